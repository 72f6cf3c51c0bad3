"""GB 2021 loader: January 2021 figures of ../data/gb-2021/README.md (skipped without the data folder)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from local_flex.scenario import ScenarioError, SystemParams, generate_scenario, load_gb2021, schema
from local_flex.scenario.gb2021 import ENV_VAR, default_gb2021_dir

DATA_DIR = default_gb2021_dir()
needs_data = pytest.mark.skipif(DATA_DIR is None, reason="gb-2021 data folder not available")


def test_default_dir_follows_the_environment_variable(monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert default_gb2021_dir() == tmp_path
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "absent"))
    assert default_gb2021_dir() is None
    monkeypatch.delenv(ENV_VAR)
    fallback = default_gb2021_dir()
    assert fallback is None or (fallback.name == "gb-2021" and Path(fallback).is_dir())


def test_missing_folder_raises(tmp_path):
    with pytest.raises(FileNotFoundError, match="hourly.csv"):
        load_gb2021(SystemParams(), data_dir=tmp_path, n_days=1)


@pytest.fixture(scope="module")
def january() -> tuple[SystemParams, object]:
    if DATA_DIR is None:
        pytest.skip("gb-2021 data folder not available")
    params = SystemParams(n_homes=3)
    return params, load_gb2021(params, data_dir=DATA_DIR, n_days=31, seed=2, dtype=torch.float64)


@needs_data
def test_january_2021_hourly(january):
    params, s = january
    assert s.batch_size == torch.Size([31]) and s[schema.PRICE].shape == (31, 24)
    price_p = s[schema.PRICE] * 100
    assert abs(float(price_p.mean()) - 16.3) < 0.05
    assert abs(float(price_p.min()) - 5.3) < 0.05 and abs(float(price_p.max()) - 35.0) < 0.05
    hourly_price = price_p.mean(0)
    torch.testing.assert_close(
        hourly_price[16:19], torch.tensor([30.8, 34.3, 31.9], dtype=torch.float64), atol=0.06, rtol=0
    )
    carbon_hourly = s[schema.CARBON].mean(0)
    assert abs(float(carbon_hourly.min()) - 158) < 1 and int(carbon_hourly.argmin()) == 4
    assert abs(float(carbon_hourly.max()) - 249) < 1 and int(carbon_hourly.argmax()) == 17
    t_out = s[schema.T_OUT]
    assert abs(float(t_out.mean()) - 2.9) < 0.05
    assert abs(float(t_out.min()) + 3.3) < 0.05 and abs(float(t_out.max()) - 11.3) < 0.05
    c_g = s[schema.PRICE] + s[schema.CARBON] * 70e-6
    assert abs(float(c_g.mean()) - 0.178) < 0.001
    assert abs(float(c_g.min()) - 0.058) < 0.001 and abs(float(c_g.max()) - 0.371) < 0.001
    assert torch.all(s[schema.SOLAR] == 0)
    assert s[schema.DAY_OF_WEEK][0] == 4 and s[schema.DAY_OF_YEAR].tolist() == list(range(31))


@needs_data
def test_households_come_from_the_generator_with_the_same_calendar(january):
    params, s = january
    generated = generate_scenario(params, 31, seed=2, dtype=torch.float64)
    assert torch.equal(generated[schema.DAY_OF_WEEK], s[schema.DAY_OF_WEEK])
    for key in schema.HOME_SERIES:
        assert torch.equal(s[schema.HOMES, key], generated[schema.HOMES, key]), key


@needs_data
def test_half_hourly():
    params = SystemParams(n_homes=2, dt_h=0.5)
    s = load_gb2021(params, data_dir=DATA_DIR, n_days=31, dtype=torch.float64)
    assert s[schema.PRICE].shape == (31, 48) and s[schema.HOMES, schema.DEMAND].shape == (31, 2, 48)
    assert abs(float(s[schema.PRICE].mean()) * 100 - 16.3) < 0.05
    t_out = s[schema.T_OUT].reshape(31, 24, 2)
    assert torch.equal(t_out[..., 0], t_out[..., 1])  # hourly temperature repeated
    hourly = load_gb2021(SystemParams(n_homes=2), data_dir=DATA_DIR, n_days=31, dtype=torch.float64)
    # the hourly file holds the means of the half-hourly values
    torch.testing.assert_close(s[schema.PRICE].reshape(31, 24, 2).mean(-1), hourly[schema.PRICE], atol=1e-9, rtol=0)


@needs_data
def test_whole_year_and_its_end():
    s = load_gb2021(SystemParams(n_homes=1), data_dir=DATA_DIR)
    assert s.batch_size == torch.Size([364])  # the series stops on 2021-12-30
    dst = load_gb2021(SystemParams(n_homes=1, dt_h=0.5), data_dir=DATA_DIR, first_day_of_year=86, n_days=1)
    assert dst[schema.PRICE].shape == (1, 48)  # 2021-03-28: a uniform 48-step day in the files
    with pytest.raises(ScenarioError, match=r"day 2021-12-31 \(day_of_year 364\): no outdoor_temp_c"):
        load_gb2021(SystemParams(n_homes=1), data_dir=DATA_DIR, first_day_of_year=360, n_days=5)
    with pytest.raises(ScenarioError, match="2021-12-31"):
        load_gb2021(SystemParams(n_homes=1, dt_h=0.5), data_dir=DATA_DIR, first_day_of_year=364, n_days=1)


@needs_data
def test_dtype_and_calendar_mid_year():
    s = load_gb2021(SystemParams(n_homes=2), data_dir=DATA_DIR, first_day_of_year=181, n_days=3)
    assert s[schema.PRICE].dtype == torch.float32
    assert s[schema.DAY_OF_YEAR].tolist() == [181, 182, 183]
    assert s[schema.DAY_OF_WEEK].tolist() == [3, 4, 5]  # 1 July 2021 was a Thursday
