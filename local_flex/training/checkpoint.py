"""Checkpoints: written atomically, self-verifying, compressed where it pays, loaded without pickle.

A checkpoint is one file ``iteration_<k>.pt`` holding a nested dict of tensors and plain numbers (module and
optimiser state dicts, the filled part of the replay, generator states, counters), serialised with ``torch.save``.
The file starts with a header line (format, sha256 and compression of the payload), so a truncated or damaged
file is recognised before it is loaded (without pickle: ``torch.load(weights_only=True)``). It is written to a
temporary file in the same folder and moved into place with ``os.replace``: a run killed mid-write leaves the
previous checkpoint intact, and a stray temporary file that :func:`clean_temporary_files` removes.

:func:`latest_checkpoint` is the newest *intact* checkpoint of a run: damaged or partial files are skipped with a
warning naming them.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import re
import zlib
from pathlib import Path

import numpy as np
import torch

from local_flex.io import atomic_write_bytes

log = logging.getLogger(__name__)

MAGIC = b"local_flex checkpoint v2"
NAME = re.compile(r"^iteration_(\d+)\.pt$")
COMPRESS_BELOW = 0.9
"""The payload is stored compressed when that makes it at most this share of its raw size."""
ZLIB_LEVEL = 6
SHUFFLE = 4
"""Bytes are regrouped by their position in 4-byte words before compression (as Blosc's shuffle does): the
exponent bytes of float32 weights and observations then sit together and compress far better."""


class CheckpointError(ValueError):
    """A checkpoint cannot be used: missing, damaged, or from another run; the message names the file."""


def checkpoint_name(iteration: int) -> str:
    return f"iteration_{iteration:06d}.pt"


def _shuffle(raw: bytes) -> bytes:
    padded = np.frombuffer(raw + b"\0" * (-len(raw) % SHUFFLE), dtype=np.uint8)
    return padded.reshape(-1, SHUFFLE).T.tobytes()


def _unshuffle(data: bytes, size: int) -> bytes:
    return np.frombuffer(data, dtype=np.uint8).reshape(SHUFFLE, -1).T.tobytes()[:size]


def encode(state: dict) -> bytes:
    """The file's bytes of ``state``: a header line, then the (possibly compressed) ``torch.save`` payload."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    raw = buffer.getvalue()
    packed = zlib.compress(_shuffle(raw), ZLIB_LEVEL)
    compression, payload = ("zlib-shuffle", packed) if len(packed) <= COMPRESS_BELOW * len(raw) else ("none", raw)
    header = b"%s %s %s %d\n" % (MAGIC, compression.encode(), hashlib.sha256(payload).hexdigest().encode(), len(raw))
    return header + payload


def decode(data: bytes, name: str) -> dict:
    """The state of a checkpoint file's bytes; :class:`CheckpointError` naming ``name`` if they are damaged."""
    head, _, payload = data.partition(b"\n")
    parts = head.split(b" ")
    if not head.startswith(MAGIC) or len(parts) != len(MAGIC.split(b" ")) + 3:
        raise CheckpointError(f"checkpoint {name}: not a local_flex checkpoint (or from an older format)")
    compression, digest, raw_size = parts[-3].decode(), parts[-2].decode(), int(parts[-1])
    if hashlib.sha256(payload).hexdigest() != digest:
        raise CheckpointError(f"checkpoint {name}: damaged or incomplete (its checksum does not match)")
    if compression not in ("none", "zlib-shuffle"):
        raise CheckpointError(f"checkpoint {name}: unknown compression {compression!r}")
    raw = _unshuffle(zlib.decompress(payload), raw_size) if compression == "zlib-shuffle" else payload
    if len(raw) != raw_size:
        raise CheckpointError(f"checkpoint {name}: damaged (size {len(raw)}, expected {raw_size})")
    return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)


def save_checkpoint(folder: str | os.PathLike, iteration: int, state: dict, keep_last: int = 1) -> tuple[Path, int]:
    """Write ``state`` as ``folder/iteration_<k>.pt`` atomically and keep the newest ``max(keep_last, 1)``.

    Returns:
        ``(path, size in bytes)``.
    """
    data = encode(state)
    path = atomic_write_bytes(Path(folder) / checkpoint_name(iteration), data)
    prune(folder, max(keep_last, 1))
    return path, len(data)


def checkpoints(folder: str | os.PathLike) -> list[Path]:
    """The checkpoint files of ``folder``, newest (highest iteration) first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := NAME.match(p.name))]
    return [p for _, p in sorted(found, reverse=True)]


def prune(folder: str | os.PathLike, keep: int) -> None:
    """Remove all but the newest ``keep`` checkpoints (``keep = 0``: all of them)."""
    for old in checkpoints(folder)[keep:]:
        old.unlink(missing_ok=True)


def clean_temporary_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files an interrupted atomic write left in ``folder`` (and below); returns them."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    stray = [p for p in folder.rglob(".*.tmp") if p.is_file()]
    for path in stray:
        path.unlink(missing_ok=True)
    if stray:
        log.info("removed %d temporary file(s) of an interrupted write: %s", len(stray), [p.name for p in stray])
    return stray


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The state of one checkpoint file (:class:`CheckpointError` naming the file when it is missing or damaged)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path}: no such file") from None
    try:
        return decode(data, str(path))
    except CheckpointError:
        raise
    except Exception as err:  # unreadable payload: one line naming the file
        raise CheckpointError(f"checkpoint {path}: cannot be read ({err})") from None


def latest_checkpoint(folder: str | os.PathLike) -> tuple[Path, dict] | None:
    """The newest intact checkpoint of ``folder`` and its state, or ``None`` when there is none.

    Damaged or incomplete checkpoints are skipped with a warning naming them.
    """
    for path in checkpoints(folder):
        try:
            return path, load_checkpoint(path)
        except CheckpointError as err:
            log.warning("skipping %s", err)
    return None
