"""A stationary home battery: a storage that is always connected and never driven (docs/model.md "Home battery").

It runs through the same EV physics (:mod:`local_flex.physics.ev`) with the battery always "plugged in" and no
driving: the floor applies at the end of every step and the day ends at its initial energy, so days stay
independent. Its wear is ``c_degradation_gbp_per_kwh x (energy in + energy out)``.
"""

from __future__ import annotations

import torch

from local_flex.physics import costs, ev, windows
from local_flex.system.devices.base import ActionDim, Device, Realised

STEP_SCALE_KW = 5.0
"""Observation scale of the window's change [kW] (the default power limit)."""


class BatteryDevice(Device):
    name = "battery"
    kind = "storage"
    action = ActionDim("home_battery", -1.0, 1.0)
    primary = "battery_delta_kwh"
    params = (
        "battery_e_capacity_kwh",
        "battery_e_initial_kwh",
        "battery_e_min_kwh",
        "battery_e_charge_max_kwh",
        "battery_e_discharge_max_kwh",
        "battery_eta_charge",
        "battery_eta_discharge",
        "battery_c_degradation_gbp_per_kwh",
    )
    channels = ("battery_end_min_kwh", "battery_end_max_kwh")
    state_keys = ("e_battery_kwh",)
    window_keys = ("battery_delta_min_kwh", "battery_delta_max_kwh")
    decision_keys = ("battery_delta_kwh", "battery_in_kwh", "battery_out_kwh")
    cvx_keys = ()
    window_bounds = ("battery_delta_min_kwh", "battery_delta_max_kwh")
    eta_keys = ("battery_eta_charge", "battery_eta_discharge")

    @staticmethod
    def members(homes):
        return homes["battery_e_capacity_kwh"] > 0

    def day_table(self, context):
        per_home = context["per_home"]
        n_days, n_homes, n_steps = context["shape"]
        always = torch.ones(n_days, n_homes, n_steps, dtype=torch.bool)
        bounds = ev.energy_bounds(
            always,
            torch.zeros(n_days, n_homes, n_steps, dtype=torch.float64),
            per_home("battery_e_capacity_kwh"),
            per_home("battery_e_initial_kwh"),
            per_home("battery_e_min_kwh"),
            per_home("battery_e_charge_max_kwh"),
            per_home("battery_e_discharge_max_kwh"),
        )
        return {"battery_end_min_kwh": bounds.end_min_kwh, "battery_end_max_kwh": bounds.end_max_kwh}

    def initial_state(self, c, batch):
        n = c["battery_e_initial_kwh"].shape[-1]
        return {"e_battery_kwh": c["battery_e_initial_kwh"].expand(batch, n).clone()}

    def window(self, state, step, c):
        e = state["e_battery_kwh"]
        lo, hi = ev.battery_window(
            e,
            torch.ones_like(e, dtype=torch.bool),
            torch.zeros_like(e),
            step["battery_end_min_kwh"],
            step["battery_end_max_kwh"],
            c["battery_e_charge_max_kwh"],
            c["battery_e_discharge_max_kwh"],
        )
        return {"battery_delta_min_kwh": lo, "battery_delta_max_kwh": hi}

    def decide(self, action, window):
        return ev.battery_delta(action, window["battery_delta_min_kwh"], window["battery_delta_max_kwh"])

    def to_action(self, primary, window):
        return windows.to_signed_action(primary, window["battery_delta_min_kwh"], window["battery_delta_max_kwh"])

    def balance_terms(self, primary, window, c):
        eta_in, eta_out = c["battery_eta_charge"], c["battery_eta_discharge"]
        if primary.dim() > eta_in.dim() + 1:  # breakpoints [..., K] of the tabular aggregate
            eta_in, eta_out = eta_in.unsqueeze(-1), eta_out.unsqueeze(-1)
        return [primary.clamp(min=0.0) / eta_in, -(eta_out * (-primary).clamp(min=0.0))]

    def realise(self, primary, window, state, step, c):
        b_in, b_out = primary.clamp(min=0.0), (-primary).clamp(min=0.0)
        return Realised(
            state={"e_battery_kwh": state["e_battery_kwh"] + primary},
            decisions={"battery_delta_kwh": primary, "battery_in_kwh": b_in, "battery_out_kwh": b_out},
            balance=self.balance_terms(primary, window, c),
            wear_gbp=costs.storage_wear(b_in + b_out, c["battery_c_degradation_gbp_per_kwh"]),
        )

    def baseline(self, kind, state, window, c):
        # Neither baseline uses a home battery: no optional action (a forced change is applied if any).
        lo, hi = window["battery_delta_min_kwh"], window["battery_delta_max_kwh"]
        return torch.minimum(torch.maximum(torch.zeros_like(lo), lo), hi)

    def hourly_features(self, dt_h):
        step_scale = 1.0 / (STEP_SCALE_KW * dt_h)

        def energy(state, window, c):
            capacity = c["battery_e_capacity_kwh"]
            inverse = torch.where(capacity > 0, 1.0 / capacity.clamp(min=1e-9), torch.zeros_like(capacity))
            return state["e_battery_kwh"] * inverse

        return {
            "battery_energy": energy,
            "battery_delta_min": lambda state, window, c: window["battery_delta_min_kwh"] * step_scale,
            "battery_delta_max": lambda state, window, c: window["battery_delta_max_kwh"] * step_scale,
        }

    def day_features(self):
        return {"battery_capacity": lambda c: c["battery_e_capacity_kwh"] / 13.5}

    def default_features(self, mode):
        return ("battery_energy",) if mode == "hourly" else ("battery_capacity",)

    # ------------------------------------------------------------------ optimiser
    def cvx_data(self, channel, c):
        # The battery's end-of-step bounds are the same every day: constants of the program, not day data.
        return {}

    def cvx(self, c, parameters, n_steps):
        import numpy as np

        from local_flex.system import cvx as x

        m = len(c["battery_e_initial_kwh"])
        always = torch.ones(1, m, n_steps, dtype=torch.bool)
        args = [torch.as_tensor(np.asarray(c[k]), dtype=torch.float64).unsqueeze(0) for k in self.params[:5]]
        bounds = ev.energy_bounds(always, torch.zeros(1, m, n_steps, dtype=torch.float64), *args)
        b_in = x.cp.Variable((m, n_steps), nonneg=True, name="battery_in_kwh")
        b_out = x.cp.Variable((m, n_steps), nonneg=True, name="battery_out_kwh")
        renamed = {
            "e_initial_kwh": c["battery_e_initial_kwh"],
            "eta_charge": c["battery_eta_charge"],
            "eta_discharge": c["battery_eta_discharge"],
        }
        return x.storage_part(
            b_in,
            b_out,
            renamed,
            driving=0.0,
            charge_cap=x.col(c["battery_e_charge_max_kwh"]),
            discharge_cap=x.col(c["battery_e_discharge_max_kwh"]),
            end_min=bounds.end_min_kwh[0].numpy(),
            end_max=bounds.end_max_kwh[0].numpy(),
            wear_per_kwh=c["battery_c_degradation_gbp_per_kwh"],
            energy_name="e_battery_end_kwh",
        )
