"""Embedded, deterministic scenario generator calibrated to a UK January (model.md §12, docs/scenarios.md).

The project ships this generator instead of data files. It draws every random number from one explicit
``torch.Generator`` seeded with ``seed`` (never the global RNG), computes on the CPU in float64 and only then
casts to ``dtype`` and moves to ``device``, so a seed gives bit-identical scenarios on every device.

Model (all series are first built at hourly resolution, then mapped onto the steps of ``params.dt_h``: an
hour's energy is split over (or summed into) the steps it overlaps, intensive values are averaged; the EV
is built directly on the step grid):

- **Household demand**: each home has its own mean daily energy (lognormal around 9.5 kWh); the daily energy
  is a mean-reverting random walk around it, clipped to [0.6, 23] kWh; the day's energy is spread over the
  hours by one of four behaviour shapes (flat, evening peak, morning spike, afternoon peak) chosen by a sticky
  Markov chain (one chain stepping over weekdays, a separate one over weekend days), times multiplicative
  hourly noise (renormalised so that the day keeps its energy).
- **PV**: a bell between sunrise and sunset (January, Oxford), daily yield per kWp by sky type (clear, mixed,
  overcast; a sticky chain shared by the substation), hourly cloud noise, a fixed factor per home
  (orientation, shading), scaled by each home's ``pv.p_peak_kwp``.
- **EV**: a day type per home (commute, other trip, no trip) from a Markov chain over weekdays (strongly
  persistent) and a separate one over weekend days; trip days leave in the morning and come back in the
  evening, plugged in overnight; the day's driving energy is lognormal (heavy-tailed, home factor included),
  spread over the away steps with most of it on the outbound and return steps. Trips are feasible by
  construction: the energy is capped so the car can leave with ``E0``, come back at or above the floor minus
  one step of charging and recharge to ``E0`` by the end of the day; the return is moved earlier when more
  recharge time is needed; no step takes more than the discharge limit. Homes with ``e_capacity_kwh = 0``
  never drive and are never plugged in.
- **Grid**: the import price follows the Agile tariff's structure (2.2 x wholesale + 12 p/kWh in 16:00-19:00,
  capped at 35 p/kWh) on a wholesale shape of January 2021; carbon intensity follows its January 2021 shape; a
  common daily "wind" factor (AR(1)) moves both, so expensive days are also carbon-intensive.
- **Outdoor temperature**: daily mean AR(1) around 2.9 degC (std 3.4 degC), a diurnal shape whose amplitude
  depends on the sky type (clear days are colder and swing more), a within-day trend and small hourly noise.

The statistical model is January's for every day; ``start_day_of_year`` sets the calendar (labels and the
weekday/weekend pattern) only. The draw order is part of the model: changing the code changes the scenarios.
"""

from __future__ import annotations

import datetime as _dt
import math

import torch
from tensordict import TensorDict

from local_flex.scenario import schema
from local_flex.scenario.params import SystemParams
from local_flex.scenario.validation import ScenarioError, validate_scenario

# ================================================================== calendar
HOURS_PER_DAY = 24
DAYS_PER_YEAR = 365
"""Days of the generator's first year, 2021 (``start_day_of_year`` lies in it)."""
CALENDAR_YEAR = 2021
"""The dates of generated days: day ``d`` after ``start_day_of_year`` is 1 January 2021 + that many days."""

