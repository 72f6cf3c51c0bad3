"""Keys, shapes and units of a scenario: the exogenous inputs of a batch of days (docs/scenarios.md).

A scenario is a TensorDict with batch size ``[days]``; per-home series sit in the sub-TensorDict ``"homes"`` of
batch size ``[days, homes]``. All energies are kWh per step of the scenario's ``dt_h``.
"""

from __future__ import annotations

# System series, [days, T].
PRICE = "price_gbp_per_kwh"
CARBON = "carbon_g_per_kwh"
T_OUT = "t_out_degc"
SOLAR = "solar_gain_w"
SYSTEM_SERIES = (PRICE, CARBON, T_OUT, SOLAR)

# Calendar, [days]: day of week (0 = Monday) and day of year (0 = 1 January), int64.
DAY_OF_WEEK = "day_of_week"
DAY_OF_YEAR = "day_of_year"

# Per-home series, ("homes", key) with shape [days, homes, T].
HOMES = "homes"
DEMAND = "demand_kwh"
PV = "pv_kwh"
EV_PLUGGED = "ev_plugged"  # bool
EV_DRIVING = "ev_driving_kwh"
HOME_SERIES = (DEMAND, PV, EV_PLUGGED, EV_DRIVING)
