"""Deferrable household load: a FIFO queue with deadlines (docs/model.md "Flexible household load")."""

from __future__ import annotations

from local_flex.physics import flex_load, windows
from local_flex.system.devices.base import ActionDim, Device, Realised

FLEX_SCALE_KW = 0.2
"""Observation scale of the queue [kW]."""


class FlexDevice(Device):
    name = "flex"
    kind = "household_load"
    action = ActionDim("flexible_load", 0.0, 1.0)
    primary = "flex_served_kwh"
    params = ("flexible_share_pu",)
    channels = ("flex_cum_arrived_kwh", "flex_cum_due_kwh")
    state_keys = ("flex_served_kwh",)
    window_keys = ("flex_min_kwh", "flex_max_kwh")
    decision_keys = ("flex_served_kwh",)
    window_bounds = ("flex_min_kwh", "flex_max_kwh")
    cvx_keys = ("flex_cum_due_kwh", "flex_cum_arrived_kwh")

    @staticmethod
    def members(homes):
        return homes["flexible_share_pu"] > 0

    def day_table(self, context):
        # The split of demand into its fixed and flexible parts is the household's (system.tables); the queue
        # reads the cumulative flexible arrivals and due amounts from it.
        household = context["household"]
        return {"flex_cum_arrived_kwh": household["cum_arrived_kwh"], "flex_cum_due_kwh": household["cum_due_kwh"]}

    def initial_state(self, c, batch):
        n = c["flexible_share_pu"].shape[-1]
        return {"flex_served_kwh": c["flexible_share_pu"].new_zeros(batch, n)}

    def window(self, state, step, c):
        lo, hi = flex_load.flex_window(state["flex_served_kwh"], step["flex_cum_arrived_kwh"], step["flex_cum_due_kwh"])
        return {"flex_min_kwh": lo, "flex_max_kwh": hi}

    def decide(self, action, window):
        return flex_load.flex_served(action, window["flex_min_kwh"], window["flex_max_kwh"])

    def to_action(self, primary, window):
        return windows.to_unit_action(primary, window["flex_min_kwh"], window["flex_max_kwh"])

    def realise(self, primary, window, state, step, c):
        return Realised(
            state={"flex_served_kwh": state["flex_served_kwh"] + primary},
            decisions={"flex_served_kwh": primary},
            balance=[primary],
        )

    def baseline(self, kind, state, window, c):
        return window["flex_max_kwh"]  # all flexible load served at once

    def hourly_features(self, dt_h):
        scale = 1.0 / (FLEX_SCALE_KW * dt_h)
        return {
            "flex_queue": lambda state, window, c: window["flex_max_kwh"] * scale,
            "flex_due": lambda state, window, c: window["flex_min_kwh"] * scale,
        }

    # ------------------------------------------------------------------ optimiser
    def cvx_data(self, channel, c):
        return {key: channel(key) for key in self.cvx_keys}

    def cvx(self, c, parameters, n_steps):
        import numpy as np

        from local_flex.system import cvx as x
        from local_flex.system.devices.base import CvxPart

        cp, P = x.cp, parameters
        f = len(c["flexible_share_pu"])
        served_cum = cp.Variable((f, n_steps), name="flex_served_cum_kwh")  # flexible energy served by step end
        served = served_cum - x.shifted(0.0, served_cum, f)
        return CvxPart(
            constraints=[served >= 0, served_cum >= P["flex_cum_due_kwh"], served_cum <= P["flex_cum_arrived_kwh"]],
            balance=[served],
            primary=lambda: np.diff(served_cum.value, axis=1, prepend=0.0).clip(min=0.0),
            variables={"flex_served_cum_kwh": served_cum},
        )
