"""Scenarios: typed system parameters and the exogenous inputs of a batch of days (docs/scenarios.md).

- :class:`SystemParams` and its groups: validated parameters (:mod:`local_flex.scenario.params`);
- :func:`generate_scenario`: the embedded, seeded generator calibrated to a UK January;
- :func:`load_csv_scenario` / :func:`save_csv_scenario`: real series in a documented CSV layout;
- :func:`load_gb2021`: the shared GB 2021 price, carbon and temperature series with generated households;
- :func:`validate_scenario`: structure, values and EV feasibility checks, raising :class:`ScenarioError`.
"""

from local_flex.scenario.csv_loader import CsvData, load_csv_scenario, read_csv_data, save_csv_scenario
from local_flex.scenario.gb2021 import default_gb2021_dir, load_gb2021
from local_flex.scenario.generator import generate_scenario
from local_flex.scenario.params import (
    BatteryParams,
    BuildingParams,
    ComfortParams,
    EVParams,
    FlexParams,
    GridParams,
    ParameterError,
    PVParams,
    SystemParams,
)
from local_flex.scenario.validation import ScenarioError, validate_scenario

__all__ = [
    "BatteryParams",
    "BuildingParams",
    "CsvData",
    "ComfortParams",
    "EVParams",
    "FlexParams",
    "GridParams",
    "PVParams",
    "ParameterError",
    "ScenarioError",
    "SystemParams",
    "default_gb2021_dir",
    "generate_scenario",
    "load_csv_scenario",
    "load_gb2021",
    "read_csv_data",
    "save_csv_scenario",
    "validate_scenario",
]
