"""Checks that a scenario is well formed and physically possible (docs/scenarios.md, "Validation").

:func:`validate_scenario` checks the structure (keys, shapes, dtypes) against the parameters, the values
(finite, non-negative where physical) and the EV feasibility of every (day, home) with the backward recursion
of :mod:`local_flex.physics.ev`. All checks are vectorised; only the error message loops over the (first few)
failures. Errors name the day, the home, the column (or the EV reason) and the offending value.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase

from local_flex.physics import ev
from local_flex.scenario import schema
from local_flex.scenario.params import SystemParams

MAX_REPORTED_FAILURES = 5
"""How many failures one error message lists before summarising the rest as a count."""

_FLOAT_SYSTEM = (schema.PRICE, schema.CARBON, schema.T_OUT, schema.SOLAR)
_CALENDAR = (schema.DAY_OF_WEEK, schema.DAY_OF_YEAR)
_FLOAT_HOME = (schema.DEMAND, schema.PV, schema.EV_DRIVING)
_NON_NEGATIVE_SYSTEM = (schema.CARBON, schema.SOLAR)
_NON_NEGATIVE_HOME = (schema.DEMAND, schema.PV, schema.EV_DRIVING)


class ScenarioError(ValueError):
    """A scenario is malformed or infeasible; the message names day, home, column and value."""


def _clock(step: int, dt_h: float) -> str:
    minutes = int(round(step * dt_h * 60))
    return f"{minutes // 60:02d}:{minutes % 60:02d}"


class _Labels:
    """Names of days and homes used in messages (indices, or dates and home ids from a file)."""

    def __init__(self, n_days: int, n_homes: int, day_labels, home_labels, dt_h: float):
        self.dt_h = dt_h
        if day_labels is not None and len(day_labels) != n_days:
            raise ValueError(f"day_labels has {len(day_labels)} entries for {n_days} days")
        if home_labels is not None and len(home_labels) != n_homes:
            raise ValueError(f"home_labels has {len(home_labels)} entries for {n_homes} homes")
        self.days = list(day_labels) if day_labels is not None else None
        self.homes = list(home_labels) if home_labels is not None else None

    def day(self, d: int) -> str:
        return f"day {self.days[d] if self.days is not None else d}"

    def home(self, i: int) -> str:
        return f"home {self.homes[i] if self.homes is not None else i}"

    def step(self, t: int) -> str:
        return f"step {t} ({_clock(t, self.dt_h)})"


def _raise_failures(problem: str, lines: list[str], n_failures: int) -> None:
    more = n_failures - len(lines)
    suffix = f"; and {more} more" if more > 0 else ""
    raise ScenarioError(f"{problem}: " + "; ".join(lines) + suffix)


def _first_failures(mask: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Indices of the first failures in a boolean mask (row-major order) and the count of all failures."""
    idx = mask.nonzero()
    return idx[:MAX_REPORTED_FAILURES].tolist(), int(idx.shape[0])


def _expect(name: str, value: torch.Tensor, shape: tuple[int, ...], kind: str, sizes: str) -> None:
    if tuple(value.shape) != shape:
        raise ScenarioError(f"{name}: shape {list(value.shape)}, expected {list(shape)} ({sizes})")
    ok = {
        "float": value.is_floating_point(),
        "bool": value.dtype == torch.bool,
        "int64": value.dtype == torch.int64,
    }[kind]
    if not ok:
        raise ScenarioError(f"{name}: dtype {value.dtype}, expected {kind}")


