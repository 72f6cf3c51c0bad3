"""The aggregated action of the tabular Q-learning family: one number mu in [0, 1] per home and step.

A home's possible net imports are ordered from least to most through six breakpoints (model.md §13):

0. maximum discharge, only the mandatory consumption (fixed load, least heating, due flexible load, forced charge);
1. discharge just enough to cover that mandatory consumption;
2. no optional battery action;
3. all optional consumption (the whole flexible queue, heating up to the most);
4. storing any PV surplus left after that consumption;
5. maximum charge with all optional consumption.

``mu`` scales the net import linearly between breakpoint 0 (``mu = 0``) and 5 (``mu = 1``); the decisions
(battery change, heating, flexible load served) are interpolated within the segment the net import falls in.
All inputs are the step's feasible windows (``[*B]`` tensors), so every ``mu`` gives a feasible decision.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from local_flex.physics import ev
from local_flex.physics.balance import home_net_import

N_BREAKPOINTS = 6


class AggregatedDecisions(NamedTuple):
    ev_delta_kwh: torch.Tensor
    heat_kwh: torch.Tensor
    flex_served_kwh: torch.Tensor


def breakpoints(
    delta_min: torch.Tensor,
    delta_max: torch.Tensor,
    heat_min: torch.Tensor,
    heat_max: torch.Tensor,
    flex_min: torch.Tensor,
    flex_max: torch.Tensor,
    base_import_kwh: torch.Tensor,
    plugged: torch.Tensor,
    eta_charge: torch.Tensor,
    eta_discharge: torch.Tensor,
) -> tuple[AggregatedDecisions, torch.Tensor]:
    """Decisions at the six breakpoints and their net imports, each ``[*B, 6]``."""
    neutral = torch.minimum(torch.maximum(torch.zeros_like(delta_min), delta_min), delta_max)
    mandatory = base_import_kwh + heat_min + flex_min  # import with no battery action and only what must be served
    cover = torch.minimum(torch.maximum(-mandatory.clamp(min=0.0) / eta_discharge, delta_min), neutral)
    surplus = (-(base_import_kwh + heat_max + flex_max)).clamp(min=0.0)
    store = torch.minimum(torch.maximum(neutral + surplus * eta_charge, neutral), delta_max)
    delta = torch.stack([delta_min, cover, neutral, neutral, store, delta_max], -1)
    heat = torch.stack([heat_min, heat_min, heat_min, heat_max, heat_max, heat_max], -1)
    flex = torch.stack([flex_min, flex_min, flex_min, flex_max, flex_max, flex_max], -1)
    plugged_k = plugged.unsqueeze(-1).expand_as(delta)
    b_in, b_out = ev.battery_flows(delta, plugged_k)
    p = home_net_import(
        base_import_kwh.unsqueeze(-1) + flex,
        heat,
        b_in,
        b_out,
        torch.zeros_like(delta),
        eta_charge.unsqueeze(-1),
        eta_discharge.unsqueeze(-1),
    )
    # Rounding can break the order by ~1e-16; the order is what the interpolation needs.
    return AggregatedDecisions(delta, heat, flex), torch.cummax(p, -1).values


def decisions_from_mu(mu: torch.Tensor, points: AggregatedDecisions, net_import: torch.Tensor) -> AggregatedDecisions:
    """Decisions for ``mu`` in [0, 1] (``[*B]``) from the breakpoints of :func:`breakpoints`."""
    target = net_import[..., :1] + mu.clamp(0.0, 1.0).unsqueeze(-1) * (net_import[..., -1:] - net_import[..., :1])
    lo, hi = net_import[..., :-1], net_import[..., 1:]
    width = hi - lo
    # Share of each segment below the target: 1 for segments passed, partial in the target's segment, 0 after.
    share = torch.where(
        width > 0, ((target - lo) / width.clamp(min=1e-12)).clamp(0.0, 1.0), (target >= hi).to(mu.dtype)
    )

    def interpolate(x: torch.Tensor) -> torch.Tensor:
        return x[..., 0] + (share * (x[..., 1:] - x[..., :-1])).sum(-1)

    return AggregatedDecisions(*(interpolate(x) for x in points))


def mu_from_decisions(
    ev_delta_kwh: torch.Tensor,
    heat_kwh: torch.Tensor,
    flex_served_kwh: torch.Tensor,
    base_import_kwh: torch.Tensor,
    plugged: torch.Tensor,
    eta_charge: torch.Tensor,
    eta_discharge: torch.Tensor,
    net_import: torch.Tensor,
) -> torch.Tensor:
    """The ``mu`` whose net import equals these decisions' (clamped to [0, 1]; 0 where the range is empty)."""
    b_in, b_out = ev.battery_flows(ev_delta_kwh, plugged)
    p = home_net_import(
        base_import_kwh + flex_served_kwh, heat_kwh, b_in, b_out, torch.zeros_like(b_in), eta_charge, eta_discharge
    )
    span = net_import[..., -1] - net_import[..., 0]
    mu = (p - net_import[..., 0]) / span.clamp(min=1e-12)
    return torch.where(span > 1e-12, mu.clamp(0.0, 1.0), torch.zeros_like(mu))
