"""A year of real data: every day evaluable and trainable, and a policy trained on the year's own training days,
judged on held-out days in every month (issue 9).

The GB 2021 data (real prices, carbon intensity and temperature; generated homes, heating on) from
``../shared/data/gb-2021`` or ``$LOCAL_FLEX_GB2021_DIR``; skipped with a message when it is absent.

1. ``python -m trainers.evaluate data=gb2021 data.eval_days=all``: the baselines and the optimum on all 365 days
   (no crash, no infeasible day; comfort violation reported).
2. ``python -m trainers.facmac data=gb2021 data.train_days=null data.selection=stratified`` with ``perfect``
   information: trained on the year's training days, evaluated on seeded held-out days spread over every month
   (4 a month), validation days apart. Target: >= 85 % of the perfect-information optimum's savings in every month;
   the month-by-month table is printed and written.

    python benchmarks/real_data.py                # (tens of minutes on 2 cores)
    python benchmarks/real_data.py --quick        # seconds (CI): a few days
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from local_flex.io import atomic_write_json
from local_flex.scenario.gb2021 import default_gb2021_dir
from local_flex.training.runs import run_trainer

TARGET_FRACTION = 0.85


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a few days (seconds), for CI")
    parser.add_argument("--homes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", nargs="*", default=[], help="extra overrides of the training run")
    parser.add_argument("--runs-dir", type=Path, default=None, help="keep the run folders here")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "real_data.json")
    args = parser.parse_args()
    if default_gb2021_dir() is None:
        print("GB 2021 data not found (../shared/data/gb-2021 or $LOCAL_FLEX_GB2021_DIR): skipped")
        atomic_write_json(args.out, {"skipped": "no GB 2021 data"})
        return
    homes = 3 if args.quick else args.homes
    with tempfile.TemporaryDirectory() as scratch:
        runs_dir = args.runs_dir or Path(scratch)
        start = time.perf_counter()
        year = ["data=gb2021", f"n_homes={homes}", f"seed={args.seed}"]
        every_day = run_trainer(
            "evaluate",
            [*year, "data.eval_days=all" if not args.quick else "data.eval_days=6", "forecast.kind=perfect"],
            runs_dir / "every_day",
        )
        evaluated_s = time.perf_counter() - start
        report = every_day["report"]
        print(
            f"every day: {report['n_days']} days evaluated in {evaluated_s:.0f} s; comfort violation "
            f"{report['comfort_violation_kh_per_home_month']} K h/home/month"
        )
        training = [
            *year,
            "data.train_days=null" if not args.quick else "data.train_days=24",
            "data.selection=stratified",
            "data.eval_days=48" if not args.quick else "data.eval_days=12",
            "data.val_days=24" if not args.quick else "data.val_days=4",
            "forecast.kind=perfect",
            f"cache_dir={runs_dir / 'cache'}",
            *(["preset=quick", f"n_homes={homes}"] if args.quick else []),
            *args.set,
        ]
        start = time.perf_counter()
        trained = run_trainer("facmac", training, runs_dir / "trained")
        trained_s = time.perf_counter() - start
    months = trained["report"].get("by_month", [])
    print(f"{'month':>8s} {'days':>4s} {'savings':>8s} {'optimum':>8s} {'fraction':>8s} {'comfort K h':>11s}")
    for row in months:
        print(
            f"{row['month']:>8s} {row['days']:4d} {row['savings_per_home_month']:8.2f} "
            f"{row['optimum_savings_per_home_month']:8.2f} {row['fraction_of_optimum']:8.3f} "
            f"{row['comfort_violation_kh_per_home_month']:11.2f}"
        )
    worst = min((row["fraction_of_optimum"] for row in months), default=float("nan"))
    total = trained["report"]["fraction_of_optimum"]
    print(f"all held-out days: {total:.3f} of the optimum; worst month {worst:.3f} (target >= {TARGET_FRACTION})")
    atomic_write_json(
        args.out,
        {
            "every_day": {
                "days": report["n_days"],
                "comfort_violation_kh_per_home_month": report["comfort_violation_kh_per_home_month"],
                "fraction_of_optimum_comfort_matched": report["fraction_of_optimum"],
                "seconds": evaluated_s,
            },
            "trained": {
                "method": trained["method"],
                "information": trained["information"],
                "fraction_of_optimum": total,
                "worst_month": worst,
                "meets_target": bool(worst >= TARGET_FRACTION),
                "by_month": months,
                "train_wall_clock_s": trained["train_wall_clock_s"],
                "run_s": trained_s,
                "dropped_days": trained["dropped_days"],
            },
            "threads": torch.get_num_threads(),
        },
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
