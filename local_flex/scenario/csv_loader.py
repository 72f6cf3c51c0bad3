"""Load a scenario from two CSV files (docs/scenarios.md, "CSV layout"), and write one.

Layout:

- **system CSV**, one row per source step: ``timestamp`` (ISO local clock without offset, the step's start,
  e.g. ``2021-01-04T17:30``), ``price_gbp_per_kwh``, ``carbon_g_per_kwh``, ``t_out_degc`` and optionally
  ``solar_gain_w`` (0 when absent).
- **homes CSV**, long format, one row per home and source step: ``timestamp``, ``home`` (any id; homes are
  ordered numerically when every id is an integer, else as text), ``demand_kwh``, ``pv_kwh`` (kWh in the
  step), ``ev_plugged`` (0/1), ``ev_driving_kwh`` (kWh in the step, 0 where plugged in).

The source step (30 min or 1 h) is detected from the timestamps and converted to ``params.dt_h``: to a finer
step, energies are split equally and intensive values (price, carbon, temperature, solar gain) and
``ev_plugged`` are repeated; to a coarser step, energies (driving included) are summed, intensive values
averaged, and the EV counts as plugged in only if it is plugged in during every source step.

Only whole days are loaded: every date in the system file must have all its steps (24 or 48), otherwise the
load fails naming the date; the same holds for every home in the homes file. Days need not be consecutive. A
local-clock day with a daylight-saving change (23 or 25 hours) therefore fails too: convert such files to a
uniform 24-hour clock (e.g. GMT) first.

Nothing is half-loaded: everything is read and validated (including EV feasibility through
:func:`~local_flex.scenario.validation.validate_scenario`) before the scenario is returned; on error a
:class:`~local_flex.scenario.validation.ScenarioError` names the day (date), the home and the column, and
nothing is returned or cached.
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict, TensorDictBase

from local_flex.scenario import schema
from local_flex.scenario.params import SystemParams
from local_flex.scenario.validation import MAX_REPORTED_FAILURES, ScenarioError, validate_scenario

TIMESTAMP = "timestamp"
HOME = "home"
SYSTEM_COLUMNS = (TIMESTAMP, schema.PRICE, schema.CARBON, schema.T_OUT)
SYSTEM_OPTIONAL_COLUMNS = (schema.SOLAR,)
HOME_COLUMNS = (TIMESTAMP, HOME, schema.DEMAND, schema.PV, schema.EV_PLUGGED, schema.EV_DRIVING)
SOURCE_STEPS_MIN = (30, 60)
"""Source resolutions the loader accepts [min]."""

_INTENSIVE = (schema.PRICE, schema.CARBON, schema.T_OUT, schema.SOLAR)
_NON_NEGATIVE = (schema.CARBON, schema.SOLAR, schema.DEMAND, schema.PV, schema.EV_DRIVING)
_PLUGGED_TRUE = {"1", "1.0", "true", "True", "TRUE"}
_PLUGGED_FALSE = {"0", "0.0", "false", "False", "FALSE"}

PathLike = str | os.PathLike
Where = Callable[[int], str]
"""Description of a row for messages (its day, time and home)."""


def _fail(problem: str, lines: Sequence[str], count: int | None = None) -> None:
    count = len(lines) if count is None else count
    shown = list(lines)[:MAX_REPORTED_FAILURES]
    more = count - len(shown)
    raise ScenarioError(f"{problem}: " + "; ".join(shown) + (f"; and {more} more" if more > 0 else ""))


def _read(path: PathLike, required: Sequence[str], optional: Sequence[str], name: str) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path, dtype=str, skipinitialspace=True)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{name} {os.fspath(path)!r}: cannot be read as CSV ({exc})") from exc
    columns = [str(c).strip() for c in frame.columns]
    frame.columns = columns
    missing = [c for c in required if c not in columns]
    unexpected = [c for c in columns if c not in (*required, *optional)]
    duplicated = sorted({c for c in columns if columns.count(c) > 1})
    if missing or unexpected or duplicated:
        parts = []
        if missing:
            parts.append(f"missing column(s) {missing}")
        if unexpected:
            parts.append(f"unexpected column(s) {unexpected}")
        if duplicated:
            parts.append(f"duplicated column(s) {duplicated}")
        raise ScenarioError(
            f"{name} {os.fspath(path)!r}: "
            + ", ".join(parts)
            + f"; expected {list(required)}"
            + (f" and optionally {list(optional)}" if optional else "")
        )
    if frame.empty:
        raise ScenarioError(f"{name} {os.fspath(path)!r}: no data rows")
    return frame


def _timestamps(frame: pd.DataFrame, name: str) -> pd.Series:
    raw = frame[TIMESTAMP]
    parsed = pd.to_datetime(raw, format="ISO8601", errors="coerce")
    bad = parsed.isna().to_numpy()
    if bad.any():
        rows = np.flatnonzero(bad)
        _fail(
            f"{name}: {TIMESTAMP} must be an ISO local date-time such as 2021-01-04T17:30",
            [f"row {r + 2}: {raw.iloc[r]!r}" for r in rows[:MAX_REPORTED_FAILURES]],
            len(rows),
        )
    if getattr(parsed.dt, "tz", None) is not None:
        raise ScenarioError(f"{name}: {TIMESTAMP} must be local clock without a UTC offset")
    return parsed


def _clock(ts: pd.Timestamp) -> str:
    return ts.strftime("%H:%M")


def _parse_float64(raw: pd.Series) -> np.ndarray:
    """Text column as float64, correctly rounded; entries that are not numbers become NaN.

    pandas < 3 parses strings in ``pd.to_numeric`` with a fast parser that is off by one ulp for about a third of
    17-digit values, which breaks the exact CSV round trip; numpy's conversion (Python's ``float``) rounds
    correctly. pandas only locates the bad entries, on the error path.
    """
    try:
        return np.asarray(raw.to_numpy(dtype=object, na_value=np.nan), dtype=np.float64)
    except (TypeError, ValueError):
        return pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)


def _numeric(frame: pd.DataFrame, column: str, where: Where, name: str) -> np.ndarray:
    """Column as float64; errors name the row's day, home (if any), column and value."""
    raw = frame[column]
    values = _parse_float64(raw)
    bad = ~np.isfinite(values)
    if bad.any():
        rows = np.flatnonzero(bad)
        lines = []
        for r in rows[:MAX_REPORTED_FAILURES]:
            what = "missing value" if pd.isna(raw.iloc[r]) else f"not a finite number: {raw.iloc[r]!r}"
            lines.append(f"{where(r)}, {column}: {what}")
        _fail(f"{name}: missing or invalid values in {column}", lines, len(rows))
    return values


