"""One step of the system for all days and homes at once: the composition of the physics functions.

Both modes of :class:`~local_flex.envs.flex_env.FlexEnv` (hourly and day-ahead) run these two functions; so do
the demonstration replay and the baselines, through the environment.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from local_flex.envs.day_tables import HOME_CHANNELS, SYSTEM_CHANNELS, HomeConstants
from local_flex.physics import balance, costs, ev, flex_load, thermal, windows
from local_flex.scenario.params import GridParams

HomeStep = NamedTuple("HomeStep", [(name, torch.Tensor) for name in HOME_CHANNELS])
HomeStep.__doc__ = "One step of the day tables for every slot and home, each ``[B, n]``."
SystemStep = NamedTuple("SystemStep", [(name, torch.Tensor) for name in SYSTEM_CHANNELS])
SystemStep.__doc__ = "One step of the system table for every slot, each ``[B]``."


class HomeState(NamedTuple):
    """State of every home at the start of a step, each ``[B, n]``."""

    e_ev_kwh: torch.Tensor
    t_mass_degc: torch.Tensor
    flex_served_kwh: torch.Tensor
    """Flexible energy served so far today (the FIFO queue's position)."""


class Windows(NamedTuple):
    """Feasible windows of the step, each ``[B, n]`` (docs/model.md)."""

    ev_delta_min_kwh: torch.Tensor
    ev_delta_max_kwh: torch.Tensor
    heat_min_kwh: torch.Tensor
    heat_max_kwh: torch.Tensor
    flex_min_kwh: torch.Tensor
    flex_max_kwh: torch.Tensor
    t_air_free_degc: torch.Tensor
    t_mass_free_next_degc: torch.Tensor
    heat_conflict: torch.Tensor
    ev_plugged: torch.Tensor
    """EV at home this step (bool)."""
    base_import_kwh: torch.Tensor
    """Import before any decision: the fixed part of demand minus PV."""


class Decisions(NamedTuple):
    """What the homes did in a step, each ``[B, n]``."""

    ev_delta_kwh: torch.Tensor
    b_in_kwh: torch.Tensor
    b_out_kwh: torch.Tensor
    heat_kwh: torch.Tensor
    flex_served_kwh: torch.Tensor
    consumption_kwh: torch.Tensor
    p_net_kwh: torch.Tensor
    t_air_degc: torch.Tensor


def initial_state(constants: HomeConstants, batch: int) -> HomeState:
    """Start of the day: EV at E0, building mass at its initial temperature, nothing served."""
    n = constants.e_initial_kwh.shape[-1]
    e = constants.e_initial_kwh.expand(batch, n).clone()
    return HomeState(e, constants.t_mass_initial_degc.expand(batch, n).clone(), torch.zeros_like(e))


def step_windows(state: HomeState, home: HomeStep, c: HomeConstants) -> Windows:
    """Feasible windows of every device for the current state."""
    plugged = home.plugged > 0.5
    delta_min, delta_max = ev.battery_window(
        state.e_ev_kwh,
        plugged,
        home.driving_kwh,
        home.ev_end_min_kwh,
        home.ev_end_max_kwh,
        c.e_charge_max_kwh,
        c.e_discharge_max_kwh,
    )
    heat_min, heat_max, t_mass_free_next, t_air_free, conflict = thermal.heating_window(
        state.t_mass_degc,
        home.free_mass_degc,
        home.free_air_degc,
        home.t_lower_degc,
        home.t_upper_degc,
        home.t_mass_ceiling_next_degc,
        c.k_mass,
        c.k_air,
        c.gain_mass_per_kwh,
        c.gain_air_per_kwh,
        c.has_heating,
    )
    flex_min, flex_max = flex_load.flex_window(state.flex_served_kwh, home.flex_cum_arrived_kwh, home.flex_cum_due_kwh)
    base_import = home.fixed_kwh - home.pv_kwh
    return Windows(
        delta_min,
        delta_max,
        heat_min,
        heat_max,
        flex_min,
        flex_max,
        t_air_free,
        t_mass_free_next,
        conflict,
        plugged,
        base_import,
    )


def apply_action(
    action: torch.Tensor, w: Windows, state: HomeState, home: HomeStep, c: HomeConstants
) -> tuple[HomeState, Decisions]:
    """Translate ``action`` ``[B, n, 3]`` (battery, heating, flexible load) into decisions and the next state."""
    a_bat, a_heat, a_flex = action.unbind(-1)
    plugged = home.plugged > 0.5
    delta = ev.battery_delta(a_bat, w.ev_delta_min_kwh, w.ev_delta_max_kwh)
    b_in, b_out = ev.battery_flows(delta, plugged)
    heat = windows.from_unit_action(a_heat, w.heat_min_kwh, w.heat_max_kwh)
    t_mass_next, t_air = thermal.apply_heating(
        heat, w.t_mass_free_next_degc, w.t_air_free_degc, c.gain_mass_per_kwh, c.gain_air_per_kwh
    )
    served = flex_load.flex_served(a_flex, w.flex_min_kwh, w.flex_max_kwh)
    consumption = home.fixed_kwh + served
    p_net = balance.home_net_import(consumption, heat, b_in, b_out, home.pv_kwh, c.eta_charge, c.eta_discharge)
    next_state = HomeState(state.e_ev_kwh + delta, t_mass_next, state.flex_served_kwh + served)
    return next_state, Decisions(delta, b_in, b_out, heat, served, consumption, p_net, t_air)


def step_costs(d: Decisions, home: HomeStep, system: SystemStep, grid: GridParams) -> costs.StepCosts:
    """Cost terms of the step (driving energy counts as battery throughput)."""
    return costs.step_costs(
        d.p_net_kwh,
        d.b_in_kwh + d.b_out_kwh + home.driving_kwh,
        system.price_gbp_per_kwh,
        system.carbon_cost_gbp_per_kwh,
        grid.c_distribution_gbp_per_kwh,
        grid.c_storage_gbp_per_kwh,
        grid.eps_grid_per_kwh,
    )
