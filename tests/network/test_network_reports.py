"""Network metrics in the reports: counted right on a constructed case, tables without a feeder unchanged, the
voltage-profile figure."""

import pytest
import torch
from tensordict import TensorDict

pytest.importorskip("pandapower")

from local_flex.evaluation import CostSummary, EvaluationReport  # noqa: E402
from local_flex.evaluation import figures as figs  # noqa: E402
from local_flex.network import NetworkConfig  # noqa: E402
from local_flex.scenario import SystemParams  # noqa: E402
from local_flex.system import compile_system  # noqa: E402

F64 = torch.float64


def test_day_metrics_on_a_constructed_case():
    params = SystemParams(n_homes=2, dt_h=0.5, network=NetworkConfig(enabled=True, feeder="kerber_dorf"))
    feeder = compile_system(params).feeder
    v = torch.tensor([[[0.93, 0.95, 1.12, 1.0], [0.94, 0.90, 1.0, 1.0]]], dtype=F64)  # [days, n, T]
    loading = torch.tensor([[1.2, 0.5, 1.01, 1.0]], dtype=F64)  # [days, T]
    got = feeder.day_metrics({"transformer_loading_pu": loading}, {"voltage_pu": v})
    assert set(got) == set(feeder.metric_keys)
    assert float(got["under_voltage_home_h"]) == 2 * 0.5  # 0.93 and 0.90; 0.94 is inside the band
    assert float(got["over_voltage_home_h"]) == 1 * 0.5  # 1.12
    assert float(got["v_min_pu"]) == 0.90 and float(got["v_max_pu"]) == 1.12
    assert float(got["transformer_overload_h"]) == 2 * 0.5  # 1.2 and 1.01; 1.0 is not above
    assert float(got["transformer_loading_max_pu"]) == 1.2


def summary(total, network=None, under=(0.0, 0.0), v_min=(0.95, 0.96)):
    """A two-day summary of a fleet of 10 homes with hand-set terms and metrics."""
    terms = {
        "total_gbp": torch.tensor(total, dtype=F64),
        "grid_gbp": torch.tensor(total, dtype=F64),
        **{k: torch.zeros(2, dtype=F64) for k in ("bill_gbp", "emissions_gbp", "distribution_gbp", "storage_gbp")},
    }
    if network is not None:
        terms["grid_gbp"] = terms["grid_gbp"] - torch.tensor(network, dtype=F64)
        terms.update({k: torch.zeros(2, dtype=F64) for k in ("voltage_gbp", "transformer_gbp", "limit_gbp")})
        terms["network_gbp"] = terms["voltage_gbp"] = torch.tensor(network, dtype=F64)
        terms.update(
            under_voltage_home_h=torch.tensor(under, dtype=F64),
            over_voltage_home_h=torch.tensor([0.0, 1.0], dtype=F64),
            v_min_pu=torch.tensor(v_min, dtype=F64),
            v_max_pu=torch.tensor([1.01, 1.02], dtype=F64),
            transformer_overload_h=torch.tensor([3.0, 0.0], dtype=F64),
            transformer_loading_max_pu=torch.tensor([1.1, 0.9], dtype=F64),
        )
    return CostSummary.from_days(TensorDict(terms, batch_size=(2,)), n_homes=10)


