"""Evaluate the baselines (and optionally the optimum) on held-out days: ``python -m trainers.evaluate``.

Every setting is in ``configs/evaluate.yaml`` and overridable (``n_homes=30 data.eval_days=60 seed=1``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from local_flex.evaluation import EvaluationReport, baseline_summaries
from local_flex.evaluation.evaluate import optimum_summary
from local_flex.io import atomic_write_json
from local_flex.scenario import SystemParams
from local_flex.scenario.sources import DataConfig, load_splits

log = logging.getLogger(__name__)
DTYPES = {"float32": torch.float32, "float64": torch.float64}


def system_params(cfg: DictConfig) -> SystemParams:
    return SystemParams.from_dict({**OmegaConf.to_container(cfg.system, resolve=True), "n_homes": cfg.n_homes})


@hydra.main(config_path="../configs", config_name="evaluate", version_base=None)
def main(cfg: DictConfig) -> dict:
    params = system_params(cfg)
    dtype = DTYPES[cfg.dtype]
    _, days = load_splits(DataConfig.from_dict(cfg.data), params, cfg.seed, dtype=dtype)
    inflexible, comfort = baseline_summaries(days, params, dtype=dtype, device=cfg.device)
    optimum = optimum_summary(days, params) if cfg.optimum else None
    report = EvaluationReport(
        method=comfort, baseline=inflexible, comfort_matched=comfort, optimum=optimum, name="comfort_matched"
    )
    print(report.table())
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    results = {"config": OmegaConf.to_container(cfg, resolve=True), "report": report.to_dict()}
    path = atomic_write_json(out_dir / cfg.results_file, results)
    log.info("results written to %s", path)
    return results


if __name__ == "__main__":
    main()
