"""Checkpoint files: exact round trip, damage recognised and named, the newest intact one found, temporary files of
interrupted writes cleaned, files created with the user's umask."""

import logging
import os
import stat

import pytest
import torch

from local_flex.io import atomic_write_bytes
from local_flex.training.checkpoint import (
    CheckpointError,
    checkpoints,
    clean_temporary_files,
    decode,
    encode,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)


def state(seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {
        "weights": torch.randn(300, 40, generator=g),
        "counts": torch.arange(50, dtype=torch.int64),
        "flags": torch.rand(77, generator=g) > 0.5,
        "nested": {"rng": torch.Generator().manual_seed(seed).get_state(), "history": [{"iteration": 3, "x": 0.5}]},
        "iteration": seed,
    }


def assert_equal(a, b):
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            assert_equal(a[key], b[key])
    elif isinstance(a, list):
        assert len(a) == len(b) and all(assert_equal(x, y) is None for x, y in zip(a, b))
    else:
        assert a == b


def test_round_trip_is_exact_and_compressed_where_it_pays():
    original = state(3)
    data = encode(original)
    assert data.startswith(b"local_flex checkpoint v2 zlib-shuffle ")
    assert_equal(decode(data, "x"), original)
    noise = {"w": torch.randint(0, 256, (200_000,), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))}
    assert encode(noise).split(b" ")[3] == b"none"  # random bytes do not compress: stored raw
    assert_equal(decode(encode(noise), "y"), noise)


@pytest.mark.parametrize("damage", ["truncate", "flip", "header", "empty"])
def test_damage_is_recognised_and_names_the_file(tmp_path, damage):
    path, _ = save_checkpoint(tmp_path, 4, state(4))
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        data[-100] ^= 0xFF
    elif damage == "header":
        data[:10] = b"garbage!!!"
    else:
        data = bytearray()
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=str(path)) as info:
        load_checkpoint(path)
    assert "\n" not in str(info.value)


def test_the_newest_intact_checkpoint_is_found_past_damaged_ones(tmp_path, caplog):
    for iteration in (2, 4, 6):
        save_checkpoint(tmp_path, iteration, state(iteration), keep_last=3)
    newest = tmp_path / "iteration_000006.pt"
    newest.write_bytes(newest.read_bytes()[:1000])
    with caplog.at_level(logging.WARNING):
        path, found = latest_checkpoint(tmp_path)
    assert path.name == "iteration_000004.pt" and found["iteration"] == 4
    assert "iteration_000006.pt" in caplog.text
    assert latest_checkpoint(tmp_path / "none") is None


def test_keep_last_prunes_older_checkpoints(tmp_path):
    for iteration in range(1, 6):
        _, size = save_checkpoint(tmp_path, iteration, state(iteration), keep_last=2)
        assert size == (tmp_path / f"iteration_{iteration:06d}.pt").stat().st_size
    assert [p.name for p in checkpoints(tmp_path)] == ["iteration_000005.pt", "iteration_000004.pt"]
    save_checkpoint(tmp_path, 6, state(6), keep_last=0)  # while a run goes on, the newest is always kept
    assert [p.name for p in checkpoints(tmp_path)] == ["iteration_000006.pt"]


def test_temporary_files_of_interrupted_writes_are_removed(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    stray = [tmp_path / ".results.json.abc.tmp", tmp_path / "checkpoints" / ".iteration_000003.pt.x1.tmp"]
    for path in stray:
        path.write_bytes(b"half")
    keep = tmp_path / "metrics.csv"
    keep.write_text("step,name,value\n")
    assert sorted(clean_temporary_files(tmp_path)) == sorted(stray)
    assert not any(p.exists() for p in stray) and keep.exists()


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_files_get_the_permissions_the_umask_gives(tmp_path, umask, monkeypatch):
    import local_flex.io

    monkeypatch.setattr(local_flex.io, "UMASK", umask)
    path = atomic_write_bytes(tmp_path / "results.json", b"{}")
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask


def test_the_umask_is_the_process_one():
    import local_flex.io

    current = os.umask(0)
    os.umask(current)
    assert local_flex.io.UMASK == current
