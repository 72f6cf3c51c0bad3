"""The omniscient day problem as one disciplined-parametrised (DPP) cvxpy program (docs/optimisation.md).

:class:`DayProblem` builds the model of docs/model.md for ``n`` homes and ``T`` steps **once** per parameter
set; a day only sets the values of its :class:`cvxpy.Parameter` s, so cvxpy's canonicalisation (the
"compilation") runs once and every later day goes straight to the solver. All variables are matrices
``[homes, T]``; there is no loop over homes or steps. Only homes that have a device get its variables
(``m`` homes with an EV, ``k`` with heating, ``f`` with flexible load); sparse selection matrices place them
in the ``[n, T]`` home balance.

This module depends only on numpy, scipy and cvxpy, so that worker processes can import it cheaply; the
day data come from :func:`day_data`, which reads :class:`~local_flex.envs.day_tables.DayTables`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

logger = logging.getLogger(__name__)

DEFAULT_SOLVER = "CLARABEL"

# Per-day data arrays, by device (leading dimension: homes of that device).
SYSTEM_KEYS = ("grid_cost_gbp_per_kwh", "loss_weight")
HOME_KEYS = ("base_load_kwh",)
EV_KEYS = ("driving_kwh", "charge_cap_kwh", "discharge_cap_kwh", "e_end_min_kwh", "e_end_max_kwh")
HEAT_KEYS = ("free_mass_degc", "free_air_degc", "t_lower_degc", "t_upper_degc")
FLEX_KEYS = ("flex_cum_due_kwh", "flex_cum_arrived_kwh")
DATA_KEYS = SYSTEM_KEYS + HOME_KEYS + EV_KEYS + HEAT_KEYS + FLEX_KEYS

# Solver statuses that count as solved.
SOLVED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

FAST_CLARABEL_OPTS = {"iterative_refinement_enable": False}
"""Clarabel options used by default: iterative refinement of the KKT solves off. On these problems it halves
the solve time and changes the optimal cost by < 1e-9 relative (benchmarks/optimisation.py); Clarabel's
termination test still uses the true residuals, and a day it does not solve is retried with the defaults."""


@dataclass(frozen=True)
class ProblemStructure:
    """What fixes the shape of the program: sizes, which homes have which device, and the constants.

    Everything here is a plain numpy array or number so that it pickles cheaply to worker processes.

    Attributes:
        n_homes: ``n``.
        n_steps: ``T``.
        ev_homes: indices of the homes with an EV (capacity > 0), ``[m]``.
        heat_homes: indices of the homes with heating, ``[k]``.
        flex_homes: indices of the homes with a flexible share > 0, ``[f]``.
        e_initial_kwh: start and end-of-day target energy of the EV homes, ``[m]`` [kWh].
        eta_charge: charging efficiency of the EV homes, ``[m]``.
        eta_discharge: discharging efficiency of the EV homes, ``[m]``.
        k_mass: ``kappa_mass[T_m]`` of the heated homes, ``[k]``.
        k_air: ``kappa_air[T_m]`` of the heated homes, ``[k]``.
        gain_mass_per_kwh: mass temperature rise per kWh of heating electricity, ``[k]`` [K/kWh].
        gain_air_per_kwh: air temperature rise per kWh of heating electricity, ``[k]`` [K/kWh].
        t_mass_initial_degc: mass temperature at the start of the day of the heated homes, ``[k]`` [degC].
        c_distribution_gbp_per_kwh: charge on each home's exports [GBP/kWh].
        c_storage_gbp_per_kwh: battery depreciation per kWh of throughput [GBP/kWh].
    """

    n_homes: int
    n_steps: int
    ev_homes: np.ndarray
    heat_homes: np.ndarray
    flex_homes: np.ndarray
    e_initial_kwh: np.ndarray
    eta_charge: np.ndarray
    eta_discharge: np.ndarray
    k_mass: np.ndarray
    k_air: np.ndarray
    gain_mass_per_kwh: np.ndarray
    gain_air_per_kwh: np.ndarray
    t_mass_initial_degc: np.ndarray
    c_distribution_gbp_per_kwh: float
    c_storage_gbp_per_kwh: float

    @property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape of each per-day data array (see :data:`DATA_KEYS`)."""
        T = self.n_steps
        m, k, f = len(self.ev_homes), len(self.heat_homes), len(self.flex_homes)
        out: dict[str, tuple[int, ...]] = {key: (T,) for key in SYSTEM_KEYS}
        out.update({key: (self.n_homes, T) for key in HOME_KEYS})
        out.update({key: (m, T) for key in EV_KEYS})
        out.update({key: (k, T) for key in HEAT_KEYS})
        out.update({key: (f, T) for key in FLEX_KEYS})
        return out


