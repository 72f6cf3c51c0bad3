"""LinDistFlow in cvxpy: DPP, the same voltages and penalty as the torch model, binding, hard limits, errors."""

import cvxpy as cp
import numpy as np
import pytest
import torch

pytest.importorskip("pandapower")

from local_flex.network import (  # noqa: E402
    NetworkError,
    NetworkModel,
    NetworkParams,
    ac_power_flow,
    network_costs,
    place_homes,
)
from local_flex.network.cvx import lindistflow_cvx  # noqa: E402

T, DT_H = 12, 2.0


def flexible_day(model, params, **kwargs):
    """Homes with a base load and a flexible energy to place anywhere in the day (at most 11 kW), a price per step."""
    n = model.n_homes
    base = cp.Parameter((n, T), name="base_kwh")
    flex = cp.Parameter(n, nonneg=True, name="flex_kwh")
    price = cp.Parameter(T, name="price_gbp_per_kwh")
    x = cp.Variable((n, T), nonneg=True)
    grid = cp.Variable(T)
    p_net = base + x
    net = lindistflow_cvx(model, p_net, DT_H, params, **kwargs)
    constraints = [cp.sum(x, axis=1) == flex, x <= 11.0 * DT_H, grid == cp.sum(p_net, axis=0), *net.constraints]
    problem = cp.Problem(cp.Minimize(price @ grid + net.penalty_gbp), constraints)
    return problem, base, flex, price, p_net, net


def set_day(base, flex, price, n, seed):
    rng = np.random.default_rng(seed)
    base.value = rng.uniform(0.3, 1.5, (n, T)) * DT_H
    flex.value = rng.uniform(10.0, 30.0, n)
    price.value = 0.2 + 0.1 * rng.random(T)
    price.value[3] = 0.05  # one cheap step: everyone would charge at once


@pytest.fixture(scope="module")
def model(ieee):
    return NetworkModel(ieee, place_homes(ieee, 20, seed=0))


def test_dpp_and_same_numbers_as_torch(model):
    params = NetworkParams()
    problem, base, flex, price, p_net, net = flexible_day(model, params)
    assert problem.is_dcp(dpp=True)
    for seed in (0, 1):  # re-solve the compiled problem for another day
        set_day(base, flex, price, model.n_homes, seed)
        problem.solve(solver=cp.CLARABEL)
        assert problem.status == "optimal"
        p_kw = torch.from_numpy(p_net.value.T / DT_H)  # [T, n]
        flow = model.lindistflow(p_kw)
        np.testing.assert_allclose(net.v2_home_pu.value.T, flow.v2_pu.numpy(), atol=1e-8)
        np.testing.assert_allclose(net.p_transformer_kw.value, flow.p_transformer_kw.numpy(), atol=1e-6)
        rating = model.transformer_rating_kva
        costs = network_costs(flow.v2_pu, flow.transformer_loading_pu, flow.p_transformer_kw,
                              transformer_rating_kva=rating, params=params, dt_h=DT_H)  # fmt: skip
        assert net.penalty_gbp.value == pytest.approx(costs.total_gbp.sum().item(), abs=1e-5)
        assert net.voltage_gbp.value == pytest.approx(costs.voltage_gbp.sum().item(), abs=1e-5)


def test_penalty_binds_and_hard_limits_hold(model):
    free = NetworkParams(voltage_penalty_gbp_per_pu2_h=0.0)
    problem, base, flex, price, p_net, net = flexible_day(model, free)
    set_day(base, flex, price, model.n_homes, 0)
    problem.solve(solver=cp.CLARABEL)
    v_free = np.sqrt(net.v2_home_pu.value)
    assert v_free.min() < 0.93  # without the penalty the cheap step breaks the band

    problem, base, flex, price, p_net, net = flexible_day(model, NetworkParams())
    set_day(base, flex, price, model.n_homes, 0)
    problem.solve(solver=cp.CLARABEL)
    assert np.sqrt(net.v2_home_pu.value).min() > 0.935  # with the default price it hardly does

    problem, base, flex, price, p_net, net = flexible_day(model, NetworkParams(), hard_voltage_limits=True)
    set_day(base, flex, price, model.n_homes, 0)
    problem.solve(solver=cp.CLARABEL)
    assert net.v2_home_pu.value.min() >= 0.94**2 - 1e-7 and net.voltage_gbp.value == 0.0
    # LinDistFlow sits above AC: at the limit the AC voltage is lower by a few thousandths of a pu
    ac = ac_power_flow(model.feeder, model.placement, p_net.value.T / DT_H)
    gap = np.sqrt(net.v2_home_pu.value.T) - ac.v_pu
    assert 0.0 <= gap.min() and gap.max() < 0.004


def test_slack_as_a_parameter(model):
    v2_lv = cp.Parameter(nonneg=True, value=1.05**2)
    problem, base, flex, price, p_net, net = flexible_day(model, NetworkParams(), v2_lv_pu=v2_lv)
    assert problem.is_dcp(dpp=True)
    set_day(base, flex, price, model.n_homes, 2)
    problem.solve(solver=cp.CLARABEL)
    flow = model.lindistflow(torch.from_numpy(p_net.value.T / DT_H), slack_pu=1.05)
    np.testing.assert_allclose(net.v2_home_pu.value.T, flow.v2_pu.numpy(), atol=1e-8)


def test_bad_inputs(model, ieee):
    x = cp.Variable((model.n_homes + 1, T))
    with pytest.raises(NetworkError, match=r"shape \[20, T\]"):
        lindistflow_cvx(model, x, DT_H, NetworkParams())
    y = cp.Variable((model.n_homes, T))
    with pytest.raises(NetworkError, match="dt_h must be positive"):
        lindistflow_cvx(model, y, 0.0, NetworkParams())
    with pytest.raises(NetworkError, match="power_factor 0.9 differs"):
        lindistflow_cvx(model, y, DT_H, NetworkParams(power_factor=0.9))
