"""Everything about a day that does not depend on the agents' actions, computed once per scenario.

The backward recursions (EV energy bounds, mass-temperature ceiling), the flexible-load schedule and the
exogenous terms of the thermal step depend only on the exogenous inputs and the parameters. They are computed
for every day of the scenario pool when the environment is built, and each step reads one time slice.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict

from local_flex.physics import costs, ev, flex_load, thermal
from local_flex.scenario import schema
from local_flex.scenario.params import SystemParams

# Channels of the per-step home table, [days, T, len(HOME_CHANNELS), n].
HOME_CHANNELS = (
    "fixed_kwh",
    "pv_kwh",
    "plugged",
    "driving_kwh",
    "ev_end_min_kwh",
    "ev_end_max_kwh",
    "flex_cum_arrived_kwh",
    "flex_cum_due_kwh",
    "free_mass_degc",
    "free_air_degc",
    "t_lower_degc",
    "t_upper_degc",
    "t_mass_ceiling_next_degc",
    "t_required_degc",
)
# Channels of the per-step system table, [days, T, len(SYSTEM_CHANNELS)].
SYSTEM_CHANNELS = ("price_gbp_per_kwh", "carbon_cost_gbp_per_kwh", "grid_cost_gbp_per_kwh")


@dataclass(frozen=True)
class HomeConstants:
    """Per-home constants of the step physics, each ``[n]``."""

    e_initial_kwh: torch.Tensor
    e_capacity_kwh: torch.Tensor
    e_charge_max_kwh: torch.Tensor
    e_discharge_max_kwh: torch.Tensor
    eta_charge: torch.Tensor
    eta_discharge: torch.Tensor
    k_mass: torch.Tensor
    k_air: torch.Tensor
    gain_mass_per_kwh: torch.Tensor
    gain_air_per_kwh: torch.Tensor
    has_heating: torch.Tensor
    t_mass_initial_degc: torch.Tensor
    p_peak_kwp: torch.Tensor


@dataclass(frozen=True)
class DayTables:
    """Precomputed day data of a scenario pool (see module docstring)."""

    home: torch.Tensor
    """``[days, T, len(HOME_CHANNELS), n]``."""
    system: torch.Tensor
    """``[days, T, len(SYSTEM_CHANNELS)]``."""
    constants: HomeConstants
    scenario: TensorDict
    """The scenario itself (``[days]``), on the tables' device and dtype, for observations."""

    @property
    def n_days(self) -> int:
        return self.home.shape[0]

    @property
    def n_steps(self) -> int:
        return self.home.shape[1]

    @property
    def n_homes(self) -> int:
        return self.home.shape[-1]

    def home_rows(self, day: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """The home table at ``(day[b], step[b])`` for every slot ``b``, ``[B, K, n]`` (contiguous).

        ``index_select`` over rows of ``[days * T, K, n]`` copies whole contiguous rows, much faster than
        two-dimensional advanced indexing.
        """
        return self.home.flatten(0, 1).index_select(0, day * self.n_steps + step)

    def system_rows(self, day: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """The system table at ``(day[b], step[b])``, ``[B, len(SYSTEM_CHANNELS)]``."""
        return self.system.flatten(0, 1).index_select(0, day * self.n_steps + step)

    def home_channel(self, name: str) -> torch.Tensor:
        """One channel for all days as ``[days, n, T]``."""
        return self.home[:, :, HOME_CHANNELS.index(name)].transpose(-1, -2)


def build_day_tables(
    scenario: TensorDict,
    params: SystemParams,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> DayTables:
    """Precompute the day tables of every day of ``scenario`` (``[days]``) in float64, then cast to ``dtype``."""
    homes_p = params.home_tensors(torch.float64, "cpu")
    sc = scenario.to("cpu")
    homes = sc[schema.HOMES]
    f64 = torch.float64
    demand = homes[schema.DEMAND].to(f64)  # [D, n, T]
    plugged = homes[schema.EV_PLUGGED].bool()
    driving = homes[schema.EV_DRIVING].to(f64)
    pv = homes[schema.PV].to(f64)
    n_days, n_homes, n_steps = demand.shape
    if n_homes != params.n_homes or n_steps != params.n_steps:
        raise ValueError(
            f"scenario has {n_homes} homes x {n_steps} steps but params expect "
            f"{params.n_homes} homes x {params.n_steps} steps (dt_h = {params.dt_h:g})"
        )

    def per_home(key: str) -> torch.Tensor:
        return homes_p[key].expand(n_days, n_homes).contiguous()  # stride-0 inputs slow the recursion ~10x

    bounds = ev.energy_bounds(
        plugged,
        driving,
        per_home("e_capacity_kwh"),
        per_home("e_initial_kwh"),
        per_home("e_min_kwh"),
        per_home("e_charge_max_kwh"),
        per_home("e_discharge_max_kwh"),
    )
    fixed, cum_arrived, cum_due = flex_load.demand_schedule(
        demand, per_home("flexible_share_pu"), params.flex_window_steps
    )
    t_out = sc[schema.T_OUT].to(f64).unsqueeze(1)  # [D, 1, T]
    solar = sc[schema.SOLAR].to(f64).unsqueeze(1)
    kappa_mass = homes_p["kappa_mass"].unsqueeze(0)  # [1, n, 5]
    kappa_air = homes_p["kappa_air"].unsqueeze(0)
    free_mass = thermal.exogenous_terms(kappa_mass, t_out, solar)  # [D, n, T]
    free_air = thermal.exogenous_terms(kappa_air, t_out, solar)
    t_lower = homes_p["t_lower_degc"].expand(n_days, n_homes, n_steps)
    unheated = thermal.unheated_air_temperature(
        homes_p["t_mass_initial_degc"].expand(n_days, n_homes), free_mass, free_air, kappa_mass, kappa_air
    )
    t_upper = torch.maximum(homes_p["t_upper_degc"].expand(n_days, n_homes, n_steps), unheated)
    ceiling = thermal.mass_temperature_ceiling(
        t_upper, free_mass, free_air, kappa_mass.expand(n_days, -1, -1), kappa_air.expand(n_days, -1, -1)
    )
    channels = {
        "fixed_kwh": fixed,
        "pv_kwh": pv,
        "plugged": plugged.to(f64),
        "driving_kwh": driving,
        "ev_end_min_kwh": bounds.end_min_kwh,
        "ev_end_max_kwh": bounds.end_max_kwh,
        "flex_cum_arrived_kwh": cum_arrived,
        "flex_cum_due_kwh": cum_due,
        "free_mass_degc": free_mass,
        "free_air_degc": free_air,
        "t_lower_degc": t_lower,
        "t_upper_degc": t_upper,
        "t_mass_ceiling_next_degc": ceiling[..., 1:],
        "t_required_degc": homes_p["t_required_degc"].expand(n_days, n_homes, n_steps),
    }
    home = torch.stack([channels[k] for k in HOME_CHANNELS], dim=1).permute(0, 3, 1, 2)  # [D, T, K, n]
    price = sc[schema.PRICE].to(f64)
    carbon_cost = costs.carbon_cost_per_kwh(sc[schema.CARBON].to(f64), params.grid.scc_gbp_per_tco2)
    system = torch.stack([price, carbon_cost, price + carbon_cost], dim=-1)  # [D, T, 3]
    # A finite stand-in for +inf keeps float32 arithmetic clean (the bound is never reached).
    home = torch.nan_to_num(home, posinf=1e6)

    def cast(x: torch.Tensor) -> torch.Tensor:
        return x.to(device=device, dtype=dtype if x.is_floating_point() else x.dtype).contiguous()

    dt = params.dt_h
    constants = HomeConstants(
        e_initial_kwh=cast(homes_p["e_initial_kwh"]),
        e_capacity_kwh=cast(homes_p["e_capacity_kwh"]),
        e_charge_max_kwh=cast(homes_p["e_charge_max_kwh"]),
        e_discharge_max_kwh=cast(homes_p["e_discharge_max_kwh"]),
        eta_charge=cast(homes_p["eta_charge"]),
        eta_discharge=cast(homes_p["eta_discharge"]),
        k_mass=cast(homes_p["kappa_mass"][:, thermal.T_MASS]),
        k_air=cast(homes_p["kappa_air"][:, thermal.T_MASS]),
        gain_mass_per_kwh=cast(thermal.gain_per_kwh(homes_p["kappa_mass"], dt)),
        gain_air_per_kwh=cast(thermal.gain_per_kwh(homes_p["kappa_air"], dt)),
        has_heating=homes_p["has_heating"].to(device),
        t_mass_initial_degc=cast(homes_p["t_mass_initial_degc"]),
        p_peak_kwp=cast(homes_p["p_peak_kwp"]),
    )
    floats = {k: v.to(dtype) for k, v in sc.items(include_nested=True, leaves_only=True) if v.is_floating_point()}
    scenario_cast = sc.clone()
    scenario_cast.update(floats)
    return DayTables(cast(home), cast(system), constants, scenario_cast.to(device))
