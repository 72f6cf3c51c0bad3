"""Train the tabular Q-learning family (IQL, OIQ, OMQ): ``python -m trainers.qlearning method=omq n_homes=30``.

seed -> scenario -> the run folder -> hourly env -> Q-tables -> (optimum on the training days for OIQ / OMQ) -> loop
over days (act, step, update) -> evaluation on held-out days -> results JSON. Every setting is a key of the config
(``--help`` lists them; ``configs/qlearning.yaml`` holds what this job changes).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import hydra
import torch
from omegaconf import DictConfig
from tqdm import tqdm

from local_flex.config import Settings, register_configs
from local_flex.envs import FlexEnv, ObservationConfig
from local_flex.io import atomic_torch_save
from local_flex.system import compile_system
from local_flex.tabular import QTables, TabularPolicy
from local_flex.tabular.learn import OptimumLevels, run_day
from local_flex.tabular.policy import N_COST_BINS, STATE_FEATURE
from local_flex.training import runs
from local_flex.training.logger import MetricLogger
from local_flex.training.setup import (
    EvaluationContext,
    demonstration_days,
    fleet_days,
    information_label,
    job_dataset,
    progress_postfix,
)

log = logging.getLogger(__name__)
JOB = "qlearning"
OBSERVATION = ObservationConfig(forecast=("grid_cost",), local=(STATE_FEATURE,))


def task(s: Settings, context: runs.JobContext) -> dict:
    start = time.perf_counter()
    torch.manual_seed(s.seed)
    config = s.qlearning
    dataset = job_dataset(s)
    params, train_days, eval_days = dataset.params, dataset.train, dataset.evaluation
    if train_days is None:
        raise runs.ConfigError("data.eval_days = 'all' leaves no training days: evaluate with trainers.evaluate")
    context.locate(params.n_homes, config.method)
    run = context.open()

    optimum = None
    if config.method in ("oiq", "omq"):
        from local_flex.optim.solve import solve_days  # the optimisations are part of these methods' training cost

        n_days = fleet_days(params.n_homes, s.optimum_days, s.optimum_home_days, s.min_days)
        train_days = train_days[demonstration_days(train_days, n_days, s.seed)]
        solution = solve_days(train_days, params)
        optimum = OptimumLevels(compile_system(params), solution.get(("trajectory", "homes")), config.n_levels)
    env = FlexEnv(
        train_days,
        params,
        mode="hourly",
        batch_size=min(s.days_per_iteration, train_days.batch_size[0]),
        day_sampling="random",
        observation=OBSERVATION,
        log_info=config.method == "omq",
        seed=s.seed,
        device=s.device,
    )
    tables = QTables(params.n_homes, N_COST_BINS, config.n_levels, device=s.device)
    policy = TabularPolicy(
        tables,
        params,
        env.observations.local_names.index(STATE_FEATURE),
        generator=torch.Generator().manual_seed(s.seed + 1),
    ).to(s.device)

    evaluation = EvaluationContext.build(
        eval_days, params, "hourly", OBSERVATION, with_optimum=True, currency=dataset.currency, device=s.device
    )
    logger = MetricLogger(run.path, s.logger, experiment=config.method)
    history = []
    bar = tqdm(range(s.iterations), desc=config.method, dynamic_ncols=True)
    for iteration in bar:
        progress = iteration / max(s.iterations - 1, 1)
        epsilon = config.epsilon + (config.epsilon_end - config.epsilon) * progress
        metrics = run_day(env, tables, policy, config, epsilon, optimum)
        done = iteration + 1
        logged = {f"train/{k}": v for k, v in metrics.items()}
        if done % s.eval_every == 0 or done == s.iterations:
            report, eval_metrics, entry = evaluation.track(policy, done, name=config.method)
            history.append(entry)
            logged.update(eval_metrics)
            bar.set_postfix(progress_postfix(entry))
        logger.log(done, logged)
    logger.close()
    wall_clock = time.perf_counter() - start - evaluation.seconds
    print(report.table())
    meta = {"config": dataclasses.asdict(config), "n_homes": params.n_homes}
    atomic_torch_save(run.path / "qtables.pt", {"q": tables.q.cpu(), **meta})
    return {
        "report": report.to_dict(),
        "train_wall_clock_s": wall_clock,
        "method": config.method,
        "information": information_label(OBSERVATION, s.forecast),
        "forecast": dataclasses.asdict(s.forecast),
        "history": history,
    }


register_configs()


@hydra.main(config_path="pkg://configs", config_name=JOB, version_base=None)
def main(cfg: DictConfig) -> dict:
    return runs.main(JOB, task, cfg)


if __name__ == "__main__":
    runs.cli(JOB, main)
