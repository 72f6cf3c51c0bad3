"""Scalar reference implementation of one day of the system: the test oracle of the batched environment.

Everything here is plain Python (floats, lists, :mod:`math`), home by home and step by step, and shares no
code with :mod:`local_flex.physics`. Each rule cites the section of ``docs/model.md`` (the contract) it
implements.

Public functions:

- :func:`simulate_day` runs one day of all homes for given actions or for one of the two baselines;
- :func:`day_from_scenario` turns one day of a scenario TensorDict into the plain dict read by
  :func:`simulate_day` (the only function that touches tensors);
- :func:`ev_bounds` / :func:`is_feasible_ev_day` are the EV backward recursion and the feasibility test;
- :func:`kappa_coefficients` derives the 5R1C coefficients from the building parameters (ISO 13790 Annex C),
  :func:`iso_5r1c_step` is one Crank-Nicolson step of the network written out as in the standard.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from local_flex.scenario.params import SystemParams

INFLEXIBLE = "inflexible"
COMFORT_MATCHED = "comfort_matched"
BASELINES = (INFLEXIBLE, COMFORT_MATCHED)

# Tolerance of the feasibility comparisons (kWh).
FEASIBILITY_TOL_KWH = 1e-9
# The inverse action maps treat windows narrower than this (kWh) as empty: rounding noise is never an action.
EMPTY_WINDOW_TOL_KWH = 1e-6
# A heating conflict is counted where the least heating exceeds the most by more than this (kWh).
CONFLICT_TOL_KWH = 1e-5


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


# ====================================================================================== space heating (§6)
def _conductances(b: Mapping[str, float]) -> dict[str, float]:
    """Conductances [W/K] of the 5R1C network of one building (ISO 13790 Annex C, model.md §6 of the spec)."""
    floor = b["floor_area_m2"]
    volume = floor * b["storey_height_m"]
    # Ventilation: H_ve = rho c [Wh/m3K] x air changes per hour x volume.
    h_ve = b["air_heat_capacity_wh_per_m3k"] * b["air_changes_per_h"] * volume
    # Windows and the door: effective U = 1 / (1/U + extra resistance), "light" element H_tr,w (here H_twd).
    u_window_eff = 1.0 / (1.0 / b["u_window_w_per_m2k"] + b["window_extra_resistance_m2k_per_w"])
    h_twd = u_window_eff * (b["window_area_m2"] + b["door_area_m2"])
    # Opaque elements: walls + roof (area = floor area) + ground (a share of the floor area).
    h_walls = b["u_wall_w_per_m2k"] * b["wall_area_m2"]
    h_roof = b["u_roof_w_per_m2k"] * floor
    h_ground = b["u_ground_w_per_m2k"] * b["ground_loss_share_pu"] * floor
    h_op = h_walls + h_roof + h_ground
    a_m = b["mass_area_factor"] * floor
    a_tot = b["total_area_factor"] * floor
    h_ms = b["h_ms_w_per_m2k"] * a_m
    h_is = b["h_is_w_per_m2k"] * a_tot
    h_em = 1.0 / (1.0 / h_op - 1.0 / h_ms)
    h1 = 1.0 / (1.0 / h_ve + 1.0 / h_is)
    h2 = h1 + h_twd
    h3 = 1.0 / (1.0 / h2 + 1.0 / h_ms)
    return {
        "h_ve": h_ve,
        "h_twd": h_twd,
        "h_op": h_op,
        "h_ms": h_ms,
        "h_is": h_is,
        "h_em": h_em,
        "h1": h1,
        "h2": h2,
        "h3": h3,
        "a_m": a_m,
        "a_tot": a_tot,
    }


def iso_5r1c_step(
    b: Mapping[str, float], dt_h: float, t_mass: float, t_out: float, solar_w: float, p_el_w: float
) -> tuple[float, float]:
    """One Crank-Nicolson step of the ISO 13790 5R1C network, written as in Annex C of the standard.

    Args:
        b: building parameters of one home (the fields of ``BuildingParams``, one float each).
        dt_h: step length [h].
        t_mass: mass temperature at the start of the step [degC].
        t_out: outdoor temperature [degC]; solar_w: solar heat gain [W]; p_el_w: heat-pump electricity [W].

    Returns:
        ``(t_mass_next, t_air)``: the mass temperature at the end of the step and the air temperature
        during it.
    """
    g = _conductances(b)
    gains = b["internal_gains_w_per_m2"] * b["floor_area_m2"]
    air_share = b["internal_gains_air_share_pu"]
    # Heat flows: the air node gets its share of internal gains and the heat pump's COP x P_el (once);
    # the rest of the internal gains and the solar gain are split between mass and surface nodes.
    phi_ia = air_share * gains + b["cop"] * p_el_w
    rest = (1.0 - air_share) * gains + solar_w
    phi_m = g["a_m"] / g["a_tot"] * rest
    phi_st = (1.0 - g["a_m"] / g["a_tot"] - g["h_twd"] / (b["h_ms_w_per_m2k"] * g["a_tot"])) * rest
    h_ve, h_is, h_ms, h_twd = g["h_ve"], g["h_is"], g["h_ms"], g["h_twd"]
    h1, h2, h3, h_em = g["h1"], g["h2"], g["h3"], g["h_em"]
    # Total heat flow into the mass node (supply temperature = outdoor temperature).
    phi_mtot = phi_m + h_em * t_out + h3 * (phi_st + h_twd * t_out + h1 * (phi_ia / h_ve + t_out)) / h2
    # Crank-Nicolson update of the mass temperature.
    c = b["c_mass_j_per_m2k"] * b["floor_area_m2"] / (dt_h * 3600.0)
    half_loss = 0.5 * (h3 + h_em)
    t_mass_next = (t_mass * (c - half_loss) + phi_mtot) / (c + half_loss)
    # Surface and air temperatures from the mean mass temperature of the step.
    t_mass_avg = 0.5 * (t_mass + t_mass_next)
    t_surface = (h_ms * t_mass_avg + phi_st + h_twd * t_out + h1 * (t_out + phi_ia / h_ve)) / (h_ms + h_twd + h1)
    t_air = (h_is * t_surface + h_ve * t_out + phi_ia) / (h_is + h_ve)
    return t_mass_next, t_air


def kappa_coefficients(b: Mapping[str, float], dt_h: float) -> tuple[list[float], list[float]]:
    """``(kappa_mass, kappa_air)``: coefficients of ``x = [1, T_m, T_e, phi, P_el]`` (P_el in W), model.md §6.

    The step of :func:`iso_5r1c_step` is affine in ``x``, so its coefficients are read off by evaluating it
    at ``x = [1, 0, 0, 0, 0]`` (the constant) and adding each input in turn.
    """
    base_mass, base_air = iso_5r1c_step(b, dt_h, 0.0, 0.0, 0.0, 0.0)
    kappa_mass, kappa_air = [base_mass], [base_air]
    for unit in ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)):
        t_mass_next, t_air = iso_5r1c_step(b, dt_h, *unit)
        kappa_mass.append(t_mass_next - base_mass)
        kappa_air.append(t_air - base_air)
    return kappa_mass, kappa_air


def _comfort_bounds(
    params: SystemParams, t_high: float, t_low: float, lower_offset: float, upper_offset: float
) -> tuple[list[float], list[float], list[float]]:
    """``(T_req, T_LB, T_UB)`` per step of one home (model.md "Space heating", Comfort)."""
    n_steps, dt_h = params.n_steps, params.dt_h
    # T_req[t] is the high requirement if the step's start clock hour lies in a high period [start, end).
    t_req = []
    for t in range(n_steps):
        hour = t * dt_h
        is_high = any(start <= hour < end for start, end in params.comfort.high_periods_h)
        t_req.append(t_high if is_high else t_low)
    t_lower = [r + lower_offset for r in t_req]
    # T_UB[t]: the highest T_req + offset over t, ..., min(t + n_pre, T - 1) (pre-heating raises the bound).
    n_pre = params.preheat_window_steps
    t_upper = [max(t_req[k] + upper_offset for k in range(t, min(t + n_pre, n_steps - 1) + 1)) for t in range(n_steps)]
    return t_req, t_lower, t_upper


# ======================================================================================== EV battery (§5)
def _last_plugged_step(plugged: Sequence[bool]) -> int | None:
    """``L``: the last plugged-in step of the day, ``None`` if the car is never plugged in."""
    last = None
    for t, p in enumerate(plugged):
        if p:
            last = t
    return last


def ev_bounds(
    plugged: Sequence[bool],
    driving: Sequence[float],
    cap: float,
    e0: float,
    floor: float,
    cmax: float,
    dmax: float,
) -> tuple[list[float], list[float], list[float], list[float]]:
    """Backward recursion of the EV energy bounds (model.md "EV battery").

    Args:
        plugged, driving: the day's plug-in flags and driving energies [kWh], ``T`` each.
        cap: capacity; e0: start-of-day energy and end-of-day target; floor: least energy at the end of a
            plugged-in step; cmax / dmax: most energy into / out of the battery per step (all kWh).

    Returns:
        ``(end_min, end_max, start_min, start_max)``: bounds on the energy at the end of each step
        (``T`` values) and at the start of each step (``T + 1`` values, ``start_min[T] = 0``,
        ``start_max[T] = cap``).
    """
    n_steps = len(plugged)
    last = _last_plugged_step(plugged)
    end_min, end_max = [0.0] * n_steps, [0.0] * n_steps
    start_min, start_max = [0.0] * (n_steps + 1), [0.0] * (n_steps + 1)
    start_min[n_steps], start_max[n_steps] = 0.0, cap
    for t in range(n_steps - 1, -1, -1):
        if plugged[t]:
            # The floor holds at the end of every plugged-in step; the target E0 at the end of step L.
            end_min[t] = max(start_min[t + 1], floor)
            end_max[t] = min(start_max[t + 1], cap)
            if t == last:
                end_min[t] = max(end_min[t], e0)
                end_max[t] = min(end_max[t], e0)
            # At most cmax can be charged and dmax discharged during the step.
            start_min[t] = max(end_min[t] - cmax, 0.0)
            start_max[t] = min(end_max[t] + dmax, cap)
        else:
            # Away: the trip's energy leaves the battery, nothing else happens.
            end_min[t] = start_min[t + 1]
            end_max[t] = start_max[t + 1]
            start_min[t] = start_min[t + 1] + driving[t]
            start_max[t] = min(start_max[t + 1] + driving[t], cap)
    return end_min, end_max, start_min, start_max


def ev_infeasibility(
    plugged: Sequence[bool],
    driving: Sequence[float],
    cap: float,
    e0: float,
    floor: float,
    cmax: float,
    dmax: float,
    tol: float = FEASIBILITY_TOL_KWH,
) -> str | None:
    """Why the EV day is infeasible (model.md "EV battery": feasibility), or ``None`` if it is feasible."""
    for t, (p, d) in enumerate(zip(plugged, driving, strict=True)):
        if d < -tol:
            return f"negative driving energy {d:g} kWh at step {t}"
        if p and d > tol:
            return f"driving energy {d:g} kWh at step {t} while plugged in"
        if d > dmax + tol:
            return f"driving energy {d:g} kWh at step {t} exceeds the discharge limit {dmax:g} kWh"
        if cap <= 0.0 and d > tol:
            return f"driving energy {d:g} kWh at step {t} but the home has no EV"
    end_min, end_max, start_min, start_max = ev_bounds(plugged, driving, cap, e0, floor, cmax, dmax)
    for t in range(len(plugged)):
        if start_min[t] > start_max[t] + tol:
            return f"start-of-step bounds cross at step {t}: {start_min[t]:g} > {start_max[t]:g} kWh"
        if end_min[t] > end_max[t] + tol:
            return f"end-of-step bounds cross at step {t}: {end_min[t]:g} > {end_max[t]:g} kWh"
    if not start_min[0] - tol <= e0 <= start_max[0] + tol:
        return f"E0 = {e0:g} kWh lies outside the start bounds [{start_min[0]:g}, {start_max[0]:g}] kWh"
    return None


def is_feasible_ev_day(
    plugged: Sequence[bool],
    driving: Sequence[float],
    cap: float,
    e0: float,
    floor: float,
    cmax: float,
    dmax: float,
    tol: float = FEASIBILITY_TOL_KWH,
) -> bool:
    """Whether the EV day can be served (model.md "EV battery": feasibility); see :func:`ev_infeasibility`."""
    return ev_infeasibility(plugged, driving, cap, e0, floor, cmax, dmax, tol) is None


# ============================================================================ action maps (§EV, §6, §7)
def _two_sided(a: float, lo: float, hi: float) -> float:
    """EV map: neutral point ``z = clamp(0, lo, hi)``, ``a > 0`` towards ``hi``, ``a < 0`` towards ``lo``."""
    z = _clamp(0.0, lo, hi)
    return z + max(a, 0.0) * (hi - z) + min(a, 0.0) * (z - lo)


def _two_sided_inverse(value: float, lo: float, hi: float) -> float:
    """Inverse of :func:`_two_sided`; 0 where the chosen side of the window is empty (narrower than
    ``EMPTY_WINDOW_TOL_KWH``)."""
    z = _clamp(0.0, lo, hi)
    if value >= z:
        return min(max((value - z) / (hi - z), 0.0), 1.0) if hi - z > EMPTY_WINDOW_TOL_KWH else 0.0
    return -min(max((z - value) / (z - lo), 0.0), 1.0) if z - lo > EMPTY_WINDOW_TOL_KWH else 0.0


def _one_sided(a: float, lo: float, hi: float) -> float:
    """Heating / flexible-load map: ``lo + a (hi - lo)``."""
    return lo + a * (hi - lo)


def _one_sided_inverse(value: float, lo: float, hi: float) -> float:
    """Inverse of :func:`_one_sided`; 0 where the window is empty (narrower than ``EMPTY_WINDOW_TOL_KWH``)."""
    return min(max((value - lo) / (hi - lo), 0.0), 1.0) if hi - lo > EMPTY_WINDOW_TOL_KWH else 0.0


# ================================================================================================ the day
_HOME_OUTPUTS = (
    "e_ev_kwh",
    "delta_min_kwh",
    "delta_max_kwh",
    "delta_kwh",
    "b_in_kwh",
    "b_out_kwh",
    "t_mass_degc",
    "t_air_degc",
    "heat_min_kwh",
    "heat_max_kwh",
    "heat_kwh",
    "heat_conflict",
    "comfort_violation_kh",
    "flex_min_kwh",
    "flex_max_kwh",
    "flex_served_kwh",
    "consumption_kwh",
    "p_net_kwh",
    "distribution_gbp",
    "storage_gbp",
    "e_battery_kwh",
    "battery_delta_min_kwh",
    "battery_delta_max_kwh",
    "battery_delta_kwh",
)
_STEP_OUTPUTS = (
    "grid_import_kwh",
    "grid_gbp",
    "bill_gbp",
    "emissions_gbp",
    "distribution_gbp",
    "storage_gbp",
    "reward",
)


class _Home:
    """What the contract precomputes for one home and one day, and the home's state during the day."""

    def __init__(self, params: SystemParams, fields: Mapping[str, list], i: int, day: Mapping[str, Any]) -> None:
        dt_h, n_steps = params.dt_h, params.n_steps
        home = day["homes"][i]
        self.demand = [float(x) for x in home["demand_kwh"]]
        self.pv = [float(x) for x in home["pv_kwh"]]
        self.plugged = [bool(x) for x in home["ev_plugged"]]
        self.drive = [float(x) for x in home["ev_driving_kwh"]]
        for name, series in (
            ("demand_kwh", self.demand),
            ("pv_kwh", self.pv),
            ("ev_plugged", self.plugged),
            ("ev_driving_kwh", self.drive),
        ):
            if len(series) != n_steps:
                raise ValueError(f"home {i}: {name} has {len(series)} steps, expected T = {n_steps}")

        # --- EV battery (model.md "EV battery"): parameters in kWh per step.
        self.cap = fields["e_capacity_kwh"][i]
        self.e0 = fields["soc_initial_pu"][i] * self.cap
        self.floor = fields["soc_min_pu"][i] * self.cap
        self.cmax = fields["p_charge_max_kw"][i] * dt_h
        self.dmax = fields["p_discharge_max_kw"][i] * dt_h
        self.eta_ch = fields["eta_charge"][i]
        self.eta_dis = fields["eta_discharge"][i]
        reason = ev_infeasibility(self.plugged, self.drive, self.cap, self.e0, self.floor, self.cmax, self.dmax)
        if reason is not None:
            raise ValueError(f"home {i}: infeasible EV day: {reason}")
        self.end_min, self.end_max, _, _ = ev_bounds(
            self.plugged, self.drive, self.cap, self.e0, self.floor, self.cmax, self.dmax
        )

        # --- Space heating (model.md "Space heating"): kappa, gains per kWh, comfort bounds, free terms and
        # the ceiling of the mass temperature.
        self.has_heating = fields["has_heating"][i]
        building = {name: fields[name][i] for name in _BUILDING_FIELDS}
        self.kappa_mass, self.kappa_air = kappa_coefficients(building, dt_h)
        self.gain_mass = self.kappa_mass[4] * 1000.0 / dt_h
        self.gain_air = self.kappa_air[4] * 1000.0 / dt_h
        self.t_req, self.t_lower, self.t_upper = _comfort_bounds(
            params,
            fields["t_required_high_degc"][i],
            fields["t_required_low_degc"][i],
            fields["t_lower_offset_k"][i],
            fields["t_upper_offset_k"][i],
        )
        t_out, solar = day["t_out_degc"], day["solar_gain_w"]
        km, ka = self.kappa_mass, self.kappa_air
        self.free_mass = [km[0] + km[2] * t_out[t] + km[3] * solar[t] for t in range(n_steps)]
        self.free_air = [ka[0] + ka[2] * t_out[t] + ka[3] * solar[t] for t in range(n_steps)]
        # Comfort rule (model.md "Space heating"): the least heating that keeps T_air >= T_LB is the coolest day the
        # building can have; the upper bound is raised to that day's air temperature, so no day is infeasible.
        self.t_upper_nominal = list(self.t_upper)
        t_mass_least = fields["t_mass_initial_degc"][i]
        for t in range(n_steps):
            t_air_free = ka[1] * t_mass_least + self.free_air[t]
            least = max((self.t_lower[t] - t_air_free) / self.gain_air, 0.0) if self.has_heating else 0.0
            self.t_upper[t] = max(self.t_upper[t], t_air_free + self.gain_air * least)
            t_mass_least = km[1] * t_mass_least + self.free_mass[t] + self.gain_mass * least
        # Ceiling M[t] of the mass temperature: from T_m[t] <= M[t], the least heating keeps every later
        # T_air <= T_UB (M[T] = +inf). Under the least heating the air is max(T_LB, free air), so the bound is on
        # the free air; the next mass is k_m T_m + fm while the free air is above T_LB, and rises with the
        # heating needed to reach T_LB below it.
        self.ceiling = [math.inf] * (n_steps + 1)
        for t in range(n_steps - 1, -1, -1):
            air_limit = (self.t_upper[t] - self.free_air[t]) / ka[1]
            t_break = (self.t_lower[t] - self.free_air[t]) / ka[1]  # below: heating is needed
            if km[1] * t_break + self.free_mass[t] <= self.ceiling[t + 1]:
                mass_limit = (self.ceiling[t + 1] - self.free_mass[t]) / km[1]
            else:
                slope = km[1] - self.gain_mass * ka[1] / self.gain_air
                offset = self.free_mass[t] + self.gain_mass * (self.t_lower[t] - self.free_air[t]) / self.gain_air
                mass_limit = (self.ceiling[t + 1] - offset) / slope
            self.ceiling[t] = min(air_limit, mass_limit)

        # --- Flexible load (model.md "Flexible household load"): cumulative arrivals and due amounts.
        f = fields["flexible_share_pu"][i]
        self.fixed = [(1.0 - f) * d for d in self.demand]
        flexible = [f * d for d in self.demand]
        n_flex = params.flex_window_steps
        # cum_arrived[t] = sum_{s<=t} x[s]; cum_due[t] = sum of x[s] over the s whose deadline
        # min(s + n_flex, T - 1) is <= t (so cum_due[T-1] = cum_arrived[T-1]).
        due_at = [0.0] * n_steps
        for s in range(n_steps):
            due_at[min(s + n_flex, n_steps - 1)] += flexible[s]
        self.cum_arrived, self.cum_due = [], []
        arrived = due = 0.0
        for t in range(n_steps):
            arrived += flexible[t]
            due += due_at[t]
            self.cum_arrived.append(arrived)
            self.cum_due.append(due)

        # --- Home battery (model.md "Home battery"): always connected, never driven, back to its initial energy at
        # the end of the day; its bounds are the EV recursion with the battery plugged in at every step.
        self.hb_cap = fields["battery_e_capacity_kwh"][i]
        self.hb_e0 = fields["battery_soc_initial_pu"][i] * self.hb_cap
        self.hb_floor = fields["battery_soc_min_pu"][i] * self.hb_cap
        self.hb_cmax = fields["battery_p_charge_max_kw"][i] * dt_h
        self.hb_dmax = fields["battery_p_discharge_max_kw"][i] * dt_h
        self.hb_eta_ch = fields["battery_eta_charge"][i]
        self.hb_eta_dis = fields["battery_eta_discharge"][i]
        self.hb_wear = fields["battery_c_degradation_gbp_per_kwh"][i]
        always, none = [True] * n_steps, [0.0] * n_steps
        self.hb_end_min, self.hb_end_max, _, _ = ev_bounds(
            always, none, self.hb_cap, self.hb_e0, self.hb_floor, self.hb_cmax, self.hb_dmax
        )

        # --- State at the start of the day.
        self.hb_e = self.hb_e0
        self.e = self.e0  # E[0] = E0
        self.t_mass = fields["t_mass_initial_degc"][i]  # T_m[0]
        self.served = 0.0  # S: flexible energy served so far