# ============================================================ household demand (model.md §12; CLNR TC1a/TC5)
DEMAND_DAILY_MEAN_KWH = 9.5
"""Target mean daily household demand per home in January."""
DEMAND_HOME_LEVEL_SIGMA = 0.25
"""Log-std of each home's own mean daily energy around DEMAND_DAILY_MEAN_KWH (mean-preserving)."""
DEMAND_REVERSION_PER_DAY = 0.2
"""Share of the gap to the home's own mean closed each day (mean-reverting random walk)."""
DEMAND_STEP_SIGMA_KWH = 1.5
"""Innovation of the daily random walk; the day-to-day change then has a std of about 1.6 kWh
(target 1.5-2)."""
DEMAND_DAILY_MIN_KWH = 0.6
DEMAND_DAILY_MAX_KWH = 23.0
"""Clip of the daily energy (model.md §12)."""
DEMAND_HOURLY_NOISE_SIGMA = 0.15
"""Multiplicative hourly noise (log-std), target 10-20 %."""
BEHAVIOUR_NAMES = ("flat", "evening_peak", "morning_spike", "afternoon_peak")
# fmt: off
BEHAVIOUR_SHAPES_PCT = (
    # hours 0-11, then 12-23
    (3.2, 3.2, 3.2, 3.2, 3.2, 3.3, 4.3, 4.3, 4.3, 4.3, 4.3, 4.3,
     4.3, 4.4, 4.4, 4.5, 4.6, 4.7, 4.7, 4.7, 4.7, 4.6, 4.5, 4.4),  # flat
    (1.8, 1.7, 1.7, 1.7, 1.7, 1.8, 3.8, 4.8, 4.8, 4.0, 3.7, 3.8,
     4.0, 4.2, 4.8, 6.2, 8.1, 9.0, 8.0, 5.9, 4.2, 3.5, 3.3, 3.2),  # evening peak
    (1.9, 1.9, 1.9, 1.9, 1.9, 1.9, 3.3, 5.6, 15.2, 5.6, 3.3, 3.3,
     3.3, 3.5, 3.7, 4.1, 4.6, 5.1, 5.4, 5.4, 5.1, 4.6, 4.1, 3.7),  # morning spike
    (1.9, 1.9, 1.9, 1.9, 1.9, 1.9, 4.0, 4.8, 4.8, 4.0, 3.6, 3.6,
     3.6, 4.0, 5.5, 8.3, 10.0, 8.3, 5.5, 4.0, 3.6, 3.6, 3.6, 3.6),  # afternoon peak
)
# fmt: on
"""Share of the day's energy per clock hour [%] (normalised to 100 in code). Targets: evening peak about 9 %
in 17:00-18:00, morning spike about 15 % at 08:00, afternoon peak about 10 % at 16:00."""
BEHAVIOUR_WEIGHTS_WEEKDAY = (0.30, 0.42, 0.13, 0.15)
"""Long-run share of each behaviour on weekdays (model.md §12)."""
BEHAVIOUR_WEIGHTS_WEEKEND = (0.30, 0.40, 0.08, 0.22)
"""Long-run share on weekend days. Assumption: model.md asks for separate weekend behaviour without figures;
fewer early risers, more afternoon activity."""
BEHAVIOUR_STICKINESS = 0.6
"""Chance of keeping the previous (weekday or weekend) behaviour; otherwise a fresh draw from the weights."""

# ============================================================ PV (model.md §12; January yield, Oxford)
PV_SUNRISE_H = 8.0
PV_SUNSET_H = 16.25
"""January daylight in Oxford (GMT); generation is zero outside (so always zero 18:00-06:00)."""
PV_BELL_EXPONENT = 1.5
"""Power ~ sin(pi x)^exponent over the daylight fraction x; peaks at about 12:08."""
SKY_NAMES = ("clear", "mixed", "overcast")
SKY_WEIGHTS = (0.2, 0.4, 0.4)
SKY_STICKINESS = 0.4
PV_YIELD_KWH_PER_KWP = (2.0, 0.8, 0.3)
"""Daily yield per kWp by sky type; with SKY_WEIGHTS the mean is 0.84 kWh/kWp/day, about 2.1 kWh/day at
2.5 kWp (target 1.5-3)."""
PV_DAY_YIELD_SIGMA = 0.25
"""Day-to-day log-std of the yield within a sky type."""
PV_HOURLY_NOISE_SIGMA = (0.05, 0.35, 0.2)
"""Hourly cloud noise (log-std) by sky type, shared by the substation."""
PV_HOME_FACTOR_SIGMA = 0.1
"""Fixed per-home factor (orientation, shading), log-std."""
PV_HOME_HOURLY_NOISE_SIGMA = 0.05