def _check_series_structure(scenario: TensorDictBase, n_days: int, n_homes: int, n_steps: int, where: str) -> None:
    """Keys, shapes and dtypes of the system and per-home series of ``scenario`` (or of its forecast)."""
    prefix = f"{where}: " if where else ""
    sizes = f"days = {n_days}, homes = params.n_homes = {n_homes}, T = params.n_steps = {n_steps}"
    keys = set(scenario.keys())
    missing = [k for k in (*_FLOAT_SYSTEM, schema.HOMES) if k not in keys]
    if missing:
        raise ScenarioError(f"{prefix}scenario is missing key(s) {missing}")
    homes = scenario.get(schema.HOMES)
    if not isinstance(homes, TensorDictBase):
        raise ScenarioError(f"{prefix}scenario[{schema.HOMES!r}] must be a TensorDict of batch size [days, homes]")
    missing = [k for k in schema.HOME_SERIES if k not in set(homes.keys())]
    if missing:
        raise ScenarioError(f"{prefix}scenario[{schema.HOMES!r}] is missing key(s) {missing}")
    for key in _FLOAT_SYSTEM:
        _expect(prefix + key, scenario.get(key), (n_days, n_steps), "float", sizes)
    for key in _FLOAT_HOME:
        _expect(prefix + key, homes.get(key), (n_days, n_homes, n_steps), "float", sizes)
    _expect(prefix + schema.EV_PLUGGED, homes.get(schema.EV_PLUGGED), (n_days, n_homes, n_steps), "bool", sizes)


def _check_structure(scenario: TensorDictBase, params: SystemParams) -> tuple[int, int, int]:
    if not isinstance(scenario, TensorDictBase):
        raise ScenarioError(f"a scenario must be a TensorDict, got {type(scenario).__name__}")
    if len(scenario.batch_size) != 1:
        raise ScenarioError(f"scenario batch size must be [days], got {list(scenario.batch_size)}")
    n_days, n_homes, n_steps = int(scenario.batch_size[0]), params.n_homes, params.n_steps
    if n_days < 1:
        raise ScenarioError("scenario has no days")
    missing = [k for k in _CALENDAR if k not in set(scenario.keys())]
    if missing:
        raise ScenarioError(f"scenario is missing key(s) {missing}")
    _check_series_structure(scenario, n_days, n_homes, n_steps, "")
    sizes = f"days = {n_days}"
    for key in _CALENDAR:
        _expect(key, scenario.get(key), (n_days,), "int64", sizes)
    if schema.DATE in scenario.keys():
        _expect(schema.DATE, scenario.get(schema.DATE), (n_days,), "int64", sizes)
    if schema.FORECAST in scenario.keys():
        forecast = scenario.get(schema.FORECAST)
        if not isinstance(forecast, TensorDictBase):
            raise ScenarioError(f"scenario[{schema.FORECAST!r}] must be a TensorDict of batch size [days]")
        _check_series_structure(forecast, n_days, n_homes, n_steps, schema.FORECAST)
    return n_days, n_homes, n_steps


def _check_calendar(scenario: TensorDictBase, labels: _Labels) -> None:
    calendar_ranges = {schema.DAY_OF_WEEK: (0, 6), schema.DAY_OF_YEAR: (0, 365)}
    for key, (lo, hi) in calendar_ranges.items():
        value = scenario.get(key)
        bad = (value < lo) | (value > hi)
        if bad.any():
            failures, count = _first_failures(bad)
            lines = [f"{labels.day(d)}, {key}: {int(value[d])}" for (d,) in failures]
            _raise_failures(f"{key} outside [{lo}, {hi}]", lines, count)
    if schema.DATE in scenario.keys():
        for d, code in enumerate(scenario.get(schema.DATE).tolist()):
            try:
                date = schema.date_of(code)
            except ValueError:
                raise ScenarioError(f"day {d}, {schema.DATE}: {code} is not a date YYYYMMDD") from None
            expected = (date.weekday(), date.timetuple().tm_yday - 1)
            got = (int(scenario.get(schema.DAY_OF_WEEK)[d]), int(scenario.get(schema.DAY_OF_YEAR)[d]))
            if got != expected:
                raise ScenarioError(
                    f"day {date.isoformat()}: day_of_week / day_of_year {got} do not match the date {expected}"
                )


