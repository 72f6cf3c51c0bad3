"""The batched environment (float64) against the scalar reference, which shares no code with it."""

import pytest
import torch
from helpers import heterogeneous_params, random_scenario
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_env_properties import system_params
from torchrl.envs.utils import step_mdp

from local_flex.envs.flex_env import FlexEnv
from local_flex.evaluation.baselines import BaselinePolicy
from local_flex.reference import day_from_scenario, simulate_day

F64 = torch.float64
ATOL = 1e-6
# env key (under ("agents", "info") or ("agents", "window")) -> reference key
HOME_KEYS = {
    ("info", "b_in_kwh"): "b_in_kwh",
    ("info", "b_out_kwh"): "b_out_kwh",
    ("info", "ev_delta_kwh"): "delta_kwh",
    ("info", "heat_kwh"): "heat_kwh",
    ("info", "flex_served_kwh"): "flex_served_kwh",
    ("info", "consumption_kwh"): "consumption_kwh",
    ("info", "p_net_kwh"): "p_net_kwh",
    ("info", "t_air_degc"): "t_air_degc",
    ("info", "distribution_gbp"): "home_distribution_gbp",
    ("info", "storage_gbp"): "home_storage_gbp",
    ("info", "heat_conflict"): "heat_conflict",
}
WINDOW_KEYS = {
    "ev_delta_min_kwh": "delta_min_kwh",
    "ev_delta_max_kwh": "delta_max_kwh",
    "heat_min_kwh": "heat_min_kwh",
    "heat_max_kwh": "heat_max_kwh",
    "flex_min_kwh": "flex_min_kwh",
    "flex_max_kwh": "flex_max_kwh",
}
STATE_KEYS = {"e_ev_kwh": "e_ev_kwh", "t_mass_degc": "t_mass_degc"}
SYSTEM_KEYS = {
    "grid_import_kwh": "grid_import_kwh",
    "grid_gbp": "grid_gbp",
    "bill_gbp": "bill_gbp",
    "emissions_gbp": "emissions_gbp",
    "distribution_gbp": "distribution_gbp",
    "storage_gbp": "storage_gbp",
}


def run_env(env, policy):
    """Hourly rollout, recording what the reference records: [days, n, T] per home, [days, T] per system."""
    td = env.reset()
    record = {k: [] for k in [*HOME_KEYS, *WINDOW_KEYS, *STATE_KEYS, *SYSTEM_KEYS, "reward", "action"]}
    for t in range(env.n_steps):
        td = policy(td, t)
        for k in WINDOW_KEYS:
            record[k].append(td["agents", "window", k])
        for k in STATE_KEYS:
            record[k].append(td["agents", k])
        record["action"].append(td["agents", "action"])
        out = env.step(td)
        for k in HOME_KEYS:
            record[k].append(out[("next", "agents") + k])
        for k in SYSTEM_KEYS:
            record[k].append(out["next", "info", k])
        record["reward"].append(out["next", "reward"].squeeze(-1))
        td = step_mdp(out)
    final = {"e_ev_end_kwh": td["agents", "e_ev_kwh"], "t_mass_end_degc": td["agents", "t_mass_degc"]}
    return {k: torch.stack(v, -1) if k != "action" else torch.stack(v, 2) for k, v in record.items()}, final


def assert_matches(env_record, final, reference, day):
    ref = lambda key: torch.tensor(reference[key], dtype=F64)  # noqa: E731
    for k, rk in [*HOME_KEYS.items(), *WINDOW_KEYS.items(), *STATE_KEYS.items()]:
        got = env_record[k][day]
        expected = ref(rk).to(got.dtype)
        torch.testing.assert_close(got, expected, atol=ATOL, rtol=0, msg=lambda m, k=k: f"{k}: {m}")
    for k, rk in [*SYSTEM_KEYS.items(), ("reward", "reward")]:
        torch.testing.assert_close(env_record[k][day], ref(rk), atol=ATOL, rtol=0, msg=lambda m, k=k: f"{k}: {m}")
    torch.testing.assert_close(final["e_ev_end_kwh"][day], ref("e_ev_end_kwh"), atol=ATOL, rtol=0)
    torch.testing.assert_close(final["t_mass_end_degc"][day], ref("t_mass_end_degc"), atol=ATOL, rtol=0)
    assert float(env_record["reward"][day].sum()) == pytest.approx(-reference["total_cost_gbp"], abs=ATOL)


def random_actions(n_days, n, T, seed):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(n_days, n, T, 3, generator=g, dtype=F64)
    a[..., 0] = 2 * a[..., 0] - 1
    # Some actions at the corners, where windows are often tight.
    corner = torch.rand(n_days, n, T, 3, generator=g, dtype=F64) < 0.2
    return torch.where(corner, a.round(), a)


def compare_random_actions(params, seed):
    n_days = 2
    scenario = random_scenario(params, n_days, seed)
    actions = random_actions(n_days, params.n_homes, params.n_steps, seed + 1)

    def policy(td, t):
        td["agents", "action"] = actions[:, :, t]
        return td

    record, final = run_env(FlexEnv(scenario, params, dtype=F64), policy)
    for day in range(n_days):
        plan = [[tuple(actions[day, i, t].tolist()) for i in range(params.n_homes)] for t in range(params.n_steps)]
        reference = simulate_day(params, day_from_scenario(scenario, day), plan)
        assert_matches(record, final, reference, day)


@pytest.mark.parametrize("dt_h", [1.0, 0.5])
def test_heterogeneous_homes_random_actions(dt_h):
    compare_random_actions(heterogeneous_params(4, dt_h), seed=7)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params=system_params(), seed=st.integers(0, 10_000))
def test_random_parameters_random_actions(params, seed):
    compare_random_actions(params, seed)


@pytest.mark.parametrize("kind", ["inflexible", "comfort_matched"])
def test_baselines_match_reference(kind):
    params = heterogeneous_params(4)
    scenario = random_scenario(params, 2, seed=5)
    baseline = BaselinePolicy(params, kind)
    record, final = run_env(FlexEnv(scenario, params, dtype=F64), lambda td, t: baseline(td))
    for day in range(2):
        reference = simulate_day(params, day_from_scenario(scenario, day), kind)
        assert_matches(record, final, reference, day)
        torch.testing.assert_close(
            record["action"][day],
            torch.tensor(reference["actions"], dtype=F64).permute(1, 0, 2),
            atol=ATOL,
            rtol=0,
        )