def _plugged(frame: pd.DataFrame, where: Where, name: str) -> np.ndarray:
    raw = frame[schema.EV_PLUGGED]
    text = raw.fillna("").astype(str).str.strip()
    is_true = text.isin(_PLUGGED_TRUE).to_numpy()
    is_false = text.isin(_PLUGGED_FALSE).to_numpy()
    bad = ~(is_true | is_false)
    if bad.any():
        rows = np.flatnonzero(bad)
        lines = []
        for r in rows[:MAX_REPORTED_FAILURES]:
            what = "missing value" if pd.isna(raw.iloc[r]) else f"must be 0 or 1, got {raw.iloc[r]!r}"
            lines.append(f"{where(r)}, {schema.EV_PLUGGED}: {what}")
        _fail(f"{name}: missing or invalid values in {schema.EV_PLUGGED}", lines, len(rows))
    return is_true


def _check_non_negative(values: np.ndarray, column: str, where: Where, name: str) -> None:
    bad = values < 0
    if bad.any():
        rows, shown = np.flatnonzero(bad), MAX_REPORTED_FAILURES
        _fail(
            f"{name}: negative values in {column}",
            [f"{where(r)}, {column}: negative value {float(values[r])!r}" for r in rows[:shown]],
            len(rows),
        )


def _home_order(ids: np.ndarray) -> list[str]:
    unique = list(pd.unique(ids))
    try:
        numbers = [int(u) for u in unique]
    except ValueError:
        return sorted(unique)
    return [u for _, u in sorted(zip(numbers, unique, strict=True))]


