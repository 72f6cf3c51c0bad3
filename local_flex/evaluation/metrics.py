"""Savings metrics of model.md §9: per home per month, % of the baseline, fraction of the optimum.

``savings per home per month = (baseline cost - method cost) / (n * days) * 365 / 12`` [GBP]. A positive
saving on a term means that term cost less than in the baseline (battery depreciation usually rises: a negative
saving).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from tensordict import TensorDictBase

from local_flex.evaluation.rollout import COST_KEYS

MONTH_DAYS = 365.0 / 12.0
# Report names of the cost terms: the grid term split into the energy bill and emissions.
BREAKDOWN = {
    "bill": "bill_gbp",
    "emissions": "emissions_gbp",
    "battery_depreciation": "storage_gbp",
    "distribution": "distribution_gbp",
}


@dataclass(frozen=True)
class CostSummary:
    """Cost terms of a method summed over the evaluation days [GBP], for ``n_homes`` homes and ``n_days`` days."""

    n_homes: int
    n_days: int
    terms_gbp: dict[str, float]
    heat_conflicts: int = 0

    @classmethod
    def from_days(cls, days: TensorDictBase, n_homes: int) -> CostSummary:
        """From the per-day output of :func:`~local_flex.evaluation.rollout.run_policy` (or the optimiser)."""
        terms = {k: float(days.get(k).double().sum()) for k in COST_KEYS}
        conflicts = int(days.get("heat_conflicts").sum()) if "heat_conflicts" in days.keys() else 0
        return cls(n_homes=n_homes, n_days=days.batch_size[0], terms_gbp=terms, heat_conflicts=conflicts)

    def per_home_month(self, key: str = "total_gbp") -> float:
        return self.terms_gbp[key] / (self.n_homes * self.n_days) * MONTH_DAYS

    def to_dict(self) -> dict[str, Any]:
        return {
            "total_gbp": self.terms_gbp,
            "gbp_per_home_month": {k: self.per_home_month(k) for k in COST_KEYS},
            "heat_conflicts": self.heat_conflicts,
        }


def savings_per_home_month(baseline: CostSummary, method: CostSummary, key: str = "total_gbp") -> float:
    """``(baseline - method) / (n * days) * 365 / 12`` for one cost term [GBP]."""
    if (baseline.n_homes, baseline.n_days) != (method.n_homes, method.n_days):
        raise ValueError(
            f"baseline covers {baseline.n_homes} homes x {baseline.n_days} days but the method "
            f"{method.n_homes} x {method.n_days}: compare over the same days"
        )
    return baseline.per_home_month(key) - method.per_home_month(key)


@dataclass(frozen=True)
class EvaluationReport:
    """A method's costs against the inflexible and comfort-matched baselines (and the optimum when given)."""

    method: CostSummary
    baseline: CostSummary
    comfort_matched: CostSummary
    optimum: CostSummary | None = None
    name: str = "method"
    extra: dict[str, Any] = field(default_factory=dict)

    def savings(self, reference: CostSummary | None = None, of: CostSummary | None = None) -> dict[str, float]:
        """Savings of ``of`` (default: the method) against ``reference`` (default: the inflexible baseline)."""
        reference = reference or self.baseline
        of = of or self.method
        out = {"total": savings_per_home_month(reference, of)}
        out.update({name: savings_per_home_month(reference, of, key) for name, key in BREAKDOWN.items()})
        return out

    def percent_of_baseline(self, reference: CostSummary | None = None, of: CostSummary | None = None) -> float:
        reference = reference or self.baseline
        of = of or self.method
        return 100.0 * (reference.terms_gbp["total_gbp"] - of.terms_gbp["total_gbp"]) / reference.terms_gbp["total_gbp"]

    def fraction_of_optimum(self, reference: CostSummary | None = None) -> float | None:
        """Method's savings / optimum's savings, both against ``reference`` (default: the inflexible baseline)."""
        if self.optimum is None:
            return None
        reference = reference or self.baseline
        best = savings_per_home_month(reference, self.optimum)
        if best <= 0:
            return None
        return savings_per_home_month(reference, self.method) / best

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "n_homes": self.method.n_homes,
            "n_days": self.method.n_days,
            "savings_gbp_per_home_month": self.savings(),
            "savings_pct_of_baseline": self.percent_of_baseline(),
            "savings_vs_comfort_matched_gbp_per_home_month": self.savings(self.comfort_matched),
            "savings_pct_of_comfort_matched": self.percent_of_baseline(self.comfort_matched),
            "costs": {
                "method": self.method.to_dict(),
                "baseline_inflexible": self.baseline.to_dict(),
                "baseline_comfort_matched": self.comfort_matched.to_dict(),
            },
        }
        if self.optimum is not None:
            out["costs"]["optimum"] = self.optimum.to_dict()
            out["optimum_savings_gbp_per_home_month"] = self.savings(of=self.optimum)
            out["optimum_savings_pct_of_baseline"] = self.percent_of_baseline(of=self.optimum)
            out["fraction_of_optimum"] = self.fraction_of_optimum()
            out["fraction_of_optimum_vs_comfort_matched"] = self.fraction_of_optimum(self.comfort_matched)
        out.update(self.extra)
        return out

    def table(self) -> str:
        """A short human-readable table (GBP per home per month)."""
        rows = [
            ("method", self.method),
            ("baseline (inflexible)", self.baseline),
            ("baseline (comfort-matched)", self.comfort_matched),
        ]
        if self.optimum is not None:
            rows.append(("optimum", self.optimum))
        lines = [f"{'':28s} {'cost':>9s} {'bill':>8s} {'emiss.':>8s} {'battery':>8s} {'distr.':>8s} {'saving':>8s}"]
        for label, summary in rows:
            values = [
                summary.per_home_month(k)
                for k in ("total_gbp", "bill_gbp", "emissions_gbp", "storage_gbp", "distribution_gbp")
            ]
            saving = savings_per_home_month(self.baseline, summary)
            lines.append(f"{label:28s} " + " ".join(f"{v:8.2f}" for v in values).rjust(44) + f" {saving:8.2f}")
        lines.append(
            f"savings: {self.savings()['total']:.2f} GBP/home/month = {self.percent_of_baseline():.2f} % "
            f"of the inflexible baseline; {self.savings(self.comfort_matched)['total']:.2f} vs comfort-matched"
        )
        fraction = self.fraction_of_optimum()
        if fraction is not None:
            lines.append(f"fraction of the optimum's savings: {100 * fraction:.1f} %")
        return "\n".join(lines)
