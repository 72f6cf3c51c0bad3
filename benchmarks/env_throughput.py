"""Throughput of the batched environment, and its speed against the scalar reference on the same work.

Home-steps per second over a grid of (B days, n homes) in both modes (float32, this machine's CPU threads);
the scalar reference simulates a sample of the same days with the same actions. Prints a table and writes JSON.

    python benchmarks/env_throughput.py            # full grid (a few minutes)
    python benchmarks/env_throughput.py --quick    # seconds (CI)
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from local_flex.envs.flex_env import FlexEnv
from local_flex.reference import day_from_scenario, simulate_day
from local_flex.scenario.generator import generate_scenario
from local_flex.scenario.params import SystemParams

FULL_GRID = [(100, 10), (1000, 30), (300, 100), (3000, 30), (1000, 100), (3000, 100), (1000, 1000)]
QUICK_GRID = [(20, 5), (100, 30)]


def random_plan(n_days: int, n_homes: int, n_steps: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    plan = torch.rand(n_days, n_homes, n_steps, 3, generator=g)
    plan[..., 0] = 2.0 * plan[..., 0] - 1.0
    return plan


def time_hourly(env: FlexEnv, plan: torch.Tensor, repeats: int) -> float:
    """Median seconds for one day (reset + T steps) of every slot."""
    times = []
    steps = [plan[:, :, t].contiguous() for t in range(env.n_steps)]
    for _ in range(repeats + 1):  # the first run warms up
        start = time.perf_counter()
        td = env.reset()
        for action in steps:
            td.set(("agents", "action"), action)
            td = step_mdp(env.step(td))
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])


def time_day_ahead(env: FlexEnv, plan: torch.Tensor, repeats: int) -> float:
    times = []
    for _ in range(repeats + 1):
        start = time.perf_counter()
        td = env.reset()
        td.set(("agents", "action"), plan)
        env.step(td)
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])


def time_reference(params: SystemParams, scenario, plan: torch.Tensor, days: int) -> float:
    """Seconds per day of the scalar reference (all homes), median over ``days`` days."""
    times = []
    for d in range(days):
        day = day_from_scenario(scenario, d)
        actions = plan[d].permute(1, 0, 2).tolist()  # [T][n][3]
        start = time.perf_counter()
        simulate_day(params, day, actions)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="tiny grid, one repeat (seconds)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference-days", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "env_throughput.json")
    args = parser.parse_args()
    grid = QUICK_GRID if args.quick else FULL_GRID
    repeats = 1 if args.quick else args.repeats
    rows = []
    header = f"{'B':>6} {'n':>6} {'B*n':>8} {'mode':>10} {'log':>4} {'Mhs/s':>8} {'ref khs/s':>10} {'ratio':>8}"
    print(header)
    print("-" * len(header))
    for n_days, n_homes in grid:
        params = SystemParams(n_homes=n_homes)
        scenario = generate_scenario(params, n_days, seed=0)
        plan = random_plan(n_days, n_homes, params.n_steps, seed=1)
        ref_days = min(args.reference_days, n_days) if n_homes <= 100 else 1
        ref_seconds = time_reference(params, scenario, plan, ref_days)
        ref_rate = n_homes * params.n_steps / ref_seconds
        for mode in ("hourly", "day_ahead"):
            for log_info in (True, False):
                env = FlexEnv(scenario, params, mode=mode, log_info=log_info)
                timer = time_hourly if mode == "hourly" else time_day_ahead
                seconds = timer(env, plan, repeats)
                rate = n_days * n_homes * params.n_steps / seconds
                row = {
                    "days": n_days,
                    "homes": n_homes,
                    "home_slots": n_days * n_homes,
                    "mode": mode,
                    "log_info": log_info,
                    "seconds_per_day": seconds,
                    "home_steps_per_s": rate,
                    "reference_home_steps_per_s": ref_rate,
                    "speedup_vs_reference": rate / ref_rate,
                }
                rows.append(row)
                print(
                    f"{n_days:6d} {n_homes:6d} {n_days * n_homes:8d} {mode:>10} {'on' if log_info else 'off':>4} "
                    f"{rate / 1e6:8.2f} {ref_rate / 1e3:10.1f} {rate / ref_rate:8.0f}"
                )
    result = {
        "benchmark": "env_throughput",
        "quick": args.quick,
        "dtype": "float32",
        "torch_threads": torch.get_num_threads(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
            "torch": torch.__version__,
        },
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
