"""Replay with an exact share of demonstrations in every batch.

Two TorchRL buffers: exploration (a ring buffer of collected transitions) and demonstrations (the optimiser's
actions, fixed). Each batch draws exactly ``round(demo_fraction * batch_size)`` samples from the demonstrations
and the rest from exploration, as :class:`torchrl.data.OfflineToOnlineReplayBuffer` does, but with an explicit
generator per buffer (reproducible, and saved in checkpoints) and a linear annealing of the fraction. Samples carry
``"is_demo"`` and ``("agents", "demo_action")`` (zeros on exploration samples, added when sampled) so the losses can
tell them apart.

Where every transition ends its episode (day-ahead mode: one step per day), the next observation is never
bootstrapped from (the target masks it), so it is not stored: samples carry the current observation in its place.
The replay's memory and its checkpoints hold half the observations.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

DEMO_ACTION = ("agents", "demo_action")
IS_DEMO = "is_demo"
ACTION = ("agents", "action")
NEXT_COPIES = ((("next", "agents", "observation"), ("agents", "observation")), (("next", "state"), ("state",)))
"""``(next key, current key)``: what terminal transitions do not store, and what stands in for it when sampled."""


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


def without_next_observation(transitions: TensorDictBase) -> TensorDictBase:
    """Terminal transitions without the next observation (:data:`NEXT_COPIES`)."""
    return transitions.exclude(*(nxt for nxt, _ in NEXT_COPIES if nxt in transitions.keys(True)))


def with_next_observation(sample: TensorDictBase) -> TensorDictBase:
    """The current observation in place of the next one that terminal transitions do not store."""
    for nxt, current in NEXT_COPIES:
        if current in sample.keys(True) and nxt not in sample.keys(True):
            sample.set(nxt, sample.get(current).clone())
    return sample


class DemoMixReplay:
    """Exploration buffer + demonstration buffer, sampled with an exact demonstration share.

    Args:
        capacity: transitions kept in the exploration buffer (oldest overwritten first).
        demonstrations: demonstration transitions (same keys as collected ones), or ``None``.
        demo_fraction: share of every batch drawn from the demonstrations, in [0, 1].
        anneal_updates: the share decays linearly to 0 over this many calls of :meth:`anneal` (``None``: constant).
        seed: seeds the two buffers' generators.
        device: storage device.
        terminal: every transition ends its episode (module docstring): the next observation is not stored.
    """

    def __init__(
        self,
        capacity: int,
        demonstrations: TensorDictBase | None = None,
        demo_fraction: float = 0.25,
        anneal_updates: int | None = None,
        seed: int = 0,
        device="cpu",
        terminal: bool = False,
    ):
        if capacity < 1:
            raise ValueError(f"replay capacity = {capacity!r}: must be >= 1")
        if not 0.0 <= demo_fraction <= 1.0:
            raise ValueError(f"replay demo_fraction = {demo_fraction!r}: must lie in [0, 1]")
        if anneal_updates is not None and anneal_updates < 1:
            raise ValueError(f"replay anneal_updates = {anneal_updates!r}: must be >= 1 (or null)")
        self.terminal = terminal
        self.exploration = _buffer(capacity, seed, device)
        self.demonstrations = None
        if demonstrations is not None and demonstrations.numel() > 0:
            self.demonstrations = _buffer(demonstrations.numel(), seed + 1, device)
            self.demonstrations.extend(mark(self._stored(demonstrations.reshape(-1).clone()), demo=True))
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

    def _stored(self, transitions: TensorDictBase) -> TensorDictBase:
        return without_next_observation(transitions) if self.terminal else transitions

    def extend(self, transitions: TensorDictBase) -> None:
        self.exploration.extend(self._stored(transitions.reshape(-1)))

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
            parts.append(mark(self.exploration.sample(batch_size - n_demo), demo=False))
        sample = parts[0] if len(parts) == 1 else torch.cat(parts, 0)
        return with_next_observation(sample) if self.terminal else sample

    def anneal(self) -> None:
        self.updates += 1

    def state_dict(self) -> dict:
        """Plain tensors and numbers only (loadable with ``torch.load(weights_only=True)``). Of the exploration
        buffer only the filled part is kept (its storage is allocated for the whole capacity), and a column whose
        rows repeat (day-ahead observations: a training day is drawn many times) is kept as its distinct rows and
        an index (:func:`deduplicated`)."""
        out = {"exploration": _filled_part(self.exploration.state_dict()), "updates": self.updates}
        if self.demonstrations is not None:
            out["demo_rng"] = self.demonstrations.state_dict()["_rng"]
        return out

    def load_state_dict(self, state: dict) -> None:
        storage = self.exploration.storage
        self.exploration.load_state_dict(_whole_storage(state["exploration"], storage.max_size, storage.device))
        self.updates = int(state["updates"])
        if self.demonstrations is not None:
            demo_state = self.demonstrations.state_dict()
            demo_state["_rng"] = state["demo_rng"]
            self.demonstrations.load_state_dict(demo_state)


DEDUPLICATE_BELOW = 0.75
"""A column is stored as distinct rows + index when that takes at most this share of its size."""


def deduplicated(column: torch.Tensor) -> torch.Tensor | dict[str, torch.Tensor]:
    """``column`` ``[N, ...]`` as ``{"rows": distinct rows, "index": [N]}`` where rows repeat enough, else itself.

    Exact: ``rows[index]`` is bitwise ``column`` (rows are compared by their bytes, so -0.0 and NaNs survive).
    """
    n = column.shape[0]
    if n < 2 or column[0].numel() == 0:
        return column
    as_bytes = column.reshape(n, -1).contiguous().view(torch.uint8)
    rows, index = torch.unique(as_bytes, dim=0, return_inverse=True)
    if rows.shape[0] * column[0].numel() * column.element_size() + n * 8 > DEDUPLICATE_BELOW * column.nbytes:
        return column
    return {"rows": rows.view(column.dtype).reshape(-1, *column.shape[1:]), "index": index}


def restored(column: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
    """Inverse of :func:`deduplicated`."""
    return column["rows"][column["index"]] if isinstance(column, dict) else column


def _filled_part(state: dict) -> dict:
    """A replay buffer's state with its storage cut to the filled entries, repeated rows stored once."""
    storage = dict(state["_storage"])
    n = int(storage.get("_len", 0))
    if isinstance(storage.get("_storage"), dict):
        storage["_storage"] = _with_values(storage["_storage"], lambda v: deduplicated(v[:n].clone()))
    return {**state, "_storage": storage}


def _whole_storage(state: dict, capacity: int, device) -> dict:
    """Inverse of :func:`_filled_part`: the filled entries padded back to the storage's capacity, on its device."""
    storage = dict(state["_storage"])
    if isinstance(storage.get("_storage"), dict):

        def padded(value):
            value = restored(value)
            whole = torch.zeros((capacity, *value.shape[1:]), dtype=value.dtype, device=device)
            whole[: value.shape[0]] = value
            return whole

        storage["_storage"] = _with_values(storage["_storage"], padded)
    return {**state, "_storage": storage}


def _with_values(state: dict, change) -> dict:
    """A copy of a TensorDict state dict with ``change`` applied to each tensor (its metadata kept)."""
    out = copy.copy(state)
    for key, value in state.items():
        if isinstance(value, torch.Tensor) or (isinstance(value, dict) and "rows" in value):
            out[key] = change(value)
    return out
