"""From parameters and day tables to the optimiser's structure and per-day data (numpy, float64).

The optimiser reads exactly the arrays the environment reads: :func:`~local_flex.envs.day_tables.build_day_tables`
computes the EV energy bounds of the backward recursion, the flexible-load schedule, the free thermal response
and the effective comfort upper bound once for all days; here they are sliced per device and converted.
"""

from __future__ import annotations

import numpy as np
import torch

from local_flex.envs.day_tables import DayTables, build_day_tables
from local_flex.optim.problem import DATA_KEYS, ProblemStructure
from local_flex.physics import thermal
from local_flex.scenario.params import SystemParams


def problem_structure(params: SystemParams) -> ProblemStructure:
    """Sizes, device membership and constants of the day problem for ``params``.

    A home has an EV when its capacity is > 0, heating when ``has_heating``, flexible load when its flexible
    share is > 0; only those homes get that device's variables.
    """
    h = params.home_tensors(torch.float64)

    def np_(key: str) -> np.ndarray:
        return h[key].numpy().astype(np.float64)

    ev_homes = np.flatnonzero(np_("e_capacity_kwh") > 0)
    heat_homes = np.flatnonzero(h["has_heating"].numpy())
    flex_homes = np.flatnonzero(np_("flexible_share_pu") > 0)
    kappa_mass, kappa_air = h["kappa_mass"], h["kappa_air"]
    gain_mass = thermal.gain_per_kwh(kappa_mass, params.dt_h).numpy()
    gain_air = thermal.gain_per_kwh(kappa_air, params.dt_h).numpy()
    return ProblemStructure(
        n_homes=params.n_homes,
        n_steps=params.n_steps,
        ev_homes=ev_homes,
        heat_homes=heat_homes,
        flex_homes=flex_homes,
        e_initial_kwh=np_("e_initial_kwh")[ev_homes],
        eta_charge=np_("eta_charge")[ev_homes],
        eta_discharge=np_("eta_discharge")[ev_homes],
        k_mass=kappa_mass[:, thermal.T_MASS].numpy()[heat_homes],
        k_air=kappa_air[:, thermal.T_MASS].numpy()[heat_homes],
        gain_mass_per_kwh=gain_mass[heat_homes],
        gain_air_per_kwh=gain_air[heat_homes],
        t_mass_initial_degc=np_("t_mass_initial_degc")[heat_homes],
        c_distribution_gbp_per_kwh=float(params.grid.c_distribution_gbp_per_kwh),
        c_storage_gbp_per_kwh=float(params.grid.c_storage_gbp_per_kwh),
    )


def float64_tables(scenario, params: SystemParams) -> DayTables:
    """The day tables of ``scenario`` in float64 on the CPU (what the optimiser reads)."""
    return build_day_tables(scenario, params, dtype=torch.float64, device="cpu")


def day_data(tables: DayTables, params: SystemParams, structure: ProblemStructure) -> dict[str, np.ndarray]:
    """Per-day data of every day, each array ``[days, *shape]`` (shapes: :attr:`ProblemStructure.shapes`).

    Args:
        tables: float64 day tables of the scenario (:func:`float64_tables`).
        params: the system's parameters.
        structure: :func:`problem_structure` of ``params``.

    Returns:
        ``grid_cost_gbp_per_kwh`` ``C_g`` and ``loss_weight = sqrt(eps max(C_g, 0))`` ``[D, T]``;
        ``base_load_kwh = fixed demand - PV`` ``[D, n, T]``; for EV homes the driving energy, the charge and
        discharge caps (zero while away) and the end-of-step energy bounds; for heated homes the free thermal
        terms and the comfort bounds (effective upper bound); for flexible homes the cumulative due and arrived
        flexible energy.
    """

    def channel(name: str, idx: np.ndarray | None = None) -> np.ndarray:
        x = tables.home_channel(name).to(torch.float64).numpy()
        return np.ascontiguousarray(x if idx is None else x[:, idx])

    s = structure
    grid_cost = tables.system[..., 2].to(torch.float64).numpy()
    eps = float(params.grid.eps_grid_per_kwh)
    h = params.home_tensors(torch.float64)
    plugged = channel("plugged", s.ev_homes) > 0.5
    cmax = h["e_charge_max_kwh"].numpy()[s.ev_homes].reshape(1, -1, 1)
    dmax = h["e_discharge_max_kwh"].numpy()[s.ev_homes].reshape(1, -1, 1)
    out = {
        "grid_cost_gbp_per_kwh": np.ascontiguousarray(grid_cost),
        "loss_weight": np.sqrt(eps * np.maximum(grid_cost, 0.0)),
        "base_load_kwh": channel("fixed_kwh") - channel("pv_kwh"),
        "driving_kwh": channel("driving_kwh", s.ev_homes),
        "charge_cap_kwh": np.where(plugged, cmax, 0.0),
        "discharge_cap_kwh": np.where(plugged, dmax, 0.0),
        "e_end_min_kwh": channel("ev_end_min_kwh", s.ev_homes),
        "e_end_max_kwh": channel("ev_end_max_kwh", s.ev_homes),
        "free_mass_degc": channel("free_mass_degc", s.heat_homes),
        "free_air_degc": channel("free_air_degc", s.heat_homes),
        "t_lower_degc": channel("t_lower_degc", s.heat_homes),
        "t_upper_degc": channel("t_upper_degc", s.heat_homes),
        "flex_cum_due_kwh": channel("flex_cum_due_kwh", s.flex_homes),
        "flex_cum_arrived_kwh": channel("flex_cum_arrived_kwh", s.flex_homes),
    }
    assert set(out) == set(DATA_KEYS)
    return out


def one_day(data: dict[str, np.ndarray], day: int) -> dict[str, np.ndarray]:
    """The arrays of one day from :func:`day_data`."""
    return {key: np.ascontiguousarray(value[day]) for key, value in data.items()}
