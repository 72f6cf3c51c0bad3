"""Network penalties and metrics: hand values, batching, and parameter validation naming field and value."""

import math

import pytest
import torch

from local_flex.network import (
    NetworkError,
    NetworkParams,
    limit_excess_kw,
    network_costs,
    network_metrics,
    transformer_overload_kva,
    voltage_violation_pu2,
)

F64 = torch.float64


def test_voltage_violation_by_hand():
    params = NetworkParams(v_min_pu=0.94, v_max_pu=1.10)
    v = torch.tensor([0.90, 0.94, 1.0, 1.10, 1.12], dtype=F64)
    expected = torch.tensor([0.94**2 - 0.81, 0.0, 0.0, 0.0, 1.12**2 - 1.21], dtype=F64)
    torch.testing.assert_close(voltage_violation_pu2(v**2, params), expected)


def test_costs_by_hand():
    params = NetworkParams()  # 100 GBP/(pu^2 h), 1 GBP/kVAh, limits 0.8 x rating at 0.2 GBP/kWh
    v2 = torch.tensor([[0.93**2, 1.0], [1.0, 1.0]], dtype=F64)  # 2 steps x 2 homes
    loading = torch.tensor([1.1, 0.5], dtype=F64)
    p_tr = torch.tensor([450.0, -500.0], dtype=F64)  # 500 kVA transformer: limits 400 kW each way
    costs = network_costs(v2, loading, p_tr, transformer_rating_kva=500.0, params=params, dt_h=0.5)
    assert costs.voltage_gbp.shape == (2, 2)
    assert costs.voltage_gbp[0, 0].item() == pytest.approx(100 * 0.5 * (0.94**2 - 0.93**2))
    assert costs.voltage_gbp[1].sum().item() == 0.0
    torch.testing.assert_close(costs.transformer_gbp, torch.tensor([1.0 * 0.5 * 50.0, 0.0], dtype=F64))
    torch.testing.assert_close(costs.limit_gbp, torch.tensor([0.2 * 0.5 * 50.0, 0.2 * 0.5 * 100.0], dtype=F64))
    torch.testing.assert_close(costs.total_gbp, costs.voltage_gbp.sum(-1) + costs.transformer_gbp + costs.limit_gbp)


def test_pieces_and_batching():
    params = NetworkParams(import_limit_pu=0.5, export_limit_pu=0.25)
    p = torch.tensor([[100.0, 60.0], [-40.0, 0.0]], dtype=F64)
    torch.testing.assert_close(limit_excess_kw(p, 100.0, params), torch.tensor([[50.0, 10.0], [15.0, 0.0]], dtype=F64))
    torch.testing.assert_close(transformer_overload_kva(torch.tensor([0.9, 1.25]), 400.0), torch.tensor([0.0, 100.0]))
    v2 = torch.rand(3, 4, 24, 7) * 0.4 + 0.8
    costs = network_costs(v2, torch.rand(3, 4, 24) * 2, torch.randn(3, 4, 24) * 300, transformer_rating_kva=400.0,
                          params=params, dt_h=1.0)  # fmt: skip
    assert costs.voltage_gbp.shape == (3, 4, 24, 7) and costs.total_gbp.shape == (3, 4, 24)
    assert costs.total_gbp.dtype == torch.float32


def test_metrics_by_hand():
    params = NetworkParams()
    v = torch.tensor([[[0.93, 1.0, 1.11], [0.95, 0.92, 1.0]]], dtype=F64)  # [B=1, T=2, n=3]
    loading = torch.tensor([[1.2, 0.8]], dtype=F64)
    out = network_metrics(v, loading, params=params, dt_h=0.5, penalty_gbp=torch.tensor([[1.0, 2.0]], dtype=F64))
    assert out["under_voltage_home_h"].item() == 1.0  # two home-steps of half an hour
    assert out["over_voltage_home_h"].item() == 0.5
    assert out["v_min_pu"].item() == 0.92 and out["v_max_pu"].item() == 1.11
    assert out["transformer_overload_h"].item() == 0.5 and out["transformer_loading_max_pu"].item() == 1.2
    assert out["network_penalty_gbp"].item() == 3.0


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("v_min_pu", 1.0, "v_min_pu must be in"),
        ("v_max_pu", 0.99, "v_max_pu must be in"),
        ("voltage_penalty_gbp_per_pu2_h", -1.0, "voltage_penalty_gbp_per_pu2_h must be >= 0, got -1.0"),
        ("import_limit_pu", 0.0, "import_limit_pu must be > 0"),
        ("power_factor", 0.0, "power_factor must be in"),
        ("limit_penalty_gbp_per_kwh", math.nan, "limit_penalty_gbp_per_kwh must be a finite number, got nan"),
        ("transformer_penalty_gbp_per_kvah", "1", "transformer_penalty_gbp_per_kvah must be a finite number"),
    ],
)
def test_params_errors_name_field_and_value(field, value, match):
    with pytest.raises(NetworkError, match=match):
        NetworkParams(**{field: value})


def test_params_defaults():
    params = NetworkParams()
    assert (params.v_min_pu, params.v_max_pu, params.power_factor) == (0.94, 1.10, 0.95)
    assert params.q_per_p == pytest.approx(0.328684, abs=1e-6)
