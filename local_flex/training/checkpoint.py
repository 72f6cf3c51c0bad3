"""Checkpoints written atomically and loaded without pickle (``torch.load(weights_only=True)``).

A checkpoint is one file holding a nested dict of tensors and plain numbers (module and optimiser state dicts,
replay buffer contents, generator states, counters). It is written to a temporary file in the same folder and
moved into place with ``os.replace``, so a run killed mid-write leaves the previous checkpoint intact; the name
of the newest is then written (atomically too) to ``latest``.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from local_flex.io import atomic_torch_save, atomic_write_bytes

LATEST = "latest"


def save_checkpoint(folder: str | os.PathLike, name: str, state: dict, keep: int = 2) -> Path:
    """Write ``state`` as ``folder/name.pt`` atomically, point ``folder/latest`` at it, keep the newest ``keep``."""
    folder = Path(folder)
    path = atomic_torch_save(folder / f"{name}.pt", state)
    atomic_write_bytes(folder / LATEST, f"{path.name}\n".encode())
    checkpoints = sorted(folder.glob("*.pt"), key=lambda p: p.stat().st_mtime)
    for old in checkpoints[:-keep]:
        if old != path:
            old.unlink(missing_ok=True)
    return path


def latest_checkpoint(folder: str | os.PathLike) -> Path | None:
    """The newest checkpoint of ``folder`` (a run folder or a checkpoint file), or ``None``."""
    folder = Path(folder)
    if folder.is_file():
        return folder
    pointer = folder / LATEST
    if not pointer.exists():
        return None
    path = folder / pointer.read_text().strip()
    return path if path.exists() else None


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict:
    """Load a checkpoint without unpickling arbitrary objects."""
    return torch.load(path, map_location=map_location, weights_only=True)
