"""Pieces a training script composes: parameters from a config, reward baselines, demonstrations, evaluation."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from local_flex.envs.observations import ObservationConfig
from local_flex.evaluation import BaselinePolicy, CostSummary, EvaluationReport, baseline_summaries, run_policy
from local_flex.evaluation.evaluate import evaluate_policy, forecast_informed_summary, optimum_summary
from local_flex.scenario import schema
from local_flex.scenario.forecasts import ForecastConfig
from local_flex.scenario.params import SystemParams
from local_flex.scenario.selection import scenario_dates, stratified_days
from local_flex.scenario.sources import DataConfig, Dataset, load_dataset

log = logging.getLogger(__name__)
DTYPES = {"float32": torch.float32, "float64": torch.float64}


PERFECT = ForecastConfig(kind="perfect")


def job_dataset(cfg, *, dtype: torch.dtype = torch.float32) -> Dataset:
    """The days of a job's config (``data``, ``system``, ``n_homes``, ``seed``, ``forecast``), split."""
    from omegaconf import OmegaConf

    # Runs from before forecasts existed saw every day exactly: their config has no forecast group.
    forecast_cfg = cfg.get("forecast")
    forecast = ForecastConfig(**OmegaConf.to_container(forecast_cfg, resolve=True)) if forecast_cfg else PERFECT
    return load_dataset(
        DataConfig.from_dict(OmegaConf.to_container(cfg.data, resolve=True)),
        OmegaConf.to_container(cfg.system, resolve=True),
        cfg.get("n_homes"),
        cfg.seed,
        forecast,
        dtype=dtype,
    )


def demonstration_days(days: TensorDictBase, count: int, seed: int) -> torch.Tensor:
    """Indices of ``count`` of ``days`` drawn across the whole set (seeded, spread over its months), never the
    first ``count`` in date order (with real data those would cover one season)."""
    count = min(count, int(days.batch_size[0]))
    return torch.tensor(stratified_days(scenario_dates(days), count, seed + 11), dtype=torch.int64)


def observation_config(config: Mapping[str, Any]) -> ObservationConfig:
    known = {"forecast", "local", "horizon_steps", "full_state"}
    unknown = sorted(set(config) - known)
    if unknown:
        raise ValueError(f"unknown field observation.{unknown[0]}; valid: {sorted(known)}")
    local = config.get("local")
    return ObservationConfig(
        forecast=tuple(config.get("forecast", ("grid_cost",))),
        local=None if local is None else tuple(local),
        horizon_steps=config.get("horizon_steps"),
        full_state=bool(config.get("full_state", False)),
    )


def fleet_days(n_homes: int, max_days: int, home_days: int | None, min_days: int) -> int:
    """Days per batch (or of demonstrations) for a fleet: at most ``max_days`` and ``home_days / n_homes``, at
    least ``min_days`` (large fleets see fewer days, each with many homes; the cost per update stays bounded)."""
    days = max_days if home_days is None else min(max_days, home_days // n_homes)
    return max(min(min_days, max_days), days)


def baseline_rewards(scenario: TensorDictBase, params: SystemParams, mode: str, device="cpu") -> torch.Tensor:
    """Reward of the comfort-matched baseline on every day of ``scenario``: ``[days]`` (day-ahead, the day's
    total) or ``[days, T]`` (hourly, per step). Minus its cost, in GBP for the whole system."""
    days = run_policy(
        scenario,
        params,
        BaselinePolicy(params, "comfort_matched").to(device),
        device=device,
        trajectory=mode == "hourly",
    )
    if mode == "day_ahead":
        return -days.get("total_gbp")
    traj = days.get("trajectory")
    return -(traj.get("grid_gbp") + traj.get("distribution_gbp") + traj.get("storage_gbp"))


def transitions(env: EnvBase, policy, n_steps: int) -> TensorDictBase:
    """One episode of every slot of ``env`` as flat transitions ``[slots * steps]`` (without the actor's param)."""
    with torch.no_grad():
        rollout = env.rollout(n_steps, policy, break_when_any_done=False)
    return rollout.exclude(("agents", "param")).reshape(-1)


@dataclass
class EvaluationContext:
    """Held-out days with their baselines (and optimum) computed once; evaluates a policy deterministically."""

    days: TensorDictBase
    params: SystemParams
    mode: str
    observation: ObservationConfig
    baselines: tuple[CostSummary, CostSummary]
    optimum: CostSummary | None
    forecast_informed: CostSummary | None = None
    currency: str = "GBP"
    device: Any = "cpu"
    seconds: float = 0.0
    """Wall-clock spent on evaluation (building included): training time excludes it."""

    @classmethod
    def build(
        cls, days, params, mode, observation, *, with_optimum: bool, currency: str = "GBP", device="cpu"
    ) -> EvaluationContext:
        """Baselines (and, ``with_optimum``, the optimum and, where the days carry a forecast, the forecast-informed
        reference) of the held-out days, computed once."""
        start = time.perf_counter()
        baselines = baseline_summaries(days, params, device=device)
        optimum = optimum_summary(days, params) if with_optimum else None
        informed = None
        if with_optimum and schema.FORECAST in days.keys():
            informed = forecast_informed_summary(days, params)
        return cls(
            days, params, mode, observation, baselines, optimum, informed, currency, device, time.perf_counter() - start
        )

    def evaluate(self, policy, name: str = "method") -> EvaluationReport:
        """Deterministic evaluation of ``policy`` on the held-out days (its time is added to ``seconds``)."""
        start = time.perf_counter()
        report = evaluate_policy(
            policy,
            self.days,
            self.params,
            mode=self.mode,
            observation=self.observation,
            optimum=self.optimum,
            baselines=self.baselines,
            forecast_informed=self.forecast_informed,
            currency=self.currency,
            name=name,
            device=self.device,
        )
        self.seconds += time.perf_counter() - start
        return report

    def track(self, policy, iteration: int, name: str = "method") -> tuple[EvaluationReport, dict[str, float], dict]:
        """An evaluation during training: the report, the ``eval/`` metrics to log and the history entry."""
        report = self.evaluate(policy, name=name)
        savings, fraction = report.savings()["total"], report.fraction_of_optimum()
        entry = {"iteration": iteration, "savings_gbp_per_home_month": savings, "fraction_of_optimum": fraction}
        return report, {"eval/savings_gbp_per_home_month": savings, "eval/fraction_of_optimum": fraction or 0.0}, entry


def progress_postfix(entry: dict[str, Any]) -> dict[str, str]:
    """The progress bar's summary of the latest evaluation."""
    return {
        "savings": f"{entry['savings_gbp_per_home_month']:.2f}",
        "optimum": f"{100 * (entry['fraction_of_optimum'] or 0):.0f}%",
    }


def demonstration_plans(days: TensorDictBase, params: SystemParams, *, cache_dir: str | Path, n_workers: int = 1):
    """The optimum's actions on ``days`` as plans ``[days, n, T, A]`` (cached on disk by content hash).

    The same plan drives both modes: day-ahead applies it at once, hourly one step at a time.
    """
    from local_flex.training.demonstrations import DemonstrationStore

    demos = DemonstrationStore(cache_dir).get(days, params, modes=("day_ahead",), n_workers=n_workers)
    return demos.get(("day_ahead", "steps", "agents", "action"))
