"""Real GB 2021 system series (Oxford) with generated households (docs/scenarios.md, "GB 2021 loader").

The shared data folder ``gb-2021`` (read-only, never copied into this repository) holds:

- ``hourly.csv``: ``hour_start``, ``import_price_p_per_kwh``, ``export_price_p_per_kwh``,
  ``carbon_intensity_g_per_kwh``, ``outdoor_temp_c``, 2021-01-01 00:00 to 2021-12-30 23:00 (the source series
  stops one day short: 364 days);
- ``half_hourly_price_carbon.csv``: ``period_start``, prices and carbon intensity every 30 min, all 365
  days.

:func:`load_gb2021` takes the system series from these files and the households (demand, PV, EV) from
:func:`~local_flex.scenario.generator.generate_scenario` with the same calendar. Only the import price is
used (p/kWh / 100 -> GBP/kWh): the model prices exports at the substation's ``C_g`` (docs/model.md), so the
export price column is ignored. ``solar_gain_w`` is 0 (the paper neglects it in January).

Step: ``dt_h = 1`` reads ``hourly.csv``; ``dt_h = 0.5`` reads ``half_hourly_price_carbon.csv`` with the hourly
temperature repeated to both half-hours; a whole multiple of 1 h averages the hourly rows. Other steps raise.

Clock and daylight saving: every date in both files, the change days 2021-03-28 and 2021-10-31 included,
has exactly 24 hourly (48 half-hourly) rows on a uniform clock, so each date is taken as one day of ``T``
steps and no hour is dropped or duplicated. A date with a different number of rows (a missing or repeated
clock hour) is rejected naming the date, like a date beyond the end of the series (2021-12-31 for the
temperature).
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict

from local_flex.scenario import schema
from local_flex.scenario.generator import generate_scenario
from local_flex.scenario.params import SystemParams
from local_flex.scenario.validation import ScenarioError, validate_scenario

ENV_VAR = "LOCAL_FLEX_GB2021_DIR"
"""Environment variable naming the gb-2021 data folder."""
YEAR = 2021
DAYS_IN_YEAR = 365
HOURLY_FILE = "hourly.csv"
HALF_HOURLY_FILE = "half_hourly_price_carbon.csv"
PENCE_PER_GBP = 100.0
_PRICE_COLUMN = "import_price_p_per_kwh"
_CARBON_COLUMN = "carbon_intensity_g_per_kwh"
_T_OUT_COLUMN = "outdoor_temp_c"


def default_gb2021_dir() -> Path | None:
    """The gb-2021 data folder: ``$LOCAL_FLEX_GB2021_DIR`` if set, else ``<repo>/../shared/data/gb-2021``.

    Returns:
        The folder if it exists (the environment variable, when set, is the only candidate), else ``None``.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        path = Path(env).expanduser()
        return path if path.is_dir() else None
    path = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "gb-2021"
    return path if path.is_dir() else None


def _read_series(path: Path, time_column: str, columns: tuple[str, ...], steps_per_day: int) -> pd.DataFrame:
    """Read ``path`` and index it by (date, step of the day); checks the clock grid."""
    if not path.is_file():
        raise FileNotFoundError(f"gb-2021 file not found: {path}")
    frame = pd.read_csv(path)
    missing = [c for c in (time_column, *columns) if c not in frame.columns]
    if missing:
        raise ScenarioError(f"{path}: missing column(s) {missing}")
    stamps = pd.to_datetime(frame[time_column], format="ISO8601")
    frame = frame[list(columns)].copy()
    frame["date"] = stamps.dt.date
    minutes = stamps.dt.hour * 60 + stamps.dt.minute
    step_min = 24 * 60 // steps_per_day
    frame["step"] = minutes // step_min
    off_grid = (minutes % step_min != 0).to_numpy()
    if off_grid.any():
        r = int(np.flatnonzero(off_grid)[0])
        raise ScenarioError(f"{path}: timestamp {stamps.iloc[r]} is not on the {step_min} min grid")
    return frame


def _day_block(frame: pd.DataFrame, dates: list[_dt.date], steps: int, path: Path, column: str) -> np.ndarray:
    """Values of ``column`` for ``dates``, ``[days, steps]``; every date must have each step exactly once."""
    sub = frame[frame["date"].isin(dates)]
    counts = sub.groupby("date").size().reindex(dates, fill_value=0)
    distinct = sub.drop_duplicates(["date", "step"]).groupby("date").size().reindex(dates, fill_value=0)
    bad = (counts != steps) | (distinct != steps)
    if bad.any():
        date = bad[bad].index[0]
        if counts[date] == 0:
            raise ScenarioError(
                f"day {date.isoformat()} (day_of_year {date.timetuple().tm_yday - 1}): no {column} in "
                f"{path.name} (the series ends on {frame['date'].max().isoformat()})"
            )
        raise ScenarioError(
            f"day {date.isoformat()}: {counts[date]} rows in {path.name}, expected {steps} (one per step; a "
            "daylight-saving day with a missing or repeated clock hour is not supported)"
        )
    table = sub.pivot(index="date", columns="step", values=column).reindex(index=dates, columns=range(steps))
    values = table.to_numpy(dtype=np.float64)
    if not np.isfinite(values).all():
        d = int(np.flatnonzero(~np.isfinite(values).all(-1))[0])
        raise ScenarioError(f"day {dates[d].isoformat()}, {column}: missing value in {path.name}")
    return values


def load_gb2021(
    params: SystemParams,
    *,
    data_dir: str | os.PathLike | None = None,
    n_days: int | None = None,
    first_day_of_year: int = 0,
    seed: int = 0,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> TensorDict:
    """A scenario of consecutive 2021 days: real price, carbon and temperature, generated households.

    Args:
        params: system parameters (``dt_h`` 1 h, 0.5 h or a whole number of hours).
        data_dir: the gb-2021 folder; default :func:`default_gb2021_dir`.
        n_days: number of days from ``first_day_of_year``; default: all days up to the end of the data
            (2021-12-30, the last day with temperature).
        first_day_of_year: first day (0 = 1 January 2021).
        seed: seed of the household generator (:func:`~local_flex.scenario.generator.generate_scenario`).
        dtype: floating dtype of the series.
        device: device of the returned TensorDict.

    Returns:
        A scenario (docs/scenarios.md) of batch size ``[n_days]``.

    Raises:
        FileNotFoundError: if the data folder or a file is missing.
        ScenarioError: if a requested day has no complete data (naming the date) or the step is unsupported.
    """
    if data_dir is None:
        data_dir = default_gb2021_dir()
        if data_dir is None:
            raise FileNotFoundError(f"no gb-2021 data folder: set {ENV_VAR} or pass data_dir")
    data_dir = Path(data_dir)
    if isinstance(first_day_of_year, bool) or not isinstance(first_day_of_year, int):
        raise ValueError(f"first_day_of_year = {first_day_of_year!r}: must be an int")
    if not 0 <= first_day_of_year < DAYS_IN_YEAR:
        raise ValueError(f"first_day_of_year = {first_day_of_year}: must lie in [0, {DAYS_IN_YEAR - 1}]")
    dt_h, n_steps = params.dt_h, params.n_steps
    hourly_path = data_dir / HOURLY_FILE
    hourly = _read_series(
        hourly_path,
        "hour_start",
        (_PRICE_COLUMN, _CARBON_COLUMN, _T_OUT_COLUMN),
        24,
    )
    if n_days is None:
        last = hourly["date"].max()
        n_days = (last - _dt.date(YEAR, 1, 1)).days + 1 - first_day_of_year
        if n_days < 1:
            raise ScenarioError(f"first_day_of_year {first_day_of_year} lies beyond the end of the data ({last})")
    if isinstance(n_days, bool) or not isinstance(n_days, int) or n_days < 1:
        raise ValueError(f"n_days = {n_days!r}: must be an int >= 1")
    dates = [_dt.date(YEAR, 1, 1) + _dt.timedelta(days=first_day_of_year + d) for d in range(n_days)]

    t_out_hourly = _day_block(hourly, dates, 24, hourly_path, _T_OUT_COLUMN)
    if abs(dt_h - 0.5) < 1e-9:
        half_path = data_dir / HALF_HOURLY_FILE
        half = _read_series(
            half_path,
            "period_start",
            (_PRICE_COLUMN, _CARBON_COLUMN),
            48,
        )
        price_p = _day_block(half, dates, 48, half_path, _PRICE_COLUMN)
        carbon = _day_block(half, dates, 48, half_path, _CARBON_COLUMN)
        t_out = np.repeat(t_out_hourly, 2, axis=-1)
    elif dt_h >= 1 and abs(dt_h - round(dt_h)) < 1e-9:
        k = int(round(dt_h))

        def coarse(x: np.ndarray) -> np.ndarray:
            return x.reshape(n_days, n_steps, k).mean(-1)

        price_p = coarse(_day_block(hourly, dates, 24, hourly_path, _PRICE_COLUMN))
        carbon = coarse(_day_block(hourly, dates, 24, hourly_path, _CARBON_COLUMN))
        t_out = coarse(t_out_hourly)
    else:
        raise ScenarioError(f"params.dt_h = {dt_h:g} h: the gb-2021 loader supports 0.5 h and whole hours")

    households = generate_scenario(params, n_days, seed, start_day_of_year=first_day_of_year, dtype=torch.float64)
    f64 = torch.float64
    scenario = TensorDict(
        {
            schema.PRICE: torch.tensor(price_p / PENCE_PER_GBP, dtype=f64),
            schema.CARBON: torch.tensor(carbon, dtype=f64),
            schema.T_OUT: torch.tensor(t_out, dtype=f64),
            schema.SOLAR: torch.zeros(n_days, n_steps, dtype=f64),
            schema.DAY_OF_WEEK: torch.tensor([d.weekday() for d in dates], dtype=torch.int64),
            schema.DAY_OF_YEAR: torch.tensor([d.timetuple().tm_yday - 1 for d in dates], dtype=torch.int64),
            schema.DATE: torch.tensor([schema.date_code(d) for d in dates], dtype=torch.int64),
            schema.HOMES: households.get(schema.HOMES),
        },
        batch_size=[n_days],
    )
    if not torch.equal(scenario.get(schema.DAY_OF_WEEK), households.get(schema.DAY_OF_WEEK)):
        raise AssertionError("calendar of the generator and of the data disagree")  # pragma: no cover
    validate_scenario(scenario, params, day_labels=[d.isoformat() for d in dates])
    return scenario.apply(lambda x: x.to(dtype) if x.is_floating_point() else x).to(device)