def _resample(array: np.ndarray, factor: float, kind: str) -> np.ndarray:
    """Change the step of ``array [..., T_src]`` by ``factor = dt_target / dt_source`` (see module docstring).

    ``kind`` is ``"energy"`` (split or summed), ``"intensive"`` (repeated or averaged) or ``"plugged"``
    (repeated, or all source steps plugged).
    """
    if abs(factor - 1.0) < 1e-9:
        return array
    if factor > 1.0:
        k = int(round(factor))
        blocks = array.reshape(*array.shape[:-1], array.shape[-1] // k, k)
        if kind == "energy":
            return blocks.sum(-1)
        if kind == "intensive":
            return blocks.mean(-1)
        return blocks.all(-1)
    k = int(round(1.0 / factor))
    repeated = np.repeat(array, k, axis=-1)
    return repeated / k if kind == "energy" else repeated


def load_csv_scenario(
    system_csv: PathLike,
    homes_csv: PathLike,
    params: SystemParams,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> TensorDict:
    """Load and validate a scenario from a system CSV and a long-format homes CSV (layout: module docstring).

    Args:
        system_csv: path of the system series file.
        homes_csv: path of the per-home series file.
        params: the system the scenario is for (``n_homes`` must match the homes in the file; the series are
            converted to ``params.dt_h``).
        dtype: floating dtype of the returned series.
        device: device of the returned TensorDict.

    Returns:
        The scenario (docs/scenarios.md), one day per date in the files, in date order; ``day_of_week`` and
        ``day_of_year`` come from the dates.

    Raises:
        ScenarioError: for a wrong or missing column, a bad timestamp, an unsupported resolution, a duplicated
            timestamp, a partial day, a home missing on a day, a wrong number of homes, a missing, non-numeric
            or negative value, driving while plugged in, or an infeasible EV day. The message names the day
            (date), the home and the column.
    """
    sys_name, homes_name = f"system CSV {os.fspath(system_csv)!r}", f"homes CSV {os.fspath(homes_csv)!r}"
    system = _read(system_csv, SYSTEM_COLUMNS, SYSTEM_OPTIONAL_COLUMNS, "system CSV")
    homes = _read(homes_csv, HOME_COLUMNS, (), "homes CSV")

    # ---------------------------------------------------------------- system timestamps and resolution
    sys_ts = _timestamps(system, sys_name)
    dup = sys_ts.duplicated(keep=False).to_numpy()
    if dup.any():
        stamps = sorted(set(sys_ts[dup]))
        _fail(
            f"{sys_name}: duplicated timestamps",
            [f"day {t.date().isoformat()}: {_clock(t)} appears more than once" for t in stamps],
            len(stamps),
        )
    order = np.argsort(sys_ts.to_numpy(), kind="stable")
    system = system.iloc[order].reset_index(drop=True)
    sys_ts = sys_ts.iloc[order].reset_index(drop=True)
    seconds_of_day = sys_ts.dt.hour.to_numpy() * 3600 + sys_ts.dt.minute.to_numpy() * 60 + sys_ts.dt.second.to_numpy()
    if len(sys_ts) < 2:
        raise ScenarioError(f"{sys_name}: a single row cannot give the resolution; need whole days")
    diffs = np.diff(sys_ts.to_numpy()).astype("timedelta64[s]").astype(np.int64)
    step_s = int(diffs.min())
    if step_s not in tuple(m * 60 for m in SOURCE_STEPS_MIN) or (seconds_of_day % step_s).any():
        raise ScenarioError(
            f"{sys_name}: timestamps must lie on a 30 min or 1 h grid (smallest spacing found: {step_s / 60:g} min)"
        )
    src_dt_h = step_s / 3600.0
    src_steps = int(round(24.0 / src_dt_h))
    dates = sys_ts.dt.normalize()
    per_date = dates.value_counts().sort_index()
    partial = per_date[per_date != src_steps]
    if len(partial):
        lines = []
        for date, count in partial.items():
            have = set(seconds_of_day[(dates == date).to_numpy()] // step_s)
            missing = [k for k in range(src_steps) if k not in have]
            first = _dt.timedelta(seconds=missing[0] * step_s) if missing else None
            lines.append(
                f"day {date.date().isoformat()}: {count} of {src_steps} steps"
                + (f" (first missing {str(first)[:-3].zfill(5)})" if first is not None else "")
            )
        _fail(f"{sys_name}: partial days (only whole days can be loaded)", lines, len(lines))
    day_dates = list(per_date.index)
    n_days = len(day_dates)
    day_labels = [d.date().isoformat() for d in day_dates]

    def sys_where(r: int) -> str:
        return f"day {sys_ts[r].date().isoformat()} {_clock(sys_ts[r])}"

    factor = params.dt_h / src_dt_h
    k = factor if factor >= 1 else 1.0 / factor
    if abs(k - round(k)) > 1e-9:
        raise ScenarioError(
            f"cannot convert the source step of {src_dt_h * 60:g} min to params.dt_h = {params.dt_h:g} h "
            "(needs a whole ratio)"
        )

    # ---------------------------------------------------------------- homes: ids, timestamps, completeness
    home_ts = _timestamps(homes, homes_name)
    home_ids = homes[HOME].fillna("").astype(str).str.strip().to_numpy()
    if (home_ids == "").any():
        rows = np.flatnonzero(home_ids == "")
        _fail(
            f"{homes_name}: missing home id",
            [f"row {r + 2}" for r in rows[:MAX_REPORTED_FAILURES]],
            len(rows),
        )
    labels = _home_order(home_ids)
    if len(labels) != params.n_homes:
        shown = labels if len(labels) <= 10 else labels[:10] + ["..."]
        raise ScenarioError(f"{homes_name}: {len(labels)} homes {shown} but params.n_homes = {params.n_homes}")
    home_index = pd.Index(labels).get_indexer(home_ids)
    ts_index = pd.Index(sys_ts).get_indexer(home_ts)

    def homes_where(r: int) -> str:
        return f"day {home_ts.iloc[r].date().isoformat()} {_clock(home_ts.iloc[r])}, home {home_ids[r]}"

    if (ts_index < 0).any():
        rows = np.flatnonzero(ts_index < 0)
        _fail(
            f"{homes_name}: timestamps not in the system CSV",
            [f"{homes_where(r)}: {TIMESTAMP} {homes[TIMESTAMP].iloc[r]!r}" for r in rows[:MAX_REPORTED_FAILURES]],
            len(rows),
        )
    n_ts = len(sys_ts)
    flat = home_index.astype(np.int64) * n_ts + ts_index
    counts = np.bincount(flat, minlength=params.n_homes * n_ts).reshape(params.n_homes, n_ts)
    if (counts > 1).any():
        pairs = np.argwhere(counts > 1)
        _fail(
            f"{homes_name}: duplicated (home, timestamp) rows",
            [
                f"day {sys_ts[t].date().isoformat()}, home {labels[i]}: "
                f"{_clock(sys_ts[t])} appears {counts[i, t]} times"
                for i, t in pairs[:MAX_REPORTED_FAILURES]
            ],
            len(pairs),
        )
    missing_steps = (counts == 0).reshape(params.n_homes, n_days, src_steps).sum(-1)
    if missing_steps.any():
        pairs = np.argwhere(missing_steps > 0)
        lines = []
        for i, d in pairs[:MAX_REPORTED_FAILURES]:
            m = int(missing_steps[i, d])
            what = "no rows (home missing for the day)" if m == src_steps else f"{m} of {src_steps} steps missing"
            lines.append(f"day {day_labels[d]}, home {labels[i]}: {what}")
        _fail(f"{homes_name}: homes missing on some days", lines, len(pairs))
    # Sort rows into [home, timestamp] order (every pair present exactly once).
    row_order = np.argsort(flat, kind="stable")
    homes = homes.iloc[row_order].reset_index(drop=True)
    home_ts = home_ts.iloc[row_order].reset_index(drop=True)
    home_ids = home_ids[row_order]

    # ---------------------------------------------------------------- values
    sys_values = {}
    for column in (*SYSTEM_COLUMNS[1:], *SYSTEM_OPTIONAL_COLUMNS):
        if column in system.columns:
            sys_values[column] = _numeric(system, column, sys_where, sys_name)
        else:
            sys_values[column] = np.zeros(n_ts)
    home_values = {
        c: _numeric(homes, c, homes_where, homes_name) for c in (schema.DEMAND, schema.PV, schema.EV_DRIVING)
    }
    plugged = _plugged(homes, homes_where, homes_name)
    for column in _NON_NEGATIVE:
        if column in sys_values:
            _check_non_negative(sys_values[column], column, sys_where, sys_name)
        elif column in home_values:
            _check_non_negative(home_values[column], column, homes_where, homes_name)
    both = plugged & (home_values[schema.EV_DRIVING] > 0)
    if both.any():
        rows = np.flatnonzero(both)
        _fail(
            f"{homes_name}: driving energy while plugged in",
            [
                f"{homes_where(r)}, {schema.EV_DRIVING}: {float(home_values[schema.EV_DRIVING][r])!r} kWh "
                f"with {schema.EV_PLUGGED} = 1"
                for r in rows[:MAX_REPORTED_FAILURES]
            ],
            len(rows),
        )

    # ---------------------------------------------------------------- arrays, resampling, calendar
    def system_array(column: str) -> np.ndarray:
        return sys_values[column].reshape(n_days, src_steps)

    def home_array(values: np.ndarray) -> np.ndarray:
        return values.reshape(params.n_homes, n_days, src_steps).transpose(1, 0, 2)

    f64 = torch.float64
    system_t = {c: torch.tensor(_resample(system_array(c), factor, "intensive"), dtype=f64) for c in _INTENSIVE}
    homes_t = {c: torch.tensor(_resample(home_array(v), factor, "energy"), dtype=f64) for c, v in home_values.items()}
    homes_t[schema.EV_PLUGGED] = torch.tensor(_resample(home_array(plugged), factor, "plugged"), dtype=torch.bool)
    calendar = {
        schema.DAY_OF_WEEK: torch.tensor([d.weekday() for d in day_dates], dtype=torch.int64),
        schema.DAY_OF_YEAR: torch.tensor([d.day_of_year - 1 for d in day_dates], dtype=torch.int64),
    }
    scenario = TensorDict(
        {
            **system_t,
            **calendar,
            schema.HOMES: TensorDict(homes_t, batch_size=[n_days, params.n_homes]),
        },
        batch_size=[n_days],
    )
    validate_scenario(scenario, params, day_labels=day_labels, home_labels=labels)
    return _cast(scenario, dtype).to(device)


def _cast(scenario: TensorDictBase, dtype: torch.dtype) -> TensorDictBase:
    """Cast the floating series of a scenario to ``dtype`` (bool and int64 entries keep their dtype)."""
    return scenario.apply(lambda x: x.to(dtype) if x.is_floating_point() else x)


def save_csv_scenario(
    scenario: TensorDictBase,
    params: SystemParams,
    system_csv: PathLike,
    homes_csv: PathLike,
    *,
    year: int = 2021,
) -> None:
    """Write a scenario in the layout of :func:`load_csv_scenario` (inverse up to float formatting).

    Dates come from ``day_of_year`` in ``year`` (moving on to the next year when ``day_of_year`` decreases
    from one day to the next); homes are written with ids ``0 .. n_homes - 1``; the step is ``params.dt_h``.
    Values are written with full precision (``repr`` of the float64 value), so loading gives them back
    exactly.

    Args:
        scenario: a valid scenario for ``params``.
        params: its parameters (step length).
        system_csv: path of the system file to write.
        homes_csv: path of the homes file to write.
        year: year of the first day.
    """
    validate_scenario(scenario, params)
    scenario = scenario.to("cpu")
    n_days, n_homes, n_steps = int(scenario.batch_size[0]), params.n_homes, params.n_steps
    day_of_year = scenario.get(schema.DAY_OF_YEAR).tolist()
    dates, current_year = [], year
    for d, doy in enumerate(day_of_year):
        if d > 0 and doy < day_of_year[d - 1]:
            current_year += 1
        dates.append(_dt.datetime(current_year, 1, 1) + _dt.timedelta(days=doy))
    offsets = [_dt.timedelta(hours=t * params.dt_h) for t in range(n_steps)]
    stamps = [(day + off).strftime("%Y-%m-%dT%H:%M") for day in dates for off in offsets]

    def column(x: torch.Tensor) -> list:
        return x.to(torch.float64).reshape(-1).tolist()

    system = {TIMESTAMP: stamps}
    for c in _INTENSIVE:
        system[c] = [repr(v) for v in column(scenario.get(c))]
    pd.DataFrame(system).to_csv(system_csv, index=False)

    homes_td = scenario.get(schema.HOMES)
    # rows ordered by day, home, step
    rows = {
        TIMESTAMP: [s for d in range(n_days) for _ in range(n_homes) for s in stamps[d * n_steps : (d + 1) * n_steps]],
        HOME: [i for _ in range(n_days) for i in range(n_homes) for _ in range(n_steps)],
    }
    for c in (schema.DEMAND, schema.PV):
        rows[c] = [repr(v) for v in column(homes_td.get(c))]
    rows[schema.EV_PLUGGED] = homes_td.get(schema.EV_PLUGGED).to(torch.int64).reshape(-1).tolist()
    rows[schema.EV_DRIVING] = [repr(v) for v in column(homes_td.get(schema.EV_DRIVING))]
    pd.DataFrame(rows).to_csv(homes_csv, index=False)
