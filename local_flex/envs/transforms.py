"""Environment transforms for learning."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform


class SavingsReward(Transform):
    """Reward as savings per home against a baseline on the same day: ``(r - r_baseline[day(, step)]) * scale``.

    In a day-ahead episode (one step) subtracting a function of the day does not change which plan is best, and
    in an hourly episode a per-(day, step) baseline is independent of the actions, so the sum over the day changes
    by a constant: the optimal policy is the same. It centres the critic's targets near zero (hysteresis acts on
    the sign of TD errors) and makes them comparable across days and fleet sizes.

    Args:
        baseline_reward: the baseline's reward per pool day ``[days]`` (day-ahead) or per day and step
            ``[days, T]`` (hourly), e.g. minus the comfort-matched baseline's cost.
        scale: factor applied after subtracting (``1 / n_homes`` gives GBP per home).
    """

    def __init__(self, baseline_reward: torch.Tensor, scale: float = 1.0):
        super().__init__(in_keys=["reward"], out_keys=["reward"])
        if baseline_reward.dim() not in (1, 2):
            raise ValueError(f"baseline_reward must be [days] or [days, T], got shape {list(baseline_reward.shape)}")
        self.register_buffer("baseline_reward", baseline_reward.clone())
        self.scale = float(scale)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        day = tensordict.get("day_index").reshape(-1)
        if self.baseline_reward.dim() == 2:
            baseline = self.baseline_reward[day, tensordict.get("step").reshape(-1)]
        else:
            baseline = self.baseline_reward[day]
        reward = next_tensordict.get("reward")
        next_tensordict.set("reward", (reward - baseline.to(reward).unsqueeze(-1)) * self.scale)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset
