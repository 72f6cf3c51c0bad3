"""Evaluate a policy on a scenario against both baselines (and the optimum when it is given)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from local_flex.envs.observations import ObservationConfig
from local_flex.evaluation.baselines import BaselinePolicy
from local_flex.evaluation.metrics import CostSummary, EvaluationReport
from local_flex.evaluation.rollout import run_policy
from local_flex.scenario.params import SystemParams


def baseline_summaries(
    scenario: TensorDictBase, params: SystemParams, *, dtype: torch.dtype = torch.float32, device="cpu"
) -> tuple[CostSummary, CostSummary]:
    """Costs of the inflexible and the comfort-matched baselines (hourly mode, same physics)."""
    out = []
    for kind in ("inflexible", "comfort_matched"):
        days = run_policy(scenario, params, BaselinePolicy(params, kind).to(device), dtype=dtype, device=device)
        out.append(CostSummary.from_days(days, params.n_homes))
    return out[0], out[1]


def evaluate_policy(
    policy: Callable[[TensorDictBase], TensorDictBase],
    scenario: TensorDictBase,
    params: SystemParams,
    *,
    mode: str = "hourly",
    observation: ObservationConfig | None = None,
    optimum: CostSummary | None = None,
    baselines: tuple[CostSummary, CostSummary] | None = None,
    name: str = "method",
    dtype: torch.dtype = torch.float32,
    device="cpu",
) -> EvaluationReport:
    """Run ``policy`` deterministically over every day of ``scenario`` and compare it with the baselines.

    Args:
        policy: TensorDict module writing ``("agents", "action")`` for ``mode``.
        scenario: evaluation days.
        params: the system's parameters.
        mode: the environment mode the policy acts in.
        observation: the policy's feature set.
        optimum: the optimum's costs on the same days (adds the fraction of the optimum's savings).
        baselines: precomputed ``(inflexible, comfort_matched)`` summaries on the same days.
        name: method name for the report.
        dtype: float dtype of the simulation.
        device: where to simulate.
    """
    days = run_policy(scenario, params, policy, mode=mode, observation=observation, dtype=dtype, device=device)
    method = CostSummary.from_days(days, params.n_homes)
    inflexible, comfort = baselines or baseline_summaries(scenario, params, dtype=dtype, device=device)
    return EvaluationReport(method=method, baseline=inflexible, comfort_matched=comfort, optimum=optimum, name=name)
