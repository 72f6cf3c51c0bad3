"""What every controllable device of a home declares: the device table's row type (docs/architecture.md).

A device is one physical concern of a home (an EV, space heating, deferrable load, a home battery) computed over
all days, slots and homes at once (``[B, n]`` tensors), never in a loop over homes. The environment's specs and
step, the optimiser's program, the baselines, the demonstrations and the tabular aggregate all loop over the same
table (:func:`local_flex.system.devices.active_devices`) and read everything device-specific from its rows:

- ``action``: the action's name and box (one action per device);
- ``kind``: where its flows enter the home balance (``"household_load"``: served household demand,
  ``"load"``: other consumption, ``"storage"``: a battery's charge and discharge); the balance is
  ``fixed demand + household loads + loads + storage - PV``, each group in table order;
- ``params``: the flat per-home parameter keys it reads (:meth:`SystemParams.home_tensors`);
- ``channels``: its per-day channels of the day tables (``[days, T, n]``, precomputed once per scenario);
- ``state_keys`` / ``window_keys`` / ``decision_keys``: the names of its state, feasible window and decisions
  (the environment emits them under ``("agents", ...)``);
- ``members``: which homes have the device (a device no home has is left out of the table);
- batched methods: ``window`` (feasible window from the state), ``decide`` (action -> its primary decision),
  ``to_action`` (the inverse), ``realise`` (primary decision -> every decision, the next state, its terms of the
  home balance and its wear cost), ``baseline`` (the baselines' decision);
- ``cvx``: its cvxpy variables, constraints and balance expressions (the optimiser's builder).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch

Tensors = dict[str, torch.Tensor]

KINDS = ("household_load", "load", "storage")
"""Where a device's flows enter the home balance (module docstring)."""


@dataclass(frozen=True)
class ActionDim:
    """One action of a device: its name and box ``[low, high]`` (the actor's output is squashed into it)."""

    name: str
    low: float
    high: float


@dataclass
class Realised:
    """What a decision does in a step, for every slot and home (``[B, n]`` each)."""

    state: Tensors
    """The device's state at the start of the next step."""
    decisions: Tensors
    """Every decision of the device (its ``decision_keys``)."""
    balance: list[torch.Tensor]
    """Its terms of the home's net import, in the order they are summed [kWh]."""
    wear_gbp: torch.Tensor | None = None
    """Battery depreciation caused by the step [GBP] (``None``: no wear)."""


@dataclass
class CvxPart:
    """A device's part of the optimiser's day program (cvxpy objects, homes of the device only).

    Attributes:
        constraints: its constraints.
        balance: its terms of the home balance, each an expression ``[m, T]`` over its member homes [kWh].
        household_load: the part that is household consumption (``[m, T]``), for ``kind="household_load"``.
        wear_gbp: its wear cost (a scalar expression) or ``None``.
        primary: from the solved variables to the primary decision ``[m, T]`` (numpy, kWh).
        variables: named variables (for diagnostics and tests).
    """

    constraints: list
    balance: list
    wear_gbp: Any = None
    primary: Callable[[], Any] | None = None
    variables: dict = field(default_factory=dict)


class Device:
    """A row of the device table (module docstring). Subclasses set the class attributes and the methods."""

    name: ClassVar[str]
    kind: ClassVar[str]
    action: ClassVar[ActionDim]
    primary: ClassVar[str]
    """Key of the decision the action sets (what the optimiser solves for and demonstrations invert)."""
    params: ClassVar[tuple[str, ...]]
    channels: ClassVar[tuple[str, ...]] = ()
    state_keys: ClassVar[tuple[str, ...]] = ()
    window_keys: ClassVar[tuple[str, ...]] = ()
    decision_keys: ClassVar[tuple[str, ...]] = ()
    bool_keys: ClassVar[frozenset[str]] = frozenset()
    """Window or decision keys that are booleans."""
    cvx_keys: ClassVar[tuple[str, ...]] = ()
    """Per-day data of the optimiser's program, each ``[m, T]`` over the member homes."""
    window_bounds: ClassVar[tuple[str, str]]
    """Keys of the least and the most primary decision in its window (what the action spans)."""
    eta_keys: ClassVar[tuple[str, str] | None] = None
    """A storage's charge and discharge efficiency constants."""

    # ------------------------------------------------------------------ membership and constants
    @staticmethod
    def members(homes: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Which homes have the device, ``[n]`` bool."""
        raise NotImplementedError

    def constants(self, homes: Mapping[str, torch.Tensor], dt_h: float) -> Tensors:
        """Per-home constants ``[n]`` of its step physics (float64, from :meth:`SystemParams.home_tensors`)."""
        return {k: homes[k] for k in self.params}

    def day_table(self, context: Mapping[str, Any]) -> Tensors:
        """Its per-day channels ``[days, n, T]`` (float64) from the day context (:mod:`local_flex.system.tables`)."""
        return {}

    # ------------------------------------------------------------------ step physics
    def initial_state(self, c: Mapping[str, torch.Tensor], batch: int) -> Tensors:
        return {}

    def window(self, state: Mapping[str, torch.Tensor], step: Mapping[str, torch.Tensor], c) -> Tensors:
        raise NotImplementedError

    def decide(self, action: torch.Tensor, window: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The primary decision for ``action`` (``[B, n]``, clamped into the box) inside the window."""
        raise NotImplementedError

    def to_action(self, primary: torch.Tensor, window: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The action that :meth:`decide` turns into ``primary`` (a fixed value where the window is empty)."""
        raise NotImplementedError

    def balance_terms(self, primary: torch.Tensor, window, c) -> list[torch.Tensor]:
        """Its terms of the home's net import for ``primary`` [kWh] (any shape broadcasting with the window)."""
        return [primary]

    def realise(self, primary: torch.Tensor, window, state, step, c) -> Realised:
        raise NotImplementedError

    def baseline(self, kind: str, state, window, step, c) -> torch.Tensor:
        """The primary decision of the baseline ``kind`` (``"inflexible"`` or ``"comfort_matched"``)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ observations
    def hourly_features(self, dt_h: float) -> dict[str, Callable[..., torch.Tensor]]:
        """Local observation features of the hourly mode: name -> ``f(state, window, c)`` ``[B, n]``, each scaled
        by a fixed documented constant (docs/environment.md)."""
        return {}

    def day_features(self) -> dict[str, Callable[..., torch.Tensor]]:
        """Local observation features of the day-ahead mode: name -> ``f(c)`` ``[n]``."""
        return {}

    def default_features(self, mode: str) -> tuple[str, ...]:
        """Features a fleet with this device observes by default beyond the paper's (``mode``: hourly or
        day_ahead; :data:`local_flex.envs.observations.DEFAULT_HOURLY_LOCAL`)."""
        return ()

    # ------------------------------------------------------------------ optimiser
    def cvx_data(self, channel: Callable[[str], Any], c: Mapping[str, Any]) -> dict[str, Any]:
        """Per-day data ``[days, m, T]`` (numpy) of its ``cvx_keys``; ``channel(name)`` gives a day channel of its
        member homes as ``[days, m, T]`` and ``c`` its constants of the member homes (numpy ``[m]``)."""
        return {}

    def cvx(self, c: Mapping[str, Any], parameters: Mapping[str, Any], n_steps: int) -> CvxPart:
        """Its variables and constraints for the member homes (constants ``c`` numpy ``[m]``, the cvxpy
        ``parameters`` of its ``cvx_keys``)."""
        raise NotImplementedError