# ============================================================ EV (model.md §5, §12; National Travel Survey)
EV_DAY_TYPES = ("commute", "other_trip", "no_trip")
EV_NO_TRIP = 2
EV_TRANSITION_WEEKDAY = (
    (0.90, 0.05, 0.05),
    (0.11, 0.46, 0.43),
    (0.03, 0.20, 0.77),
)
"""Weekday-to-weekday transitions (rows: from). A commuter stays one with 0.9, a no-trip day stays one with
0.77; the chain's long-run shares are about 35 / 20 / 45 % (target: 45 % of weekdays without a trip)."""
EV_WEIGHTS_WEEKEND = (0.10, 0.56, 0.34)
EV_STICKINESS_WEEKEND = 0.5
"""Weekend-to-weekend chain: keep the previous weekend day type with 0.5, else draw from the weights
(target: 34 % of weekend days without a trip)."""
EV_DEPART_MEAN_H = (7.5, 9.5)
EV_DEPART_SIGMA_H = (0.75, 1.5)
EV_RETURN_MEAN_H = (19.5, 21.0)
EV_RETURN_SIGMA_H = (1.25, 1.5)
"""Departure and return clock hours of commute and other trip days (target: away 11-15 h on trip days)."""
EV_DEPART_MIN_H = 5.0
EV_DEPART_MAX_H = 14.0
EV_RETURN_MAX_H = 23.0
EV_MIN_AWAY_H = 2.0
EV_TRIP_ENERGY_MEAN_KWH = 8.9
"""Mean driving energy of a trip day (about 65 km at 0.136 kWh/km)."""
EV_TRIP_ENERGY_SIGMA = 0.6
"""Log-std of the day's driving energy (heavy tail)."""
EV_HOME_FACTOR_SIGMA = 0.3
"""Fixed per-home driving factor (mean 1), log-std."""
EV_TRIP_LOG_MEAN_CORRECTION = 0.01
"""Small lift of the log-mean that offsets the feasibility caps (keeps the achieved mean near 8.9 kWh)."""
EV_LEG_MID_WEIGHT = 0.15
"""Driving weight of the away steps between the outbound and the return step (which weigh 1)."""
EV_FEASIBILITY_MARGIN = 0.98
"""Trips use at most this share of what the battery, the charger and the discharge limit allow."""
EV_MIN_TRIP_KWH = 0.05
"""A trip day whose feasible energy falls below this becomes a no-trip day."""

# ============================================================ grid (January 2021, ../data/gb-2021/README.md)
AGILE_MULTIPLIER = 2.2
AGILE_PEAK_ADDER_P_PER_KWH = 12.0
AGILE_PEAK_HOURS = (16, 19)
"""[start, end) clock hours of the Agile peak adder."""
AGILE_CAP_P_PER_KWH = 35.0
"""Octopus Agile: price = min(2.2 x wholesale + 12 p/kWh during 16:00-19:00, 35 p/kWh)."""
# fmt: off
WHOLESALE_SHAPE_P_PER_KWH = (
    5.85, 5.7, 5.35, 5.0, 4.8, 5.1, 5.65, 5.95, 6.6, 7.45, 7.55, 7.6,
    8.05, 7.85, 7.25, 7.0, 8.9, 10.5, 9.5, 8.15, 6.6, 6.2, 5.6, 5.85,
)
# fmt: on
"""Mean wholesale price by clock hour [p/kWh] (the day level is a mean-one factor). Targets (January 2021):
import price mean 16.3 p/kWh, hourly means 30.8 / 34.3 / 31.9 at 16-18 h and 10.8 / 10.4 at 03-04 h."""
PRICE_DAY_SIGMA = 0.16
"""Log-std of the day's wholesale level (std of daily mean import price about 2.3 p/kWh)."""
PRICE_HOURLY_NOISE_SIGMA = 0.08
# fmt: off
CARBON_SHAPE_G_PER_KWH = (
    171.0, 167.0, 163.0, 159.0, 158.0, 166.0, 187.0, 209.0, 223.0, 229.0, 232.0, 233.0,
    233.0, 234.0, 240.0, 246.0, 248.0, 249.0, 247.0, 244.0, 232.0, 214.0, 194.0, 175.0,
)
# fmt: on
"""Carbon intensity by clock hour [g/kWh] (target: hourly means 158 at 04:00 to 249 at 17:00)."""
CARBON_DAY_SIGMA = 0.22
"""Log-std of the day's carbon level (std of daily means about 47 g/kWh)."""
CARBON_PRICE_CORRELATION = 0.8
"""Correlation of the daily carbon and price levels (both follow the wind)."""
CARBON_HOURLY_NOISE_SIGMA = 0.04
GRID_DAY_PERSISTENCE = 0.55
"""Lag-1 autocorrelation of the daily price and carbon levels (0.51 and 0.57 in January 2021)."""

# ============================================================ outdoor temperature (MERRA-2, Oxford, Jan 2021)
T_OUT_MEAN_DEGC = 2.9
T_OUT_DAY_SIGMA_DEGC = 3.4
"""Std of the daily mean temperature (the ±4 degC day-to-day spread of model.md §12)."""
T_OUT_DAY_PERSISTENCE = 0.67
T_OUT_SKY_OFFSET_DEGC = (-1.5, 0.0, 0.75)
"""Daily mean offset by sky type: clear January days are colder (mean offset 0 over SKY_WEIGHTS)."""
# fmt: off
T_OUT_DIURNAL_SHAPE = (
    -0.45, -0.5, -0.52, -0.53, -0.53, -0.52, -0.49, -0.5, -0.49, -0.2, 0.24, 0.64,
    0.99, 1.14, 1.09, 0.89, 0.4, 0.1, 0.0, -0.07, -0.15, -0.2, -0.26, -0.36,
)
# fmt: on
"""Diurnal shape by clock hour (mean about 0, warmest 13:00-14:00), times the sky-dependent amplitude below."""
T_OUT_DIURNAL_AMPLITUDE_K = (3.5, 2.0, 1.2)
T_OUT_TREND_SIGMA_K = 3.0
"""Std of the temperature change from 00:00 to 24:00 of a day (fronts passing)."""
T_OUT_HOURLY_NOISE_K = 0.2


