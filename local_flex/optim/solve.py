"""Batch API of the omniscient optimum: a scenario (many days) into decisions, states and costs.

:func:`solve_days` checks every day (EV feasibility, comfort), builds the day problem once
(:class:`~local_flex.optim.problem.DayProblem`), solves the days - in this process or in ``n_workers`` worker
processes - and recomputes states and costs from the optimal decisions with the environment's own physics
functions, so the cost breakdown is exactly what the environment would charge for them. The output has the
layout of :func:`~local_flex.evaluation.rollout.run_policy` with ``trajectory=True``, so
:meth:`~local_flex.evaluation.metrics.CostSummary.from_days` and every comparison with a rollout work on it.

Examples:
    >>> from local_flex.scenario import SystemParams, generate_scenario
    >>> params = SystemParams(n_homes=3)
    >>> days = solve_days(generate_scenario(params, n_days=2, seed=0), params)
    >>> days.batch_size, days["trajectory", "homes", "heat_kwh"].shape
    (torch.Size([2]), torch.Size([2, 3, 24]))
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing as mp
import os
import sys
import time
from collections import OrderedDict

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tqdm.auto import tqdm

from local_flex.envs.day_tables import HOME_CHANNELS, DayTables
from local_flex.envs.step import Decisions, HomeState
from local_flex.optim.data import day_data, float64_tables, one_day, problem_structure
from local_flex.optim.problem import (
    DEFAULT_SOLVER,
    DayProblem,
    DaySolution,
    ProblemStructure,
    SolverFailure,
    worker_init,
    worker_solve,
)
from local_flex.physics import balance, costs, ev, thermal
from local_flex.scenario import schema
from local_flex.scenario.params import SystemParams
from local_flex.scenario.validation import ScenarioError, validate_scenario

logger = logging.getLogger(__name__)

COST_KEYS = ("total_gbp", "grid_gbp", "bill_gbp", "emissions_gbp", "distribution_gbp", "storage_gbp")
"""Per-day cost keys, the same as :data:`local_flex.evaluation.rollout.COST_KEYS` (tested)."""
SYSTEM_INFO_KEYS = ("grid_import_kwh", "grid_gbp", "bill_gbp", "emissions_gbp", "distribution_gbp", "storage_gbp")
DECISION_KEYS = Decisions._fields
STATE_KEYS = HomeState._fields
FAMILIES = ("EV battery", "comfort")
"""Constraint families an infeasible day is attributed to (flexible load is always feasible)."""
SIMULTANEOUS_TOL_KWH = 1e-6
"""Charge and discharge in the same step below this [kWh] are solver noise and are netted."""
PROGRESS_MIN_DAYS = 20
"""With ``progress=None`` a progress bar is shown for batches of at least this many days."""


class InfeasibleDayError(ScenarioError):
    """A day has no feasible schedule; the message names the day, the home and the constraint family.

    Attributes:
        day: index of the day in the scenario.
        home: index of the home.
        family: ``"EV battery"`` or ``"comfort"`` (:data:`FAMILIES`).
        step: the step where the comfort conflict shows (``None`` for EV days).
    """

    def __init__(self, message: str, *, day: int, home: int, family: str, step: int | None = None):
        super().__init__(message)
        self.day, self.home, self.family, self.step = day, home, family, step

    def __reduce__(self):
        return (_rebuild_infeasible, (self.args[0], self.day, self.home, self.family, self.step))


def _rebuild_infeasible(message, day, home, family, step):
    return InfeasibleDayError(message, day=day, home=home, family=family, step=step)


def _clock(step: int, dt_h: float) -> str:
    minutes = int(round(step * dt_h * 60))
    return f"{minutes // 60:02d}:{minutes % 60:02d}"


# ---------------------------------------------------------------------- feasibility checks
def _first_ev_failure(scenario: TensorDictBase, params: SystemParams) -> tuple[int, int, int, int] | None:
    """``(day, home, reason code, count)`` of the first EV-infeasible (day, home), or ``None``."""
    homes = scenario.get(schema.HOMES)
    p = params.home_tensors(torch.float64)
    plugged = homes.get(schema.EV_PLUGGED).bool().cpu()
    driving = homes.get(schema.EV_DRIVING).to(torch.float64).cpu()
    n_days = plugged.shape[0]

    def per_day(key: str) -> torch.Tensor:
        return p[key].unsqueeze(0).expand(n_days, -1).contiguous()

    bounds = ev.energy_bounds(
        plugged,
        driving,
        *(
            per_day(k)
            for k in ("e_capacity_kwh", "e_initial_kwh", "e_min_kwh", "e_charge_max_kwh", "e_discharge_max_kwh")
        ),
    )
    reason = ev.infeasibility_reason(
        bounds, plugged, driving, per_day("e_capacity_kwh"), per_day("e_initial_kwh"), per_day("e_discharge_max_kwh")
    )
    bad = (reason != ev.FEASIBLE).nonzero()
    if bad.shape[0] == 0:
        return None
    d, i = (int(x) for x in bad[0])
    return d, i, int(reason[d, i]), int(bad.shape[0])


def _validate(scenario: TensorDictBase, params: SystemParams) -> None:
    """:func:`validate_scenario`, with EV infeasibility raised as :class:`InfeasibleDayError`."""
    try:
        validate_scenario(scenario, params)
    except ScenarioError as err:
        failure = _first_ev_failure(scenario, params) if schema.HOMES in scenario.keys() else None
        if failure is None:
            raise
        d, i, code, count = failure
        more = f" ({count - 1} more infeasible (day, home) pairs)" if count > 1 else ""
        raise InfeasibleDayError(
            f"day {d}, home {i}: infeasible, constraint family: EV battery - {ev.REASONS[code]}{more}. {err}",
            day=d,
            home=i,
            family="EV battery",
        ) from err


def comfort_check(tables: DayTables, params: SystemParams) -> tuple[list[tuple[int, int, int, str]], torch.Tensor]:
    """Heating conflicts of the least-heating schedule, per (day, home).

    The least heating (``h = h_min`` at every step, the comfort-matched baseline's heating) is the coolest
    schedule that keeps ``T_air >= T_LB``, provided ``k_mass - gain_mass k_air / gain_air >= 0`` (a warmer
    mass with the air held at ``T_LB`` stays warmer next step; true for every physical building tried; docs).
    Then a day has a feasible heating schedule iff this one has no conflict: with a conflict at step ``t``
    the least heating already takes the mass above the ceiling from which ``T_UB`` can be kept later, and
    any other schedule is at least as warm.

    Args:
        tables: float64 day tables.
        params: the system's parameters.

    Returns:
        ``(conflicts, provable)``: the first conflict of each conflicting (day, home) as ``(day, home, step,
        description)`` in row-major order, and ``provable`` ``[n]`` (bool): whether the argument above holds for
        the home (where it does not, a conflict is only a suspicion and the solver decides).
    """
    c = tables.constants
    n_days, n_steps, n = tables.n_days, tables.n_steps, tables.n_homes
    provable = (c.k_mass - c.gain_mass_per_kwh * c.k_air / c.gain_air_per_kwh) >= 0
    t_mass = c.t_mass_initial_degc.expand(n_days, n).clone()
    first = torch.full((n_days, n), -1, dtype=torch.int64)
    info: dict[tuple[int, int], str] = {}
    idx = {name: HOME_CHANNELS.index(name) for name in HOME_CHANNELS}
    for t in range(n_steps):
        rows = tables.home[:, t]  # [D, K, n]

        def ch(name: str) -> torch.Tensor:
            return rows[:, idx[name]]  # noqa: B023 - used within the iteration

        h_min, _, t_mass_free, t_air_free, conflict = thermal.heating_window(
            t_mass,
            ch("free_mass_degc"),
            ch("free_air_degc"),
            ch("t_lower_degc"),
            ch("t_upper_degc"),
            ch("t_mass_ceiling_next_degc"),
            c.k_mass,
            c.k_air,
            c.gain_mass_per_kwh,
            c.gain_air_per_kwh,
            c.has_heating,
        )
        new = conflict & (first < 0)
        if new.any():
            for d, i in new.nonzero().tolist():
                first[d, i] = t
                h_upper = min(
                    float((ch("t_upper_degc")[d, i] - t_air_free[d, i]) / c.gain_air_per_kwh[i]),
                    float((ch("t_mass_ceiling_next_degc")[d, i] - t_mass_free[d, i]) / c.gain_mass_per_kwh[i]),
                )
                info[(d, i)] = (
                    f"at step {t} ({_clock(t, params.dt_h)}) the least heating that keeps the air at or above "
                    f"T_LB = {float(ch('t_lower_degc')[d, i]):.2f} degC ({float(h_min[d, i]):.4g} kWh) exceeds "
                    f"the most that keeps it at or below T_UB = {float(ch('t_upper_degc')[d, i]):.2f} degC now "
                    f"and at every later step ({max(h_upper, 0.0):.4g} kWh)"
                )
        t_mass = t_mass_free + c.gain_mass_per_kwh * h_min
    conflicts = [(d, i, int(first[d, i]), info[(d, i)]) for d, i in (first >= 0).nonzero().tolist()]
    return conflicts, provable


def check_days(scenario: TensorDictBase, params: SystemParams) -> tuple[DayTables, dict[int, tuple[int, int, str]]]:
    """Validate ``scenario`` and check that every day has a feasible schedule.

    Returns:
        The float64 day tables and the unproven comfort suspicions ``{day: (home, step, description)}``
        (see :func:`comfort_check`; empty for physical buildings).

    Raises:
        InfeasibleDayError: an EV day that no charging schedule serves, or comfort bounds that no heating
            schedule meets; the message names the day, the home, the family and (comfort) the step.
        ScenarioError: any other problem with the scenario.
    """
    _validate(scenario, params)
    tables = float64_tables(scenario, params)
    conflicts, provable = comfort_check(tables, params)
    suspects: dict[int, tuple[int, int, str]] = {}
    proven = [x for x in conflicts if bool(provable[x[1]])]
    if proven:
        d, i, t, text = proven[0]
        more = f" ({len(proven) - 1} more (day, home) pairs conflict)" if len(proven) > 1 else ""
        raise InfeasibleDayError(
            f"day {d}, home {i}: infeasible, constraint family: comfort - {text}; heating only ever raises "
            f"temperatures, so no heating schedule meets both bounds (the environment counts a heating "
            f"conflict here){more}",
            day=d,
            home=i,
            family="comfort",
            step=t,
        )
    for d, i, t, text in conflicts:
        suspects.setdefault(d, (i, t, text))
    return tables, suspects


# ---------------------------------------------------------------------- problem cache and solving
_PROBLEMS: OrderedDict[str, DayProblem] = OrderedDict()
_MAX_CACHED_PROBLEMS = 4


def params_fingerprint(params: SystemParams) -> str:
    """A canonical JSON text of every parameter value (floats in full precision)."""
    return json.dumps(dataclasses.asdict(params), sort_keys=True, default=list)


def get_problem(
    params: SystemParams,
    *,
    solver: str = DEFAULT_SOLVER,
    solver_opts: dict | None = None,
    warm_start: bool | None = None,
) -> DayProblem:
    """The compiled day problem of ``params`` for this process (kept for the last few parameter sets)."""
    key = json.dumps(
        [params_fingerprint(params), solver.upper(), solver_opts, warm_start], sort_keys=True, default=repr
    )
    problem = _PROBLEMS.get(key)
    if problem is None:
        problem = DayProblem(problem_structure(params), solver=solver, solver_opts=solver_opts, warm_start=warm_start)
        problem.compile()
        _PROBLEMS[key] = problem
        while len(_PROBLEMS) > _MAX_CACHED_PROBLEMS:
            _PROBLEMS.popitem(last=False)
    else:
        _PROBLEMS.move_to_end(key)
    return problem


def default_mp_context() -> str:
    """``"fork"`` on Linux, else ``"spawn"`` (see :func:`solve_days`)."""
    return "fork" if sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods() else "spawn"


def _worker_count(n_workers: int, n_days: int) -> int:
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 0:
        raise ValueError(f"n_workers = {n_workers!r}: must be a whole number >= 0 (0: one per CPU)")
    if n_workers == 0:
        n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, min(n_workers, n_days))


def _solve_all(
    params: SystemParams,
    structure: ProblemStructure,
    data: dict[str, np.ndarray],
    n_days: int,
    *,
    solver: str,
    solver_opts: dict | None,
    warm_start: bool | None,
    n_workers: int,
    progress: bool,
    mp_context: str | None,
) -> list[DaySolution]:
    """Solve every day; raise the failure of the first failing day (others are not awaited)."""
    solutions: list[DaySolution | None] = [None] * n_days
    bar = tqdm(total=n_days, desc="omniscient optimum", unit="day", disable=not progress)
    try:
        if n_workers == 1:
            problem = get_problem(params, solver=solver, solver_opts=solver_opts, warm_start=warm_start)
            for d in range(n_days):
                try:
                    solutions[d] = problem.solve(one_day(data, d))
                except SolverFailure as err:
                    raise SolverFailure(str(err), err.status, d) from err
                bar.update()
        else:
            ctx = mp.get_context(mp_context or default_mp_context())
            tasks = ((d, one_day(data, d)) for d in range(n_days))
            with ctx.Pool(
                n_workers, initializer=worker_init, initargs=(structure, solver, solver_opts, warm_start)
            ) as pool:
                for d, result in pool.imap_unordered(worker_solve, tasks, chunksize=1):
                    if isinstance(result, SolverFailure):
                        pool.terminate()
                        raise result
                    solutions[d] = result
                    bar.update()
    finally:
        bar.close()
    return solutions  # type: ignore[return-value]


def solve_days(
    scenario: TensorDictBase,
    params: SystemParams,
    *,
    solver: str = DEFAULT_SOLVER,
    solver_opts: dict | None = None,
    warm_start: bool | None = None,
    n_workers: int = 1,
    progress: bool | None = None,
    mp_context: str | None = None,
) -> TensorDict:
    """The omniscient optimum of every day of ``scenario``: all homes jointly, with perfect foresight.

    Args:
        scenario: the days, a scenario TensorDict ``[days]`` (docs/scenarios.md).
        params: the system's parameters.
        solver: cvxpy solver name (default Clarabel).
        solver_opts: solver options (``None``: fast Clarabel options with a fallback to its defaults, see
            :class:`~local_flex.optim.problem.DayProblem`).
        warm_start: reuse the solver's allocation between days (default: on for Clarabel).
        n_workers: processes solving days in parallel: 1 solves in this process (the compiled problem is kept
            for later calls), ``k > 1`` starts ``k`` worker processes that each compile the problem once (worth it
            from a few dozen days on; capped at the number of days), 0 one per CPU.
        progress: show a tqdm progress bar (default: for batches of at least :data:`PROGRESS_MIN_DAYS` days).
        mp_context: multiprocessing start method of the workers; default ``"fork"`` on Linux (starts in
            milliseconds; the workers only run numpy, scipy and cvxpy, never torch) and ``"spawn"`` elsewhere
            (``"spawn"`` re-imports the calling script in every worker: scripts need the
            ``if __name__ == "__main__":`` guard, and a script that imports torch pays that per worker).

    Returns:
        A TensorDict ``[days]`` (float64) with

        - the day's system cost terms ``COST_KEYS`` [GBP] and ``heat_conflicts`` (0), as
          :func:`~local_flex.evaluation.rollout.run_policy`;
        - ``objective_gbp`` (the solver's objective plus the constant depreciation of driving; equals
          ``total_gbp`` to solver tolerance), ``solve_time_s``, ``simultaneous_kwh`` (energy charged and
          discharged in the same step by the relaxation, 0 unless prices are very negative, docs);
        - ``("homes", k)`` ``[days, n]``: the day totals of ``distribution_gbp``, ``storage_gbp``, ``p_net_kwh``;
        - ``("trajectory", k)`` ``[days, T]`` for the system terms (``grid_import_kwh``, ``grid_gbp``, ...) and
          ``("trajectory", "homes", k)`` ``[days, n, T]`` for every decision of the environment
          (``ev_delta_kwh``, ``b_in_kwh``, ``b_out_kwh``, ``heat_kwh``, ``flex_served_kwh``, ``consumption_kwh``,
          ``p_net_kwh``, ``t_air_degc``), ``heat_conflict`` (False) and the per-home cost terms;
        - ``("state", k)`` ``[days, n, T + 1]``: ``e_ev_kwh``, ``t_mass_degc`` and ``flex_served_kwh``
          (cumulative) at the start of every step and at the end of the day.

    Raises:
        InfeasibleDayError: a day without a feasible schedule (day, home, constraint family in the message).
        ScenarioError: a malformed scenario.
        SolverFailure: the solver failed on a day; ``status`` and ``day`` say which and how.
    """
    start = time.perf_counter()
    n_days = int(scenario.batch_size[0])
    tables, suspects = check_days(scenario, params)
    structure = problem_structure(params)
    data = day_data(tables, params, structure)
    workers = _worker_count(n_workers, n_days)
    show = n_days >= PROGRESS_MIN_DAYS if progress is None else bool(progress)
    try:
        solutions = _solve_all(
            params,
            structure,
            data,
            n_days,
            solver=solver,
            solver_opts=solver_opts,
            warm_start=warm_start,
            n_workers=workers,
            progress=show,
            mp_context=mp_context,
        )
    except SolverFailure as err:
        if err.day in suspects and err.status in ("infeasible", "infeasible_inaccurate"):
            i, t, text = suspects[err.day]
            raise InfeasibleDayError(
                f"day {err.day}, home {i}: infeasible, constraint family: comfort - {text} (solver status "
                f"{err.status})",
                day=err.day,
                home=i,
                family="comfort",
                step=t,
            ) from err
        hint = ""
        if err.status in ("infeasible", "infeasible_inaccurate", "unbounded", "unbounded_inaccurate"):
            hint = (
                " although every EV and comfort constraint was checked satisfiable: numerical trouble; "
                "try solver_opts (e.g. tighter tolerances) or another solver"
            )
        raise SolverFailure(f"day {err.day}: {err}{hint}", err.status, err.day) from err
    out = assemble(tables, params, solutions)
    logger.info(
        "solved %d days of %d homes in %.2f s (%d worker(s))",
        n_days,
        params.n_homes,
        time.perf_counter() - start,
        workers,
    )
    return out


# ---------------------------------------------------------------------- decisions -> states and costs
def assemble(tables: DayTables, params: SystemParams, solutions: list[DaySolution]) -> TensorDict:
    """States and costs of the optimal decisions, computed with the environment's physics (float64)."""
    f64 = torch.float64

    def stack(key: str) -> torch.Tensor:
        return torch.as_tensor(np.stack([getattr(s, key) for s in solutions]), dtype=f64)  # [D, n, T]

    b_in, b_out = stack("b_in_kwh"), stack("b_out_kwh")
    # Interior-point noise leaves ~1e-8 kWh charged and discharged at once; only the net change is meant there.
    both = torch.minimum(b_in, b_out)
    both = torch.where(both <= SIMULTANEOUS_TOL_KWH, both, torch.zeros_like(both))
    b_in, b_out = b_in - both, b_out - both
    heat, served = stack("heat_kwh"), stack("flex_served_kwh")
    c = tables.constants
    n_days, n, n_steps = b_in.shape
    plugged = tables.home_channel("plugged") > 0.5
    driving = tables.home_channel("driving_kwh")
    delta = torch.where(plugged, b_in - b_out, -driving)
    consumption = tables.home_channel("fixed_kwh") + served
    p_net = balance.home_net_import(
        consumption,
        heat,
        b_in,
        b_out,
        tables.home_channel("pv_kwh"),
        c.eta_charge.unsqueeze(-1),
        c.eta_discharge.unsqueeze(-1),
    )
    e_ev = torch.cat([c.e_initial_kwh.expand(n_days, n).unsqueeze(-1), delta], -1).cumsum(-1)
    free_mass, free_air = tables.home_channel("free_mass_degc"), tables.home_channel("free_air_degc")
    t_mass = [c.t_mass_initial_degc.expand(n_days, n)]
    t_air = []
    for t in range(n_steps):
        t_air.append(c.k_air * t_mass[-1] + free_air[..., t] + c.gain_air_per_kwh * heat[..., t])
        t_mass.append(c.k_mass * t_mass[-1] + free_mass[..., t] + c.gain_mass_per_kwh * heat[..., t])
    flex_cum = torch.cat([torch.zeros(n_days, n, 1, dtype=f64), served.cumsum(-1)], -1)
    price, carbon_cost = tables.system[..., 0], tables.system[..., 1]  # [D, T]
    grid = params.grid
    step_cost = costs.step_costs(
        p_net.transpose(1, 2),
        (b_in + b_out + driving).transpose(1, 2),
        price,
        carbon_cost,
        grid.c_distribution_gbp_per_kwh,
        grid.c_storage_gbp_per_kwh,
        grid.eps_grid_per_kwh,
    )
    system_t = {
        "grid_import_kwh": p_net.sum(1),
        "grid_gbp": step_cost.grid_gbp,
        "bill_gbp": step_cost.bill_gbp,
        "emissions_gbp": step_cost.emissions_gbp,
        "distribution_gbp": step_cost.distribution_gbp,
        "storage_gbp": step_cost.storage_gbp,
    }
    decisions = {
        "ev_delta_kwh": delta,
        "b_in_kwh": b_in,
        "b_out_kwh": b_out,
        "heat_kwh": heat,
        "flex_served_kwh": served,
        "consumption_kwh": consumption,
        "p_net_kwh": p_net,
        "t_air_degc": torch.stack(t_air, -1),
    }
    homes_t = dict(decisions)
    homes_t["heat_conflict"] = torch.zeros(n_days, n, n_steps, dtype=torch.bool)
    homes_t["distribution_gbp"] = step_cost.home_distribution_gbp.transpose(1, 2)
    homes_t["storage_gbp"] = step_cost.home_storage_gbp.transpose(1, 2)
    day = {k: system_t[k].sum(-1) for k in COST_KEYS if k != "total_gbp"}
    day["total_gbp"] = day["grid_gbp"] + day["distribution_gbp"] + day["storage_gbp"]
    day["heat_conflicts"] = torch.zeros(n_days, dtype=torch.int64)
    driving_cost = grid.c_storage_gbp_per_kwh * driving.sum((-1, -2))
    day["objective_gbp"] = torch.tensor([s.objective_gbp for s in solutions], dtype=f64) + driving_cost
    day["solve_time_s"] = torch.tensor([s.solve_time_s for s in solutions], dtype=f64)
    day["simultaneous_kwh"] = torch.minimum(b_in, b_out).sum((-1, -2))
    simultaneous = day["simultaneous_kwh"] > 0
    if simultaneous.any():
        logger.warning(
            "the optimum charges and discharges at once on %d day(s) (very negative prices); the "
            "environment applies the net change (docs/optimisation.md)",
            int(simultaneous.sum()),
        )
    day["homes"] = TensorDict(
        {k: homes_t[k].sum(-1) for k in ("distribution_gbp", "storage_gbp", "p_net_kwh")}, batch_size=(n_days, n)
    )
    trajectory = dict(system_t)
    trajectory["homes"] = TensorDict(homes_t, batch_size=(n_days, n))
    day["trajectory"] = TensorDict(trajectory, batch_size=(n_days,))
    day["state"] = TensorDict(
        {"e_ev_kwh": e_ev, "t_mass_degc": torch.stack(t_mass, -1), "flex_served_kwh": flex_cum},
        batch_size=(n_days, n),
    )
    return TensorDict(day, batch_size=(n_days,))