@dataclass
class DaySolution:
    """Optimal decisions of one day, each ``[n, T]`` [kWh] (zero for homes without the device).

    Attributes:
        b_in_kwh: energy into the EV battery.
        b_out_kwh: energy out of the EV battery for the home.
        heat_kwh: heating electricity.
        flex_served_kwh: flexible load served in the step.
        status: the solver's status string.
        objective_gbp: the solver's objective (excludes the constant depreciation of driving) [GBP].
        solve_time_s: wall time of the solve call, cvxpy included [s].
        solve_cpu_s: CPU time of this process during the solve call [s] (robust to other load on the machine).
        solver_time_s: the solver's own time as it reports it [s] (NaN where it does not).
    """

    b_in_kwh: np.ndarray
    b_out_kwh: np.ndarray
    heat_kwh: np.ndarray
    flex_served_kwh: np.ndarray
    status: str
    objective_gbp: float
    solve_time_s: float
    solve_cpu_s: float
    solver_time_s: float


class SolverFailure(RuntimeError):
    """The solver did not return an optimal solution.

    Attributes:
        status: the solver's status (cvxpy's name: ``"infeasible"``, ``"unbounded"``, ``"solver_error"``, ...).
        day: the day of the scenario, where known.
    """

    def __init__(self, message: str, status: str, day: int | None = None):
        super().__init__(message)
        self.status = status
        self.day = day

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.args[0], self.status, self.day))


def _selector(n_homes: int, idx: np.ndarray) -> sp.csr_matrix | None:
    """``[n, len(idx)]`` 0/1 matrix placing a device's rows among all homes (``None`` when it is every home)."""
    if len(idx) == n_homes and np.array_equal(idx, np.arange(n_homes)):
        return None
    return sp.csr_matrix((np.ones(len(idx)), (idx, np.arange(len(idx)))), shape=(n_homes, len(idx)))


def _place(selector: sp.csr_matrix | None, x: cp.Expression) -> cp.Expression:
    return x if selector is None else selector @ x