def _check_values(scenario: TensorDictBase, labels: _Labels, where: str = "") -> None:
    homes = scenario.get(schema.HOMES)
    prefix = f"{where} " if where else ""

    def system_failures(key: str, bad: torch.Tensor, what: str) -> None:
        if bad.any():
            value = scenario.get(key)
            failures, count = _first_failures(bad)
            lines = [f"{labels.day(d)}, {key}: {what} {float(value[d, t])!r} at {labels.step(t)}" for d, t in failures]
            _raise_failures(f"{what} in {prefix}{key}", lines, count)

    def home_failures(key: str, bad: torch.Tensor, what: str) -> None:
        if bad.any():
            value = homes.get(key)
            failures, count = _first_failures(bad)
            lines = [
                f"{labels.day(d)}, {labels.home(i)}, {key}: {what} {float(value[d, i, t])!r} at {labels.step(t)}"
                for d, i, t in failures
            ]
            _raise_failures(f"{what} in {prefix}{key}", lines, count)

    for key in _FLOAT_SYSTEM:
        system_failures(key, ~torch.isfinite(scenario.get(key)), "non-finite value")
    for key in _FLOAT_HOME:
        home_failures(key, ~torch.isfinite(homes.get(key)), "non-finite value")
    for key in _NON_NEGATIVE_SYSTEM:
        system_failures(key, scenario.get(key) < 0, "negative value")
    for key in _NON_NEGATIVE_HOME:
        home_failures(key, homes.get(key) < 0, "negative value")
    driving = homes.get(schema.EV_DRIVING)
    home_failures(schema.EV_DRIVING, homes.get(schema.EV_PLUGGED) & (driving > 0), "driving energy while plugged in")


EV_FIXES = {
    ev.DRIVING_WHILE_PLUGGED: "set ev_plugged to 0 where the car is driven",
    ev.TRIP_STEP_ABOVE_DISCHARGE_LIMIT: "raise system.ev.p_discharge_max_kw for this home, or spread the trip over "
    "more steps",
    ev.TRIPS_EXCEED_BATTERY: "raise system.ev.e_capacity_kwh or system.ev.p_charge_max_kw for this home, lower its "
    "ev_driving_kwh, or take generated EVs (data.ev=generator)",
    ev.NO_EV_BUT_DRIVING: "give the home a battery (system.ev.e_capacity_kwh > 0) or no driving",
}
"""What a user can change to make an infeasible EV day feasible, by reason."""


