"""Local observations of each home and the global state for a mixer.

A home observes the public grid-cost (and weather) forecast plus its own series and state, never another home's. The
series are what the homes are told before the day (the scenario's ``forecast`` part,
:mod:`local_flex.scenario.forecasts`; without one, the day itself: perfect information). Features are named; the
configuration picks them (:class:`ObservationConfig`). Every feature is scaled by a fixed documented constant
(docs/environment.md), never by statistics of the data, so that a policy trained on one scenario reads another the
same way. A feature of a device that no home of the fleet has reads as zeros, so an actor's observation layout does
not depend on the fleet.

- ``forecast``: per-step series over a horizon, ``[B, n, C, H]``; in hourly mode the window starts at the
  current step and is zero-padded past the end of the day; in day-ahead mode it is the whole day.
- ``local``: per-home scalars, ``[B, n, k]``.
- ``state``: the mean over homes of both, flattened, ``[B, C * H + k]`` (its size does not grow with ``n``; the
  public channels are the same for every home, so their mean is the series itself); with an LV feeder also the
  feeder's state over the horizon (``+ H``: the lowest voltage at any home with every home at its base import, for
  the mixer and the critic in training, never a home's observation); optionally ``state_full``, the concatenation
  of every home's observation ``[B, n * (C * H + k)]``.

With an LV feeder a home may also observe what its own meter measures (never another home's data): the voltage at
its connection point over the last step (``voltage``, hourly) and how much its own voltage drops per kW it draws
(``feeder_sensitivity``, both modes). Neither is observed by default.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from local_flex.scenario import schema
from local_flex.system import DayTables
from local_flex.system.devices import DEVICE_TYPES

# Forecast channels: name -> (public, function of the tables giving [days, 1 or n, T]).
_GRID_COST_SCALE = 0.2  # GBP/kWh
_CARBON_SCALE = 250.0  # g/kWh
_TEMPERATURE_SCALE = 10.0  # K
_POWER_SCALE = 1.0  # kW (energies per step are divided by dt_h first)
_DRIVING_SCALE = 5.0  # kW
_VOLTAGE_SCALE = 0.06  # pu: (v - 1) / 0.06 is -1 at the GB lower limit of 0.94 pu
_SENSITIVITY_SCALE = 0.001  # pu^2/kW: the IEEE feeder's homes lie at 0.0003-0.0016


# Every series is read from what the homes are told (DayTables.observed: the forecast, or the day itself).
def _system(tables: DayTables, column: int, scale: float) -> torch.Tensor:
    return (tables.observed_system[..., column] / scale).unsqueeze(1)


def _scenario(tables: DayTables, key: str, scale: float, offset: float = 0.0) -> torch.Tensor:
    return ((tables.observed[key] - offset) / scale).unsqueeze(1)


def _home(tables: DayTables, key: str, scale: float, dt_h: float) -> torch.Tensor:
    return tables.observed[schema.HOMES][key].to(tables.dtype) / (scale * dt_h)


def _required(tables: DayTables, dt_h: float) -> torch.Tensor:
    t_required = tables.model.homes["t_required_degc"].to(device=tables.device, dtype=tables.dtype)  # [n, T]
    return ((t_required - 18.0) / 2.0).expand(tables.n_days, -1, -1)


FORECAST_FEATURES: dict[str, tuple[bool, Callable[[DayTables, float], torch.Tensor]]] = {
    "grid_cost": (True, lambda tb, dt: _system(tb, 2, _GRID_COST_SCALE)),
    "price": (True, lambda tb, dt: _system(tb, 0, _GRID_COST_SCALE)),
    "carbon": (True, lambda tb, dt: _scenario(tb, schema.CARBON, _CARBON_SCALE)),
    "t_out": (True, lambda tb, dt: _scenario(tb, schema.T_OUT, _TEMPERATURE_SCALE)),
    "demand": (False, lambda tb, dt: _home(tb, schema.DEMAND, _POWER_SCALE, dt)),
    "pv": (False, lambda tb, dt: _home(tb, schema.PV, _POWER_SCALE, dt)),
    "ev_plugged": (False, lambda tb, dt: _home(tb, schema.EV_PLUGGED, 1.0, 1.0)),
    "ev_driving": (False, lambda tb, dt: _home(tb, schema.EV_DRIVING, _DRIVING_SCALE, dt)),
    "t_required": (False, _required),
}

SYSTEM_HOURLY_FEATURES = ("grid_cost_position", "time_of_day")
"""Hourly features of every home that no device owns."""
NETWORK_DAY_FEATURES = ("feeder_sensitivity",)
"""Local features of the LV feeder in both modes: how much the home's own squared voltage drops per kW of its own
import (its connection's impedance to the transformer, which its meter measures), ``/ 0.001 pu^2/kW``; 0 without a
feeder."""
NETWORK_HOURLY_FEATURES = ("voltage", *NETWORK_DAY_FEATURES)
"""Hourly features of the LV feeder: also the voltage the home's meter measured over the last step,
``(v - 1) / 0.06`` (before the first step: with every home at its base import); 0 without a feeder."""
_DEVICE_HOURLY = {name: dev for dev in DEVICE_TYPES for name in dev.hourly_features(1.0)}
HOURLY_LOCAL_FEATURES = SYSTEM_HOURLY_FEATURES + tuple(_DEVICE_HOURLY) + NETWORK_HOURLY_FEATURES

# Day-ahead local scalars: name -> (owning device or None, function of the tables giving [days, n]).
_DAY_SERIES = {
    "demand_day": (None, lambda tb: tb.observed[schema.HOMES][schema.DEMAND].sum(-1) / 10.0),
    "driving_day": ("ev", lambda tb: tb.observed[schema.HOMES][schema.EV_DRIVING].sum(-1) / 10.0),
    "pv_day": (None, lambda tb: tb.observed[schema.HOMES][schema.PV].sum(-1) / 3.0),
    "pv_peak": (None, lambda tb: tb.constants["p_peak_kwp"].expand(tb.n_days, -1) / 2.5),
}
_DEVICE_DAY = {name: dev for dev in DEVICE_TYPES for name in dev.day_features()}
DAY_AHEAD_LOCAL_FEATURES = tuple(
    ["ev_capacity", "pv_peak", "has_heating", "demand_day", "driving_day", "pv_day"]
    + [n for n in _DEVICE_DAY if n not in ("ev_capacity", "has_heating")]
    + list(NETWORK_DAY_FEATURES)
)

DEFAULT_HOURLY_LOCAL = ("time_of_day", "ev_energy", "ev_plugged_now", "t_mass", "flex_queue", "flex_due")
DEFAULT_DAY_AHEAD_LOCAL = ("ev_capacity", "pv_peak", "has_heating")
"""The paper's defaults; a feature whose device no home has is dropped, and each device outside the paper's three
adds its own ``default_features`` (e.g. the home battery's energy)."""


@dataclass(frozen=True)
class ObservationConfig:
    """Which features each home observes.

    Attributes:
        forecast: names of forecast channels (keys of ``FORECAST_FEATURES``).
        local: names of local scalars (``HOURLY_LOCAL_FEATURES`` or ``DAY_AHEAD_LOCAL_FEATURES`` by mode);
            ``None``: the mode's default for the fleet's devices.
        horizon_steps: forecast length ``H``; ``None`` means a whole day ``T``.
        full_state: also emit ``state_full``.
    """

    forecast: tuple[str, ...] = ("grid_cost",)
    local: tuple[str, ...] | None = None
    horizon_steps: int | None = None
    full_state: bool = False

    def local_features(self, mode: str, device_names: tuple[str, ...] | None = None) -> tuple[str, ...]:
        """The local features in ``mode`` (for a fleet with the devices ``device_names``; ``None``: all)."""
        if self.local is not None:
            return tuple(self.local)
        present = set(device_names) if device_names is not None else {d.name for d in DEVICE_TYPES}
        if mode == "hourly":
            owners = {**{n: None for n in SYSTEM_HOURLY_FEATURES}, **{n: d.name for n, d in _DEVICE_HOURLY.items()}}
            base = DEFAULT_HOURLY_LOCAL
        else:
            owners = {**{n: o for n, (o, _) in _DAY_SERIES.items()}, **{n: d.name for n, d in _DEVICE_DAY.items()}}
            base = DEFAULT_DAY_AHEAD_LOCAL
        chosen = [n for n in base if owners[n] is None or owners[n] in present]
        for dev in DEVICE_TYPES:
            if dev.name in present:
                chosen += [n for n in dev.default_features(mode) if n not in chosen]
        return tuple(chosen)

    def validate(self, mode: str, n_steps: int) -> None:
        if not self.forecast:
            raise ValueError("observation.forecast = []: at least one forecast channel is needed (e.g. 'grid_cost')")
        for name in self.forecast:
            if name not in FORECAST_FEATURES:
                raise ValueError(f"observation.forecast: unknown channel {name!r}; valid: {sorted(FORECAST_FEATURES)}")
        valid_local = HOURLY_LOCAL_FEATURES if mode == "hourly" else DAY_AHEAD_LOCAL_FEATURES
        local = self.local_features(mode)
        for name in local:
            if name not in valid_local:
                raise ValueError(
                    f"observation.local: unknown feature {name!r} in {mode} mode; valid: {list(valid_local)}"
                )
        horizon = self.horizon_steps
        if horizon is not None and not (1 <= horizon <= n_steps):
            raise ValueError(f"observation.horizon_steps = {horizon!r}: must lie in [1, {n_steps}]")
        if mode == "day_ahead" and horizon not in (None, n_steps):
            raise ValueError("observation.horizon_steps: the day-ahead forecast always covers the whole day")


class ObservationBuilder:
    """Computes observations for slots given their day indices, the step and the home state."""

    def __init__(self, tables: DayTables, config: ObservationConfig, mode: str, dt_h: float):
        config.validate(mode, tables.n_steps)
        self.tables, self.config, self.mode, self.dt_h = tables, config, mode, dt_h
        present = tuple(d.name for d in tables.model.devices)
        self.local_names = config.local_features(mode, present)
        self.horizon = config.horizon_steps or tables.n_steps
        n_steps = tables.n_steps
        public = [n for n in config.forecast if FORECAST_FEATURES[n][0]]
        private = [n for n in config.forecast if not FORECAST_FEATURES[n][0]]
        self.channels = tuple(public + private)
        """Channel order of ``forecast``: the public channels first, then the home's own, each in config order."""
        pad = self.horizon

        def stacked(names: list[str]) -> torch.Tensor | None:
            if not names:
                return None
            series = [
                FORECAST_FEATURES[n][1](tables, dt_h).expand(-1, tables.n_homes if n in private else 1, -1)
                for n in names
            ]
            x = torch.stack(series, dim=2)  # [D, n|1, C, T]
            x = torch.cat([x, torch.zeros_like(x[..., :pad])], dim=-1)  # zero-padded past the day
            # [D, T + 1, n|1, C, H] view of every window start.
            return x.unfold(-1, self.horizon, 1)[..., : n_steps + 1, :].permute(0, 3, 1, 2, 4)

        public_windows = stacked(public)
        # The public windows are small ([days, T + 1, 1, C, H]): stored contiguous for fast row selection.
        self._public_windows = None if public_windows is None else public_windows.flatten(0, 1).contiguous()
        self._private_windows = stacked(private)
        # Today's grid cost at this step within the day's range (0 = cheapest hour, 1 = dearest): day-ahead prices
        # are public, so a home knows where the current hour stands. Padded with one step past the end of the day.
        c_grid = tables.observed_system[..., 2]
        low, high = c_grid.amin(-1, keepdim=True), c_grid.amax(-1, keepdim=True)
        position = torch.where(high > low, (c_grid - low) / (high - low).clamp(min=1e-12), torch.zeros_like(c_grid))
        self._cost_position = torch.cat([position, position[:, -1:]], -1).flatten()
        self._hourly = {}
        for dev in tables.model.devices:
            self._hourly.update(dev.hourly_features(dt_h))
        feeder = tables.model.feeder
        self._sensitivity = torch.zeros(tables.n_homes, dtype=tables.dtype, device=tables.device)
        if feeder is not None:
            own = torch.as_tensor(feeder.own_sensitivity_pu2_per_kw / _SENSITIVITY_SCALE)
            self._sensitivity = own.to(device=tables.device, dtype=tables.dtype)
        if mode == "day_ahead":
            self._day_local = _stacked(
                [self._day_feature(n) for n in self.local_names],
                like=torch.zeros(tables.n_days, tables.n_homes, dtype=tables.dtype, device=tables.device),
            )
        # The mixer's (and critic's) view of the feeder in training, never a home's observation: over the horizon,
        # the lowest voltage at any home with every home at its base import, (v - 1) / 0.06.
        self._feeder_windows = None
        if feeder is not None:
            base = tables.home_channel("fixed_kwh") - tables.home_channel("pv_kwh")  # [D, n, T]
            v_min = tables.model.feeder.flow(base.transpose(-1, -2)).v_pu.amin(-1)  # [D, T]
            x = torch.cat([(v_min - 1.0) / _VOLTAGE_SCALE, torch.zeros_like(v_min[:, :pad])], dim=-1)
            self._feeder_windows = x.unfold(-1, self.horizon, 1)[:, : n_steps + 1].flatten(0, 1).contiguous()

    def _day_feature(self, name: str) -> torch.Tensor:
        """A day-ahead local feature ``[days, n]`` (zeros for a device no home has)."""
        tables = self.tables
        if name in NETWORK_DAY_FEATURES:
            return self._sensitivity.expand(tables.n_days, -1)
        owner = _DAY_SERIES[name][0] if name in _DAY_SERIES else _DEVICE_DAY[name].name
        if owner is not None and not tables.model.has(owner):
            return torch.zeros(tables.n_days, tables.n_homes, dtype=tables.dtype, device=tables.device)
        if name in _DAY_SERIES:
            value = _DAY_SERIES[name][1](tables)
        else:
            value = _DEVICE_DAY[name].day_features()[name](tables.constants).expand(tables.n_days, -1)
        return value.to(device=tables.device, dtype=tables.dtype)

    @property
    def n_forecast(self) -> int:
        return len(self.config.forecast)

    @property
    def n_local(self) -> int:
        return len(self.local_names)

    @property
    def state_size(self) -> int:
        feeder = self.horizon if self._feeder_windows is not None else 0
        return self.n_forecast * self.horizon + self.n_local + feeder

    def _forecast(self, day: torch.Tensor, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Forecast windows ``[B, n, C, H]`` starting at ``step`` of the days ``day`` (both ``[B]``), and their
        mean over homes ``[B, C, H]`` (the public part is computed once, not per home)."""
        n = self.tables.n_homes
        parts, means = [], []
        if self._public_windows is not None:
            rows = self._public_windows.index_select(0, day * (self.tables.n_steps + 1) + step)  # [B, 1, C, H]
            parts.append(rows.expand(-1, n, -1, -1))
            means.append(rows[:, 0])
        if self._private_windows is not None:
            own = self._private_windows[day, step]
            parts.append(own)
            means.append(own.mean(1))
        if len(parts) == 1:
            return parts[0], means[0]
        return torch.cat(parts, dim=2), torch.cat(means, dim=1)

    def observe(self, day: torch.Tensor, step: torch.Tensor, local: torch.Tensor) -> dict[str, torch.Tensor]:
        """Observation, global state (and full state) for the slots' days at ``step`` with ``local`` scalars."""
        forecast, forecast_mean = self._forecast(day, step)
        state = [forecast_mean.flatten(1), local.mean(1)]
        if self._feeder_windows is not None:
            state.append(self._feeder_windows.index_select(0, day * (self.tables.n_steps + 1) + step))
        out = {"forecast": forecast, "local": local, "state": torch.cat(state, dim=-1)}
        if self.config.full_state:
            out["state_full"] = torch.cat([forecast.flatten(2), local], dim=-1).flatten(1)
        return out

    def hourly_local(self, day: torch.Tensor, step: torch.Tensor, state, windows) -> torch.Tensor:
        """Local scalars ``[B, n, k]`` in hourly mode."""
        c = self.tables.constants
        b, n = day.shape[0], self.tables.n_homes
        dtype, device = self.tables.dtype, self.tables.device

        def feature(name: str) -> torch.Tensor:
            if name == "grid_cost_position":
                return (
                    self._cost_position.index_select(0, day * (self.tables.n_steps + 1) + step)
                    .unsqueeze(-1)
                    .expand(b, n)
                )
            if name == "time_of_day":
                return (step.to(dtype) / self.tables.n_steps).unsqueeze(-1).expand(b, n)
            if name in self._hourly:
                return self._hourly[name](state, windows, c)
            if name == "voltage" and "voltage_pu" in state:
                return (state["voltage_pu"] - 1.0) / _VOLTAGE_SCALE
            if name == "feeder_sensitivity":
                return self._sensitivity.expand(b, n)
            return torch.zeros(b, n, dtype=dtype, device=device)  # a device (or a feeder) the fleet does not have

        empty = torch.zeros(b, n, dtype=dtype, device=device)
        return _stacked([feature(name) for name in self.local_names], like=empty)

    def day_local(self, day: torch.Tensor) -> torch.Tensor:
        """Local scalars ``[B, n, k]`` in day-ahead mode."""
        return self._day_local[day]


def _stacked(features: list[torch.Tensor], like: torch.Tensor) -> torch.Tensor:
    """The local features ``[..., k]`` (``k = 0``: no local scalar, as in the paper's information setting)."""
    if not features:
        return like.new_zeros((*like.shape, 0))
    return torch.stack(features, dim=-1)
