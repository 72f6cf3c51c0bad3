"""The omniscient optimum: the day of all homes solved jointly with perfect foresight (docs/optimisation.md).

- :class:`DayProblem` (:mod:`.problem`): the DPP cvxpy model, compiled once per parameter set;
- :func:`solve_days` (:mod:`.solve`): the batch API (the optimum's costs as a ``CostSummary``, the savings bound:
  :func:`local_flex.evaluation.evaluate.optimum_summary`, since optim does not import evaluation);
- :func:`replay`, :class:`OptimumPolicy`, :class:`DemonstrationStore` (:mod:`.demonstrations`): the inverse
  translation into agent actions and the on-disk demonstration store.

Names are imported lazily, so that worker processes that only need :mod:`.problem` (numpy, scipy, cvxpy) do not
import torch.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "DayProblem": "problem",
    "DaySolution": "problem",
    "ProblemStructure": "problem",
    "SolverFailure": "problem",
    "DEFAULT_SOLVER": "problem",
    "problem_structure": "data",
    "day_data": "data",
    "solve_days": "solve",
    "check_days": "solve",
    "InfeasibleDayError": "solve",
    "OptimumPolicy": "demonstrations",
    "DemonstrationStore": "demonstrations",
    "build_demonstrations": "demonstrations",
    "replay": "demonstrations",
    "replay_errors": "demonstrations",
    "content_key": "demonstrations",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name == "optimum_summary":
        raise AttributeError(
            "optimum_summary lives in local_flex.evaluation (the optimum's CostSummary is an evaluation type and "
            "optim must not import evaluation): use `from local_flex.evaluation.evaluate import optimum_summary`"
        )
    if name in _EXPORTS:
        module = importlib.import_module(f"{__name__}.{_EXPORTS[name]}")
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
