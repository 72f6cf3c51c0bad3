"""The model core: the device table, the day tables, the step composition and the coupling stage.

Everything the environment, the optimiser, the baselines, the demonstrations and the tabular methods share
lives here (docs/architecture.md):

- :mod:`.devices`: the device table (EV, space heating, deferrable load, home battery), one row per device type;
- :mod:`.tables`: :class:`DayTables`, the per-day data computed once per scenario;
- :mod:`.model`: :class:`SystemModel`, the compiled system (parameters as tensors once, the active devices, the
  coupling) and the composition of one step;
- :mod:`.couplings`: the coupling stage after the homes (today: the substation).
"""

from local_flex.system.couplings import SYSTEM_CHANNELS, StepCosts, SubstationCoupling
from local_flex.system.model import SystemModel, compile_system, params_fingerprint
from local_flex.system.tables import HOUSEHOLD_CHANNELS, DayTables, build_day_tables

__all__ = [
    "HOUSEHOLD_CHANNELS",
    "SYSTEM_CHANNELS",
    "DayTables",
    "StepCosts",
    "SubstationCoupling",
    "SystemModel",
    "build_day_tables",
    "compile_system",
    "params_fingerprint",
]
