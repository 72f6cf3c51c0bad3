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
    is reproducible and a resumed run draws the same noise as an uninterrupted one. Optionally a share
    ``uniform_share`` of the homes (of each slot: a home's whole day plan in day-ahead mode, its action of the step
    in hourly mode) acts uniformly at random in the box instead: actions that do not depend on the observation,
    which let a critic tell the effect of an action from that of the context it is usually taken in.

    Args:
        spec: the action spec (its bounds are the box); ``[*B, n, 3]`` or ``[*B, n, T, 3]``.
        sigma: noise scale in action units.
        generator: the generator of the draws (default: a new one seeded with 0).
        action_key: where the action is.
        uniform_share: share of homes acting uniformly at random, in [0, 1].
    """

    def __init__(
        self,
        spec: TensorSpec,
        sigma: float = 0.1,
        generator: torch.Generator | None = None,
        action_key=ACTION,
        uniform_share: float = 0.0,
    ):
        super().__init__()
        if sigma < 0:
            raise ValueError(f"exploration sigma = {sigma!r}: must be >= 0")
        if not 0.0 <= uniform_share <= 1.0:
            raise ValueError(f"exploration uniform_share = {uniform_share!r}: must lie in [0, 1]")
        self.in_keys = [action_key]
        self.out_keys = [action_key]
        self.action_key = action_key
        self.sigma = float(sigma)
        self.uniform_share = float(uniform_share)
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.register_buffer("low", spec.space.low.clone())
        self.register_buffer("high", spec.space.high.clone())
        # One home's action: the last dimension (hourly, unbatched spec [n, 3]) or the last two (a plan, [n, T, 3]).
        self.home_dims = len(spec.shape) - 1

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        action = tensordict.get(self.action_key)
        low, high = self.low.to(action), self.high.to(action)
        if self.sigma > 0:
            noise = torch.randn(action.shape, generator=self.generator, dtype=action.dtype).to(action.device)
            action = torch.clamp(action + self.sigma * noise, low, high)
        if self.uniform_share > 0:
            per_home = action.shape[: action.dim() - self.home_dims]
            pick = torch.rand(per_home, generator=self.generator) < self.uniform_share
            uniform = torch.rand(action.shape, generator=self.generator, dtype=action.dtype).to(action.device)
            pick = pick.to(action.device).reshape(*per_home, *([1] * (action.dim() - len(per_home))))
            action = torch.where(pick, low + uniform * (high - low), action)
        tensordict.set(self.action_key, action)
        return tensordict
