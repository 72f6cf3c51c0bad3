"""Shared test helpers: small random scenarios that stress the edge cases (independent of the generator)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from local_flex.physics import ev
from local_flex.scenario import schema
from local_flex.scenario.params import SystemParams


def random_scenario(
    params: SystemParams, n_days: int, seed: int, *, price_low: float = 0.05, mild_share: float = 0.0
) -> TensorDict:
    """Random feasible days: arbitrary plug-in patterns (away at the start or the end of the day too), trips that
    bring cars home below the floor, bursts of demand, PV, cold and mild weather, noisy prices.

    ``mild_share`` of the days (drawn after everything else, so the other days do not change) get a cool night and
    a warm sunny afternoon, where the comfort rule's raised upper bound binds. Trips are shrunk until the day is
    feasible for each home's EV (so every draw is a valid scenario).
    """
    g = torch.Generator().manual_seed(seed)
    n, T, dt = params.n_homes, params.n_steps, params.dt_h
    f64 = torch.float64

    def rand(*shape):
        return torch.rand(*shape, generator=g, dtype=f64)

    price = price_low + 0.3 * rand(n_days, T)
    carbon = 150.0 + 100.0 * rand(n_days, T)
    t_out = -3.0 + 14.0 * rand(n_days, 1) + 2.0 * rand(n_days, T)
    solar = 300.0 * rand(n_days, T) * (rand(n_days, 1) < 0.5)
    demand = (0.1 + 0.6 * rand(n_days, n, T) + 2.0 * (rand(n_days, n, T) < 0.05)) * dt
    pv = 1.5 * rand(n_days, n, T) * (rand(n_days, n, 1) < 0.7) * dt
    # Plug-in pattern: 1-3 away periods per day at random positions.
    plugged = torch.ones(n_days, n, T, dtype=torch.bool)
    steps = torch.arange(T)
    for _ in range(3):
        start = (rand(n_days, n, 1) * T).long()
        length = (rand(n_days, n, 1) * T / 3).long()
        present = rand(n_days, n, 1) < 0.6
        plugged &= ~(present & (steps >= start) & (steps < start + length))
    homes = params.home_tensors(f64)
    dmax = homes["e_discharge_max_kwh"].view(1, n, 1)
    driving = torch.where(plugged, 0.0, rand(n_days, n, T) * dmax)
    driving = torch.where(homes["e_capacity_kwh"].view(1, n, 1) > 0, driving, 0.0)
    args = [
        homes[k].expand(n_days, n)
        for k in ("e_capacity_kwh", "e_initial_kwh", "e_min_kwh", "e_charge_max_kwh", "e_discharge_max_kwh")
    ]
    for _ in range(40):
        bounds = ev.energy_bounds(plugged, driving, *args)
        bad = ev.infeasibility_reason(bounds, plugged, driving, args[0], args[1], args[4]) != 0
        if not bad.any():
            break
        driving = torch.where(bad.unsqueeze(-1), driving * 0.7, driving)
    else:
        driving = torch.where(bad.unsqueeze(-1), torch.zeros_like(driving), driving)
    if mild_share > 0:
        mild = rand(n_days, 1) < mild_share
        hours = torch.arange(T, dtype=f64) * dt
        shape = torch.clamp(1 - (hours - 14).abs() / 9, min=0)
        night, peak = 6.0 + 6.0 * rand(n_days, 1), 20.0 + 8.0 * rand(n_days, 1)
        t_out = torch.where(mild, night + (peak - night) * shape, t_out)
        solar = torch.where(mild, 2500.0 * rand(n_days, 1) * torch.clamp(1 - (hours - 13).abs() / 4, min=0), solar)
    return TensorDict(
        {
            schema.PRICE: price,
            schema.CARBON: carbon,
            schema.T_OUT: t_out,
            schema.SOLAR: solar,
            schema.DAY_OF_WEEK: torch.arange(n_days) % 7,
            schema.DAY_OF_YEAR: torch.arange(n_days) % 365,
            schema.HOMES: TensorDict(
                {
                    schema.DEMAND: demand,
                    schema.PV: pv,
                    schema.EV_PLUGGED: plugged,
                    schema.EV_DRIVING: driving,
                },
                batch_size=[n_days, n],
            ),
        },
        batch_size=[n_days],
    )


def heterogeneous_params(n_homes: int = 4, dt_h: float = 1.0) -> SystemParams:
    """Homes that differ: battery sizes (one without EV), PV sizes, one without heating, no flexible load."""
    from local_flex.scenario.params import BuildingParams, EVParams, FlexParams, PVParams

    def cycle(values):
        return [values[i % len(values)] for i in range(n_homes)]

    return SystemParams(
        n_homes=n_homes,
        dt_h=dt_h,
        ev=EVParams(e_capacity_kwh=cycle([39.0, 60.0, 0.0, 24.0]), soc_initial_pu=cycle([1.0, 0.8, 1.0, 0.9])),
        building=BuildingParams(
            has_heating=cycle([True, True, False, True]), floor_area_m2=cycle([96.0, 120.0, 80.0, 70.0])
        ),
        flex=FlexParams(flexible_share_pu=cycle([0.1, 0.2, 0.0, 0.1])),
        pv=PVParams(p_peak_kwp=cycle([2.5, 4.0, 0.0, 1.0])),
    )


ALL_ACTIONS = ("battery", "heating", "flexible_load", "home_battery")
"""Every device type's action, in table order (local_flex.system.devices.DEVICE_TYPES)."""


def full_random_actions(n_days: int, n_homes: int, n_steps: int, seed: int, corner_share: float = 0.2):
    """Random actions of every device type ``[days, n, T, 4]`` in their boxes, some at the corners."""
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(n_days, n_homes, n_steps, len(ALL_ACTIONS), generator=g, dtype=torch.float64)
    signed = torch.tensor([True, False, False, True])
    a = torch.where(signed, 2 * a - 1, a)
    corner = torch.rand(a.shape, generator=g, dtype=torch.float64) < corner_share
    return torch.where(corner, a.round(), a)


def env_columns(env, actions):
    """The columns of ``actions [..., 4]`` (every device type) that ``env``'s fleet has, in its order."""
    return actions[..., [ALL_ACTIONS.index(name) for name in env.action_names]]


def get_or_zeros(td, key, like):
    """``td[key]``, or zeros shaped like ``like`` where the fleet has no such device (the key is absent)."""
    if key in td.keys(include_nested=True):
        return td.get(key)
    return torch.zeros_like(like, dtype=torch.bool if key[-1] == "heat_conflict" else like.dtype)
