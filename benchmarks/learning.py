"""Learning without the optimiser (issue 10): FACMAC, MADDPG and IDDPG with and without demonstrations.

Every run trains from scratch with ``trainers.facmac.train`` (the code of ``python -m trainers.facmac``) on
generator data: training days (seed ``s``), validation days (their own seed and calendar days: the learning
curve, the kept actor, the choice of hyperparameters) and held-out evaluation days (another seed and calendar
days, evaluated once after training). It reports per method, mode, fleet size and seed the fraction of the
optimum's savings on the validation and evaluation days, the savings and the training wall-clock (without
validation and evaluation), prints a table and writes JSON.

    python benchmarks/learning.py                                  # the recommended methods at 30 homes, seeds 0-2
    python benchmarks/learning.py --methods facmac --homes 10 30 100 --seeds 0 1 2
    python benchmarks/learning.py --methods facmac --set train.updates_per_iteration=32 --tag upd32  # a variant
    python benchmarks/learning.py --quick                          # seconds (CI)

``--set`` adds Hydra overrides to every method (an experiment of the sweep); ``--log`` appends each row as a JSON
line (the findings in docs/results/learning.md were collected so).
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

NO_DEMOS = ["algo.supervised_coef=0", "replay.demo_days=0"]
# The recommended configurations (configs/facmac.yaml holds the FACMAC defaults; see docs/training.md).
METHODS: dict[str, list[str]] = {
    "facmac": [*NO_DEMOS],
    "facmac_demo": [],
    "facmac_paper_obs": [*NO_DEMOS, "observation.forecast=[grid_cost]"],
    "maddpg": ["algo.loss=maddpg", *NO_DEMOS],
    "iddpg": ["algo.loss=iddpg", *NO_DEMOS],
    "facmac_hourly": ["mode=hourly", *NO_DEMOS],
    "facmac_hourly_demo": ["mode=hourly"],
}
DEFAULT_METHODS = ["facmac", "facmac_demo", "maddpg", "iddpg"]
TARGETS = {"facmac": 0.8, "facmac_hourly": 0.6, "facmac_hourly_demo": 0.9}
TARGET_TRAIN_S = 600.0
QUICK = ["preset=quick"]  # configs/preset/quick.yaml: a tiny problem (seconds), for CI


def run_one(method: str, overrides: list[str], workdir: Path, name: str) -> dict:
    start = time.perf_counter()
    results = run_trainer("facmac", [f"cache_dir={workdir / 'cache'}", *overrides], workdir / name)
    row = summary_row(results)
    validation = results.get("validation") or {}
    cfg = results["config"]
    return {
        "method": method,
        "mode": cfg["mode"],
        "overrides": overrides,
        **row,
        "val_fraction_of_optimum": validation.get("kept_fraction_of_optimum"),
        "val_final_fraction_of_optimum": validation.get("final_fraction_of_optimum"),
        "val_best_fraction_of_optimum": validation.get("best_fraction_of_optimum"),
        "kept_iteration": validation.get("kept_iteration"),
        "updates": results.get("updates"),
        "curve": [
            {k: e[k] for k in ("iteration", "updates", "train_s", "fraction_of_optimum")} for e in results["history"]
        ],
        "total_wall_clock_s": time.perf_counter() - start,
    }


def plot(path: Path, rows: list[dict], log: Path | None) -> Path:
    """Learning curves (validation days) of every row of ``log`` (of ``rows`` without one), labelled by method,
    tag, fleet size and seed."""
    from local_flex.evaluation.figures import learning_curves

    if log is not None:
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    curves = {
        f"{r['method']}{' ' + r['tag'] if r.get('tag') else ''}, n={r['n_homes']}, seed {r['seed']}": r["curve"]
        for r in rows
        if r["curve"]
    }
    return learning_curves(curves, path, title="FACMAC and comparators, validation days")


def _median(rows: list[dict], key: str) -> float | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(values) if values else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="tiny runs (seconds), for CI")
    parser.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS))
    parser.add_argument("--homes", type=int, nargs="+", default=[30])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--set", nargs="*", default=[], help="extra Hydra overrides for every run")
    parser.add_argument("--tag", default="", help="label of the --set variant in the table and JSON")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--log", type=Path, default=None, help="append every row to this JSON-lines file")
    parser.add_argument("--keep", type=Path, default=None, help="keep the run folders here (default: a temporary one)")
    parser.add_argument(
        "--figure",
        type=Path,
        default=None,
        help="PNG of the learning curves of every row of --log (of this run without --log)",
    )
    parser.add_argument("--plot-only", action="store_true", help="only draw --figure from --log (no training)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "learning.json")
    args = parser.parse_args()
    if args.plot_only:
        if args.figure is None or args.log is None:
            parser.error("--plot-only needs --figure and --log")
        print(f"wrote {plot(args.figure, [], args.log)}")
        return
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    methods = args.methods or (["facmac", "maddpg"] if args.quick else DEFAULT_METHODS)
    homes, seeds = ([3], [0]) if args.quick else (args.homes, args.seeds)
    rows = []
    header = (
        f"{'method':20s} {'tag':14s} {'homes':>5s} {'seed':>4s} {'val':>6s} {'eval':>6s} {'saving':>7s} "
        f"{'optimum':>7s} {'train s':>7s} {'updates':>7s}"
    )
    print(header)
    print("-" * len(header))
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp) if args.keep is None else args.keep
        for method in methods:
            for n in homes:
                for seed in seeds:
                    overrides = [
                        *METHODS[method],
                        f"n_homes={n}",
                        f"seed={seed}",
                        *(QUICK if args.quick else []),
                        *args.set,
                    ]
                    name = f"{method}{'_' + args.tag if args.tag else ''}_n{n}_seed{seed}"
                    row = run_one(method, overrides, workdir, name)
                    row.update(tag=args.tag, seed=seed, threads=torch.get_num_threads())
                    rows.append(row)
                    val = row["val_fraction_of_optimum"]
                    val = float("nan") if val is None else val
                    print(
                        f"{method:20s} {args.tag[:14]:14s} {n:5d} {seed:4d} {val:6.3f} "
                        f"{row['fraction_of_optimum']:6.3f} {row['savings_gbp_per_home_month']:7.2f} "
                        f"{row['optimum_savings_gbp_per_home_month']:7.2f} {row['train_wall_clock_s']:7.0f} "
                        f"{row['updates']:7d}",
                        flush=True,
                    )
                    if args.log is not None:
                        args.log.parent.mkdir(parents=True, exist_ok=True)
                        with args.log.open("a") as f:
                            f.write(
                                json.dumps({k: v for k, v in row.items() if k != "curve"} | {"curve": row["curve"]})
                                + "\n"
                            )
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(f"{row['method']}/n{row['n_homes']}", []).append(row)
    summary = {}
    for key, group in groups.items():
        method = group[0]["method"]
        entry = {
            "seeds": len(group),
            "val_fraction_of_optimum_median": _median(group, "val_fraction_of_optimum"),
            "fraction_of_optimum_median": _median(group, "fraction_of_optimum"),
            "savings_gbp_per_home_month_median": _median(group, "savings_gbp_per_home_month"),
            "train_wall_clock_s_median": _median(group, "train_wall_clock_s"),
        }
        if method in TARGETS:
            entry["target_fraction"] = TARGETS[method]
            entry["meets_target"] = entry["fraction_of_optimum_median"] >= TARGETS[method] and (
                entry["train_wall_clock_s_median"] <= TARGET_TRAIN_S
            )
        summary[key] = entry
    result = {
        "benchmark": "learning",
        "quick": args.quick,
        "tag": args.tag,
        "set": args.set,
        "machine": {"platform": platform.platform(), "threads": torch.get_num_threads(), "torch": torch.__version__},
        "summary": summary,
        "rows": rows,
    }
    atomic_write_json(args.out, result)
    if args.figure is not None:
        print(f"wrote {plot(args.figure, rows, args.log)}")
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
