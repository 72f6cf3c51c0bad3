"""Rollouts, the policies that are not learned (baselines, plans, given decisions) and savings metrics (model.md §9)."""

from local_flex.evaluation.evaluate import baseline_summaries, evaluate_policy
from local_flex.evaluation.metrics import CostSummary, EvaluationReport, savings_per_home_month
from local_flex.evaluation.policies import BASELINES, BaselinePolicy, ConstantPolicy, DecisionPolicy, PlanPolicy
from local_flex.evaluation.rollout import COST_KEYS, run_policy

__all__ = [
    "BASELINES",
    "COST_KEYS",
    "BaselinePolicy",
    "ConstantPolicy",
    "CostSummary",
    "DecisionPolicy",
    "EvaluationReport",
    "PlanPolicy",
    "baseline_summaries",
    "evaluate_policy",
    "run_policy",
    "savings_per_home_month",
]
