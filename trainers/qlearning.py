"""Train the tabular Q-learning family (IQL, OIQ, OMQ): ``python -m trainers.qlearning method=omq n_homes=30``.

seed -> scenario -> hourly env -> Q-tables -> (optimum on the training days for OIQ / OMQ) -> loop over days
(act, step, update) -> evaluation on held-out days -> results JSON. Settings: ``configs/qlearning.yaml``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from local_flex.envs import FlexEnv, ObservationConfig
from local_flex.io import atomic_torch_save, atomic_write_bytes, atomic_write_json
from local_flex.system import compile_system
from local_flex.tabular import QTables, TabularPolicy
from local_flex.tabular.learn import OptimumLevels, QLearningConfig, run_day
from local_flex.tabular.policy import N_COST_BINS, STATE_FEATURE
from local_flex.training.logger import MetricLogger
from local_flex.training.setup import EvaluationContext, demonstration_days, fleet_days, job_dataset, progress_postfix

log = logging.getLogger(__name__)
OBSERVATION = ObservationConfig(forecast=("grid_cost",), local=(STATE_FEATURE,))


def tables_meta(cfg: DictConfig) -> dict:
    return {"config": OmegaConf.to_container(cfg.qlearning, resolve=True), "n_homes": cfg.n_homes}


def train(cfg: DictConfig, run_dir: Path) -> dict:
    start = time.perf_counter()
    torch.manual_seed(cfg.seed)
    config = QLearningConfig(**OmegaConf.to_container(cfg.qlearning, resolve=True))
    if cfg.cost_bins != N_COST_BINS:
        raise ValueError(f"cost_bins = {cfg.cost_bins!r}: only {N_COST_BINS} bins are implemented")
    dataset = job_dataset(cfg)
    params, train_days, eval_days = dataset.params, dataset.train, dataset.evaluation

    optimum = None
    if config.method in ("oiq", "omq"):
        from local_flex.optim.solve import solve_days  # the optimisations are part of these methods' training cost

        n_days = fleet_days(params.n_homes, cfg.optimum_days, cfg.optimum_home_days, cfg.min_days)
        train_days = train_days[demonstration_days(train_days, n_days, cfg.seed)]
        solution = solve_days(train_days, params)
        optimum = OptimumLevels(compile_system(params), solution.get(("trajectory", "homes")), config.n_levels)
    env = FlexEnv(
        train_days,
        params,
        mode="hourly",
        batch_size=min(cfg.days_per_iteration, train_days.batch_size[0]),
        day_sampling="random",
        observation=OBSERVATION,
        log_info=config.method == "omq",
        seed=cfg.seed,
        device=cfg.device,
    )
    tables = QTables(params.n_homes, N_COST_BINS, config.n_levels, device=cfg.device)
    policy = TabularPolicy(
        tables,
        params,
        env.observations.local_names.index(STATE_FEATURE),
        generator=torch.Generator().manual_seed(cfg.seed + 1),
    ).to(cfg.device)

    evaluation = EvaluationContext.build(
        eval_days, params, "hourly", OBSERVATION, with_optimum=True, currency=dataset.currency, device=cfg.device
    )
    logger = MetricLogger(run_dir)
    history = []
    report = None
    bar = tqdm(range(cfg.iterations), desc=config.method, dynamic_ncols=True)
    for iteration in bar:
        progress = iteration / max(cfg.iterations - 1, 1)
        epsilon = config.epsilon + (config.epsilon_end - config.epsilon) * progress
        metrics = run_day(env, tables, policy, config, epsilon, optimum)
        done = iteration + 1
        logged = {f"train/{k}": v for k, v in metrics.items()}
        if done % cfg.eval_every == 0 or done == cfg.iterations:
            report, eval_metrics, entry = evaluation.track(policy, done, name=config.method)
            history.append(entry)
            logged.update(eval_metrics)
            bar.set_postfix(progress_postfix(entry))
        logger.log(done, logged)
    logger.close()
    if report is None:  # resumed after the last iteration
        report = evaluation.evaluate(policy, name=config.method)
    wall_clock = time.perf_counter() - start - evaluation.seconds
    print(report.table())
    atomic_torch_save(run_dir / "qtables.pt", {"q": tables.q.cpu(), **tables_meta(cfg)})
    results = {
        "config": OmegaConf.to_container(cfg, resolve=True),
        "report": report.to_dict(),
        "train_wall_clock_s": wall_clock,
        "history": history,
        "run_dir": str(run_dir),
    }
    atomic_write_json(run_dir / cfg.results_file, results)
    return results


@hydra.main(config_path="../configs", config_name="qlearning", version_base=None)
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True).encode())
    return train(cfg, run_dir)


if __name__ == "__main__":
    main()