def _col(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(-1, 1)


def _shifted(initial: np.ndarray | float, x: cp.Variable, rows: int) -> cp.Expression:
    """``[initial, x[:, :-1]]`` along the time axis: the start-of-step value from the end-of-step values."""
    first = np.broadcast_to(np.asarray(initial, dtype=np.float64).reshape(-1, 1), (rows, 1))
    if x.shape[1] == 1:
        return cp.Constant(np.array(first))
    return cp.hstack([cp.Constant(np.array(first)), x[:, :-1]])


class DayProblem:
    """The day problem of one system, compiled once, solved for any day's data.

    Args:
        structure: sizes, device membership and constants (:func:`problem_structure`).
        solver: a cvxpy solver name (default ``"CLARABEL"``); any installed solver that takes a convex QP works
            (e.g. ``"SCS"``, ``"OSQP"``, ``"ECOS"`` where installed).
        solver_opts: keyword options passed to the solver (e.g. ``{"tol_gap_rel": 1e-9}`` for Clarabel). With
            ``None`` and Clarabel, :data:`FAST_CLARABEL_OPTS` are used and a day they do not solve to
            optimality is solved again with Clarabel's own defaults (docs/optimisation.md, "Solver and settings").
        warm_start: let cvxpy keep the solver object between days and update its data in place (Clarabel:
            reuses the allocation and the KKT symbolic factorisation; needs Clarabel's presolve off, which is
            then set). Default: on for Clarabel, off otherwise.

    Examples:
        >>> from local_flex.optim.data import problem_structure
        >>> from local_flex.scenario.params import SystemParams
        >>> problem = DayProblem(problem_structure(SystemParams(n_homes=2)))
        >>> problem.variable_count > 0
        True
    """

    def __init__(
        self,
        structure: ProblemStructure,
        *,
        solver: str = DEFAULT_SOLVER,
        solver_opts: dict | None = None,
        warm_start: bool | None = None,
    ):
        self.structure = s = structure
        self.solver = solver.upper()
        clarabel = self.solver == "CLARABEL"
        self.warm_start = clarabel if warm_start is None else bool(warm_start)
        if solver_opts is None and clarabel:
            self.solver_opts = dict(FAST_CLARABEL_OPTS)
            self.fallback_opts: dict | None = {}
        else:
            self.solver_opts = dict(solver_opts or {})
            self.fallback_opts = None
        if self.warm_start and clarabel:
            self.solver_opts.setdefault("presolve_enable", False)
        n, T = s.n_homes, s.n_steps
        m, k, f = len(s.ev_homes), len(s.heat_homes), len(s.flex_homes)
        shapes = s.shapes
        self.parameters: dict[str, cp.Parameter] = {
            key: cp.Parameter(shapes[key], name=key, nonneg=key == "loss_weight") for key in DATA_KEYS
        }
        P = self.parameters
        constraints: list[cp.Constraint] = []
        p_net = P["base_load_kwh"]
        throughput = 0.0
        self.variables: dict[str, cp.Variable] = {}
        if m:
            b_in = cp.Variable((m, T), nonneg=True, name="b_in_kwh")
            b_out = cp.Variable((m, T), nonneg=True, name="b_out_kwh")
            e_end = cp.Variable((m, T), name="e_end_kwh")  # stored energy at the end of each step
            e_start = _shifted(s.e_initial_kwh, e_end, m)
            constraints += [
                e_end == e_start + b_in - b_out - P["driving_kwh"],
                b_in <= P["charge_cap_kwh"],
                b_out <= P["discharge_cap_kwh"],
                e_end >= P["e_end_min_kwh"],
                e_end <= P["e_end_max_kwh"],
            ]
            battery_import = cp.multiply(_col(1.0 / s.eta_charge), b_in) - cp.multiply(_col(s.eta_discharge), b_out)
            p_net = p_net + _place(_selector(n, s.ev_homes), battery_import)
            throughput = cp.sum(b_in) + cp.sum(b_out)
            self.variables.update(b_in_kwh=b_in, b_out_kwh=b_out, e_end_kwh=e_end)
        if k:
            heat = cp.Variable((k, T), nonneg=True, name="heat_kwh")
            t_mass_end = cp.Variable((k, T), name="t_mass_end_degc")  # T_m at the end of each step
            t_mass = _shifted(s.t_mass_initial_degc, t_mass_end, k)
            t_air = (
                cp.multiply(_col(s.k_air), t_mass) + cp.multiply(_col(s.gain_air_per_kwh), heat) + P["free_air_degc"]
            )
            constraints += [
                t_mass_end
                == cp.multiply(_col(s.k_mass), t_mass)
                + cp.multiply(_col(s.gain_mass_per_kwh), heat)
                + P["free_mass_degc"],
                t_air >= P["t_lower_degc"],
                t_air <= P["t_upper_degc"],
            ]
            p_net = p_net + _place(_selector(n, s.heat_homes), heat)
            self.variables.update(heat_kwh=heat, t_mass_end_degc=t_mass_end)
        if f:
            served_cum = cp.Variable((f, T), name="flex_served_cum_kwh")  # flexible energy served by step end
            served = served_cum - _shifted(0.0, served_cum, f)
            constraints += [
                served >= 0,
                served_cum >= P["flex_cum_due_kwh"],
                served_cum <= P["flex_cum_arrived_kwh"],
            ]
            p_net = p_net + _place(_selector(n, s.flex_homes), served)
            self.variables["flex_served_cum_kwh"] = served_cum
        # The net imports are variables of their own: each home then enters the substation balance through one
        # entry per step (sparser coupling rows, ~5 % less CPU at n = 1000), and the substation import g, which
        # C_g and the loss weight multiply, is parameter-free (DPP: a parameter may only multiply such terms).
        net = cp.Variable((n, T), name="p_net_kwh")
        export = cp.Variable((n, T), nonneg=True, name="export_kwh")
        g = cp.Variable(T, name="grid_import_kwh")
        constraints += [net == p_net, export >= -net, g == cp.sum(net, axis=0)]
        # Loss term eps max(C_g, 0) g^2 = sum(loss^2) with loss = sqrt(eps max(C_g, 0)) g: convex for any sign of
        # C_g. The weighted import is a variable of its own so that the quadratic term is parameter-free.
        loss = cp.Variable(T, name="weighted_import")
        constraints.append(loss == cp.multiply(P["loss_weight"], g))
        # The linear cost terms sit in one scalar variable: cvxpy expands the coefficients of a quadratic objective
        # into a dense [objective variables x parameter entries] table (155 GiB at n = 1000 with the [n, T]
        # variables in the objective), so the objective keeps T + 1 variables.
        linear_cost = cp.Variable(name="linear_cost_gbp")
        constraints.append(
            linear_cost
            == P["grid_cost_gbp_per_kwh"] @ g
            + s.c_distribution_gbp_per_kwh * cp.sum(export)
            + s.c_storage_gbp_per_kwh * throughput
        )
        self.problem = cp.Problem(cp.Minimize(linear_cost + cp.sum_squares(loss)), constraints)
        if not self.problem.is_dcp(dpp=True):  # pragma: no cover - a guard on the formulation
            raise AssertionError("the day problem is not DPP")
        self.compile_time_s = float("nan")
        self._compiled = False

    @property
    def variable_count(self) -> int:
        return sum(v.size for v in self.problem.variables())

    @property
    def constraint_count(self) -> int:
        """Scalar constraint rows (equalities and inequalities)."""
        return sum(c.size for c in self.problem.constraints)

    def compile(self) -> float:
        """Canonicalise the program for the solver once (cvxpy's DPP cache); returns the time taken [s]."""
        if not self._compiled:
            start = time.perf_counter()
            for key, shape in self.structure.shapes.items():
                if self.parameters[key].value is None:
                    self.parameters[key].value = np.zeros(shape)
            self.problem.get_problem_data(self.solver, enforce_dpp=True)
            self.compile_time_s = time.perf_counter() - start
            self._compiled = True
            logger.debug("compiled the day problem (%d variables) in %.3f s", self.variable_count, self.compile_time_s)
        return self.compile_time_s

    def set_data(self, data: dict[str, np.ndarray]) -> None:
        """Set the parameter values of a day (keys :data:`DATA_KEYS`, shapes :attr:`ProblemStructure.shapes`)."""
        shapes = self.structure.shapes
        for key in DATA_KEYS:
            value = np.asarray(data[key], dtype=np.float64)
            if value.shape != shapes[key]:
                raise ValueError(f"day data {key!r} has shape {value.shape}, expected {shapes[key]}")
            self.parameters[key].value = value

    def _run(self, opts: dict, warm_start: bool) -> str:
        """One solver call with the parameter values already set; returns the status or raises SolverFailure."""
        try:
            self.problem.solve(solver=self.solver, warm_start=warm_start, **opts)
        except cp.error.SolverError as err:
            status = self.problem.status or "solver_error"
            raise SolverFailure(f"solver {self.solver} failed (status {status}): {err}", status) from err
        status = self.problem.status
        if status not in SOLVED:
            raise SolverFailure(f"solver {self.solver} returned status {status!r}", status)
        return status

    def solve(self, data: dict[str, np.ndarray]) -> DaySolution:
        """Solve one day.

        Args:
            data: the day's arrays (:func:`day_data` gives them for a whole scenario).

        Returns:
            The :class:`DaySolution` (decisions ``[n, T]``).

        Raises:
            SolverFailure: the solver failed or returned a status other than optimal (infeasible, unbounded,
                numerical trouble); the message and ``status`` carry the solver's status.
        """
        self.compile()
        self.set_data(data)
        start, start_cpu = time.perf_counter(), time.process_time()
        try:
            status = self._run(self.solver_opts, self.warm_start)
            if status != cp.OPTIMAL and self.fallback_opts is not None:
                raise SolverFailure(f"solver {self.solver} returned status {status!r}", status)
        except SolverFailure as first:
            if self.fallback_opts is None:
                raise
            logger.info("solver %s with %s: %s; solving again with its defaults", self.solver, self.solver_opts, first)
            try:
                status = self._run(self.fallback_opts, False)
            except SolverFailure as second:
                raise SolverFailure(f"{second} (and with the fast options: {first})", second.status) from first
        elapsed, elapsed_cpu = time.perf_counter() - start, time.process_time() - start_cpu
        if status == cp.OPTIMAL_INACCURATE:
            logger.warning("solver %s returned %s", self.solver, status)
        s = self.structure
        n, T = s.n_homes, s.n_steps

        def scatter(idx: np.ndarray, values: np.ndarray | None) -> np.ndarray:
            out = np.zeros((n, T))
            if values is not None and len(idx):
                out[idx] = values
            return out

        v = self.variables
        b_in = v["b_in_kwh"].value.clip(min=0.0) if "b_in_kwh" in v else None
        b_out = v["b_out_kwh"].value.clip(min=0.0) if "b_out_kwh" in v else None
        heat = v["heat_kwh"].value.clip(min=0.0) if "heat_kwh" in v else None
        served = None
        if "flex_served_cum_kwh" in v:
            served = np.diff(v["flex_served_cum_kwh"].value, axis=1, prepend=0.0).clip(min=0.0)
        stats = self.problem.solver_stats
        solver_time = stats.solve_time if stats is not None and stats.solve_time is not None else float("nan")
        return DaySolution(
            b_in_kwh=scatter(s.ev_homes, b_in),
            b_out_kwh=scatter(s.ev_homes, b_out),
            heat_kwh=scatter(s.heat_homes, heat),
            flex_served_kwh=scatter(s.flex_homes, served),
            status=status,
            objective_gbp=float(self.problem.value),
            solve_time_s=elapsed,
            solve_cpu_s=elapsed_cpu,
            solver_time_s=float(solver_time),
        )


# ---------------------------------------------------------------------- worker processes
# Each worker builds and compiles its own DayProblem once (cvxpy problems are not shared between processes);
# this module imports only numpy/scipy/cvxpy, so a spawned worker starts quickly.
_WORKER_PROBLEM: DayProblem | None = None


def worker_init(structure: ProblemStructure, solver: str, solver_opts: dict | None, warm_start: bool | None) -> None:
    """Initializer of a worker process: build and compile the day problem."""
    global _WORKER_PROBLEM
    _WORKER_PROBLEM = DayProblem(structure, solver=solver, solver_opts=solver_opts, warm_start=warm_start)
    _WORKER_PROBLEM.compile()


def worker_solve(task: tuple[int, dict[str, np.ndarray]]) -> tuple[int, DaySolution | SolverFailure]:
    """Solve one ``(day, data)`` task in a worker; failures are returned, not raised."""
    day, data = task
    assert _WORKER_PROBLEM is not None, "worker_init was not called"
    try:
        return day, _WORKER_PROBLEM.solve(data)
    except SolverFailure as err:
        return day, SolverFailure(str(err), err.status, day)
