"""Train FACMAC (or the MADDPG / IDDPG comparators) on the residential energy system: ``python -m trainers.facmac``.

Reads top-down: seed -> scenario -> env -> modules -> loss -> demonstrations and replay -> loop (collect, update,
evaluate, checkpoint) -> final evaluation and results JSON. Every hyperparameter is in ``configs/facmac.yaml``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.envs import TransformedEnv
from tqdm import tqdm

from local_flex.envs import FlexEnv
from local_flex.envs.transforms import SavingsReward
from local_flex.evaluation.policies import PlanPolicy
from local_flex.execution import ActorSpec, save_actor
from local_flex.io import atomic_write_bytes, atomic_write_json
from local_flex.modules.exploration import GaussianExploration
from local_flex.training.builders import (
    AlgoConfig,
    ModelConfig,
    OptimConfig,
    add_agent_targets,
    build_actor,
    build_learner,
)
from local_flex.training.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from local_flex.training.logger import MetricLogger
from local_flex.training.replay import DemoMixReplay
from local_flex.training.setup import (
    EvaluationContext,
    baseline_rewards,
    demonstration_days,
    demonstration_plans,
    fleet_days,
    job_dataset,
    observation_config,
    progress_postfix,
    transitions,
)

log = logging.getLogger(__name__)


def make_env(days, params, cfg, observation, reward_baseline, batch_size, sampling):
    """The base FlexEnv and the env to collect from (with the savings reward when a baseline is given)."""
    base = FlexEnv(
        days,
        params,
        mode=cfg.mode,
        batch_size=batch_size,
        day_sampling=sampling,
        observation=observation,
        log_info=False,
        device=cfg.device,
        seed=cfg.seed,
    )
    if reward_baseline is None:
        return base, base
    return base, TransformedEnv(base, SavingsReward(reward_baseline.to(cfg.device), scale=1.0 / params.n_homes))


def train(cfg: DictConfig, run_dir: Path) -> dict:
    start = time.perf_counter()
    # Subnormal floats (e.g. Adam moments of inputs that are always zero) slow CPU arithmetic by orders of
    # magnitude; flushing them to zero changes no result that matters.
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed)
    observation = observation_config(OmegaConf.to_container(cfg.observation, resolve=True))
    model, algo = ModelConfig.from_dict(cfg.model), AlgoConfig.from_dict(cfg.algo)
    optim = OptimConfig.from_dict(cfg.optim)
    dataset = job_dataset(cfg)
    params, train_days, eval_days = dataset.params, dataset.train, dataset.evaluation
    steps = 1 if cfg.mode == "day_ahead" else params.n_steps

    # Environment: random training days; reward as savings per home against the comfort-matched baseline.
    baseline = baseline_rewards(train_days, params, cfg.mode) if algo.reward == "savings" else None
    base_env, env = make_env(train_days, params, cfg, observation, baseline, cfg.collect.days_per_iteration, "random")
    actor = build_actor(base_env, model)
    learner = build_learner(base_env, actor, model, algo, optim)
    noise = GaussianExploration(
        env.full_action_spec_unbatched["agents", "action"],
        cfg.collect.exploration_sigma,
        torch.Generator().manual_seed(cfg.seed + 1),
    )
    explore = TensorDictSequential(actor, noise)

    # Demonstrations: the optimum of training days drawn across the whole training set (seeded, spread over its
    # months), replayed through the same env. Large fleets use fewer days (a bounded number of home-days), as they
    # do for batches, so the cost per update stays bounded.
    demos = None
    n_demo_days = fleet_days(params.n_homes, cfg.replay.demo_days, cfg.replay.demo_home_days, cfg.replay.min_days)
    batch_days = fleet_days(params.n_homes, cfg.replay.batch_days, cfg.replay.batch_home_days, cfg.replay.min_days)
    if cfg.replay.demo_days > 0:
        chosen = demonstration_days(train_days, n_demo_days, cfg.seed)
        demo_days = train_days[chosen]
        plans = demonstration_plans(demo_days, params, cache_dir=cfg.cache_dir)
        demo_baseline = None if baseline is None else baseline[chosen]
        _, demo_env = make_env(
            demo_days, params, cfg, observation, demo_baseline, demo_days.batch_size[0], "sequential"
        )
        demos = transitions(demo_env, PlanPolicy(plans.to(cfg.device), cfg.mode), steps)
    replay = DemoMixReplay(
        fleet_days(params.n_homes, cfg.replay.capacity, cfg.replay.capacity_home_days, cfg.replay.min_days),
        demos,
        cfg.replay.demo_fraction,
        cfg.replay.demo_anneal_updates,
        seed=cfg.seed + 2,
        device=cfg.device,
    )
    evaluation = EvaluationContext.build(
        eval_days, params, cfg.mode, observation, with_optimum=True, currency=dataset.currency, device=cfg.device
    )

    first, elapsed_before, history = 0, 0.0, []
    checkpoint = latest_checkpoint(run_dir / "checkpoints") if cfg.resume else None
    if checkpoint is not None:
        state = load_checkpoint(checkpoint, map_location=cfg.device)
        learner.load_state_dict(state["learner"])
        replay.load_state_dict(state["replay"])
        noise.generator.set_state(state["noise_rng"])
        base_env.load_sampler_state(state["env_sampler"])
        torch.set_rng_state(state["torch_rng"])
        first, elapsed_before, history = state["iteration"], state["elapsed_s"], state["history"]
        log.info("resumed from %s at iteration %d", checkpoint, first)
    logger = MetricLogger(run_dir, resume_step=first if checkpoint is not None else None)

    def save(iteration: int) -> None:
        state = {
            "learner": learner.state_dict(),
            "replay": replay.state_dict(),
            "noise_rng": noise.generator.get_state(),
            "env_sampler": base_env.sampler_state(),
            "torch_rng": torch.get_rng_state(),
            "iteration": iteration,
            "elapsed_s": elapsed_before + time.perf_counter() - start - evaluation.seconds,
            "history": history,
            "actor": actor.state_dict(),
        }
        save_checkpoint(run_dir / "checkpoints", f"iteration_{iteration:06d}", state)

    report = None
    bar = tqdm(
        range(first, cfg.train.iterations), initial=first, total=cfg.train.iterations, desc="facmac", dynamic_ncols=True
    )
    for iteration in bar:
        collect_start = time.perf_counter()
        batch = transitions(env, explore, steps)
        replay.extend(batch)
        metrics = {
            "train/reward": float(batch.get(("next", "reward")).mean()),
            "time/collect_s": time.perf_counter() - collect_start,
        }
        if iteration >= cfg.train.warmup_iterations:
            update_start = time.perf_counter()
            for _ in range(cfg.train.updates_per_iteration):
                sample = replay.sample(batch_days)
                losses = learner.update(add_agent_targets(sample) if algo.loss == "iddpg" else sample)
                replay.anneal()
            metrics.update({f"loss/{k}": v for k, v in losses.items()})
            metrics["time/update_s"] = time.perf_counter() - update_start
        done = iteration + 1
        if done % cfg.train.eval_every == 0 or done == cfg.train.iterations:
            report, eval_metrics, entry = evaluation.track(actor, done, name=algo.loss)
            history.append(entry)
            metrics.update(eval_metrics)
            bar.set_postfix(progress_postfix(entry))
        logger.log(done, metrics)
        if done % cfg.train.checkpoint_every == 0 or done == cfg.train.iterations:
            save(done)
        if cfg.train.stop_after_iterations is not None and done >= cfg.train.stop_after_iterations:
            log.info("stopping after %d iterations (train.stop_after_iterations)", done)
            return {"stopped_at": done}
    logger.close()

    if report is None:  # resumed after the last iteration
        report = evaluation.evaluate(actor, name=algo.loss)
    wall_clock = elapsed_before + time.perf_counter() - start - evaluation.seconds
    print(report.table())
    obs = base_env.observations
    spec = ActorSpec(
        mode=cfg.mode,
        n_steps=params.n_steps,
        n_channels=obs.n_forecast,
        horizon=obs.horizon,
        n_local=obs.n_local,
        kind=model.actor,
        conv_channels=model.conv_channels,
        hidden=model.actor_hidden,
        forecast=obs.channels,
        local=obs.local_names,
        actions=tuple(zip(base_env.action_names, base_env.model.action_low, base_env.model.action_high)),
        information=tuple(OmegaConf.to_container(cfg.forecast, resolve=True).items()),
    )
    save_actor(run_dir / "actor.pt", actor, spec)
    results = {
        "config": OmegaConf.to_container(cfg, resolve=True),
        "report": report.to_dict(),
        "train_wall_clock_s": wall_clock,
        "batch_days": batch_days,
        "demo_days": n_demo_days if cfg.replay.demo_days > 0 else 0,
        "history": history,
        "run_dir": str(run_dir),
    }
    atomic_write_json(run_dir / cfg.results_file, results)
    return results


@hydra.main(config_path="../configs", config_name="facmac", version_base=None)
def main(cfg: DictConfig) -> dict:
    if cfg.resume:
        run_dir = Path(cfg.resume)
        if run_dir.is_file():
            run_dir = run_dir.parent.parent
        saved = run_dir / "config.yaml"
        if not saved.exists():
            raise FileNotFoundError(f"resume = {cfg.resume!r}: no config.yaml in {run_dir}")
        # The run continues with its own saved settings (an early stop for tests does not carry over).
        cfg = OmegaConf.merge(OmegaConf.load(saved), {"resume": str(run_dir), "train": {"stop_after_iterations": None}})
    else:
        run_dir = Path(HydraConfig.get().runtime.output_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True).encode())
    return train(cfg, run_dir)


if __name__ == "__main__":
    main()
