"""Run a trainer in-process from its Hydra config and overrides (for benchmarks and tests)."""

from __future__ import annotations

import importlib
from pathlib import Path

from hydra import compose, initialize_config_dir

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def run_trainer(trainer: str, overrides: list[str], run_dir: Path) -> dict:
    """Compose ``configs/<trainer>.yaml`` with ``overrides`` and call ``trainers.<trainer>.train`` into ``run_dir``.

    Args:
        trainer: ``"facmac"`` or ``"qlearning"``.
        overrides: Hydra overrides, as on the command line.
        run_dir: the run folder (created).
    """
    module = importlib.import_module(f"trainers.{trainer}")
    with initialize_config_dir(config_dir=str(CONFIGS), version_base=None):
        cfg = compose(trainer, overrides=overrides)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    return module.train(cfg, run_dir)


def summary_row(results: dict) -> dict:
    """The headline numbers of one run's results."""
    report = results["report"]
    return {
        "n_homes": report["n_homes"],
        "savings_gbp_per_home_month": report["savings_gbp_per_home_month"]["total"],
        "savings_vs_comfort_matched_gbp_per_home_month": report["savings_vs_comfort_matched_gbp_per_home_month"][
            "total"
        ],
        "optimum_savings_gbp_per_home_month": report["optimum_savings_gbp_per_home_month"]["total"],
        "fraction_of_optimum": report["fraction_of_optimum"],
        "fraction_of_optimum_vs_comfort_matched": report["fraction_of_optimum_vs_comfort_matched"],
        "breakdown_gbp_per_home_month": report["savings_gbp_per_home_month"],
        "train_wall_clock_s": results["train_wall_clock_s"],
    }
