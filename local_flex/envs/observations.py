"""Local observations of each home and the global state for a mixer.

A home observes the public grid-cost (and weather) forecast plus its own series and state, never another
home's. Features are named; the configuration picks them (:class:`ObservationConfig`). Every feature is scaled by a
fixed documented constant (docs/environment.md), never by statistics of the data, so that a policy trained on
one scenario reads another the same way.

- ``forecast``: per-step series over a horizon, ``[B, n, C, H]``; in hourly mode the window starts at the
  current step and is zero-padded past the end of the day; in day-ahead mode it is the whole day.
- ``local``: per-home scalars, ``[B, n, k]``.
- ``state``: the mean over homes of both, flattened, ``[B, C * H + k]`` (its size does not grow with ``n``; the
  public channels are the same for every home, so their mean is the series itself); optionally ``state_full``,
  the concatenation of every home's observation ``[B, n * (C * H + k)]``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from local_flex.envs.day_tables import DayTables
from local_flex.scenario import schema

# Forecast channels: name -> (public, function of the tables giving [days, 1 or n, T]).
_GRID_COST_SCALE = 0.2  # GBP/kWh
_CARBON_SCALE = 250.0  # g/kWh
_TEMPERATURE_SCALE = 10.0  # K
_POWER_SCALE = 1.0  # kW (energies per step are divided by dt_h first)
_DRIVING_SCALE = 5.0  # kW


def _system(tables: DayTables, column: int, scale: float) -> torch.Tensor:
    return (tables.system[..., column] / scale).unsqueeze(1)


def _scenario(tables: DayTables, key: str, scale: float, offset: float = 0.0) -> torch.Tensor:
    return ((tables.scenario[key] - offset) / scale).unsqueeze(1)


def _home(tables: DayTables, key: str, scale: float, dt_h: float) -> torch.Tensor:
    return tables.scenario[schema.HOMES][key].to(tables.home.dtype) / (scale * dt_h)


FORECAST_FEATURES: dict[str, tuple[bool, Callable[[DayTables, float], torch.Tensor]]] = {
    "grid_cost": (True, lambda tb, dt: _system(tb, 2, _GRID_COST_SCALE)),
    "price": (True, lambda tb, dt: _system(tb, 0, _GRID_COST_SCALE)),
    "carbon": (True, lambda tb, dt: _scenario(tb, schema.CARBON, _CARBON_SCALE)),
    "t_out": (True, lambda tb, dt: _scenario(tb, schema.T_OUT, _TEMPERATURE_SCALE)),
    "demand": (False, lambda tb, dt: _home(tb, schema.DEMAND, _POWER_SCALE, dt)),
    "pv": (False, lambda tb, dt: _home(tb, schema.PV, _POWER_SCALE, dt)),
    "ev_plugged": (False, lambda tb, dt: _home(tb, schema.EV_PLUGGED, 1.0, 1.0)),
    "ev_driving": (False, lambda tb, dt: _home(tb, schema.EV_DRIVING, _DRIVING_SCALE, dt)),
    "t_required": (False, lambda tb, dt: (tb.home_channel("t_required_degc") - 18.0) / 2.0),
}

HOURLY_LOCAL_FEATURES = (
    "grid_cost_position",
    "time_of_day",
    "ev_energy",
    "ev_plugged_now",
    "ev_delta_min",
    "ev_delta_max",
    "t_mass",
    "heat_min",
    "heat_max",
    "flex_queue",
    "flex_due",
)
DAY_AHEAD_LOCAL_FEATURES = ("ev_capacity", "pv_peak", "has_heating", "demand_day", "driving_day", "pv_day")


@dataclass(frozen=True)
class ObservationConfig:
    """Which features each home observes.

    Attributes:
        forecast: names of forecast channels (keys of ``FORECAST_FEATURES``).
        local: names of local scalars (``HOURLY_LOCAL_FEATURES`` or ``DAY_AHEAD_LOCAL_FEATURES`` by mode).
        horizon_steps: forecast length ``H``; ``None`` means a whole day ``T``.
        full_state: also emit ``state_full``.
    """

    forecast: tuple[str, ...] = ("grid_cost",)
    local: tuple[str, ...] | None = None
    horizon_steps: int | None = None
    full_state: bool = False

    def local_features(self, mode: str) -> tuple[str, ...]:
        if self.local is not None:
            return tuple(self.local)
        if mode == "hourly":
            return ("time_of_day", "ev_energy", "ev_plugged_now", "t_mass", "flex_queue", "flex_due")
        return ("ev_capacity", "pv_peak", "has_heating")

    def validate(self, mode: str, n_steps: int) -> None:
        if not self.forecast:
            raise ValueError("observation.forecast: at least one forecast channel is needed (e.g. 'grid_cost')")
        for name in self.forecast:
            if name not in FORECAST_FEATURES:
                raise ValueError(f"observation.forecast: unknown channel {name!r}; valid: {sorted(FORECAST_FEATURES)}")
        valid_local = HOURLY_LOCAL_FEATURES if mode == "hourly" else DAY_AHEAD_LOCAL_FEATURES
        local = self.local_features(mode)
        if not local:
            raise ValueError("observation.local: at least one local feature is needed")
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
        self.local_names = config.local_features(mode)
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
        c_grid = tables.system[..., 2]
        low, high = c_grid.amin(-1, keepdim=True), c_grid.amax(-1, keepdim=True)
        position = torch.where(high > low, (c_grid - low) / (high - low).clamp(min=1e-12), torch.zeros_like(c_grid))
        self._cost_position = torch.cat([position, position[:, -1:]], -1).flatten()
        c = tables.constants
        self._inv_capacity = torch.where(c.e_capacity_kwh > 0, 1.0 / c.e_capacity_kwh.clamp(min=1e-9), 0.0)
        self._ev_step_scale = 1.0 / (7.0 * dt_h)
        self._heat_scale = 1.0 / (2.5 * dt_h)
        self._flex_scale = 1.0 / (0.2 * dt_h)
        if mode == "day_ahead":
            homes = tables.scenario[schema.HOMES]
            day_features = {
                "ev_capacity": c.e_capacity_kwh.expand(tables.n_days, -1) / 39.0,
                "pv_peak": c.p_peak_kwp.expand(tables.n_days, -1) / 2.5,
                "has_heating": c.has_heating.to(tables.home.dtype).expand(tables.n_days, -1),
                "demand_day": homes[schema.DEMAND].sum(-1) / 10.0,
                "driving_day": homes[schema.EV_DRIVING].sum(-1) / 10.0,
                "pv_day": homes[schema.PV].sum(-1) / 3.0,
            }
            self._day_local = torch.stack(
                [day_features[n].to(tables.home.dtype) for n in self.local_names], dim=-1
            )  # [D, n, k]

    @property
    def n_forecast(self) -> int:
        return len(self.config.forecast)

    @property
    def n_local(self) -> int:
        return len(self.local_names)

    @property
    def state_size(self) -> int:
        return self.n_forecast * self.horizon + self.n_local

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
        out = {
            "forecast": forecast,
            "local": local,
            "state": torch.cat([forecast_mean.flatten(1), local.mean(1)], dim=-1),
        }
        if self.config.full_state:
            out["state_full"] = torch.cat([forecast.flatten(2), local], dim=-1).flatten(1)
        return out

    def hourly_local(
        self, day: torch.Tensor, step: torch.Tensor, state, windows, plugged: torch.Tensor
    ) -> torch.Tensor:
        """Local scalars ``[B, n, k]`` in hourly mode."""
        b, n = state.e_ev_kwh.shape
        values = {
            "grid_cost_position": lambda: (
                self._cost_position.index_select(0, day * (self.tables.n_steps + 1) + step).unsqueeze(-1).expand(b, n)
            ),
            "time_of_day": lambda: (step.to(state.e_ev_kwh.dtype) / self.tables.n_steps).unsqueeze(-1).expand(b, n),
            "ev_energy": lambda: state.e_ev_kwh * self._inv_capacity,
            "ev_plugged_now": lambda: plugged,
            "ev_delta_min": lambda: windows.ev_delta_min_kwh * self._ev_step_scale,
            "ev_delta_max": lambda: windows.ev_delta_max_kwh * self._ev_step_scale,
            "t_mass": lambda: (state.t_mass_degc - 18.0) / 2.0,
            "heat_min": lambda: windows.heat_min_kwh * self._heat_scale,
            "heat_max": lambda: windows.heat_max_kwh * self._heat_scale,
            "flex_queue": lambda: windows.flex_max_kwh * self._flex_scale,
            "flex_due": lambda: windows.flex_min_kwh * self._flex_scale,
        }
        return torch.stack([values[name]() for name in self.local_names], dim=-1)

    def day_local(self, day: torch.Tensor) -> torch.Tensor:
        """Local scalars ``[B, n, k]`` in day-ahead mode."""
        return self._day_local[day]