_BUILDING_FIELDS = (
    "floor_area_m2",
    "storey_height_m",
    "wall_area_m2",
    "window_area_m2",
    "door_area_m2",
    "u_wall_w_per_m2k",
    "u_window_w_per_m2k",
    "window_extra_resistance_m2k_per_w",
    "u_roof_w_per_m2k",
    "u_ground_w_per_m2k",
    "ground_loss_share_pu",
    "mass_area_factor",
    "c_mass_j_per_m2k",
    "total_area_factor",
    "h_is_w_per_m2k",
    "h_ms_w_per_m2k",
    "air_changes_per_h",
    "air_heat_capacity_wh_per_m3k",
    "internal_gains_w_per_m2",
    "internal_gains_air_share_pu",
    "cop",
)


def simulate_day(params: SystemParams, day: Mapping[str, Any], actions: Any) -> dict[str, Any]:
    """Simulate one day of all ``n`` homes, step by step (docs/model.md).

    Args:
        params: the system's parameters (``params.n_homes`` homes, ``params.n_steps`` steps).
        day: plain inputs: ``price_gbp_per_kwh``, ``carbon_g_per_kwh``, ``t_out_degc`` and optionally
            ``solar_gain_w`` (default 0), each ``[T]``; ``homes``: a list of ``n`` dicts with ``demand_kwh``,
            ``pv_kwh``, ``ev_plugged`` (bool) and ``ev_driving_kwh``, each ``[T]``.
        actions: ``actions[t][i] = (a_bat, a_heat, a_flex)`` or ``(a_bat, a_heat, a_flex, a_home_battery)``
            (clamped into ``[-1, 1] x [0, 1] x [0, 1] x [-1, 1]``; without the fourth, the home battery takes no
            optional action), or ``"inflexible"`` / ``"comfort_matched"`` for the baselines (model.md "Baselines").

    Returns:
        A dict of lists: per home and step ``[n][T]`` the state, windows, decisions and per-home costs
        (``e_ev_kwh``, ``delta_min_kwh``, ..., see ``_HOME_OUTPUTS``; the per-home cost terms are named
        ``home_distribution_gbp`` and ``home_storage_gbp``); per step ``[T]`` the system terms
        (``grid_import_kwh``, ``grid_gbp``, ``bill_gbp``, ``emissions_gbp``, ``distribution_gbp``,
        ``storage_gbp``, ``reward``); ``e_ev_end_kwh`` and ``t_mass_end_degc`` ``[n]``;
        ``total_cost_gbp``; and ``actions`` ``[T][n]`` of 3-tuples: the (clamped) actions used, or for a
        baseline the actions that reproduce its decisions through the maps of the contract.

    Raises:
        ValueError: on series of the wrong length, wrong action shape, or an infeasible EV day.
    """
    n_homes, n_steps, dt_h = params.n_homes, params.n_steps, params.dt_h
    baseline = actions if isinstance(actions, str) else None
    if baseline is not None and baseline not in BASELINES:
        raise ValueError(f"unknown baseline {baseline!r}; expected one of {BASELINES}")
    if baseline is None and len(actions) != n_steps:
        raise ValueError(f"actions has {len(actions)} steps, expected T = {n_steps}")

    day = dict(day)
    day.setdefault("solar_gain_w", [0.0] * n_steps)
    for key in ("price_gbp_per_kwh", "carbon_g_per_kwh", "t_out_degc", "solar_gain_w"):
        day[key] = [float(x) for x in day[key]]
        if len(day[key]) != n_steps:
            raise ValueError(f"{key} has {len(day[key])} steps, expected T = {n_steps}")
    if len(day["homes"]) != n_homes:
        raise ValueError(f"day has {len(day['homes'])} homes, params.n_homes = {n_homes}")

    fields = params._validated_home_fields()
    homes = [_Home(params, fields, i, day) for i in range(n_homes)]
    grid = params.grid

    out: dict[str, Any] = {key: [[] for _ in range(n_homes)] for key in _HOME_OUTPUTS}
    system: dict[str, list] = {key: [] for key in _STEP_OUTPUTS}
    used_actions: list[list[tuple[float, ...]]] = []
    any_battery = any(h.hb_cap > 0 for h in homes)

    for t in range(n_steps):
        if baseline is None:
            if len(actions[t]) != n_homes:
                raise ValueError(f"actions[{t}] has {len(actions[t])} homes, expected n = {n_homes}")
        step_actions = []
        p_net = []
        storage_total = 0.0
        exports = 0.0
        for i, home in enumerate(homes):
            if baseline is None:
                given = [float(a) for a in actions[t][i]]
                if len(given) not in (3, 4):
                    raise ValueError(f"actions[{t}][{i}] has {len(given)} values, expected 3 or 4")
                a_bat, a_heat, a_flex = given[:3]
                a_hb = given[3] if len(given) == 4 else 0.0
                # Values outside the action box are clamped (model.md "Actions and modes").
                a_bat, a_heat, a_flex, a_hb = (
                    _clamp(a_bat, -1.0, 1.0),
                    _clamp(a_heat, 0.0, 1.0),
                    _clamp(a_flex, 0.0, 1.0),
                    _clamp(a_hb, -1.0, 1.0),
                )

            # --- EV: window of the change this step (model.md "EV battery").
            e = home.e
            if home.plugged[t]:
                delta_min = max(home.end_min[t] - e, -home.dmax)
                delta_max = max(min(home.end_max[t] - e, home.cmax), delta_min)
            else:
                delta_min = delta_max = -home.drive[t]
            if baseline is None:
                delta = _two_sided(a_bat, delta_min, delta_max)
            else:
                # Baselines: charge as fast as possible up to E0, no V2G.
                delta = _clamp(max(home.e0 - e, 0.0), delta_min, delta_max)
                a_bat = _two_sided_inverse(delta, delta_min, delta_max)
            if home.plugged[t]:
                b_in, b_out = max(delta, 0.0), max(-delta, 0.0)
            else:
                b_in = b_out = 0.0  # away: the change is the trip's energy, no charge, no V2G
            home.e = e + delta

            # --- Heating: window from the free response and the ceiling M (model.md "Space heating").
            t_mass = home.t_mass
            t_air_free = home.kappa_air[1] * t_mass + home.free_air[t]
            t_mass_free = home.kappa_mass[1] * t_mass + home.free_mass[t]
            conflict = False
            if home.has_heating:
                heat_min = max((home.t_lower[t] - t_air_free) / home.gain_air, 0.0)
                heat_max = max(
                    min(
                        (home.t_upper[t] - t_air_free) / home.gain_air,
                        (home.ceiling[t + 1] - t_mass_free) / home.gain_mass,
                    ),
                    0.0,
                )
                if heat_min > heat_max:  # comfort first: the least wins
                    conflict = heat_min > heat_max + CONFLICT_TOL_KWH  # counted beyond rounding
                    heat_max = heat_min
            else:
                heat_min = heat_max = 0.0  # no heating, no comfort constraint
            if baseline is None:
                heat = _one_sided(a_heat, heat_min, heat_max) if home.has_heating else 0.0
            else:
                if baseline == INFLEXIBLE and home.has_heating:
                    # Heat exactly to the required temperature, inside the window.
                    heat = _clamp((home.t_req[t] - t_air_free) / home.gain_air, heat_min, heat_max)
                else:
                    heat = heat_min  # comfort-matched: only to the lower bound (a_heat = 0)
                a_heat = _one_sided_inverse(heat, heat_min, heat_max)
            t_air = t_air_free + home.gain_air * heat
            home.t_mass = t_mass_free + home.gain_mass * heat
            violation = 0.0
            if home.has_heating:  # discomfort: outside the nominal band [T_LB, T_UB], times the step
                violation = (max(t_air - home.t_upper_nominal[t], 0.0) + max(home.t_lower[t] - t_air, 0.0)) * dt_h

            # --- Flexible load: the due part plus a share of the rest of the queue
            # (model.md "Flexible household load").
            flex_min = max(home.cum_due[t] - home.served, 0.0)
            flex_max = max(home.cum_arrived[t] - home.served, flex_min)
            if baseline is None:
                served = _one_sided(a_flex, flex_min, flex_max)
            else:
                served = flex_max  # all flexible load served at once (a_flex = 1)
                a_flex = _one_sided_inverse(served, flex_min, flex_max)
            consumption = home.fixed[t] + served
            home.served += served

            # --- Home battery: the EV's two-sided map over its own window (model.md "Home battery").
            hb_e = home.hb_e
            hb_min = max(home.hb_end_min[t] - hb_e, -home.hb_dmax)
            hb_max = max(min(home.hb_end_max[t] - hb_e, home.hb_cmax), hb_min)
            if baseline is None:
                hb_delta = _two_sided(a_hb, hb_min, hb_max)
            else:
                hb_delta = _clamp(0.0, hb_min, hb_max)  # the baselines take no optional battery action
                a_hb = _two_sided_inverse(hb_delta, hb_min, hb_max)
            hb_in, hb_out = max(hb_delta, 0.0), max(-hb_delta, 0.0)
            home.hb_e = hb_e + hb_delta

            # --- Home balance (model.md "Home balance").
            p = (
                consumption
                + heat
                + b_in / home.eta_ch
                - home.eta_dis * b_out
                + hb_in / home.hb_eta_ch
                - home.hb_eta_dis * hb_out
                - home.pv[t]
            )
            home_distribution = grid.c_distribution_gbp_per_kwh * max(-p, 0.0)
            home_storage = grid.c_storage_gbp_per_kwh * (b_in + b_out + home.drive[t]) + home.hb_wear * (hb_in + hb_out)
            p_net.append(p)
            exports += max(-p, 0.0)
            storage_total += home_storage
            step_actions.append((a_bat, a_heat, a_flex, a_hb) if any_battery else (a_bat, a_heat, a_flex))

            rec = {
                "e_ev_kwh": e,
                "delta_min_kwh": delta_min,
                "delta_max_kwh": delta_max,
                "delta_kwh": delta,
                "b_in_kwh": b_in,
                "b_out_kwh": b_out,
                "t_mass_degc": t_mass,
                "t_air_degc": t_air,
                "heat_min_kwh": heat_min,
                "heat_max_kwh": heat_max,
                "heat_kwh": heat,
                "heat_conflict": conflict,
                "comfort_violation_kh": violation,
                "flex_min_kwh": flex_min,
                "flex_max_kwh": flex_max,
                "flex_served_kwh": served,
                "consumption_kwh": consumption,
                "p_net_kwh": p,
                "distribution_gbp": home_distribution,
                "storage_gbp": home_storage,
                "e_battery_kwh": hb_e,
                "battery_delta_min_kwh": hb_min,
                "battery_delta_max_kwh": hb_max,
                "battery_delta_kwh": hb_delta,
            }
            for key in _HOME_OUTPUTS:
                out[key][i].append(rec[key])

        # --- System costs of the step (model.md "Costs and reward").
        price, carbon = day["price_gbp_per_kwh"][t], day["carbon_g_per_kwh"][t]
        cc = carbon * 1e-6 * grid.scc_gbp_per_tco2
        c_g = price + cc
        g = sum(p_net)  # exports net off at the substation
        loss = grid.eps_grid_per_kwh * g * g if c_g > 0 else 0.0
        bill = price * (g + loss)
        emissions = cc * (g + loss)
        grid_cost = bill + emissions  # = C_g g + eps max(C_g, 0) g^2
        distribution = grid.c_distribution_gbp_per_kwh * exports
        storage = storage_total
        for key, value in (
            ("grid_import_kwh", g),
            ("grid_gbp", grid_cost),
            ("bill_gbp", bill),
            ("emissions_gbp", emissions),
            ("distribution_gbp", distribution),
            ("storage_gbp", storage),
            ("reward", -(grid_cost + distribution + storage)),
        ):
            system[key].append(value)
        used_actions.append(step_actions)

    # The per-home cost terms are returned as "home_distribution_gbp" / "home_storage_gbp" [n][T]; the plain
    # names "distribution_gbp" / "storage_gbp" hold the system's per-step sums [T].
    result: dict[str, Any] = {key: out[key] for key in _HOME_OUTPUTS if key not in system}
    result["home_distribution_gbp"] = out["distribution_gbp"]
    result["home_storage_gbp"] = out["storage_gbp"]
    result.update(system)
    result["e_ev_end_kwh"] = [h.e for h in homes]
    result["t_mass_end_degc"] = [h.t_mass for h in homes]
    result["e_battery_end_kwh"] = [h.hb_e for h in homes]
    result["total_cost_gbp"] = -sum(system["reward"])
    result["actions"] = used_actions
    return result