# ================================================================== helpers
def _overlap_matrix(dt_h: float, n_steps: int) -> torch.Tensor:
    """Hours of clock hour ``h`` inside step ``t``, ``[24, T]`` (rows sum to 1, columns to dt_h)."""
    hours = torch.arange(HOURS_PER_DAY, dtype=torch.float64)
    starts = torch.arange(n_steps, dtype=torch.float64) * dt_h
    lo = torch.maximum(hours[:, None], starts[None, :])
    hi = torch.minimum(hours[:, None] + 1.0, starts[None, :] + dt_h)
    return (hi - lo).clamp(min=0.0)


def _energy_to_steps(hourly_kwh: torch.Tensor, overlap: torch.Tensor) -> torch.Tensor:
    """Energies per clock hour ``[..., 24]`` -> energies per step ``[..., T]`` (split or summed)."""
    return hourly_kwh @ overlap


def _intensive_to_steps(hourly: torch.Tensor, overlap: torch.Tensor, dt_h: float) -> torch.Tensor:
    """Intensive values per clock hour ``[..., 24]`` -> step means ``[..., T]`` (repeated or averaged)."""
    return (hourly @ overlap) / dt_h


def _categorical(u: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
    """Category of uniforms ``u [*B]`` under probabilities ``probs [*B, S]`` (inverse CDF), int64."""
    cum = probs.cumsum(-1)[..., :-1]
    return (u.unsqueeze(-1) >= cum).sum(-1)


def _sticky(weights: tuple[float, ...], stickiness: float) -> torch.Tensor:
    """Transition matrix of 'keep the state with ``stickiness``, else draw from ``weights``', ``[S, S]``."""
    w = torch.tensor(weights, dtype=torch.float64)
    w = w / w.sum()
    return stickiness * torch.eye(len(weights), dtype=torch.float64) + (1.0 - stickiness) * w.expand(len(w), -1)


def _normalised(rows: tuple[tuple[float, ...], ...]) -> torch.Tensor:
    """Transition matrix from rows of non-negative weights, ``[S, S]`` (each row scaled to sum to 1)."""
    p = torch.tensor(rows, dtype=torch.float64)
    return p / p.sum(-1, keepdim=True)


def _stationary(transition: torch.Tensor) -> torch.Tensor:
    """Long-run distribution of a transition matrix ``[S, S]`` (power iteration)."""
    p = torch.linalg.matrix_power(transition, 256)
    return p[0] / p[0].sum()


def _two_chains(
    u_init: torch.Tensor,
    u_step: torch.Tensor,
    weekend: list[bool],
    transitions: tuple[torch.Tensor, torch.Tensor],
) -> torch.Tensor:
    """States of a weekday chain and a weekend chain interleaved by the calendar.

    Each chain steps only on its own kind of day, from the state of the previous day of that kind.

    Args:
        u_init: uniforms for the initial state of each chain, ``[2, *B]``.
        u_step: one uniform per day, ``[days, *B]``.
        weekend: whether each day is a weekend day, ``days`` entries.
        transitions: weekday and weekend transition matrices, ``[S, S]`` each.

    Returns:
        State per day, ``[days, *B]`` int64.
    """
    last = [_categorical(u_init[k], _stationary(transitions[k]).expand(*u_init.shape[1:], -1)) for k in (0, 1)]
    cums = [p.cumsum(-1)[:, :-1] for p in transitions]
    out = []
    for d, is_weekend in enumerate(weekend):
        k = int(is_weekend)
        cum = cums[k][last[k]]
        state = (u_step[d].unsqueeze(-1) >= cum).sum(-1)
        last[k] = state
        out.append(state)
    return torch.stack(out)


def _ar1(eps: torch.Tensor, phi: float) -> torch.Tensor:
    """Stationary AR(1) with unit variance from standard normals ``eps [days, *B]``."""
    scale = math.sqrt(1.0 - phi * phi)
    out = [eps[0]]
    for d in range(1, eps.shape[0]):
        out.append(phi * out[-1] + scale * eps[d])
    return torch.stack(out)


def _lognormal_factor(eps: torch.Tensor, sigma: float | torch.Tensor) -> torch.Tensor:
    """Mean-one lognormal factor ``exp(sigma eps - sigma^2 / 2)``."""
    return torch.exp(sigma * eps - 0.5 * sigma * sigma)


def _pv_hour_profile() -> torch.Tensor:
    """Share of the day's PV energy per clock hour, ``[24]`` (bell over daylight, sums to 1)."""
    sub = 60
    minutes = (torch.arange(HOURS_PER_DAY * sub, dtype=torch.float64) + 0.5) / sub
    x = (minutes - PV_SUNRISE_H) / (PV_SUNSET_H - PV_SUNRISE_H)
    daylight = (x > 0.0) & (x < 1.0)
    bell = torch.sin(math.pi * x.clamp(0.0, 1.0)).clamp(min=0.0) ** PV_BELL_EXPONENT
    power = torch.where(daylight, bell, 0.0)
    hourly = power.reshape(HOURS_PER_DAY, sub).sum(-1)
    return hourly / hourly.sum()


# ================================================================== components
def _system_series(g: torch.Generator, n_days: int, sky: torch.Tensor) -> dict[str, torch.Tensor]:
    """Import price [GBP/kWh], carbon [g/kWh] and outdoor temperature [degC] per hour, ``[days, 24]``."""
    f64 = torch.float64
    wind = _ar1(torch.randn(n_days, generator=g, dtype=f64), GRID_DAY_PERSISTENCE)
    own = _ar1(torch.randn(n_days, generator=g, dtype=f64), GRID_DAY_PERSISTENCE)
    eps_price = torch.randn(n_days, HOURS_PER_DAY, generator=g, dtype=f64)
    eps_carbon = torch.randn(n_days, HOURS_PER_DAY, generator=g, dtype=f64)
    rho = CARBON_PRICE_CORRELATION
    hours = torch.arange(HOURS_PER_DAY)
    peak = ((hours >= AGILE_PEAK_HOURS[0]) & (hours < AGILE_PEAK_HOURS[1])).to(f64)
    wholesale = (
        torch.tensor(WHOLESALE_SHAPE_P_PER_KWH, dtype=f64)
        * _lognormal_factor(wind, PRICE_DAY_SIGMA).unsqueeze(-1)
        * _lognormal_factor(eps_price, PRICE_HOURLY_NOISE_SIGMA)
    )
    price_p = torch.clamp(AGILE_MULTIPLIER * wholesale + AGILE_PEAK_ADDER_P_PER_KWH * peak, max=AGILE_CAP_P_PER_KWH)
    carbon_level = _lognormal_factor(rho * wind + math.sqrt(1 - rho * rho) * own, CARBON_DAY_SIGMA)
    carbon = (
        torch.tensor(CARBON_SHAPE_G_PER_KWH, dtype=f64)
        * carbon_level.unsqueeze(-1)
        * _lognormal_factor(eps_carbon, CARBON_HOURLY_NOISE_SIGMA)
    )

    day_mean = T_OUT_MEAN_DEGC + T_OUT_DAY_SIGMA_DEGC * _ar1(
        torch.randn(n_days, generator=g, dtype=f64), T_OUT_DAY_PERSISTENCE
    )
    day_mean = day_mean + torch.tensor(T_OUT_SKY_OFFSET_DEGC, dtype=f64)[sky]
    trend = T_OUT_TREND_SIGMA_K * torch.randn(n_days, generator=g, dtype=f64)
    noise = T_OUT_HOURLY_NOISE_K * torch.randn(n_days, HOURS_PER_DAY, generator=g, dtype=f64)
    amplitude = torch.tensor(T_OUT_DIURNAL_AMPLITUDE_K, dtype=f64)[sky]
    hour_frac = (hours.to(f64) + 0.5) / HOURS_PER_DAY - 0.5
    t_out = (
        day_mean.unsqueeze(-1)
        + amplitude.unsqueeze(-1) * torch.tensor(T_OUT_DIURNAL_SHAPE, dtype=f64)
        + trend.unsqueeze(-1) * hour_frac
        + noise
    )
    return {schema.PRICE: price_p / 100.0, schema.CARBON: carbon, schema.T_OUT: t_out}


def _demand(g: torch.Generator, n_days: int, n_homes: int, weekend: list[bool]) -> torch.Tensor:
    """Household demand per clock hour, ``[days, homes, 24]`` [kWh]."""
    f64 = torch.float64
    level = DEMAND_DAILY_MEAN_KWH * _lognormal_factor(
        torch.randn(n_homes, generator=g, dtype=f64), DEMAND_HOME_LEVEL_SIGMA
    )
    phi = 1.0 - DEMAND_REVERSION_PER_DAY
    stationary_sd = DEMAND_STEP_SIGMA_KWH / math.sqrt(1.0 - phi * phi)
    walk = stationary_sd * _ar1(torch.randn(n_days, n_homes, generator=g, dtype=f64), phi)
    daily = (level + walk).clamp(DEMAND_DAILY_MIN_KWH, DEMAND_DAILY_MAX_KWH)
    behaviour = _two_chains(
        torch.rand(2, n_homes, generator=g, dtype=f64),
        torch.rand(n_days, n_homes, generator=g, dtype=f64),
        weekend,
        (
            _sticky(BEHAVIOUR_WEIGHTS_WEEKDAY, BEHAVIOUR_STICKINESS),
            _sticky(BEHAVIOUR_WEIGHTS_WEEKEND, BEHAVIOUR_STICKINESS),
        ),
    )
    shapes = torch.tensor(BEHAVIOUR_SHAPES_PCT, dtype=f64)
    shapes = shapes / shapes.sum(-1, keepdim=True)
    noise = _lognormal_factor(
        torch.randn(n_days, n_homes, HOURS_PER_DAY, generator=g, dtype=f64), DEMAND_HOURLY_NOISE_SIGMA
    )
    profile = shapes[behaviour] * noise
    profile = profile / profile.sum(-1, keepdim=True)
    return daily.unsqueeze(-1) * profile


def _sky(g: torch.Generator, n_days: int) -> torch.Tensor:
    """Sky type per day (index into SKY_NAMES), ``[days]`` int64, shared by the substation."""
    transition = _sticky(SKY_WEIGHTS, SKY_STICKINESS)
    u_init = torch.rand(2, generator=g, dtype=torch.float64)
    u_step = torch.rand(n_days, generator=g, dtype=torch.float64)
    return _two_chains(u_init, u_step, [False] * n_days, (transition, transition))


def _pv(g: torch.Generator, sky: torch.Tensor, p_peak_kwp: torch.Tensor) -> torch.Tensor:
    """PV generation per clock hour, ``[days, homes, 24]`` [kWh]."""
    f64 = torch.float64
    n_days, n_homes = sky.shape[0], p_peak_kwp.shape[0]
    yield_kwh_per_kwp = torch.tensor(PV_YIELD_KWH_PER_KWP, dtype=f64)[sky] * _lognormal_factor(
        torch.randn(n_days, generator=g, dtype=f64), PV_DAY_YIELD_SIGMA
    )
    sky_sigma = torch.tensor(PV_HOURLY_NOISE_SIGMA, dtype=f64)[sky].unsqueeze(-1)
    clouds = _lognormal_factor(torch.randn(n_days, HOURS_PER_DAY, generator=g, dtype=f64), sky_sigma)
    home_factor = _lognormal_factor(torch.randn(n_homes, generator=g, dtype=f64), PV_HOME_FACTOR_SIGMA)
    home_noise = _lognormal_factor(
        torch.randn(n_days, n_homes, HOURS_PER_DAY, generator=g, dtype=f64), PV_HOME_HOURLY_NOISE_SIGMA
    )
    per_kwp = yield_kwh_per_kwp.unsqueeze(-1) * _pv_hour_profile() * clouds  # [days, 24]
    return per_kwp.unsqueeze(1) * (p_peak_kwp * home_factor).unsqueeze(-1) * home_noise


def _ev(
    g: torch.Generator, params: SystemParams, n_days: int, weekend: list[bool], home: TensorDict
) -> tuple[torch.Tensor, torch.Tensor]:
    """EV plugged-in flag and driving energy per step, ``[days, homes, T]`` each (bool, [kWh])."""
    f64 = torch.float64
    n_homes, n_steps, dt_h = params.n_homes, params.n_steps, params.dt_h
    day_type = _two_chains(
        torch.rand(2, n_homes, generator=g, dtype=f64),
        torch.rand(n_days, n_homes, generator=g, dtype=f64),
        weekend,
        (_normalised(EV_TRANSITION_WEEKDAY), _sticky(EV_WEIGHTS_WEEKEND, EV_STICKINESS_WEEKEND)),
    )
    eps_depart = torch.randn(n_days, n_homes, generator=g, dtype=f64)
    eps_return = torch.randn(n_days, n_homes, generator=g, dtype=f64)
    eps_energy = torch.randn(n_days, n_homes, generator=g, dtype=f64)
    home_factor = _lognormal_factor(torch.randn(n_homes, generator=g, dtype=f64), EV_HOME_FACTOR_SIGMA)

    trip_kind = day_type.clamp(max=1)  # 0 commute, 1 other trip (ignored on no-trip days)
    depart_h = (
        torch.tensor(EV_DEPART_MEAN_H, dtype=f64)[trip_kind]
        + torch.tensor(EV_DEPART_SIGMA_H, dtype=f64)[trip_kind] * eps_depart
    ).clamp(EV_DEPART_MIN_H, EV_DEPART_MAX_H)
    return_h = torch.minimum(
        torch.maximum(
            torch.tensor(EV_RETURN_MEAN_H, dtype=f64)[trip_kind]
            + torch.tensor(EV_RETURN_SIGMA_H, dtype=f64)[trip_kind] * eps_return,
            depart_h + EV_MIN_AWAY_H,
        ),
        torch.full_like(depart_h, EV_RETURN_MAX_H),
    )
    energy_kwh = (
        EV_TRIP_ENERGY_MEAN_KWH
        * math.exp(EV_TRIP_LOG_MEAN_CORRECTION)
        * _lognormal_factor(eps_energy, EV_TRIP_ENERGY_SIGMA)
        * home_factor
    )

    capacity = home["e_capacity_kwh"]
    e0, floor = home["e_initial_kwh"], home["e_min_kwh"]
    charge_max, discharge_max = home["e_charge_max_kwh"], home["e_discharge_max_kwh"]
    margin = EV_FEASIBILITY_MARGIN
    # Step grid: plugged at steps [0, depart) and [ret, T); the first and the last step are always plugged.
    depart = torch.round(depart_h / dt_h).clamp(1, max(n_steps - 2, 1)).to(torch.int64)
    ret = torch.round(return_h / dt_h).to(torch.int64)
    ret = torch.minimum(torch.maximum(ret, depart + 1), torch.full_like(ret, n_steps - 1))
    # Keep the car home long enough to recharge the trip: at least ceil(energy / charge) steps after return.
    safe_charge = (charge_max * margin).clamp(min=1e-12)
    need_steps = torch.ceil(energy_kwh / safe_charge).clamp(max=n_steps).to(torch.int64)
    ret = torch.maximum(torch.minimum(ret, n_steps - need_steps), depart + 1)
    home_steps = (n_steps - ret).to(f64)
    away_steps = (ret - depart).to(f64)
    # Cap the energy: arrive no lower than what the plugged-in steps after return can bring back to E0
    # (floor at the end of the first plugged-in step, E0 at the end of the last), leave with E0, and no step
    # above the discharge limit.
    arrival_min = torch.maximum(torch.maximum(floor - charge_max, e0 - home_steps * charge_max), torch.zeros_like(e0))
    energy_cap = margin * torch.minimum((e0 - arrival_min).clamp(min=0.0), away_steps * discharge_max)
    energy_kwh = torch.minimum(energy_kwh, energy_cap)
    trip = (day_type != EV_NO_TRIP) & (capacity > 0) & (energy_kwh >= EV_MIN_TRIP_KWH) & (n_steps >= 3)

    steps = torch.arange(n_steps)
    away = trip.unsqueeze(-1) & (steps >= depart.unsqueeze(-1)) & (steps < ret.unsqueeze(-1))
    plugged = (capacity > 0).unsqueeze(-1) & ~away
    ends = (steps == depart.unsqueeze(-1)) | (steps == (ret - 1).unsqueeze(-1))
    weight = torch.where(ends, torch.ones((), dtype=f64), torch.full((), EV_LEG_MID_WEIGHT, dtype=f64)) * away
    driving = energy_kwh.unsqueeze(-1) * weight / weight.sum(-1, keepdim=True).clamp(min=1e-12)
    uniform = energy_kwh.unsqueeze(-1) * away / away_steps.unsqueeze(-1)
    too_much = driving.amax(-1, keepdim=True) > margin * discharge_max.unsqueeze(-1)
    driving = torch.where(too_much, uniform, driving)
    return plugged, driving


# ================================================================== public API
def generate_scenario(
    params: SystemParams,
    n_days: int,
    seed: int,
    *,
    start_day_of_year: int = 0,
    start_date: _dt.date | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> TensorDict:
    """Generate ``n_days`` consecutive days of exogenous inputs for the homes of ``params``.

    Args:
        params: system parameters (number of homes, step length, per-home EV and PV sizes).
        n_days: number of consecutive days (>= 1).
        seed: seed of the generator's own ``torch.Generator``; the global RNG is left untouched.
        start_day_of_year: day of year of the first day (0 = 1 January 2021, a Friday); sets the calendar
            only.
        start_date: the date of the first day instead (any year; its weekdays are the real ones): lays the
            generated days on a real calendar (the CSV loader's generated EVs).
        dtype: floating dtype of the series (generated in float64, then cast).
        device: device of the returned TensorDict (generated on the CPU, then moved).

    Returns:
        A scenario (docs/scenarios.md), batch size ``[n_days]``: system series ``[days, T]``
        (``price_gbp_per_kwh``, ``carbon_g_per_kwh``, ``t_out_degc``, ``solar_gain_w`` = 0), calendar
        ``[days]`` int64, and ``"homes"`` ``[days, homes]`` with ``demand_kwh``, ``pv_kwh``,
        ``ev_driving_kwh`` [kWh per step] and ``ev_plugged`` (bool), ``[days, homes, T]`` each.

    Raises:
        ValueError: for a bad ``n_days``, ``seed`` or ``start_day_of_year``.
        ScenarioError: if the parameters admit no feasible EV day (e.g. ``soc_initial_pu < soc_min_pu``).

    Examples:
        >>> params = SystemParams(n_homes=2)
        >>> scenario = generate_scenario(params, n_days=3, seed=0)
        >>> scenario["homes", "demand_kwh"].shape
        torch.Size([3, 2, 24])
        >>> scenario["day_of_week"].tolist()  # 1-3 January 2021: Friday, Saturday, Sunday
        [4, 5, 6]
    """
    for name, value in (("n_days", n_days), ("seed", seed), ("start_day_of_year", start_day_of_year)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} = {value!r}: must be an int")
    if n_days < 1:
        raise ValueError(f"n_days = {n_days}: must be >= 1")
    if not 0 <= start_day_of_year < DAYS_PER_YEAR:
        raise ValueError(f"start_day_of_year = {start_day_of_year}: must lie in [0, {DAYS_PER_YEAR - 1}]")
    if not dtype.is_floating_point:
        raise ValueError(f"dtype = {dtype}: must be a floating dtype")
    home = params.home_tensors(dtype=torch.float64)
    has_ev = home["e_capacity_kwh"] > 0
    bad = has_ev & (home["e_initial_kwh"] < home["e_min_kwh"])
    if bad.any():
        i = int(bad.nonzero()[0])
        raise ScenarioError(
            f"home {i}: start/target energy {float(home['e_initial_kwh'][i]):g} kWh is below the floor "
            f"{float(home['e_min_kwh'][i]):g} kWh (ev.soc_initial_pu < ev.soc_min_pu): no EV day is feasible"
        )

    g = torch.Generator(device="cpu")
    g.manual_seed(seed)
    n_homes, n_steps, dt_h = params.n_homes, params.n_steps, params.dt_h
    if start_date is None:
        start_date = _dt.date(CALENDAR_YEAR, 1, 1) + _dt.timedelta(days=start_day_of_year)
    # The labels follow the dates, which run on past 2021 (a leap year's 31 December is its day 365).
    calendar_days = [start_date + _dt.timedelta(days=d) for d in range(n_days)]
    dates = torch.tensor([schema.date_code(d) for d in calendar_days], dtype=torch.int64)
    day_of_year = torch.tensor([d.timetuple().tm_yday - 1 for d in calendar_days], dtype=torch.int64)
    day_of_week = torch.tensor([d.weekday() for d in calendar_days], dtype=torch.int64)
    weekend = (day_of_week >= 5).tolist()

    sky = _sky(g, n_days)
    system_hourly = _system_series(g, n_days, sky)
    demand_hourly = _demand(g, n_days, n_homes, weekend)
    pv_hourly = _pv(g, sky, home["p_peak_kwp"])
    plugged, driving = _ev(g, params, n_days, weekend, home)

    overlap = _overlap_matrix(dt_h, n_steps)
    system = {key: _intensive_to_steps(value, overlap, dt_h) for key, value in system_hourly.items()}
    system[schema.SOLAR] = torch.zeros(n_days, n_steps, dtype=torch.float64)
    homes = TensorDict(
        {
            schema.DEMAND: _energy_to_steps(demand_hourly, overlap).to(dtype),
            schema.PV: _energy_to_steps(pv_hourly, overlap).to(dtype),
            schema.EV_PLUGGED: plugged,
            schema.EV_DRIVING: driving.to(dtype),
        },
        batch_size=[n_days, n_homes],
    )
    scenario = TensorDict(
        {
            **{key: value.to(dtype) for key, value in system.items()},
            schema.DAY_OF_WEEK: day_of_week,
            schema.DAY_OF_YEAR: day_of_year,
            schema.DATE: dates,
            schema.HOMES: homes,
        },
        batch_size=[n_days],
    )
    validate_scenario(scenario, params)
    return scenario.to(device)
