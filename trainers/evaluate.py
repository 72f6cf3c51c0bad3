"""Evaluate the baselines, the optimum and (optionally) a trained policy on any data: ``python -m trainers.evaluate``.

    python -m trainers.evaluate data=csv data.path=/my/homes data.eval_days=all       # baselines and the optimum
    python -m trainers.evaluate policy=outputs/facmac/<run> data=gb2021 data.eval_days=30

``policy`` is a run folder (its ``actor.pt``) or an actor file; the actor's saved observation settings and
information setting (forecaster) are used, and its action columns are matched to the fleet's devices by name.
Without a policy the comfort-matched baseline is the reported method and ``data.eval_days=all`` evaluates every
day. Writes ``results.json`` and ``example_day.png`` (price, consumption, EV energy and indoor temperature of one
day) in the run folder. Every setting is in ``configs/evaluate.yaml``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from local_flex.evaluation import BaselinePolicy, EvaluationReport, baseline_summaries
from local_flex.evaluation import figures as figs
from local_flex.evaluation.evaluate import dates_of, evaluate_policy, forecast_informed_summary, optimum_summary
from local_flex.execution import HomeController
from local_flex.io import atomic_write_json
from local_flex.scenario import schema
from local_flex.scenario.forecasts import ForecastConfig
from local_flex.scenario.sources import DataConfig, load_dataset
from local_flex.system import compile_system

log = logging.getLogger(__name__)
DTYPES = {"float32": torch.float32, "float64": torch.float64}


def actor_file(policy: str) -> Path:
    """The actor file of ``policy`` (a run folder holding ``actor.pt``, or the file itself)."""
    path = Path(policy)
    if path.is_dir():
        path = path / "actor.pt"
    if not path.is_file():
        raise FileNotFoundError(f"policy = {policy!r}: no actor file at {path} (give a run folder or an actor.pt)")
    return path


def evaluate(cfg: DictConfig, out_dir: Path) -> dict:
    """The job: load the days, evaluate, print the table, write ``results.json`` and ``example_day.png``."""
    start = time.perf_counter()
    dtype = DTYPES[cfg.dtype]
    controller = HomeController.load(actor_file(cfg.policy)) if cfg.policy else None
    forecast_cfg = OmegaConf.to_container(cfg.forecast, resolve=True)
    if controller is not None and not cfg.override_information:
        forecast_cfg = {**forecast_cfg, **dict(controller.spec.information)}  # what the actor was trained to read
    forecast = ForecastConfig(**forecast_cfg)
    dataset = load_dataset(
        DataConfig.from_dict(OmegaConf.to_container(cfg.data, resolve=True)),
        OmegaConf.to_container(cfg.system, resolve=True),
        cfg.n_homes,
        cfg.seed,
        forecast,
        dtype=dtype,
    )
    params, days = dataset.params, dataset.evaluation
    inflexible, comfort = baseline_summaries(days, params, dtype=dtype, device=cfg.device)
    optimum = optimum_summary(days, params) if cfg.optimum else None
    informed = forecast_informed_summary(days, params) if cfg.optimum and schema.FORECAST in days.keys() else None
    env_actions = compile_system(params).action_names
    if controller is not None:
        spec = controller.spec
        report = evaluate_policy(
            controller.policy_for(env_actions),
            days,
            params,
            mode=spec.mode,
            observation=spec.observation(),
            optimum=optimum,
            baselines=(inflexible, comfort),
            forecast_informed=informed,
            currency=dataset.currency,
            name=cfg.name or "policy",
            dtype=dtype,
            device=cfg.device,
        )
    else:
        report = EvaluationReport(
            method=comfort,
            baseline=inflexible,
            comfort_matched=comfort,
            optimum=optimum,
            forecast_informed=informed,
            name="comfort_matched",
            currency=dataset.currency,
        )
    print(report.table())
    figure = example_day_figure(cfg, dataset, controller, out_dir / "example_day.png")
    results = {
        "config": OmegaConf.to_container(cfg, resolve=True),
        "information": forecast_cfg,
        "policy": str(actor_file(cfg.policy)) if cfg.policy else None,
        "report": report.to_dict(),
        "days": {"count": int(days.batch_size[0]), "dates": dates_of(days)},
        "home_ids": dataset.home_ids,
        "n_homes": params.n_homes,
        "threads": torch.get_num_threads(),
        "wall_clock_s": time.perf_counter() - start,
        "example_day_png": str(figure),
    }
    path = atomic_write_json(out_dir / cfg.results_file, results)
    log.info("results written to %s", path)
    return results


def example_day_figure(cfg: DictConfig, dataset, controller, path: Path) -> Path:
    """The PNG of one evaluation day (``cfg.example_day``): the baselines, the policy (if any) and its comfort."""
    days = dataset.evaluation
    index = min(int(cfg.example_day), int(days.batch_size[0]) - 1)
    day = days[index : index + 1]
    params = dataset.params
    policies = {
        "inflexible baseline": (BaselinePolicy(params, "inflexible"), "hourly", None),
        "comfort-matched baseline": (BaselinePolicy(params, "comfort_matched"), "hourly", None),
    }
    if controller is not None:
        actions = compile_system(params).action_names
        policies[cfg.name or "policy"] = (
            controller.policy_for(actions),
            controller.spec.mode,
            controller.spec.observation(),
        )
    traces = figs.day_traces(day, params, policies)
    price = day[schema.PRICE][0].double().numpy()
    carbon = day[schema.CARBON][0].double().numpy() * params.grid.scc_gbp_per_tco2 * 1e-6
    homes = params.home_tensors(torch.float64)
    band = (homes["t_lower_degc"][0].numpy(), homes["t_upper_degc"][0].numpy())
    labels = schema.day_labels(day)
    return figs.example_day(
        traces,
        price + carbon,
        price,
        carbon,
        params.dt_h,
        path,
        comfort=band,
        currency=dataset.currency,
        title=labels[0] if labels else None,
    )


@hydra.main(config_path="../configs", config_name="evaluate", version_base=None)
def main(cfg: DictConfig) -> dict:
    return evaluate(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
