"""Gaussian exploration noise drawn from an explicit generator (reproducible, and resumable from a checkpoint)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type

from local_flex.modules.actors import ACTION


class GaussianExploration(TensorDictModuleBase):
    """Adds ``sigma * N(0, 1)`` to the action and projects it back into the box (exploration mode only).

    Like :class:`torchrl.modules.AdditiveGaussianModule`, but every draw comes from ``generator`` so that a run
    is reproducible and a resumed run draws the same noise as an uninterrupted one.

    Args:
        spec: the action spec (its bounds are the box).
        sigma: noise scale in action units.
        generator: the generator of the draws (default: a new one seeded with 0).
        action_key: where the action is.
    """

    def __init__(
        self, spec: TensorSpec, sigma: float = 0.1, generator: torch.Generator | None = None, action_key=ACTION
    ):
        super().__init__()
        if sigma < 0:
            raise ValueError(f"exploration sigma = {sigma!r}: must be >= 0")
        self.in_keys = [action_key]
        self.out_keys = [action_key]
        self.action_key = action_key
        self.sigma = float(sigma)
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.register_buffer("low", spec.space.low.clone())
        self.register_buffer("high", spec.space.high.clone())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() in (ExplorationType.RANDOM, None) and self.sigma > 0:
            action = tensordict.get(self.action_key)
            noise = torch.randn(action.shape, generator=self.generator, dtype=action.dtype).to(action.device)
            noisy = torch.clamp(action + self.sigma * noise, self.low.to(action), self.high.to(action))
            tensordict.set(self.action_key, noisy)
        return tensordict
