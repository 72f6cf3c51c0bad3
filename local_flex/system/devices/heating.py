"""Heat-pump space heating of a 5R1C building with comfort bounds (docs/model.md "Space heating")."""

from __future__ import annotations

import torch

from local_flex.physics import thermal, windows
from local_flex.system.devices.base import ActionDim, Device, Realised

T_MASS_CENTRE_DEGC = 18.0
T_MASS_SCALE_K = 2.0
HEAT_SCALE_KW = 2.5
"""Observation scales: (T_m - 18) / 2, and heating windows per 2.5 kW."""


class HeatingDevice(Device):
    name = "heating"
    kind = "load"
    action = ActionDim("heating", 0.0, 1.0)
    primary = "heat_kwh"
    params = ("has_heating", "t_mass_initial_degc")
    channels = (
        "free_mass_degc",
        "free_air_degc",
        "t_lower_degc",
        "t_upper_degc",
        "t_upper_nominal_degc",
        "t_mass_ceiling_next_degc",
        "t_required_degc",
    )
    state_keys = ("t_mass_degc",)
    window_keys = (
        "heat_min_kwh",
        "heat_max_kwh",
        "t_air_free_degc",
        "t_mass_free_next_degc",
        "heat_conflict",
        "t_required_degc",
        "t_lower_degc",
        "t_upper_nominal_degc",
    )
    decision_keys = ("heat_kwh", "t_air_degc", "comfort_violation_kh")
    bool_keys = frozenset({"heat_conflict"})
    window_bounds = ("heat_min_kwh", "heat_max_kwh")
    cvx_keys = ("free_mass_degc", "free_air_degc", "t_lower_degc", "t_upper_degc")

    @staticmethod
    def members(homes):
        return homes["has_heating"].bool()

    def constants(self, homes, dt_h):
        out = super().constants(homes, dt_h)
        out.update(
            k_mass=homes["kappa_mass"][:, thermal.T_MASS],
            k_air=homes["kappa_air"][:, thermal.T_MASS],
            gain_mass_per_kwh=thermal.gain_per_kwh(homes["kappa_mass"], dt_h),
            gain_air_per_kwh=thermal.gain_per_kwh(homes["kappa_air"], dt_h),
            step_h=torch.full_like(homes["t_mass_initial_degc"], dt_h),
        )
        return out

    def day_table(self, context):
        scenario, homes = context["scenario"], context["homes"]
        n_days, n_homes, n_steps = context["shape"]
        c = self.constants(homes, context["dt_h"])
        t_out = scenario["t_out_degc"].to(torch.float64).unsqueeze(1)  # [D, 1, T]
        solar = scenario["solar_gain_w"].to(torch.float64).unsqueeze(1)
        free_mass = thermal.exogenous_terms(homes["kappa_mass"].unsqueeze(0), t_out, solar)  # [D, n, T]
        free_air = thermal.exogenous_terms(homes["kappa_air"].unsqueeze(0), t_out, solar)
        t_lower = homes["t_lower_degc"].expand(n_days, n_homes, n_steps)
        t_upper = homes["t_upper_degc"].expand(n_days, n_homes, n_steps)
        physics = [c[k] for k in ("k_mass", "k_air", "gain_mass_per_kwh", "gain_air_per_kwh")]
        # Comfort rule (docs/model.md): the upper bound is raised to the air temperature of the least heating that
        # meets the lower bound, the coolest day the building can have; then every day is feasible.
        least = thermal.least_heating_air_temperature(
            context["per_home"]("t_mass_initial_degc"), free_mass, free_air, t_lower, *physics, c["has_heating"]
        )
        t_upper_effective = torch.maximum(t_upper, least)
        ceiling = thermal.mass_temperature_ceiling(t_lower, t_upper_effective, free_mass, free_air, *physics)
        return {
            "free_mass_degc": free_mass,
            "free_air_degc": free_air,
            "t_lower_degc": t_lower,
            "t_upper_degc": t_upper_effective,
            "t_upper_nominal_degc": t_upper,
            "t_mass_ceiling_next_degc": ceiling[..., 1:],
            "t_required_degc": homes["t_required_degc"].expand(n_days, n_homes, n_steps),
        }

    def initial_state(self, c, batch):
        n = c["t_mass_initial_degc"].shape[-1]
        return {"t_mass_degc": c["t_mass_initial_degc"].expand(batch, n).clone()}

    def window(self, state, step, c):
        heat_min, heat_max, t_mass_free_next, t_air_free, conflict = thermal.heating_window(
            state["t_mass_degc"],
            step["free_mass_degc"],
            step["free_air_degc"],
            step["t_lower_degc"],
            step["t_upper_degc"],
            step["t_mass_ceiling_next_degc"],
            c["k_mass"],
            c["k_air"],
            c["gain_mass_per_kwh"],
            c["gain_air_per_kwh"],
            c["has_heating"],
        )
        return {
            "heat_min_kwh": heat_min,
            "heat_max_kwh": heat_max,
            "t_air_free_degc": t_air_free,
            "t_mass_free_next_degc": t_mass_free_next,
            "heat_conflict": conflict,
            "t_required_degc": step["t_required_degc"],
            "t_lower_degc": step["t_lower_degc"],
            "t_upper_nominal_degc": step["t_upper_nominal_degc"],
        }

    def decide(self, action, window):
        return windows.from_unit_action(action, window["heat_min_kwh"], window["heat_max_kwh"])

    def to_action(self, primary, window):
        return windows.to_unit_action(primary, window["heat_min_kwh"], window["heat_max_kwh"])

    def realise(self, primary, window, state, step, c):
        t_mass_next, t_air = thermal.apply_heating(
            primary,
            window["t_mass_free_next_degc"],
            window["t_air_free_degc"],
            c["gain_mass_per_kwh"],
            c["gain_air_per_kwh"],
        )
        violation = thermal.comfort_violation(
            t_air, window["t_lower_degc"], window["t_upper_nominal_degc"], c["step_h"], c["has_heating"]
        )
        return Realised(
            state={"t_mass_degc": t_mass_next},
            decisions={"heat_kwh": primary, "t_air_degc": t_air, "comfort_violation_kh": violation},
            balance=[primary],
        )

    def baseline(self, kind, state, window, c):
        h_min, h_max = window["heat_min_kwh"], window["heat_max_kwh"]
        if kind == "comfort_matched":
            return h_min  # only to the comfort lower bound
        heat = (window["t_required_degc"] - window["t_air_free_degc"]) / c["gain_air_per_kwh"]
        return torch.minimum(torch.maximum(heat, h_min), h_max)  # exactly to the required temperature

    def hourly_features(self, dt_h):
        heat_scale = 1.0 / (HEAT_SCALE_KW * dt_h)
        return {
            "t_mass": lambda state, window, c: (state["t_mass_degc"] - T_MASS_CENTRE_DEGC) / T_MASS_SCALE_K,
            "heat_min": lambda state, window, c: window["heat_min_kwh"] * heat_scale,
            "heat_max": lambda state, window, c: window["heat_max_kwh"] * heat_scale,
        }

    def day_features(self):
        return {"has_heating": lambda c: c["has_heating"].to(c["k_mass"].dtype)}

    # ------------------------------------------------------------------ optimiser
    def cvx_data(self, channel, c):
        return {key: channel(key) for key in self.cvx_keys}

    def cvx(self, c, parameters, n_steps):
        from local_flex.system import cvx as x
        from local_flex.system.devices.base import CvxPart

        cp, P = x.cp, parameters
        k = len(c["k_mass"])
        heat = cp.Variable((k, n_steps), nonneg=True, name="heat_kwh")
        t_mass_end = cp.Variable((k, n_steps), name="t_mass_end_degc")  # T_m at the end of each step
        t_mass = x.shifted(c["t_mass_initial_degc"], t_mass_end, k)
        t_air = (
            cp.multiply(x.col(c["k_air"]), t_mass)
            + cp.multiply(x.col(c["gain_air_per_kwh"]), heat)
            + P["free_air_degc"]
        )
        constraints = [
            t_mass_end
            == cp.multiply(x.col(c["k_mass"]), t_mass)
            + cp.multiply(x.col(c["gain_mass_per_kwh"]), heat)
            + P["free_mass_degc"],
            t_air >= P["t_lower_degc"],
            t_air <= P["t_upper_degc"],
        ]
        return CvxPart(
            constraints=constraints,
            balance=[heat],
            primary=lambda: heat.value.clip(min=0.0),
            variables={"heat_kwh": heat, "t_mass_end_degc": t_mass_end},
        )
