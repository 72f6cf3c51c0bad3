"""The batched environment (float64) against the scalar reference, which shares no code with it."""

import pytest
import torch
from helpers import env_columns, full_random_actions, get_or_zeros, heterogeneous_params, random_scenario
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_env_properties import system_params
from torchrl.envs.utils import step_mdp

from local_flex.envs.flex_env import FlexEnv
from local_flex.evaluation.policies import BaselinePolicy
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
    ("info", "comfort_violation_kh"): "comfort_violation_kh",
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
# keys a fleet without the device does not emit (the reference reports its own values there)
OWNER = {
    "t_mass_degc": "heating",
    ("info", "t_air_degc"): "heating",
    "e_ev_kwh": "ev",
}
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
    zeros = torch.zeros(env.batch_size[0], env.n_homes, dtype=env.float_dtype)
    for t in range(env.n_steps):
        td = policy(td, t)
        for k in WINDOW_KEYS:
            record[k].append(get_or_zeros(td, ("agents", "window", k), zeros))
        for k in STATE_KEYS:
            record[k].append(get_or_zeros(td, ("agents", k), zeros))
        record["action"].append(td["agents", "action"])
        out = env.step(td)
        for k in HOME_KEYS:
            record[k].append(get_or_zeros(out, ("next", "agents") + k, zeros))
        for k in SYSTEM_KEYS:
            record[k].append(out["next", "info", k])
        record["reward"].append(out["next", "reward"].squeeze(-1))
        td = step_mdp(out)
    final = {
        "e_ev_end_kwh": get_or_zeros(td, ("agents", "e_ev_kwh"), zeros),
        "t_mass_end_degc": get_or_zeros(td, ("agents", "t_mass_degc"), zeros),
    }
    out = {k: torch.stack(v, -1) if k != "action" else torch.stack(v, 2) for k, v in record.items()}
    out["devices"] = {d.name for d in env.model.devices}
    return out, final


def assert_matches(env_record, final, reference, day):
    ref = lambda key: torch.tensor(reference[key], dtype=F64)  # noqa: E731
    for k, rk in [*HOME_KEYS.items(), *WINDOW_KEYS.items(), *STATE_KEYS.items()]:
        owner = OWNER.get(k)
        if owner is not None and owner not in env_record["devices"]:
            continue  # the fleet has no such device: the env has no key, the reference its own default
        got = env_record[k][day]
        expected = ref(rk).to(got.dtype)
        torch.testing.assert_close(got, expected, atol=ATOL, rtol=0, msg=lambda m, k=k: f"{k}: {m}")
    for k, rk in [*SYSTEM_KEYS.items(), ("reward", "reward")]:
        torch.testing.assert_close(env_record[k][day], ref(rk), atol=ATOL, rtol=0, msg=lambda m, k=k: f"{k}: {m}")
    has = env_record["devices"]
    if "ev" in has:
        torch.testing.assert_close(final["e_ev_end_kwh"][day], ref("e_ev_end_kwh"), atol=ATOL, rtol=0)
    if "heating" in has:
        torch.testing.assert_close(final["t_mass_end_degc"][day], ref("t_mass_end_degc"), atol=ATOL, rtol=0)
    assert float(env_record["reward"][day].sum()) == pytest.approx(-reference["total_cost_gbp"], abs=ATOL)


def compare_random_actions(params, seed):
    n_days = 2
    scenario = random_scenario(params, n_days, seed, mild_share=0.5)
    # Every device type's action (some at the corners, where windows are often tight); the env takes its columns.
    actions = full_random_actions(n_days, params.n_homes, params.n_steps, seed + 1)
    env = FlexEnv(scenario, params, dtype=F64)

    def policy(td, t):
        td["agents", "action"] = env_columns(env, actions[:, :, t])
        return td

    record, final = run_env(env, policy)
    for day in range(n_days):
        plan = [[tuple(actions[day, i, t, :3].tolist()) for i in range(params.n_homes)] for t in range(params.n_steps)]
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
    scenario = random_scenario(params, 2, seed=5, mild_share=0.5)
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
