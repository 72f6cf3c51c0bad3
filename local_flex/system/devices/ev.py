"""The V2G electric vehicle (docs/model.md "EV battery"): a storage that is away while driving."""

from __future__ import annotations

import torch

from local_flex.physics import costs, ev, windows
from local_flex.system.devices.base import ActionDim, Device, Realised

STEP_SCALE_KW = 7.0
"""Observation scale of the window's change [kW] (the default discharge limit)."""


class EVDevice(Device):
    name = "ev"
    kind = "storage"
    action = ActionDim("battery", -1.0, 1.0)
    primary = "ev_delta_kwh"
    params = (
        "e_capacity_kwh",
        "e_initial_kwh",
        "e_min_kwh",
        "e_charge_max_kwh",
        "e_discharge_max_kwh",
        "eta_charge",
        "eta_discharge",
    )
    channels = ("plugged", "driving_kwh", "ev_end_min_kwh", "ev_end_max_kwh")
    state_keys = ("e_ev_kwh",)
    window_keys = ("ev_delta_min_kwh", "ev_delta_max_kwh", "ev_plugged")
    decision_keys = ("ev_delta_kwh", "b_in_kwh", "b_out_kwh")
    bool_keys = frozenset({"ev_plugged"})
    cvx_keys = ("driving_kwh", "charge_cap_kwh", "discharge_cap_kwh", "e_end_min_kwh", "e_end_max_kwh")
    window_bounds = ("ev_delta_min_kwh", "ev_delta_max_kwh")
    eta_keys = ("eta_charge", "eta_discharge")

    @staticmethod
    def members(homes):
        return homes["e_capacity_kwh"] > 0

    def constants(self, homes, dt_h):
        out = super().constants(homes, dt_h)
        out["c_storage_gbp_per_kwh"] = homes["c_storage_gbp_per_kwh"]
        return out

    def day_table(self, context):
        per_home = context["per_home"]
        homes = context["scenario"]["homes"]
        plugged = homes["ev_plugged"].bool()
        driving = homes["ev_driving_kwh"].to(torch.float64)
        bounds = ev.energy_bounds(
            plugged,
            driving,
            per_home("e_capacity_kwh"),
            per_home("e_initial_kwh"),
            per_home("e_min_kwh"),
            per_home("e_charge_max_kwh"),
            per_home("e_discharge_max_kwh"),
        )
        return {
            "plugged": plugged.to(torch.float64),
            "driving_kwh": driving,
            "ev_end_min_kwh": bounds.end_min_kwh,
            "ev_end_max_kwh": bounds.end_max_kwh,
        }

    def initial_state(self, c, batch):
        n = c["e_initial_kwh"].shape[-1]
        return {"e_ev_kwh": c["e_initial_kwh"].expand(batch, n).clone()}

    def window(self, state, step, c):
        plugged = step["plugged"] > 0.5
        lo, hi = ev.battery_window(
            state["e_ev_kwh"],
            plugged,
            step["driving_kwh"],
            step["ev_end_min_kwh"],
            step["ev_end_max_kwh"],
            c["e_charge_max_kwh"],
            c["e_discharge_max_kwh"],
        )
        return {"ev_delta_min_kwh": lo, "ev_delta_max_kwh": hi, "ev_plugged": plugged}

    def decide(self, action, window):
        return ev.battery_delta(action, window["ev_delta_min_kwh"], window["ev_delta_max_kwh"])

    def to_action(self, primary, window):
        return windows.to_signed_action(primary, window["ev_delta_min_kwh"], window["ev_delta_max_kwh"])

    def balance_terms(self, primary, window, c):
        plugged = window["ev_plugged"]
        if primary.dim() > plugged.dim():  # breakpoints [..., K] of the tabular aggregate
            plugged = plugged.unsqueeze(-1).expand_as(primary)
            eta_in, eta_out = c["eta_charge"].unsqueeze(-1), c["eta_discharge"].unsqueeze(-1)
        else:
            eta_in, eta_out = c["eta_charge"], c["eta_discharge"]
        b_in, b_out = ev.battery_flows(primary, plugged)
        return [b_in / eta_in, -(eta_out * b_out)]

    def realise(self, primary, window, state, step, c):
        plugged = window["ev_plugged"]
        delta = torch.where(plugged, primary, -step["driving_kwh"])  # away: the trip's energy, whatever is asked
        b_in, b_out = ev.battery_flows(delta, plugged)
        wear = costs.storage_wear(b_in + b_out + step["driving_kwh"], c["c_storage_gbp_per_kwh"])  # driving counts
        return Realised(
            state={"e_ev_kwh": state["e_ev_kwh"] + delta},
            decisions={"ev_delta_kwh": delta, "b_in_kwh": b_in, "b_out_kwh": b_out},
            balance=self.balance_terms(delta, window, c),
            wear_gbp=wear,
        )

    def baseline(self, kind, state, window, c):
        # Both baselines charge as fast as possible whenever plugged in below E0, and never discharge for the home.
        target = (c["e_initial_kwh"] - state["e_ev_kwh"]).clamp(min=0.0)
        return torch.minimum(torch.maximum(target, window["ev_delta_min_kwh"]), window["ev_delta_max_kwh"])

    def hourly_features(self, dt_h):
        step_scale = 1.0 / (STEP_SCALE_KW * dt_h)

        def energy(state, window, c):
            capacity = c["e_capacity_kwh"]
            inverse = torch.where(capacity > 0, 1.0 / capacity.clamp(min=1e-9), torch.zeros_like(capacity))
            return state["e_ev_kwh"] * inverse

        return {
            "ev_energy": energy,
            "ev_plugged_now": lambda state, window, c: window["ev_plugged"].to(state["e_ev_kwh"].dtype),
            "ev_delta_min": lambda state, window, c: window["ev_delta_min_kwh"] * step_scale,
            "ev_delta_max": lambda state, window, c: window["ev_delta_max_kwh"] * step_scale,
        }

    def day_features(self):
        return {"ev_capacity": lambda c: c["e_capacity_kwh"] / 39.0}

    # ------------------------------------------------------------------ optimiser
    def cvx_data(self, channel, c):
        import numpy as np

        plugged = channel("plugged") > 0.5
        return {
            "driving_kwh": channel("driving_kwh"),
            "charge_cap_kwh": np.where(plugged, c["e_charge_max_kwh"].reshape(1, -1, 1), 0.0),
            "discharge_cap_kwh": np.where(plugged, c["e_discharge_max_kwh"].reshape(1, -1, 1), 0.0),
            "e_end_min_kwh": channel("ev_end_min_kwh"),
            "e_end_max_kwh": channel("ev_end_max_kwh"),
        }

    def cvx(self, c, parameters, n_steps):
        from local_flex.system import cvx as x

        m = len(c["e_initial_kwh"])
        P = parameters
        b_in = x.cp.Variable((m, n_steps), nonneg=True, name="b_in_kwh")
        b_out = x.cp.Variable((m, n_steps), nonneg=True, name="b_out_kwh")
        return x.storage_part(
            b_in,
            b_out,
            c,
            driving=P["driving_kwh"],
            charge_cap=P["charge_cap_kwh"],
            discharge_cap=P["discharge_cap_kwh"],
            end_min=P["e_end_min_kwh"],
            end_max=P["e_end_max_kwh"],
            wear_per_kwh=c["c_storage_gbp_per_kwh"],
            energy_name="e_end_kwh",
        )
