"""Checkpoint size and time at 10 and 1000 homes, and resume stays bit-exact.

A checkpoint holds the learner (networks and Adam moments; day-ahead mode keeps no target networks), the filled
part of the replay (day-ahead: without the next observations) and the generator states, shuffled and
zlib-compressed. Its size grows with the replay until the replay is full (``replay.capacity`` days, at most
``replay.capacity_home_days`` home-days), so each run here trains until its replay is full (one update per
iteration; the size does not depend on the number of updates) and stops before the final evaluation: the default
run's 60 iterations, and (where that leaves it part-filled) until the replay is full. Then a
second run is killed half-way and resumed, and its final checkpoint must equal the uninterrupted one's learner.

Targets (issue 13): <= 10 MB at 10 homes and <= 200 MB at 1000 homes.

    python benchmarks/checkpoints.py            # 10 and 1000 homes (a few minutes on 2 cores)
    python benchmarks/checkpoints.py --quick    # seconds (CI)
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import torch

from local_flex.io import atomic_write_json
from local_flex.training.checkpoint import checkpoints, load_checkpoint
from local_flex.training.runs import run_trainer

TARGET_MB = {10: 10.0, 1000: 200.0}
QUICK = ["preset=quick"]


def overrides(n_homes: int, quick: bool, full: bool) -> list[str]:
    """Default settings, one update per iteration, and the default run's 60 iterations or (``full``) as many as
    the replay needs to fill."""
    capacity_days = min(4096, 200_000 // n_homes)
    iterations = 4 if quick else (math.ceil(capacity_days / 16) + 1 if full else 60)
    return [
        *(QUICK if quick else []),
        f"n_homes={n_homes}",
        "train.updates_per_iteration=1",
        f"train.iterations={iterations}",
        f"train.checkpoint_every={iterations}",
        f"train.stop_after_iterations={iterations}",
        "replay.demo_days=0",
        "data.train_days=64" if not quick else "data.train_days=16",
    ]


def same_state(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same_state(x, y) for x, y in zip(a, b))
    return a == b


def measure(n_homes: int, quick: bool, full: bool, workdir: Path) -> dict:
    settings = [*overrides(n_homes, quick, full), f"cache_dir={workdir / 'cache'}"]
    start = time.perf_counter()
    name = f"{n_homes}_{'full' if full else 'default'}"
    run_trainer("facmac", settings, workdir / f"whole_{name}")
    seconds = time.perf_counter() - start
    (path,) = checkpoints(workdir / f"whole_{name}" / "checkpoints")
    size_mb = path.stat().st_size / 1e6
    state = load_checkpoint(path)
    iterations = state["iteration"]
    # Killed half-way (an early stop) and resumed: the same final learner, replay and generators.
    half = max(1, iterations // 2)
    killed = workdir / f"killed_{name}"
    run_trainer(
        "facmac",
        [*settings, f"train.checkpoint_every={half}", f"train.stop_after_iterations={half}"],
        killed,
    )
    run_trainer("facmac", [f"resume={killed}", f"train.stop_after_iterations={iterations}"], None)
    (resumed_path,) = checkpoints(killed / "checkpoints")
    resumed = load_checkpoint(resumed_path)
    exact = all(same_state(state[k], resumed[k]) for k in ("learner", "replay", "noise_rng", "env_sampler"))
    filled = int(state["replay"]["exploration"]["_storage"]["_len"])
    return {
        "n_homes": n_homes,
        "replay": "full" if full else "default run",
        "iterations": iterations,
        "replay_days_filled": filled,
        "checkpoint_mb": size_mb,
        "target_mb": TARGET_MB.get(n_homes),
        "meets_target": None if n_homes not in TARGET_MB else size_mb <= TARGET_MB[n_homes],
        "resume_bit_exact": exact,
        "run_s": seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="tiny runs (seconds), for CI")
    parser.add_argument("--homes", type=int, nargs="+", default=[10, 1000])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "checkpoints.json")
    args = parser.parse_args()
    cases = [(3, False)] if args.quick else [(n, full) for n in args.homes for full in (False, True)]
    rows = []
    print(
        f"{'homes':>6s} {'replay':>12s} {'iters':>6s} {'days':>6s} {'checkpoint MB':>13s} {'target':>7s} {'exact':>6s}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n, full in cases:
            if full and min(4096, 200_000 // n) <= 60 * 16:
                continue  # the default run already fills the replay
            row = measure(n, args.quick, full, Path(tmp))
            rows.append(row)
            target = "-" if row["target_mb"] is None else f"{row['target_mb']:.0f}"
            print(
                f"{n:6d} {row['replay']:>12s} {row['iterations']:6d} {row['replay_days_filled']:6d} "
                f"{row['checkpoint_mb']:13.2f} {target:>7s} {str(row['resume_bit_exact']):>6s}",
                flush=True,
            )
    atomic_write_json(args.out, {"rows": rows, "threads": torch.get_num_threads()})
    print(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