def ev_infeasibility(scenario: TensorDictBase, params: SystemParams) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The first reason each (day, home) of ``scenario`` is infeasible for its EV, ``[days, n]`` (0: feasible,
    :data:`local_flex.physics.ev.REASONS`), and the day quantities the messages quote."""
    homes = scenario.get(schema.HOMES)
    n_days = int(scenario.batch_size[0])
    device = homes.get(schema.EV_PLUGGED).device
    p = params.home_tensors(dtype=torch.float64, device=device)

    def per_day(key: str) -> torch.Tensor:
        # contiguous copies: the recursion is several times slower on stride-0 (expanded) inputs
        return p[key].unsqueeze(0).expand(n_days, -1).contiguous()

    plugged = homes.get(schema.EV_PLUGGED)
    driving = homes.get(schema.EV_DRIVING).to(torch.float64)
    capacity, e_initial, e_discharge_max = (
        per_day("e_capacity_kwh"),
        per_day("e_initial_kwh"),
        per_day("e_discharge_max_kwh"),
    )
    bounds = ev.energy_bounds(
        plugged,
        driving,
        capacity,
        e_initial,
        per_day("e_min_kwh"),
        per_day("e_charge_max_kwh"),
        e_discharge_max,
    )
    reason = ev.infeasibility_reason(bounds, plugged, driving, capacity, e_initial, e_discharge_max)
    quantities = {"plugged": plugged, "driving": driving, "capacity": capacity, "e_initial": e_initial}
    return reason, {**quantities, "e_discharge_max": e_discharge_max}


def _check_ev(scenario: TensorDictBase, params: SystemParams, labels: _Labels, where: str = "") -> None:
    reason, q = ev_infeasibility(scenario, params)
    plugged, driving, capacity = q["plugged"], q["driving"], q["capacity"]
    e_initial, e_discharge_max = q["e_initial"], q["e_discharge_max"]
    bad = reason != ev.FEASIBLE
    if not bad.any():
        return
    failures, count = _first_failures(bad)
    lines = []
    for d, i in failures:
        code = int(reason[d, i])
        day_driving = driving[d, i]
        head = f"{labels.day(d)}, {labels.home(i)}, {schema.EV_DRIVING}: {ev.REASONS[code]}"
        if code == ev.DRIVING_WHILE_PLUGGED:
            t = int((plugged[d, i] & (day_driving > 0)).nonzero()[0])
            detail = f"{float(day_driving[t]):.6g} kWh at {labels.step(t)} while plugged in"
        elif code == ev.TRIP_STEP_ABOVE_DISCHARGE_LIMIT:
            t = int(day_driving.argmax())
            detail = (
                f"{float(day_driving[t]):.6g} kWh at {labels.step(t)} > discharge limit "
                f"{float(e_discharge_max[d, i]):.6g} kWh per step"
            )
        else:
            steps_plugged = int(plugged[d, i].sum())
            detail = (
                f"{float(day_driving.sum()):.6g} kWh of driving in the day, capacity "
                f"{float(capacity[d, i]):.6g} kWh, start/target {float(e_initial[d, i]):.6g} kWh, "
                f"{steps_plugged} of {plugged.shape[-1]} steps plugged in"
            )
        lines.append(f"{head} ({detail}; fix: {EV_FIXES[code]})")
    _raise_failures(
        f"infeasible EV day(s){' in the ' + where if where else ''} (data.infeasible_days=drop leaves them out)",
        lines,
        count,
    )


def validate_scenario(
    scenario: TensorDictBase,
    params: SystemParams,
    *,
    day_labels: Sequence[object] | None = None,
    home_labels: Sequence[object] | None = None,
) -> None:
    """Raise :class:`ScenarioError` unless ``scenario`` is a well-formed, feasible scenario for ``params``.

    Checks, in order: keys present (docs/scenarios.md); shapes ``[days, T]`` for the system series,
    ``[days]`` for the calendar (and the optional ``date``) and ``[days, n_homes, T]`` for the per-home series
    with ``T = params.n_steps``; dtypes (floating series, int64 calendar, bool ``ev_plugged``); calendar ranges
    and dates that agree with them; finite values; demand, PV, driving energy, carbon intensity and solar gain
    >= 0; driving only where unplugged; and the EV feasibility of every (day, home)
    (:func:`local_flex.physics.ev.energy_bounds` and :func:`~local_flex.physics.ev.infeasibility_reason`,
    computed in float64). The same checks apply to the optional ``forecast`` part (what the homes are told).

    Args:
        scenario: the scenario, batch size ``[days]``.
        params: the system parameters it is meant for.
        day_labels: optional name of each day for messages; default: its ``date``, else the day index.
        home_labels: optional name of each home for messages (e.g. its id in a file); default: the home index.

    Raises:
        ScenarioError: with a message such as ``"day 3, home 7, ev_driving_kwh: trips cannot be served: ..."``
            listing the first few failures of the first failing check and the count of the others.
    """
    n_days, n_homes, _ = _check_structure(scenario, params)
    if day_labels is None:
        day_labels = schema.day_labels(scenario)
    labels = _Labels(n_days, n_homes, day_labels, home_labels, params.dt_h)
    _check_calendar(scenario, labels)
    _check_values(scenario, labels)
    _check_ev(scenario, params, labels)
    if schema.FORECAST in scenario.keys():
        forecast = scenario.get(schema.FORECAST)
        _check_values(forecast, labels, schema.FORECAST)
        _check_ev(forecast, params, labels, schema.FORECAST)
