"""The LV network models: torch throughput, voltage error against AC power flow, and the cvxpy day-solve time.

(a) Throughput of ``NetworkModel.lindistflow`` and ``.fixed_point`` in home-steps per second over a grid of
    (feeder, homes, batch) with B x n >= 30,000 (median of repeats; this machine's CPU, ``--threads`` torch threads).
(b) Voltage error at the homes of LinDistFlow and the 3-pass fixed point against AC power flow (power-grid-model,
    else pandapower) on two load sets: the inflexible baseline fleet on generated days (the env's default homes:
    base load, heat pump, EV charging, PV) and docs/network.md's stress set, uniform -5..+12 kW a home.
(c) Solve time per day of a day LP with the network (homes with a base load and a flexible energy of 5-25 kWh at up
    to 7 kW, a price per half hour, LinDistFlow on the reduced tree with the default penalties), compiled once and
    re-solved with new Parameter values, at 30/55/100 homes on the IEEE feeder, with the growth exponent ``b`` of
    ``time ~ n^b``, and the gap between its voltages and AC at its solution.

    python benchmarks/network.py            # full (a couple of minutes)
    python benchmarks/network.py --quick    # seconds (CI)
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
import torch

from local_flex.io import atomic_write_json
from local_flex.network import NetworkModel, NetworkParams, ac_power_flow, load_feeder, place_homes
from local_flex.network.cvx import lindistflow_cvx

FEEDER = "ieee_eu_lv"
THROUGHPUT_FULL = [
    ("ieee_eu_lv", 55, 600),
    ("ieee_eu_lv", 55, 6000),
    ("ieee_eu_lv", 100, 300),
    ("ieee_eu_lv", 100, 3000),
    ("kerber_vorstadt", 146, 210),
    ("kerber_vorstadt", 146, 2100),
]
THROUGHPUT_QUICK = [("ieee_eu_lv", 55, 600)]
METHODS = [("lindistflow", torch.float32), ("lindistflow", torch.float64), ("fixed_point", torch.float32)]
TARGET_HOME_STEPS_PER_S = 2e6
TARGET_V_ERROR_PU = 0.005
TARGET_SOLVE_S = {100: 1.0}


def time_throughput(feeder_name: str, n: int, batch: int, method: str, dtype: torch.dtype, repeats: int) -> dict:
    feeder = load_feeder(feeder_name)
    model = NetworkModel(feeder, place_homes(feeder, n, seed=0))
    p = torch.empty(batch, n, dtype=dtype).uniform_(-5.0, 12.0, generator=torch.Generator().manual_seed(0))
    run = getattr(model, method)
    run(p)  # warm-up: builds the (device, dtype) cache
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run(p)
        times.append(time.perf_counter() - start)
    seconds = statistics.median(times)
    return {"feeder": feeder_name, "homes": n, "batch": batch, "home_steps": batch * n, "method": method,
            "dtype": str(dtype).removeprefix("torch."), "seconds_per_call": seconds,
            "home_steps_per_s": batch * n / seconds}  # fmt: skip


def fleet_loads(n_homes: int, n_days: int, seed: int) -> np.ndarray:
    """Net import [kW] of the inflexible baseline on generated days, ``[days * T, n]`` (the env's default homes)."""
    from local_flex.evaluation import BaselinePolicy
    from local_flex.evaluation.rollout import run_policy
    from local_flex.scenario import SystemParams, generate_scenario

    params = SystemParams(n_homes=n_homes)
    days = generate_scenario(params, n_days=n_days, seed=seed)
    out = run_policy(days, params, BaselinePolicy(params, "inflexible"), trajectory=True, dtype=torch.float64)
    p_kw = out["trajectory", "homes", "p_net_kwh"].numpy() / params.dt_h  # [days, n, T]
    return p_kw.transpose(0, 2, 1).reshape(-1, n_homes)


def accuracy(feeder_name: str, n: int, loads: str, p_kw: np.ndarray) -> dict:
    feeder = load_feeder(feeder_name)
    placement = place_homes(feeder, n, seed=0)
    model = NetworkModel(feeder, placement)
    start = time.perf_counter()
    ac = ac_power_flow(feeder, placement, p_kw)
    ac_s = time.perf_counter() - start
    row = {"feeder": feeder_name, "homes": n, "loads": loads, "steps": len(p_kw), "ac_backend": ac.backend,
           "ac_seconds_per_step": ac_s / len(p_kw), "ac_v_min_pu": float(ac.v_pu.min()),
           "ac_v_min_pu_median_step": float(np.median(ac.v_pu.min(1))),
           "p_total_kw_max": float(p_kw.sum(1).max()), "p_home_kw_max": float(p_kw.max()),
           "p_home_kw_min": float(p_kw.min())}  # fmt: skip
    p = torch.from_numpy(p_kw)
    for name, flow in (("lindistflow", model.lindistflow(p)), ("fixed_point", model.fixed_point(p))):
        error = flow.v_pu.numpy() - ac.v_pu
        row[f"{name}_v_error_max_pu"] = float(np.abs(error).max())
        row[f"{name}_v_error_mean_pu"] = float(np.abs(error).mean())
        row[f"{name}_v_error_signed_min_pu"] = float(error.min())
        loading = flow.transformer_loading_pu.numpy() - ac.transformer_loading_pu
        row[f"{name}_loading_error_max_points"] = float(100 * np.abs(loading).max())
    # LinDistFlow's error grows with the square of the drop: its worst error per band of the step's AC min V
    v_min = ac.v_pu.min(1)
    lin = np.abs(model.lindistflow(p).v_pu.numpy() - ac.v_pu).max(1)
    bands = {}
    for lo, hi in ((0.0, 0.88), (0.88, 0.92), (0.92, 0.95), (0.95, 2.0)):
        mask = (v_min >= lo) & (v_min < hi)
        if mask.any():
            bands[f"{lo:.2f}-{hi:.2f}"] = {
                "steps": int(mask.sum()),
                "lindistflow_v_error_max_pu": float(lin[mask].max()),
            }
    row["lindistflow_error_by_min_v"] = bands
    return row


def day_lp(model: NetworkModel, params: NetworkParams, n_steps: int, dt_h: float):
    n = model.n_homes
    base = cp.Parameter((n, n_steps), name="base_kwh")
    flex = cp.Parameter(n, nonneg=True, name="flex_kwh")
    price = cp.Parameter(n_steps, name="price_gbp_per_kwh")
    x = cp.Variable((n, n_steps), nonneg=True, name="flex_served_kwh")
    grid = cp.Variable(n_steps, name="grid_import_kwh")
    p_net = base + x
    net = lindistflow_cvx(model, p_net, dt_h, params)
    constraints = [cp.sum(x, axis=1) == flex, x <= 7.0 * dt_h, grid == cp.sum(p_net, axis=0), *net.constraints]
    problem = cp.Problem(cp.Minimize(price @ grid + net.penalty_gbp), constraints)
    return problem, (base, flex, price), p_net, net


def set_day(parameters, n: int, n_steps: int, dt_h: float, rng: np.random.Generator) -> None:
    base, flex, price = parameters
    hours = np.arange(n_steps) * dt_h
    evening = 0.5 + 1.0 * np.exp(-(((hours - 18.0) / 2.0) ** 2))  # kW
    base.value = evening[None, :] * rng.uniform(0.7, 1.3, (n, 1)) * dt_h
    flex.value = rng.uniform(5.0, 25.0, n)
    price.value = 0.15 + 0.1 * np.sin(2 * np.pi * hours / 24.0) + 0.05 * rng.random(n_steps)


def time_cvx(n: int, n_days: int, n_steps: int, dt_h: float, seed: int) -> dict:
    feeder = load_feeder(FEEDER)
    placement = place_homes(feeder, n, seed=0)
    model = NetworkModel(feeder, placement)
    start = time.perf_counter()
    problem, parameters, p_net, net = day_lp(model, NetworkParams(), n_steps, dt_h)
    build_s = time.perf_counter() - start
    rng = np.random.default_rng(seed)
    set_day(parameters, n, n_steps, dt_h, rng)
    start = time.perf_counter()
    problem.solve(solver=cp.CLARABEL)  # compiles (DPP cache) and solves the first day
    first_s = time.perf_counter() - start
    walls, solver_s, iterations, gaps, v_min = [], [], [], [], []
    for _ in range(n_days):
        set_day(parameters, n, n_steps, dt_h, rng)
        start = time.perf_counter()
        problem.solve(solver=cp.CLARABEL)
        walls.append(time.perf_counter() - start)
        solver_s.append(problem.solver_stats.solve_time)
        iterations.append(int(problem.solver_stats.num_iters or 0))
        ac = ac_power_flow(feeder, placement, p_net.value.T / dt_h)
        v_cvx = np.sqrt(net.v2_home_pu.value.T)
        gaps.append(float(np.abs(v_cvx - ac.v_pu).max()))
        v_min.append((float(v_cvx.min()), float(ac.v_pu.min())))
    data = problem.get_problem_data(cp.CLARABEL)[0]
    return {"feeder": FEEDER, "homes": n, "steps": n_steps, "branches": model.tree.n_branches,
            "variables": int(data["A"].shape[1]), "rows": int(data["A"].shape[0]), "build_s": build_s,
            "first_solve_with_compile_s": first_s, "solve_s_median": statistics.median(walls), "solve_s_all": walls,
            "solver_reported_s_median": statistics.median(solver_s), "iterations": iterations,
            "status": problem.status, "ac_v_gap_max_pu": max(gaps), "v_min_cvx_ac_pu": v_min}  # fmt: skip


def growth_exponent(rows: list[dict], key: str) -> float | None:
    """Least-squares slope of log(time) on log(n)."""
    if len(rows) < 2:
        return None
    n = np.log([r["homes"] for r in rows])
    return float(np.polyfit(n, np.log([r[key] for r in rows]), 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="one throughput case, few steps, small LPs (seconds)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the machine is shared)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--days", type=int, default=5, help="days solved per size in (c) (median reported)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "network.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None

    print("(a) throughput [M home-steps/s]")
    header = f"{'feeder':>16} {'n':>4} {'B':>6} {'B*n':>7} {'method':>12} {'dtype':>8} {'ms/call':>8} {'Mhs/s':>8}"
    print(header + "\n" + "-" * len(header))
    throughput = []
    for feeder_name, n, batch in THROUGHPUT_QUICK if args.quick else THROUGHPUT_FULL:
        for method, dtype in METHODS:
            row = time_throughput(feeder_name, n, batch, method, dtype, 3 if args.quick else args.repeats)
            throughput.append(row)
            print(f"{feeder_name:>16} {n:4d} {batch:6d} {batch * n:7d} {method:>12} {row['dtype']:>8} "
                  f"{1e3 * row['seconds_per_call']:8.3f} {row['home_steps_per_s'] / 1e6:8.1f}")  # fmt: skip
    lin_rates = [r["home_steps_per_s"] for r in throughput if r["method"] == "lindistflow" and r["home_steps"] >= 30000]

    print("\n(b) voltage error at the homes against AC (slack 1.0 pu)")
    n_days, n_uniform = (2, 48) if args.quick else (20, 480)
    cases = [(FEEDER, 55, "inflexible_fleet", fleet_loads(55, n_days, args.seed)),
             (FEEDER, 55, "uniform_-5_12_kw",
              np.random.default_rng(args.seed).uniform(-5.0, 12.0, size=(n_uniform, 55)))]  # fmt: skip
    if not args.quick:
        cases.append(("kerber_vorstadt", 146, "inflexible_fleet", fleet_loads(146, n_days, args.seed)))
    header = (f"{'feeder':>16} {'n':>4} {'loads':>17} {'steps':>6} {'AC min V':>9} {'lin max':>8} {'lin mean':>9} "
              f"{'fp max':>8} {'lin load pts':>12} {'AC ms/step':>10}")  # fmt: skip
    print(header + "\n" + "-" * len(header))
    accuracy_rows = []
    for feeder_name, n, loads, p_kw in cases:
        row = accuracy(feeder_name, n, loads, p_kw)
        accuracy_rows.append(row)
        print(f"{feeder_name:>16} {n:4d} {loads:>17} {row['steps']:6d} {row['ac_v_min_pu']:9.3f} "
              f"{row['lindistflow_v_error_max_pu']:8.4f} {row['lindistflow_v_error_mean_pu']:9.5f} "
              f"{row['fixed_point_v_error_max_pu']:8.5f} {row['lindistflow_loading_error_max_points']:12.2f} "
              f"{1e3 * row['ac_seconds_per_step']:10.2f}")  # fmt: skip

    print("\n(c) cvxpy day LP with LinDistFlow (Clarabel, compiled once)")
    sizes = (10, 30) if args.quick else (30, 55, 100)
    n_steps, dt_h = (24, 1.0) if args.quick else (48, 0.5)
    header = (f"{'n':>4} {'branches':>8} {'vars':>7} {'rows':>7} {'1st+compile s':>13} {'solve s/day':>11} "
              f"{'solver s':>8} {'iters':>5} {'AC gap pu':>9}")  # fmt: skip
    print(header + "\n" + "-" * len(header))
    cvx_rows = []
    for n in sizes:
        row = time_cvx(n, 2 if args.quick else args.days, n_steps, dt_h, args.seed)
        cvx_rows.append(row)
        print(f"{n:4d} {row['branches']:8d} {row['variables']:7d} {row['rows']:7d} "
              f"{row['first_solve_with_compile_s']:13.3f} {row['solve_s_median']:11.3f} "
              f"{row['solver_reported_s_median']:8.3f} {statistics.median(row['iterations']):5.0f} "
              f"{row['ac_v_gap_max_pu']:9.4f}")  # fmt: skip
    exponent = growth_exponent(cvx_rows, "solve_s_median")

    default = next(r for r in accuracy_rows if r["feeder"] == FEEDER and r["loads"] == "inflexible_fleet")
    summary = {
        "lindistflow_home_steps_per_s_min_at_30k": min(lin_rates) if lin_rates else None,
        "throughput_target_met": bool(lin_rates) and min(lin_rates) >= TARGET_HOME_STEPS_PER_S,
        "default_feeder_lindistflow_v_error_max_pu": default["lindistflow_v_error_max_pu"],
        "v_error_target_met": default["lindistflow_v_error_max_pu"] <= TARGET_V_ERROR_PU,
        "cvx_growth_exponent": exponent,
        "cvx_targets": {
            str(n): {"target_s": t, "solve_s": r["solve_s_median"], "met": r["solve_s_median"] <= t}
            for n, t in TARGET_SOLVE_S.items()
            for r in cvx_rows
            if r["homes"] == n
        },  # fmt: skip
    }
    print(f"\nLinDistFlow >= {min(lin_rates) / 1e6 if lin_rates else float('nan'):.1f} M home-steps/s at B*n >= 30k "
          f"(target {TARGET_HOME_STEPS_PER_S / 1e6:.0f} M); max voltage error on {FEEDER} with the fleet "
          f"{default['lindistflow_v_error_max_pu']:.4f} pu (target {TARGET_V_ERROR_PU}); cvx solve ~ n^"
          f"{'n/a' if exponent is None else f'{exponent:.2f}'}")  # fmt: skip
    result = {
        "benchmark": "network",
        "quick": args.quick,
        "torch_threads": torch.get_num_threads(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg() if hasattr(os, "getloadavg") else None,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "cvxpy": cp.__version__,
        },
        "summary": summary,
        "throughput": throughput,
        "accuracy": accuracy_rows,
        "cvx": cvx_rows,
    }
    path = atomic_write_json(args.out, result)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
