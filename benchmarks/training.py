"""Learning quality and training cost of FACMAC: savings on held-out days against the optimum, and wall-clock.

For 10, 30 and 100 homes with the default hyperparameters (conv actor, hysteresis, supervised loss), and the
ablation conv/linear x hysteresis on/off x supervised loss on/off at 10 homes. Every run trains from scratch with
``trainers.facmac.train`` (the same code as ``python -m trainers.facmac``); savings are against the paper's
(inflexible) baseline and the comfort-matched baseline. Prints a table and writes JSON.

    python benchmarks/training.py                 # everything (about an hour on 2 cores)
    python benchmarks/training.py --only scaling  # 10, 30, 100 homes
    python benchmarks/training.py --quick         # seconds (CI)
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch

from local_flex.io import atomic_write_json
from local_flex.training.runs import run_trainer, summary_row

TARGET_FRACTION = 0.8
TARGET_WALL_CLOCK_S = 15 * 60
# The ablation presets of configs/ablation/ (conv/linear x hysteresis on/off x supervised loss on/off).
ABLATION = ["conv_hyst_sup", "conv_hyst", "conv_sup", "conv", "linear_hyst_sup", "linear_hyst", "linear_sup", "linear"]
QUICK = ["preset=quick"]  # configs/preset/quick.yaml: a tiny problem (seconds), for CI


def run(overrides: list[str], workdir: Path, name: str) -> dict:
    start = time.perf_counter()
    results = run_trainer("facmac", [f"cache_dir={workdir / 'cache'}", *overrides], workdir / name)
    return {
        "name": name,
        "overrides": overrides,
        **summary_row(results),
        "history": results["history"],
        "total_wall_clock_s": time.perf_counter() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="tiny runs (seconds), for CI")
    parser.add_argument("--only", choices=["scaling", "ablation"], default=None)
    parser.add_argument("--homes", type=int, nargs="+", default=[10, 30, 100])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "training.json")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        jobs = []
        if args.quick:
            jobs = [("quick", "n3", ["n_homes=3", *QUICK], 0)]
        else:
            if args.only in (None, "scaling"):
                jobs += [("scaling", f"n{n}", [f"n_homes={n}"], seed) for n in args.homes for seed in args.seeds]
            if args.only in (None, "ablation"):
                jobs += [
                    ("ablation", name, ["n_homes=10", f"ablation={name}"], seed)
                    for name in ABLATION
                    for seed in args.seeds
                ]
        header = (
            f"{'group':9s} {'run':16s} {'seed':>4s} {'homes':>5s} {'saving':>8s} {'optimum':>8s} {'frac':>6s} "
            f"{'frac(cm)':>8s} {'train s':>8s}"
        )
        print(header)
        print("-" * len(header))
        for group, name, overrides, seed in jobs:
            row = run([*overrides, f"seed={seed}"], workdir, f"{group}_{name}_seed{seed}")
            row.update(group=group, seed=seed)
            rows.append(row)
            print(
                f"{group:9s} {name:16s} {seed:4d} {row['n_homes']:5d} {row['savings_gbp_per_home_month']:8.2f} "
                f"{row['optimum_savings_gbp_per_home_month']:8.2f} {row['fraction_of_optimum']:6.3f} "
                f"{row['fraction_of_optimum_vs_comfort_matched']:8.3f} {row['train_wall_clock_s']:8.0f}",
                flush=True,
            )
    summary = {}
    for row in rows:
        summary.setdefault(f"{row['group']}/{row['name']}", []).append(row)
    medians = {
        key: {
            "fraction_of_optimum_median": statistics.median(r["fraction_of_optimum"] for r in group),
            "savings_gbp_per_home_month_median": statistics.median(r["savings_gbp_per_home_month"] for r in group),
            "train_wall_clock_s_median": statistics.median(r["train_wall_clock_s"] for r in group),
            "meets_targets": all(r["fraction_of_optimum"] >= TARGET_FRACTION for r in group)
            and all(r["train_wall_clock_s"] <= TARGET_WALL_CLOCK_S for r in group),
        }
        for key, group in summary.items()
    }
    result = {
        "benchmark": "training",
        "quick": args.quick,
        "targets": {"fraction_of_optimum": TARGET_FRACTION, "train_wall_clock_s": TARGET_WALL_CLOCK_S},
        "machine": {"platform": platform.platform(), "threads": torch.get_num_threads(), "torch": torch.__version__},
        "summary": medians,
        "rows": rows,
    }
    atomic_write_json(args.out, result)
    print(json.dumps(medians, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
