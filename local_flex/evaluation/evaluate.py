"""Evaluate a policy on a scenario against both baselines and (when asked) the omniscient optimum."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from local_flex.envs.observations import ObservationConfig
from local_flex.evaluation.metrics import CostSummary, EvaluationReport
from local_flex.evaluation.policies import BaselinePolicy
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


def optimum_summary(scenario: TensorDictBase, params: SystemParams, **solve_kwargs) -> CostSummary:
    """The omniscient optimum's costs over the days of ``scenario`` (the savings bound of every policy).

    Args:
        scenario: the evaluation days.
        params: the system's parameters.
        **solve_kwargs: options of :func:`local_flex.optim.solve.solve_days` (``solver``, ``n_workers``, ...).
    """
    from local_flex.optim.solve import solve_days  # imported on use: cvxpy is only needed here

    return CostSummary.from_days(solve_days(scenario, params, **solve_kwargs), params.n_homes)


def evaluate_policy(
    policy: Callable[[TensorDictBase], TensorDictBase],
    scenario: TensorDictBase,
    params: SystemParams,
    *,
    mode: str = "hourly",
    observation: ObservationConfig | None = None,
    optimum: CostSummary | str | None = "solve",
    optimum_options: dict | None = None,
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
        optimum: the optimum's costs on the same days, or ``"solve"`` to compute them here with
            :func:`optimum_summary`; either adds the optimum's savings and the fraction of them
            the policy reaches to the report. ``None``: no optimum.
        optimum_options: keyword options of :func:`~local_flex.optim.solve.solve_days` with ``"solve"``
            (``solver``, ``n_workers``, ...).
        baselines: precomputed ``(inflexible, comfort_matched)`` summaries on the same days.
        name: method name for the report.
        dtype: float dtype of the simulation.
        device: where to simulate.
    """
    days = run_policy(scenario, params, policy, mode=mode, observation=observation, dtype=dtype, device=device)
    method = CostSummary.from_days(days, params.n_homes)
    inflexible, comfort = baselines or baseline_summaries(scenario, params, dtype=dtype, device=device)
    if isinstance(optimum, str):
        if optimum != "solve":
            raise ValueError(f"optimum = {optimum!r}: give a CostSummary, 'solve' or None")
        optimum = optimum_summary(scenario, params, **(optimum_options or {}))
    return EvaluationReport(method=method, baseline=inflexible, comfort_matched=comfort, optimum=optimum, name=name)
