"""Training and held-out evaluation scenarios from a data configuration (generator, CSV or GB 2021)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from local_flex.scenario.csv_loader import load_csv_scenario
from local_flex.scenario.gb2021 import default_gb2021_dir, load_gb2021
from local_flex.scenario.generator import generate_scenario
from local_flex.scenario.params import ParameterError, SystemParams

KINDS = ("generator", "csv", "gb2021")
# Evaluation days of the generator come from another seed (and other calendar days) than training.
EVAL_SEED_OFFSET = 1_000_003


@dataclass(frozen=True)
class DataConfig:
    """Where the days come from (``configs/data/*.yaml``).

    Attributes:
        kind: ``"generator"``, ``"csv"`` or ``"gb2021"``.
        train_days: training days (generator; for real data ``None`` = all days not held out).
        eval_days: held-out evaluation days (the last days of real data).
        first_day_of_year: calendar day of the first day (generator, gb2021).
        path: folder of the CSV files (csv) or of the GB 2021 data (gb2021; ``None`` = the default folder).
        system_file: system series file name in ``path`` (csv).
        homes_file: per-home series file name in ``path`` (csv).
    """

    kind: str = "generator"
    train_days: int | None = 256
    eval_days: int = 30
    first_day_of_year: int = 0
    path: str | None = None
    system_file: str | None = "system.csv"
    homes_file: str | None = "homes.csv"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError(f"data.kind = {self.kind!r}: must be one of {KINDS}")
        if self.train_days is not None and (not isinstance(self.train_days, int) or self.train_days < 1):
            raise ParameterError(f"data.train_days = {self.train_days!r}: must be a whole number >= 1 (or null)")
        if self.kind == "generator" and self.train_days is None:
            raise ParameterError("data.train_days = null: the generator needs a number of training days")
        if not isinstance(self.eval_days, int) or self.eval_days < 1:
            raise ParameterError(f"data.eval_days = {self.eval_days!r}: must be a whole number >= 1")
        if self.kind == "csv" and not self.path:
            raise ParameterError("data.path is required for data=csv (the folder with the CSV files)")

    @classmethod
    def from_dict(cls, config: Mapping[str, Any]) -> DataConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(config) - names)
        if unknown:
            raise ParameterError(f"unknown field data.{unknown[0]}; valid: {sorted(names)}")
        return cls(**dict(config))


def load_splits(
    data: DataConfig, params: SystemParams, seed: int, *, dtype: torch.dtype = torch.float32, device="cpu"
) -> tuple[TensorDict, TensorDict]:
    """``(train, eval)`` scenarios for ``data``; the evaluation days are never training days."""
    if data.kind == "generator":
        train = generate_scenario(
            params,
            data.train_days,
            seed,
            start_day_of_year=data.first_day_of_year,
            dtype=dtype,
            device=device,
        )
        held_out_start = (data.first_day_of_year + data.train_days) % 365
        evaluation = generate_scenario(
            params,
            data.eval_days,
            seed + EVAL_SEED_OFFSET,
            start_day_of_year=held_out_start,
            dtype=dtype,
            device=device,
        )
        return train, evaluation
    if data.kind == "csv":
        folder = Path(data.path)
        days = load_csv_scenario(
            folder / data.system_file, folder / data.homes_file, params, dtype=dtype, device=device
        )
    else:
        folder = data.path or default_gb2021_dir()
        if folder is None:
            raise FileNotFoundError(
                "data=gb2021: no data folder; set data.path or $LOCAL_FLEX_GB2021_DIR to the gb-2021 folder"
            )
        n_days = None if data.train_days is None else data.train_days + data.eval_days
        days = load_gb2021(
            params,
            data_dir=folder,
            n_days=n_days,
            first_day_of_year=data.first_day_of_year,
            seed=seed,
            dtype=dtype,
            device=device,
        )
    n = days.batch_size[0]
    if n <= data.eval_days:
        raise ParameterError(f"data.eval_days = {data.eval_days} leaves no training days of the {n} loaded")
    train_end = n - data.eval_days
    if data.train_days is not None:
        train_end = min(train_end, data.train_days)
    return days[:train_end], days[n - data.eval_days :]
