"""Replay with an exact share of demonstrations in every batch.

Two TorchRL buffers: exploration (a ring buffer of collected transitions) and demonstrations (the optimiser's
actions, fixed). Each batch draws exactly ``round(demo_fraction * batch_size)`` samples from the demonstrations
and the rest from exploration, as :class:`torchrl.data.OfflineToOnlineReplayBuffer` does, but with an explicit
generator per buffer (reproducible, and saved in checkpoints) and a linear annealing of the fraction. Samples carry
``"is_demo"`` and ``("agents", "demo_action")`` (zeros on exploration samples) so the losses can tell them apart.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

DEMO_ACTION = ("agents", "demo_action")
IS_DEMO = "is_demo"
ACTION = ("agents", "action")


def _buffer(capacity: int, seed: int, device) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity, device=device),
        sampler=RandomSampler(),
        generator=torch.Generator().manual_seed(seed),
    )


def mark(transitions: TensorDictBase, demo: bool) -> TensorDictBase:
    """Add the demonstration flag and action (the taken action for demonstrations, zeros otherwise)."""
    action = transitions.get(ACTION)
    transitions.set(IS_DEMO, torch.full(transitions.batch_size, demo, dtype=torch.bool, device=action.device))
    transitions.set(DEMO_ACTION, action.clone() if demo else torch.zeros_like(action))
    return transitions


class DemoMixReplay:
    """Exploration buffer + demonstration buffer, sampled with an exact demonstration share.

    Args:
        capacity: transitions kept in the exploration buffer (oldest overwritten first).
        demonstrations: demonstration transitions (same keys as collected ones), or ``None``.
        demo_fraction: share of every batch drawn from the demonstrations, in [0, 1].
        anneal_updates: the share decays linearly to 0 over this many calls of :meth:`anneal` (``None``: constant).
        seed: seeds the two buffers' generators.
        device: storage device.
    """

    def __init__(
        self,
        capacity: int,
        demonstrations: TensorDictBase | None = None,
        demo_fraction: float = 0.25,
        anneal_updates: int | None = None,
        seed: int = 0,
        device="cpu",
    ):
        if capacity < 1:
            raise ValueError(f"replay capacity = {capacity!r}: must be >= 1")
        if not 0.0 <= demo_fraction <= 1.0:
            raise ValueError(f"replay demo_fraction = {demo_fraction!r}: must lie in [0, 1]")
        if anneal_updates is not None and anneal_updates < 1:
            raise ValueError(f"replay anneal_updates = {anneal_updates!r}: must be >= 1 (or null)")
        self.exploration = _buffer(capacity, seed, device)
        self.demonstrations = None
        if demonstrations is not None and demonstrations.numel() > 0:
            self.demonstrations = _buffer(demonstrations.numel(), seed + 1, device)
            self.demonstrations.extend(mark(demonstrations.reshape(-1).clone(), demo=True))
        self.base_fraction = demo_fraction if self.demonstrations is not None else 0.0
        self.anneal_updates = anneal_updates
        self.updates = 0

    @property
    def demo_fraction(self) -> float:
        if self.anneal_updates is None:
            return self.base_fraction
        return self.base_fraction * max(0.0, 1.0 - self.updates / self.anneal_updates)

    def __len__(self) -> int:
        return len(self.exploration)

    def extend(self, transitions: TensorDictBase) -> None:
        self.exploration.extend(mark(transitions.reshape(-1), demo=False))

    def sample(self, batch_size: int) -> TensorDictBase:
        n_demo = round(self.demo_fraction * batch_size)
        if len(self.exploration) == 0:
            n_demo = batch_size
        if n_demo > 0 and self.demonstrations is None:
            raise RuntimeError("nothing to sample: the exploration buffer is empty and there are no demonstrations")
        parts = []
        if n_demo > 0:
            parts.append(self.demonstrations.sample(n_demo))
        if n_demo < batch_size:
            parts.append(self.exploration.sample(batch_size - n_demo))
        return parts[0] if len(parts) == 1 else torch.cat(parts, 0)

    def anneal(self) -> None:
        self.updates += 1

    def state_dict(self) -> dict:
        """Plain tensors and numbers only (loadable with ``torch.load(weights_only=True)``)."""
        out = {"exploration": self.exploration.state_dict(), "updates": self.updates}
        if self.demonstrations is not None:
            out["demo_rng"] = self.demonstrations.state_dict()["_rng"]
        return out

    def load_state_dict(self, state: dict) -> None:
        self.exploration.load_state_dict(state["exploration"])
        self.updates = int(state["updates"])
        if self.demonstrations is not None:
            demo_state = self.demonstrations.state_dict()
            demo_state["_rng"] = state["demo_rng"]
            self.demonstrations.load_state_dict(demo_state)