def test_summaries_and_reports_count_the_network():
    base = summary([100.0, 100.0], network=[10.0, 6.0], under=(30.0, 20.0), v_min=(0.90, 0.92))
    method = summary([80.0, 80.0], network=[2.0, 1.0], under=(4.0, 1.0))
    assert base.network == {
        "under_voltage_home_h": 50.0,
        "over_voltage_home_h": 1.0,
        "v_min_pu": 0.90,
        "v_max_pu": 1.02,
        "transformer_overload_h": 3.0,
        "transformer_loading_max_pu": 1.1,
    }
    assert base.terms_gbp["network_gbp"] == 16.0
    report = EvaluationReport(method=method, baseline=base, comfort_matched=base, name="facmac")
    assert report.under_voltage_cut_pct() == pytest.approx(90.0)  # 50 -> 5 home-hours
    assert report.savings()["network"] == pytest.approx((16.0 - 3.0) / 20 * 365 / 12)
    out = report.to_dict()
    assert out["network"]["method"]["under_voltage_home_h"] == 5.0
    assert out["under_voltage_cut_pct_vs_inflexible"] == pytest.approx(90.0)
    assert out["costs"]["baseline_inflexible"]["network"]["v_min_pu"] == 0.90
    table = report.table()
    header, costs = table.splitlines()[0].split()[1:], table.splitlines()[1].split()[1:]
    assert costs[header.index("network")] == f"{3.0 / 20 * 365 / 12:.2f}" and "[LV feeder, all days]" in table
    row = next(line for line in table.splitlines()[-4:] if line.startswith("facmac"))
    assert row.split()[1:3] == ["5", "1"] and row.endswith("90.0%")


def test_reports_without_a_feeder_are_unchanged():
    base, method = summary([100.0, 100.0]), summary([80.0, 80.0])
    assert base.network is None and "network" not in base.to_dict()
    report = EvaluationReport(method=method, baseline=base, comfort_matched=base, name="facmac")
    out = report.to_dict()
    assert "network" not in out and "under_voltage_cut_pct_vs_inflexible" not in out
    assert set(out["savings_gbp_per_home_month"]) == {"total", "bill", "emissions", "battery_depreciation",
                                                      "distribution"}  # fmt: skip
    header = report.table().splitlines()[0].split()
    assert header[:7] == ["[GBP/home/month]", "cost", "bill", "emiss.", "battery", "distr.", "saving"]
    assert "LV feeder" not in report.table()


def test_voltage_profile_figure(tmp_path):
    distance = [0.02, 0.10, 0.25]
    profiles = {"inflexible baseline": [0.97, 0.93, 0.91], "FACMAC": [0.98, 0.95, 0.945], "optimum": [0.99, 0.96, 0.95]}
    path = figs.voltage_profile(distance, profiles, (0.94, 1.10), tmp_path / "v.png", title="worst hour")
    assert path.is_file() and path.stat().st_size > 1000
    with pytest.raises(ValueError, match="FACMAC"):
        figs.voltage_profile(distance, {"FACMAC": [1.0, 1.0]}, (0.94, 1.10), tmp_path / "bad.png")


def test_ac_check_reports_exact_ac_voltages_beside_lindistflow():
    """With network.ac_check every evaluation also runs AC power flow on each step: LinDistFlow is never below AC
    and close to it at these loads; without it no AC key appears."""
    from local_flex.evaluation import BaselinePolicy, run_policy
    from local_flex.scenario import generate_scenario

    def evaluated(ac_check: bool) -> CostSummary:
        network = NetworkConfig(enabled=True, feeder="ieee_eu_lv", ac_check=ac_check)
        params = SystemParams(n_homes=12, network=network)
        days = generate_scenario(params, 2, seed=1)
        out = run_policy(days, params, BaselinePolicy(params, "inflexible"), dtype=torch.float64)
        return CostSummary.from_days(out, params.n_homes)

    plain, checked = evaluated(False), evaluated(True)
    assert not any(k.startswith("ac_") for k in plain.network)
    assert {f"ac_{k}" for k in plain.network} <= set(checked.network)
    assert {k: v for k, v in checked.network.items() if not k.startswith("ac_")} == plain.network
    ac_min, lin_min = checked.network["ac_v_min_pu"], checked.network["v_min_pu"]
    assert ac_min <= lin_min + 1e-9 and lin_min - ac_min < 0.01, (ac_min, lin_min)
    assert checked.network["ac_under_voltage_home_h"] >= checked.network["under_voltage_home_h"]
