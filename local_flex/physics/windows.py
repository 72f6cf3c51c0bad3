"""Mapping between agent actions and positions inside a feasible window ``[lo, hi]``.

One convention serves every device: heating and flexible load use the one-sided map (``a`` in [0, 1] from the
least to the most), the EV battery the two-sided map (``a`` in [-1, 1] around the no-action point). The inverse
maps return a fixed value (0) where the window is empty, never a random number; ``empty_below`` widens "empty" to
windows narrower than a tolerance (a solver's ~1e-9 kWh windows carry no decision, only round-off).
"""

from __future__ import annotations

import torch


def from_unit_action(action: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """``lo + a (hi - lo)`` for ``a`` in [0, 1] (clamped).

    Examples:
        >>> from_unit_action(torch.tensor(0.25), torch.tensor(1.0), torch.tensor(3.0))
        tensor(1.5000)
    """
    return lo + action.clamp(0.0, 1.0) * (hi - lo)


def to_unit_action(value: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, empty_below: float = 0.0) -> torch.Tensor:
    """Inverse of :func:`from_unit_action`; 0 where the window is empty (``hi - lo <= empty_below``)."""
    width = hi - lo
    has_room = width > empty_below
    ratio = (value - lo) / torch.where(has_room, width, torch.ones_like(width))
    return torch.where(has_room, ratio.clamp(0.0, 1.0), torch.zeros_like(ratio))


def from_signed_action(action: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Two-sided map for ``a`` in [-1, 1] (clamped).

    The no-action point is ``0`` clamped into ``[lo, hi]``; ``a > 0`` moves from it towards ``hi``, ``a < 0``
    towards ``lo``. Where ``lo > 0`` (a forced increase) every ``a <= 0`` gives ``lo``.

    Examples:
        >>> lo, hi = torch.tensor(-4.0), torch.tensor(2.0)
        >>> from_signed_action(torch.tensor([-1.0, -0.5, 0.0, 0.5, 1.0]), lo, hi)
        tensor([-4., -2.,  0.,  1.,  2.])
    """
    a = action.clamp(-1.0, 1.0)
    neutral = torch.minimum(torch.maximum(torch.zeros_like(lo), lo), hi)
    return neutral + a.clamp(min=0.0) * (hi - neutral) + a.clamp(max=0.0) * (neutral - lo)


def to_signed_action(value: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, empty_below: float = 0.0) -> torch.Tensor:
    """Inverse of :func:`from_signed_action`; 0 where the chosen side of the window is empty (no wider than
    ``empty_below``)."""
    neutral = torch.minimum(torch.maximum(torch.zeros_like(lo), lo), hi)
    up = to_unit_action(value, neutral, hi, empty_below)
    down = to_unit_action(-value, -neutral, -lo, empty_below)
    return torch.where(value >= neutral, up, -down)