# ======================================================================================= scenario adapter
def day_from_scenario(scenario: Any, day_index: int) -> dict[str, Any]:
    """Day ``day_index`` of a scenario TensorDict (keys: ``local_flex.scenario.schema``) as the plain dict of
    :func:`simulate_day`. A scenario without ``solar_gain_w`` gets zeros (its default)."""
    from local_flex.scenario import schema

    def row(key: str) -> list:
        return scenario[key][day_index].tolist()

    price = row(schema.PRICE)
    solar = row(schema.SOLAR) if schema.SOLAR in scenario.keys() else [0.0] * len(price)
    homes_td = scenario[schema.HOMES]
    per_home = {key: homes_td[key][day_index].tolist() for key in schema.HOME_SERIES}
    n_homes = len(per_home[schema.DEMAND])
    homes = [
        {
            schema.DEMAND: [float(x) for x in per_home[schema.DEMAND][i]],
            schema.PV: [float(x) for x in per_home[schema.PV][i]],
            schema.EV_PLUGGED: [bool(x) for x in per_home[schema.EV_PLUGGED][i]],
            schema.EV_DRIVING: [float(x) for x in per_home[schema.EV_DRIVING][i]],
        }
        for i in range(n_homes)
    ]
    return {
        schema.PRICE: [float(x) for x in price],
        schema.CARBON: [float(x) for x in row(schema.CARBON)],
        schema.T_OUT: [float(x) for x in row(schema.T_OUT)],
        schema.SOLAR: [float(x) for x in solar],
        schema.HOMES: homes,
    }
