"""The baselines of model.md §9 as policies of the hourly environment.

Both read only what a home knows: its own state, the feasible windows the environment reports for the step, its
required temperature and its own building's response. Their decisions are mapped into actions by the inverse
maps of :mod:`local_flex.physics.windows`, so the environment's translation reproduces them exactly.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from local_flex.physics import thermal
from local_flex.physics.windows import to_signed_action, to_unit_action
from local_flex.scenario.params import SystemParams

BASELINES = ("inflexible", "comfort_matched")

_IN_KEYS = [
    "step",
    ("agents", "e_ev_kwh"),
    ("agents", "window", "ev_delta_min_kwh"),
    ("agents", "window", "ev_delta_max_kwh"),
    ("agents", "window", "heat_min_kwh"),
    ("agents", "window", "heat_max_kwh"),
    ("agents", "window", "t_air_free_degc"),
    ("agents", "window", "flex_min_kwh"),
    ("agents", "window", "flex_max_kwh"),
]


class BaselinePolicy(TensorDictModuleBase):
    """Inflexible (``"inflexible"``) or comfort-matched (``"comfort_matched"``) home behaviour, hourly mode.

    - EV: charged as fast as possible whenever plugged in below ``E0``, never discharged for the home;
    - heating: exactly to the required temperature (inflexible) or to the comfort lower bound (comfort-matched);
    - flexible load: all served at once.

    Args:
        params: the system's parameters (for ``E0``, the required temperature and the building response).
        kind: ``"inflexible"`` or ``"comfort_matched"``.
    """

    in_keys = _IN_KEYS
    out_keys = [("agents", "action")]

    def __init__(self, params: SystemParams, kind: str = "inflexible"):
        super().__init__()
        if kind not in BASELINES:
            raise ValueError(f"baseline kind = {kind!r}: must be one of {BASELINES}")
        self.kind = kind
        homes = params.home_tensors(torch.float64)
        self.register_buffer("e_initial_kwh", homes["e_initial_kwh"])
        self.register_buffer("t_required_degc", homes["t_required_degc"])  # [n, T]
        self.register_buffer("gain_air_per_kwh", thermal.gain_per_kwh(homes["kappa_air"], params.dt_h))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        window = tensordict.get(("agents", "window"))
        e_ev = tensordict.get(("agents", "e_ev_kwh"))
        dtype = e_ev.dtype
        lo, hi = window.get("ev_delta_min_kwh"), window.get("ev_delta_max_kwh")
        target = (self.e_initial_kwh.to(dtype) - e_ev).clamp(min=0.0)
        delta = torch.minimum(torch.maximum(target, lo), hi)
        a_bat = to_signed_action(delta, lo, hi)
        h_min, h_max = window.get("heat_min_kwh"), window.get("heat_max_kwh")
        if self.kind == "inflexible":
            step = tensordict.get("step").reshape(-1).clamp(max=self.t_required_degc.shape[-1] - 1)
            t_required = self.t_required_degc.to(dtype).T[step]  # [B, n]
            heat = (t_required - window.get("t_air_free_degc")) / self.gain_air_per_kwh.to(dtype)
            a_heat = to_unit_action(torch.minimum(torch.maximum(heat, h_min), h_max), h_min, h_max)
        else:
            a_heat = torch.zeros_like(h_min)
        flex_min, flex_max = window.get("flex_min_kwh"), window.get("flex_max_kwh")
        a_flex = to_unit_action(flex_max, flex_min, flex_max)  # everything now (0 where nothing can wait)
        action = torch.stack([a_bat, a_heat, a_flex], dim=-1)
        tensordict.set(("agents", "action"), action)
        return tensordict


class ConstantPolicy(TensorDictModuleBase):
    """The same action for every home and step, in either mode (``[3]``, ``[n, 3]`` or ``[n, T, 3]``)."""

    in_keys = [("agents", "observation", "local")]
    out_keys = [("agents", "action")]

    def __init__(self, action, mode: str = "hourly", n_steps: int = 24):
        super().__init__()
        self.register_buffer("action", torch.as_tensor(action, dtype=torch.float64))
        self.mode, self.n_steps = mode, n_steps

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        local = tensordict.get(("agents", "observation", "local"))
        b, n = local.shape[:2]
        shape = (b, n, self.n_steps, 3) if self.mode == "day_ahead" else (b, n, 3)
        action = self.action.to(local.dtype)
        if self.mode == "day_ahead" and action.ndim == 2 and action.shape[0] == n:  # [n, 3]: same all day
            action = action.unsqueeze(1)
        tensordict.set(("agents", "action"), action.expand(shape).clone())
        return tensordict
