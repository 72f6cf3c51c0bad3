"""Train FACMAC (or the MADDPG / IDDPG comparators) on the residential energy system: ``python -m trainers.facmac``.

Reads top-down: seed -> scenario (training, validation and held-out evaluation days, with what the homes are told)
-> env -> modules -> loss -> demonstrations and replay -> loop (collect, update, validate, checkpoint) -> the optima
of the validation and evaluation days (and the forecast-informed reference) -> final evaluation and results JSON.
Every hyperparameter is in ``configs/facmac.yaml``.

The solver is called during training only for demonstrations (``replay.demo_days > 0``): the validation curve is
recorded in GBP during training and turned into fractions of the optimum afterwards, when the optima of the
validation and evaluation days are computed (outside the training wall-clock).
"""

from __future__ import annotations

import dataclasses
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
from local_flex.evaluation.evaluate import forecast_informed_summary, optimum_summary
from local_flex.evaluation.metrics import savings_per_home_month
from local_flex.evaluation.policies import PlanPolicy
from local_flex.execution import ActorSpec, save_actor
from local_flex.io import atomic_write_bytes, atomic_write_json
from local_flex.modules.exploration import GaussianExploration
from local_flex.objectives.returns import multi_step
from local_flex.scenario import schema
from local_flex.training.builders import (
    AlgoConfig,
    ModelConfig,
    OptimConfig,
    build_actor,
    build_learner,
)
from local_flex.training.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from local_flex.training.logger import MetricLogger
from local_flex.training.losses import LOSSES
from local_flex.training.replay import DemoMixReplay
from local_flex.training.setup import (
    EvaluationContext,
    baseline_rewards,
    demonstration_days,
    demonstration_plans,
    fleet_days,
    job_dataset,
    observation_config,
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


def collect_transitions(env, policy, n_steps: int, algo: AlgoConfig):
    """One episode of every slot of ``env`` as flat transitions (``algo.n_steps``-step returns in hourly mode)."""
    if algo.n_steps == 1 or n_steps == 1:
        return transitions(env, policy, n_steps)
    with torch.no_grad():
        rollout = env.rollout(n_steps, policy, break_when_any_done=False)
    return multi_step(rollout.exclude(("agents", "param")), algo.n_steps, algo.gamma).reshape(-1)


def exploration_sigma(collect, iteration: int) -> float:
    """Exploration scale of an iteration: ``exploration_sigma``, decaying linearly to ``sigma_final`` over
    ``sigma_decay_iterations`` (constant when either is null)."""
    if collect.get("sigma_final") is None or not collect.get("sigma_decay_iterations"):
        return float(collect.exploration_sigma)
    share = min(1.0, iteration / collect.sigma_decay_iterations)
    return float(collect.exploration_sigma + share * (collect.sigma_final - collect.exploration_sigma))


def method_label(cfg: DictConfig) -> str:
    """The method with its demonstration setting: ``facmac``, ``facmac+demos``, ``maddpg``, ..."""
    demos = cfg.replay.demo_days > 0 and (cfg.algo.supervised_coef > 0 or cfg.replay.demo_fraction > 0)
    return f"{cfg.algo.loss}+demos" if demos else cfg.algo.loss


def train(cfg: DictConfig, run_dir: Path) -> dict:
    start = time.perf_counter()
    # Subnormal floats (e.g. Adam moments of inputs that are always zero) slow CPU arithmetic by orders of
    # magnitude; flushing them to zero changes no result that matters.
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed)
    observation = observation_config(OmegaConf.to_container(cfg.observation, resolve=True))
    model, algo = ModelConfig.from_dict(cfg.model), AlgoConfig.from_dict(cfg.algo)
    if LOSSES.get(algo.loss).full_state:  # a centralised critic sees every home's observation
        observation = dataclasses.replace(observation, full_state=True)
    optim = OptimConfig.from_dict(cfg.optim)
    dataset = job_dataset(cfg)
    params, train_days, val_days, eval_days = dataset.params, dataset.train, dataset.validation, dataset.evaluation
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
        demos = collect_transitions(demo_env, PlanPolicy(plans.to(cfg.device), cfg.mode), steps, algo)
    replay = DemoMixReplay(
        fleet_days(params.n_homes, cfg.replay.capacity, cfg.replay.capacity_home_days, cfg.replay.min_days),
        demos,
        cfg.replay.demo_fraction,
        cfg.replay.demo_anneal_updates,
        seed=cfg.seed + 2,
        device=cfg.device,
    )
    # Baselines only: no optimum is solved before or during training (it is solved after the loop).
    currency = dataset.currency
    evaluation = EvaluationContext.build(
        eval_days, params, cfg.mode, observation, with_optimum=False, currency=currency, device=cfg.device
    )
    validation = None
    if val_days is not None:
        validation = EvaluationContext.build(
            val_days, params, cfg.mode, observation, with_optimum=False, currency=currency, device=cfg.device
        )

    def evaluation_seconds() -> float:
        return evaluation.seconds + (validation.seconds if validation is not None else 0.0)

    first, elapsed_before, history, best = 0, 0.0, [], None
    checkpoint = latest_checkpoint(run_dir / "checkpoints") if cfg.resume else None
    if checkpoint is not None:
        state = load_checkpoint(checkpoint, map_location=cfg.device)
        learner.load_state_dict(state["learner"])
        replay.load_state_dict(state["replay"])
        noise.generator.set_state(state["noise_rng"])
        base_env.load_sampler_state(state["env_sampler"])
        torch.set_rng_state(state["torch_rng"])
        first, elapsed_before, history = state["iteration"], state["elapsed_s"], state["history"]
        best = state.get("best")
        log.info("resumed from %s at iteration %d", checkpoint, first)
    logger = MetricLogger(run_dir, resume_step=first if checkpoint is not None else None)

    def train_seconds() -> float:
        return elapsed_before + time.perf_counter() - start - evaluation_seconds()

    def save(iteration: int) -> None:
        state = {
            "learner": learner.state_dict(),
            "replay": replay.state_dict(),
            "noise_rng": noise.generator.get_state(),
            "env_sampler": base_env.sampler_state(),
            "torch_rng": torch.get_rng_state(),
            "iteration": iteration,
            "elapsed_s": train_seconds(),
            "history": history,
            "actor": actor.state_dict(),
        }
        if best is not None:
            state["best"] = best
        save_checkpoint(run_dir / "checkpoints", f"iteration_{iteration:06d}", state)

    updates = max(0, first - cfg.train.warmup_iterations) * cfg.train.updates_per_iteration
    bar = tqdm(
        range(first, cfg.train.iterations), initial=first, total=cfg.train.iterations, desc="facmac", dynamic_ncols=True
    )
    for iteration in bar:
        collect_start = time.perf_counter()
        noise.sigma = exploration_sigma(cfg.collect, iteration)
        batch = collect_transitions(env, explore, steps, algo)
        replay.extend(batch)
        metrics = {
            "train/reward": float(batch.get(("next", "reward")).mean()),
            "train/exploration_sigma": noise.sigma,
            "time/collect_s": time.perf_counter() - collect_start,
        }
        if iteration >= cfg.train.warmup_iterations:
            update_start = time.perf_counter()
            for _ in range(cfg.train.updates_per_iteration):
                sample = replay.sample(batch_days)
                losses = learner.update(sample)
                replay.anneal()
                updates += 1
            metrics.update({f"loss/{k}": v for k, v in losses.items()})
            metrics["time/update_s"] = time.perf_counter() - update_start
        done = iteration + 1
        metrics["train/updates"] = updates
        if validation is not None and (done % cfg.train.eval_every == 0 or done == cfg.train.iterations):
            # Validation in GBP (no optimum yet): the learning curve, and the best actor when keep_best is on.
            _, val_metrics, entry = validation.track(actor, done, name=algo.loss)
            entry.update(updates=updates, train_s=train_seconds())
            entry["fraction_of_optimum"] = None
            history.append(entry)
            metrics["val/savings_gbp_per_home_month"] = val_metrics["eval/savings_gbp_per_home_month"]
            metrics["time/train_s"] = entry["train_s"]
            if cfg.validation.keep_best and (best is None or entry["savings_gbp_per_home_month"] > best["savings"]):
                best = {
                    "savings": entry["savings_gbp_per_home_month"],
                    "iteration": done,
                    "actor": {k: v.detach().clone() for k, v in actor.state_dict().items()},
                }
            bar.set_postfix({"val_savings": f"{entry['savings_gbp_per_home_month']:.2f}"})
        logger.log(done, metrics)
        if done % cfg.train.checkpoint_every == 0 or done == cfg.train.iterations:
            save(done)
        if cfg.train.stop_after_iterations is not None and done >= cfg.train.stop_after_iterations:
            log.info("stopping after %d iterations (train.stop_after_iterations)", done)
            return {"stopped_at": done}
    wall_clock = train_seconds()

    # After training: the kept actor, then the optima of the validation and evaluation days.
    if best is not None:
        actor.load_state_dict(best["actor"])
    if validation is not None:
        validation.optimum = optimum_summary(val_days, params)
        optimum_savings = savings_per_home_month(validation.baselines[0], validation.optimum)
        for entry in history:
            entry["fraction_of_optimum"] = entry["savings_gbp_per_home_month"] / optimum_savings
            logger.log(entry["iteration"], {"val/fraction_of_optimum": entry["fraction_of_optimum"]})
    evaluation.optimum = optimum_summary(eval_days, params)
    if schema.FORECAST in eval_days.keys():
        evaluation.forecast_informed = forecast_informed_summary(eval_days, params)
    report = evaluation.evaluate(actor, name=method_label(cfg))
    logger.log(
        cfg.train.iterations,
        {
            "eval/savings_gbp_per_home_month": report.savings()["total"],
            "eval/fraction_of_optimum": report.fraction_of_optimum(),
        },
    )
    logger.close()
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
    val_fractions = [e["fraction_of_optimum"] for e in history]
    results = {
        "config": OmegaConf.to_container(cfg, resolve=True),
        "report": report.to_dict(),
        "train_wall_clock_s": wall_clock,
        "threads": torch.get_num_threads(),
        "information": OmegaConf.to_container(cfg.forecast, resolve=True),
        "method": method_label(cfg),
        "batch_days": batch_days,
        "demo_days": n_demo_days if cfg.replay.demo_days > 0 else 0,
        "updates": updates,
        "history": history,
        "validation": None
        if validation is None
        else {
            "days": int(val_days.batch_size[0]),
            "final_fraction_of_optimum": val_fractions[-1] if val_fractions else None,
            "best_fraction_of_optimum": max(val_fractions) if val_fractions else None,
            "kept_iteration": best["iteration"] if best is not None else cfg.train.iterations,
            "kept_fraction_of_optimum": (
                next(e["fraction_of_optimum"] for e in history if e["iteration"] == best["iteration"])
                if best is not None
                else (val_fractions[-1] if val_fractions else None)
            ),
        },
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
