"""Decentralised execution: one home runs the trained shared actor on its own local observation alone.

Training saves ``actor.pt`` next to the results: the actor's weights and what is needed to rebuild it (the
observation features, the mode and the network sizes). Loading it needs no environment, no other home's data and no
pickle (``torch.load(weights_only=True)``).

Example:
    >>> controller = HomeController.load("outputs/facmac/<run>/actor.pt")   # doctest: +SKIP
    >>> plan = controller.act(forecast, local)   # forecast [C, H], local [k] -> plan [T, 3] (day-ahead)
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from local_flex.envs.observations import ObservationConfig
from local_flex.io import atomic_torch_save
from local_flex.modules.actors import ACTION, OBS_FORECAST, OBS_LOCAL, make_actor

FORMAT_VERSION = 2
PAPER_ACTIONS = (("battery", -1.0, 1.0), ("heating", 0.0, 1.0), ("flexible_load", 0.0, 1.0))
"""The action layout of actor files of format 1 (before the device table): the paper's three devices."""


@dataclasses.dataclass(frozen=True)
class ActorSpec:
    """Everything needed to rebuild the shared actor."""

    mode: str
    n_steps: int
    n_channels: int
    horizon: int
    n_local: int
    kind: str
    conv_channels: int
    hidden: tuple[int, ...]
    forecast: tuple[str, ...]
    local: tuple[str, ...]
    actions: tuple[tuple[str, float, float], ...] = PAPER_ACTIONS
    """``(name, low, high)`` of each action column (the device table of the fleet it was trained on)."""

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(a[0] for a in self.actions)

    @property
    def action_shape(self) -> tuple[int, ...]:
        a = len(self.actions)
        return (self.n_steps, a) if self.mode == "day_ahead" else (a,)

    def observation(self) -> ObservationConfig:
        return ObservationConfig(
            forecast=self.forecast, local=self.local, horizon_steps=None if self.mode == "day_ahead" else self.horizon
        )


def single_home_action_spec(spec: ActorSpec) -> Bounded:
    shape = (1, *spec.action_shape)
    low = torch.tensor([a[1] for a in spec.actions]).expand(shape).clone()
    high = torch.tensor([a[2] for a in spec.actions]).expand(shape).clone()
    return Bounded(low=low, high=high, shape=shape)


def build_actor_from_spec(spec: ActorSpec) -> TensorDictSequential:
    return make_actor(
        single_home_action_spec(spec),
        spec.n_channels,
        spec.horizon,
        spec.n_local,
        kind=spec.kind,
        conv_channels=spec.conv_channels,
        hidden=spec.hidden,
    )


def save_actor(path: str | os.PathLike, actor: TensorDictSequential, spec: ActorSpec) -> Path:
    """Write the actor's weights and spec atomically (plain tensors and numbers only)."""
    blob = {
        "format": FORMAT_VERSION,
        "spec": dataclasses.asdict(spec),
        "state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()},
    }
    return atomic_torch_save(path, blob)


class HomeController:
    """The policy of one home: local observation in, its action (or day plan) out.

    Args:
        actor: the shared actor (as built for one home).
        spec: its :class:`ActorSpec`.
    """

    def __init__(self, actor: TensorDictSequential, spec: ActorSpec):
        self.actor, self.spec = actor.eval(), spec

    @classmethod
    def load(cls, path: str | os.PathLike, device="cpu") -> HomeController:
        blob = torch.load(path, map_location=device, weights_only=True)
        if blob.get("format") not in (1, FORMAT_VERSION):
            raise ValueError(f"{path}: not a local_flex actor file (format {blob.get('format')!r})")
        raw = dict(blob["spec"])
        raw.update({k: tuple(raw[k]) for k in ("hidden", "forecast", "local")})
        raw["actions"] = tuple(tuple(a) for a in raw.get("actions", PAPER_ACTIONS))
        spec = ActorSpec(**raw)
        actor = build_actor_from_spec(spec).to(device)
        actor.load_state_dict(blob["state_dict"])
        return cls(actor, spec)

    @torch.no_grad()
    def act(self, forecast: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """The home's action ``[3]`` (hourly) or plan ``[T, 3]`` (day-ahead) from its own observation.

        Args:
            forecast: ``[C, H]`` forecast channels (docs/environment.md), or ``[..., C, H]`` for several moments.
            local: ``[k]`` local scalars (or ``[..., k]``).
        """
        s = self.spec
        if forecast.shape[-2:] != (s.n_channels, s.horizon) or local.shape[-1] != s.n_local:
            raise ValueError(
                f"observation shapes forecast {list(forecast.shape)} / local {list(local.shape)} do not match the "
                f"actor's [.., {s.n_channels}, {s.horizon}] / [.., {s.n_local}]"
            )
        batch = forecast.shape[:-2]
        td = TensorDict(
            {
                OBS_FORECAST: forecast.reshape(-1, 1, s.n_channels, s.horizon).float(),
                OBS_LOCAL: local.reshape(-1, 1, s.n_local).float(),
            },
            batch_size=[forecast[..., 0, 0].numel(), 1],
        )
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.actor(td).get(ACTION)
        return action.reshape(*batch, *s.action_shape)
