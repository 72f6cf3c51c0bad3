"""Load a scenario from CSV files as users have them (docs/scenarios.md, "CSV layout"), and write one.

Layout:

- **system CSV**, one row per source step: ``timestamp`` (ISO local clock without offset; the step's start, or its
  end with ``timestamps="end"``, e.g. ``2021-01-04T17:30``), the import price ``price_<currency>_per_kwh``
  (``price_gbp_per_kwh``, ``price_eur_per_kwh``, ...: the currency of every money value of the run),
  ``carbon_g_per_kwh`` (grams: values that can only be kg/kWh are refused), ``t_out_degc`` and optionally
  ``solar_gain_w`` (0 when absent).
- **homes CSV**, long format, one row per home and source step: ``timestamp``, ``home`` (any id; homes are
  ordered numerically when every id is an integer, else as text; their number is the fleet size),
  ``demand_kwh``, ``pv_kwh`` (kWh in the step) and optionally ``ev_plugged`` (0/1) with ``ev_driving_kwh``
  (kWh in the step, 0 where plugged in). Without the EV columns the EVs come from the embedded generator's EV
  model, seeded and laid on the data's calendar (weekdays, weekends), or the homes have none (``ev="none"``).
- **home attributes CSV** (optional), one row per home: ``home`` and any of :data:`ATTRIBUTE_COLUMNS` (e.g.
  ``pv_peak_kwp``, ``has_heating``, ``ev_capacity_kwh``): what the data says about each home overrides the
  parameters. Without ``pv_peak_kwp`` the PV peak of a home is the largest PV power in its data (a lower bound
  of the installed peak, what the observation ``pv_peak`` then reads).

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
import logging
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict, TensorDictBase

from local_flex.physics import ev as ev_physics
from local_flex.scenario import schema
from local_flex.scenario.generator import generate_scenario
from local_flex.scenario.params import SystemParams
from local_flex.scenario.validation import (
    EV_FIXES,
    MAX_REPORTED_FAILURES,
    ScenarioError,
    ev_infeasibility,
    validate_scenario,
)

TIMESTAMP = "timestamp"
HOME = "home"
SYSTEM_COLUMNS = (TIMESTAMP, schema.PRICE, schema.CARBON, schema.T_OUT)
SYSTEM_OPTIONAL_COLUMNS = (schema.SOLAR,)
HOME_COLUMNS = (TIMESTAMP, HOME, schema.DEMAND, schema.PV)
HOME_EV_COLUMNS = (schema.EV_PLUGGED, schema.EV_DRIVING)
"""Optional, together: without them the EVs come from the generator (or the homes have none)."""
PRICE_COLUMN = re.compile(r"^price_([a-z]{3})_per_kwh$")
"""The import price column names its currency (ISO 4217 code, lower case)."""
ATTRIBUTE_COLUMNS = {
    "pv_peak_kwp": ("pv", "p_peak_kwp", float),
    "has_heating": ("building", "has_heating", bool),
    "ev_capacity_kwh": ("ev", "e_capacity_kwh", float),
    "flexible_share_pu": ("flex", "flexible_share_pu", float),
    "battery_capacity_kwh": ("battery", "e_capacity_kwh", float),
    "floor_area_m2": ("building", "floor_area_m2", float),
}
"""Columns of the home attributes CSV -> (parameter group, field, type) they override per home."""
CARBON_KG_LIMIT_G_PER_KWH = 5.0
"""A carbon column whose largest value is positive and below this can only be in kg/kWh (grids run at 20-900 g)."""
TIMESTAMP_CONVENTIONS = ("start", "end")
log = logging.getLogger(__name__)
EV_SOURCES = ("auto", "data", "generator", "none")
INFEASIBLE_DAYS = ("drop", "error")
"""What becomes of an EV day that no charging schedule serves: left out with a warning, or an error."""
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


def _read_frame(path: PathLike, name: str) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path, dtype=str, skipinitialspace=True)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{name} {os.fspath(path)!r}: cannot be read as CSV ({exc})") from exc
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame


def _read(
    path: PathLike, required: Sequence[str], optional: Sequence[str], name: str, frame: pd.DataFrame | None = None
) -> pd.DataFrame:
    frame = _read_frame(path, name) if frame is None else frame
    columns = list(frame.columns)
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


@dataclass(frozen=True)
class CsvData:
    """What the CSV files hold, parsed and checked, at their own resolution (before any parameters are known).

    Attributes:
        system: system series ``[days, T_src]`` by scenario key (float64).
        homes: per-home series ``[days, n, T_src]`` by scenario key (``ev_plugged`` bool); no EV keys when the file
            has no EV columns.
        dates: the days, in order.
        home_ids: the homes' ids, in order.
        source_dt_h: the files' step [h].
        currency: the currency of the price column (ISO 4217, upper case).
        attributes: per-home parameter overrides from the attributes file, ``"group.field" -> [n]``.
        names: the files, for messages.
    """

    system: dict[str, np.ndarray]
    homes: dict[str, np.ndarray]
    dates: list[_dt.date]
    home_ids: list[str]
    source_dt_h: float
    currency: str
    attributes: dict[str, list]
    names: tuple[str, str]

    @property
    def n_homes(self) -> int:
        return len(self.home_ids)

    @property
    def n_days(self) -> int:
        return len(self.dates)

    @property
    def has_ev(self) -> bool:
        """Whether the homes file has the EV columns."""
        return schema.EV_PLUGGED in self.homes

    @property
    def day_labels(self) -> list[str]:
        return [d.isoformat() for d in self.dates]

    def pv_peak_kwp(self) -> list[float]:
        """Each home's largest PV power in the data [kW] (a lower bound of its installed peak)."""
        return [float(x) for x in (self.homes[schema.PV] / self.source_dt_h).max(axis=(0, 2))]

    def parameter_overrides(self) -> dict[str, list]:
        """What the data says about each home, ``"group.field" -> [n]``: the attributes file, and the PV peak
        from the data where the file does not give it."""
        out = dict(self.attributes)
        out.setdefault("pv.p_peak_kwp", self.pv_peak_kwp())
        return out

    def scenario(
        self,
        params: SystemParams,
        *,
        ev: str = "auto",
        seed: int = 0,
        infeasible_days: str = "error",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> TensorDict:
        """The scenario for ``params`` (the files' series converted to ``params.dt_h``), validated.

        Args:
            params: the system (``n_homes`` must be the number of homes in the files).
            ev: ``"data"`` (the EV columns), ``"generator"`` (the generator's EV model on the data's calendar,
                seeded by ``seed``), ``"none"`` (no driving and never plugged in: for homes without an EV, whose
                ``ev.e_capacity_kwh`` is 0), or ``"auto"`` (``"data"`` when the file has the columns, else
                ``"generator"``).
            seed: seed of the generated EVs.
            infeasible_days: ``"error"`` (an EV day that no charging schedule serves is an error naming its date,
                home, reason and fix) or ``"drop"`` (such days are left out, each logged as a warning naming its
                date, home, reason and fix).
            dtype: floating dtype of the series.
            device: device of the returned TensorDict.

        Raises:
            ScenarioError: a wrong number of homes, EV columns asked for but absent, or an infeasible EV day (the
                message names the date, the home and the reason).
        """
        if ev not in EV_SOURCES:
            raise ScenarioError(f"ev = {ev!r}: must be one of {EV_SOURCES}")
        if params.n_homes != self.n_homes:
            shown = self.home_ids if self.n_homes <= 10 else self.home_ids[:10] + ["..."]
            raise ScenarioError(
                f"{self.names[1]}: {self.n_homes} homes {shown} but params.n_homes = {params.n_homes} "
                "(leave n_homes unset to take the fleet from the data)"
            )
        source = ("data" if self.has_ev else "generator") if ev == "auto" else ev
        if source == "data" and not self.has_ev:
            raise ScenarioError(
                f"{self.names[1]}: ev = 'data' but the file has no {list(HOME_EV_COLUMNS)} columns "
                "(use ev=generator for the generator's EV model, or ev=none for homes without an EV)"
            )
        factor = params.dt_h / self.source_dt_h
        k = factor if factor >= 1 else 1.0 / factor
        if abs(k - round(k)) > 1e-9:
            raise ScenarioError(
                f"cannot convert the source step of {self.source_dt_h * 60:g} min to params.dt_h = "
                f"{params.dt_h:g} h (needs a whole ratio)"
            )
        f64 = torch.float64
        system_t = {c: torch.tensor(_resample(v, factor, "intensive"), dtype=f64) for c, v in self.system.items()}
        homes_t = {
            c: torch.tensor(_resample(self.homes[c], factor, "energy"), dtype=f64) for c in (schema.DEMAND, schema.PV)
        }
        n_days, n, T = self.n_days, self.n_homes, params.n_steps
        if source == "data":
            homes_t[schema.EV_DRIVING] = torch.tensor(_resample(self.homes[schema.EV_DRIVING], factor, "energy"))
            plugged = _resample(self.homes[schema.EV_PLUGGED], factor, "plugged")
            homes_t[schema.EV_PLUGGED] = torch.tensor(plugged, dtype=torch.bool)
        elif source == "generator":
            homes_t.update(generated_ev(params, self.dates, seed))
        else:
            homes_t[schema.EV_PLUGGED] = torch.zeros(n_days, n, T, dtype=torch.bool)
            homes_t[schema.EV_DRIVING] = torch.zeros(n_days, n, T, dtype=f64)
        homes_t[schema.EV_DRIVING] = homes_t[schema.EV_DRIVING].to(f64)
        scenario = TensorDict(
            {
                **system_t,
                **calendar(self.dates),
                schema.HOMES: TensorDict(homes_t, batch_size=[n_days, n]),
            },
            batch_size=[n_days],
        )
        if infeasible_days not in INFEASIBLE_DAYS:
            raise ScenarioError(f"infeasible_days = {infeasible_days!r}: must be one of {INFEASIBLE_DAYS}")
        labels = self.day_labels
        if infeasible_days == "drop":
            scenario, labels = self._without_infeasible_ev_days(scenario, params)
        validate_scenario(scenario, params, day_labels=labels, home_labels=self.home_ids)
        return _cast(scenario, dtype).to(device)

    def _without_infeasible_ev_days(self, scenario: TensorDict, params: SystemParams) -> tuple[TensorDict, list]:
        """The scenario without the days where some home's EV cannot be served; each is logged with its fix."""
        reason, _ = ev_infeasibility(scenario, params)
        bad = (reason != ev_physics.FEASIBLE).any(-1)
        for d in bad.nonzero().flatten().tolist():
            i = int((reason[d] != ev_physics.FEASIBLE).nonzero()[0])
            code = int(reason[d, i])
            log.warning(
                "%s left out: home %s, %s: %s (fix: %s)",
                self.day_labels[d],
                self.home_ids[i],
                schema.EV_DRIVING,
                ev_physics.REASONS[code],
                EV_FIXES[code],
            )
        if bool(bad.all()):
            raise ScenarioError(f"{self.names[1]}: every day has an infeasible EV day; nothing is left (see the log)")
        keep = (~bad).nonzero().flatten()
        return scenario[keep], [self.day_labels[d] for d in keep.tolist()]


def calendar(dates: Sequence[_dt.date]) -> dict[str, torch.Tensor]:
    """The calendar keys of a scenario of ``dates`` (day of week, day of year, ``date`` as YYYYMMDD)."""
    return {
        schema.DAY_OF_WEEK: torch.tensor([d.weekday() for d in dates], dtype=torch.int64),
        schema.DAY_OF_YEAR: torch.tensor([d.timetuple().tm_yday - 1 for d in dates], dtype=torch.int64),
        schema.DATE: torch.tensor([schema.date_code(d) for d in dates], dtype=torch.int64),
    }


def generated_ev(params: SystemParams, dates: Sequence[_dt.date], seed: int) -> dict[str, torch.Tensor]:
    """The generator's EV days (plug-in and driving ``[days, n, T]``) on a real calendar.

    The generator runs once over the consecutive days from the first to the last date, starting on the first
    date (so weekdays and weekends are the data's, and a date always gets the same car for a seed); the dates of
    the data are then picked from it.
    """
    span = (dates[-1] - dates[0]).days + 1
    generated = generate_scenario(params, span, seed, start_date=dates[0], dtype=torch.float64)
    index = torch.tensor([(d - dates[0]).days for d in dates])
    homes = generated.get(schema.HOMES)
    return {k: homes.get(k)[index] for k in HOME_EV_COLUMNS}


def read_csv_data(
    system_csv: PathLike,
    homes_csv: PathLike,
    *,
    attributes_csv: PathLike | None = None,
    timestamps: str = "start",
    currency: str | None = None,
) -> CsvData:
    """Read and check the CSV files (layout: module docstring) without any parameters.

    Args:
        system_csv: path of the system series file.
        homes_csv: path of the per-home series file.
        attributes_csv: optional path of the home attributes file.
        timestamps: ``"start"`` (each timestamp is its step's start) or ``"end"`` (hour-ending stamps, e.g.
            01:00 .. 24:00 / next day 00:00: each is moved back by one source step).
        currency: the expected currency (e.g. ``"EUR"``); ``None``: whatever the price column names.

    Raises:
        ScenarioError: for a wrong or missing column, a bad timestamp, an unsupported resolution, a duplicated
            timestamp, a partial day, a home missing on a day, a missing, non-numeric or negative value, carbon in
            kg/kWh, driving while plugged in, a currency that contradicts ``currency``, or a bad attribute; the
            message names the file, the day (date), the home and the column.
    """
    if timestamps not in TIMESTAMP_CONVENTIONS:
        raise ScenarioError(f"timestamps = {timestamps!r}: must be one of {TIMESTAMP_CONVENTIONS}")
    sys_name, homes_name = f"system CSV {os.fspath(system_csv)!r}", f"homes CSV {os.fspath(homes_csv)!r}"
    system_raw = _read_frame(system_csv, "system CSV")
    price_columns = [c for c in system_raw.columns if PRICE_COLUMN.match(c)]
    if len(price_columns) > 1:
        raise ScenarioError(f"{sys_name}: several price columns {price_columns}; give one")
    found = PRICE_COLUMN.match(price_columns[0]).group(1).upper() if price_columns else None
    if found is not None:
        system_raw = system_raw.rename(columns={price_columns[0]: schema.PRICE})
        if currency is not None and currency.upper() != found:
            raise ScenarioError(
                f"{sys_name}: the price column {price_columns[0]!r} is in {found} but the currency is declared as "
                f"{currency.upper()} (data.currency)"
            )
    system = _read(system_csv, SYSTEM_COLUMNS, SYSTEM_OPTIONAL_COLUMNS, "system CSV", frame=system_raw)
    homes_raw = _read_frame(homes_csv, "homes CSV")
    ev_present = [c for c in HOME_EV_COLUMNS if c in homes_raw.columns]
    if len(ev_present) == 1:
        missing = [c for c in HOME_EV_COLUMNS if c not in ev_present]
        raise ScenarioError(
            f"homes CSV {os.fspath(homes_csv)!r}: has {ev_present} but not {missing}: give both EV columns or neither"
        )
    homes = _read(homes_csv, HOME_COLUMNS, HOME_EV_COLUMNS, "homes CSV", frame=homes_raw)
    has_ev = bool(ev_present)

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
    if len(sys_ts) < 2:
        raise ScenarioError(f"{sys_name}: a single row cannot give the resolution; need whole days")
    diffs = np.diff(sys_ts.to_numpy()).astype("timedelta64[s]").astype(np.int64)
    step_s = int(diffs.min())
    shift = pd.Timedelta(seconds=step_s) if timestamps == "end" else pd.Timedelta(0)
    sys_ts = sys_ts - shift
    seconds_of_day = sys_ts.dt.hour.to_numpy() * 3600 + sys_ts.dt.minute.to_numpy() * 60 + sys_ts.dt.second.to_numpy()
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
        hint = "" if timestamps == "end" else " (hour-ending stamps 01:00..24:00? read them with timestamps=end)"
        _fail(f"{sys_name}: partial days (only whole days can be loaded){hint}", lines, len(lines))
    day_dates = list(per_date.index)
    n_days = len(day_dates)
    day_labels = [d.date().isoformat() for d in day_dates]

    def sys_where(r: int) -> str:
        return f"day {sys_ts[r].date().isoformat()} {_clock(sys_ts[r])}"

    # ---------------------------------------------------------------- homes: ids, timestamps, completeness
    home_ts = _timestamps(homes, homes_name) - shift
    home_ids = homes[HOME].fillna("").astype(str).str.strip().to_numpy()
    if (home_ids == "").any():
        rows = np.flatnonzero(home_ids == "")
        _fail(
            f"{homes_name}: missing home id",
            [f"row {r + 2}" for r in rows[:MAX_REPORTED_FAILURES]],
            len(rows),
        )
    labels = _home_order(home_ids)
    n_homes = len(labels)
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
    counts = np.bincount(flat, minlength=n_homes * n_ts).reshape(n_homes, n_ts)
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
    missing_steps = (counts == 0).reshape(n_homes, n_days, src_steps).sum(-1)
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
    energy_columns = (schema.DEMAND, schema.PV, *((schema.EV_DRIVING,) if has_ev else ()))
    home_values = {c: _numeric(homes, c, homes_where, homes_name) for c in energy_columns}
    for column in _NON_NEGATIVE:
        if column in sys_values:
            _check_non_negative(sys_values[column], column, sys_where, sys_name)
        elif column in home_values:
            _check_non_negative(home_values[column], column, homes_where, homes_name)
    carbon_max = float(sys_values[schema.CARBON].max())
    if 0.0 < carbon_max < CARBON_KG_LIMIT_G_PER_KWH:
        raise ScenarioError(
            f"{sys_name}, {schema.CARBON}: the largest value is {carbon_max:g}, which can only be kg/kWh; the column "
            f"must be in g/kWh (grams of CO2 per kWh, grids run at about 20-900): multiply it by 1000"
        )
    if has_ev:
        plugged = _plugged(homes, homes_where, homes_name)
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
        home_values[schema.EV_PLUGGED] = plugged

    def home_array(values: np.ndarray) -> np.ndarray:
        return values.reshape(n_homes, n_days, src_steps).transpose(1, 0, 2)

    attributes = {} if attributes_csv is None else _attributes(attributes_csv, labels)
    return CsvData(
        system={c: v.reshape(n_days, src_steps) for c, v in sys_values.items() if c in _INTENSIVE},
        homes={c: home_array(v) for c, v in home_values.items()},
        dates=[d.date() for d in day_dates],
        home_ids=labels,
        source_dt_h=src_dt_h,
        currency=found or (currency.upper() if currency else "GBP"),
        attributes=attributes,
        names=(sys_name, homes_name),
    )


def _attributes(path: PathLike, labels: list[str]) -> dict[str, list]:
    """Per-home parameter overrides from the attributes file (module docstring), in the order of ``labels``."""
    name = f"home attributes CSV {os.fspath(path)!r}"
    frame = _read(path, (HOME,), tuple(ATTRIBUTE_COLUMNS), "home attributes CSV")
    ids = frame[HOME].fillna("").astype(str).str.strip()
    duplicated = sorted(set(ids[ids.duplicated()]))
    if duplicated:
        raise ScenarioError(f"{name}: home(s) {duplicated} appear more than once")
    unknown = sorted(set(ids) - set(labels))
    missing = [h for h in labels if h not in set(ids)]
    if unknown or missing:
        parts = ([f"homes {unknown} are not in the homes CSV"] if unknown else []) + (
            [f"homes {missing} of the homes CSV have no row"] if missing else []
        )
        raise ScenarioError(f"{name}: " + "; ".join(parts))
    frame = frame.set_index(ids).loc[labels]
    out: dict[str, list] = {}
    for column, (group, field, kind) in ATTRIBUTE_COLUMNS.items():
        if column not in frame.columns:
            continue
        raw = frame[column]
        if kind is bool:
            text = raw.fillna("").astype(str).str.strip()
            bad = ~(text.isin(_PLUGGED_TRUE) | text.isin(_PLUGGED_FALSE))
            values = text.isin(_PLUGGED_TRUE).tolist()
        else:
            numbers = _parse_float64(raw)
            bad = pd.Series(~np.isfinite(numbers) | (numbers < 0), index=raw.index)
            values = numbers.tolist()
        if bad.any():
            home = bad[bad].index[0]
            raise ScenarioError(f"{name}, home {home}, {column}: invalid value {raw.loc[home]!r}")
        out[f"{group}.{field}"] = values
    return out


def load_csv_scenario(
    system_csv: PathLike,
    homes_csv: PathLike,
    params: SystemParams,
    *,
    attributes_csv: PathLike | None = None,
    timestamps: str = "start",
    currency: str | None = None,
    ev: str = "auto",
    seed: int = 0,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> TensorDict:
    """Load and validate a scenario from the CSV files (layout: module docstring) for ``params``.

    :func:`read_csv_data` then :meth:`CsvData.scenario`; the attributes file's values are checked, not applied
    (apply them to the parameters with :meth:`CsvData.parameter_overrides`, as the data sources do).

    Returns:
        The scenario (docs/scenarios.md), one day per date in the files, in date order; the calendar (day of week,
        day of year, ``date``) comes from the dates.

    Raises:
        ScenarioError: as :func:`read_csv_data` and :meth:`CsvData.scenario`; the message names the file, the day
            (date), the home and the column.
    """
    data = read_csv_data(system_csv, homes_csv, attributes_csv=attributes_csv, timestamps=timestamps, currency=currency)
    return data.scenario(params, ev=ev, seed=seed, dtype=dtype, device=device)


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

    Dates come from the scenario's ``date`` (or, without one, from ``day_of_year`` in ``year``, moving on to the
    next year when ``day_of_year`` decreases from one day to the next); homes are written with ids
    ``0 .. n_homes - 1``; the step is ``params.dt_h``.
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
    if schema.DATE in scenario.keys():
        dates = [_dt.datetime.combine(schema.date_of(c), _dt.time()) for c in scenario.get(schema.DATE).tolist()]
    else:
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
