"""Compile and solve time of the omniscient day problem against the number of homes, with the growth exponent.

For each n: the cvxpy model is built and compiled once (``compile``: canonicalisation into the solver's
matrices, cvxpy's DPP cache), then a few generated days are solved by updating the Parameters only. Per day it
records the wall time of the solve (parameter update + cvxpy's data step + the solver) and the solver's own time,
and reports the median. The growth exponent ``b`` of ``time ~ n^b`` is the least-squares slope on a log-log
scale (over n >= 10 and n >= 30, where fixed overheads no longer dominate; also over all n). ``--compare`` also times
Clarabel with its default settings (iterative refinement on, no data update between days), the configurations
tried while tuning (docs/optimisation.md, "Benchmark").

    python benchmarks/optimisation.py            # n in {1, 10, 30, 100, 300, 1000} (a few minutes)
    python benchmarks/optimisation.py --quick    # seconds (CI)
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import cvxpy as cp
import numpy as np

from local_flex.evaluation.results import growth_exponent as log_log_slope
from local_flex.io import atomic_write_json
from local_flex.optim.data import day_data, one_day, problem_structure
from local_flex.optim.problem import DayProblem
from local_flex.optim.solve import check_days
from local_flex.scenario.generator import generate_scenario
from local_flex.scenario.params import SystemParams

FULL_SIZES = (1, 10, 30, 100, 300, 1000)
QUICK_SIZES = (1, 10, 30)
TARGETS_S = {30: 0.2, 300: 2.0}
CONFIGS = {
    # name: (solver_opts, warm_start) for DayProblem; None = the package default
    "default": (None, None),
    "clarabel_defaults": ({}, False),
    "no_refinement_no_update": ({"iterative_refinement_enable": False}, False),
    "defaults_with_update": ({}, True),
    "faer_2_threads": ({"iterative_refinement_enable": False, "direct_solve_method": "faer", "max_threads": 2}, True),
}


def time_size(n_homes: int, n_days: int, config: str, seed: int) -> dict:
    params = SystemParams(n_homes=n_homes)
    scenario = generate_scenario(params, n_days, seed=seed)
    start = time.perf_counter()
    structure = problem_structure(params)
    data = day_data(check_days(scenario, params), structure)
    data_s = time.perf_counter() - start
    opts, warm = CONFIGS[config]
    start = time.perf_counter()
    problem = DayProblem(structure, solver_opts=opts, warm_start=warm)
    build_s = time.perf_counter() - start
    compile_s = problem.compile()
    walls, cpus, solver_times, update_times, data_times, iterations = [], [], [], [], [], []
    for d in range(n_days):
        day = one_day(data, d)
        start = time.perf_counter()
        problem.set_data(day)
        update_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        problem.problem.get_problem_data(problem.solver)  # cvxpy's per-solve step: parameters -> solver matrices
        data_times.append(time.perf_counter() - start)
        solution = problem.solve(day)
        walls.append(solution.solve_time_s)
        cpus.append(solution.solve_cpu_s)
        solver_times.append(solution.solver_time_s)
        iterations.append(int(problem.problem.solver_stats.num_iters or 0))
    return {
        "homes": n_homes,
        "config": config,
        "days": n_days,
        "variables": problem.variable_count,
        "constraints": problem.constraint_count,
        "day_data_s": data_s,
        "build_s": build_s,
        "compile_s": compile_s,
        "solve_s_median": statistics.median(walls),
        "solve_s_all": walls,
        "solve_cpu_s_median": statistics.median(cpus),
        "solver_reported_s_median": statistics.median(solver_times),
        "cvxpy_data_s_median": statistics.median(data_times),
        "parameter_update_s_median": statistics.median(update_times),
        "iterations": iterations,
        "status": problem.problem.status,
    }


def growth_exponent(rows: list[dict], key: str, min_homes: int) -> float | None:
    """Log-log slope over the sizes >= ``min_homes``; ``None`` with fewer than two sizes."""
    pts = [(r["homes"], r[key]) for r in rows if r["homes"] >= min_homes]
    if len(pts) < 2:
        return None
    return log_log_slope(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))


def _exp(b: float | None) -> str:
    return "n/a" if b is None else f"{b:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="n in {1, 10, 30}, 2 days (seconds)")
    parser.add_argument("--sizes", type=int, nargs="+", help="numbers of homes (default: the full grid)")
    parser.add_argument("--days", type=int, default=5, help="days solved per size (median reported)")
    parser.add_argument("--compare", action="store_true", help="also time the other solver configurations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "optimisation.json")
    args = parser.parse_args()
    sizes = tuple(args.sizes) if args.sizes else (QUICK_SIZES if args.quick else FULL_SIZES)
    n_days = 2 if args.quick else args.days
    configs = list(CONFIGS) if args.compare else ["default"]
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    rows = []
    header = (
        f"{'config':>24} {'n':>5} {'vars':>8} {'rows':>8} {'compile s':>10} {'solve s/day':>12} {'cpu s':>7} "
        f"{'cvxpy ms':>9} {'update ms':>10} {'iters':>6}"
    )
    print(header)
    print("-" * len(header))
    for config in configs:
        for n in sizes:
            row = time_size(n, n_days, config, args.seed)
            rows.append(row)
            print(
                f"{config:>24} {n:5d} {row['variables']:8d} {row['constraints']:8d} {row['compile_s']:10.3f} "
                f"{row['solve_s_median']:12.3f} {row['solve_cpu_s_median']:7.3f} "
                f"{1e3 * row['cvxpy_data_s_median']:9.1f} {1e3 * row['parameter_update_s_median']:10.2f} "
                f"{statistics.median(row['iterations']):6.0f}"
            )
    summary = {}
    for config in configs:
        sub = [r for r in rows if r["config"] == config]
        summary[config] = {
            "growth_exponent_solve_n_ge_10": growth_exponent(sub, "solve_s_median", 10),
            "growth_exponent_solve_n_ge_30": growth_exponent(sub, "solve_s_median", 30),
            "growth_exponent_solve_all_n": growth_exponent(sub, "solve_s_median", 1),
            "growth_exponent_solve_cpu_n_ge_10": growth_exponent(sub, "solve_cpu_s_median", 10),
            "growth_exponent_compile_n_ge_10": growth_exponent(sub, "compile_s", 10),
            "targets": {
                str(n): {"target_s": t, "solve_s": r["solve_s_median"], "met": r["solve_s_median"] <= t}
                for n, t in TARGETS_S.items()
                for r in sub
                if r["homes"] == n
            },
        }
        s = summary[config]
        print(
            f"{config}: solve time ~ n^{_exp(s['growth_exponent_solve_n_ge_10'])} (n >= 10), "
            f"n^{_exp(s['growth_exponent_solve_n_ge_30'])} (n >= 30), "
            f"n^{_exp(s['growth_exponent_solve_all_n'])} (all n); compile ~ "
            f"n^{_exp(s['growth_exponent_compile_n_ge_10'])}; targets: "
            + ", ".join(
                f"n={n}: {v['solve_s']:.3f} s <= {v['target_s']} s {'ok' if v['met'] else 'MISSED'}"
                for n, v in s["targets"].items()
            )
        )
    result = {
        "benchmark": "optimisation",
        "quick": args.quick,
        "days_per_size": n_days,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg() if hasattr(os, "getloadavg") else None,
            "python": platform.python_version(),
            "cvxpy": cp.__version__,
            "solvers": cp.installed_solvers(),
        },
        "summary": summary,
        "rows": rows,
    }
    path = atomic_write_json(args.out, result)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
