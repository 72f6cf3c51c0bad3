"""The coupling stage: what couples the homes, computed after the per-home devices (docs/architecture.md).

A coupling reads every home's net import of a step and returns system cost terms ``[B]`` and per-home terms
``[B, n]``; its ``cvx`` method gives the optimiser the same terms as convex expressions. Today's coupling is the
substation (energy bill and emissions of the substation's net import with the quadratic loss term, and the
distribution charge on each home's exports); a low-voltage feeder is the next.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from local_flex.physics import costs
from local_flex.scenario.params import GridParams

SYSTEM_CHANNELS = ("price_gbp_per_kwh", "carbon_cost_gbp_per_kwh", "grid_cost_gbp_per_kwh")
"""Channels of the per-step system table ``[days, T, 3]``."""


@dataclass
class StepCosts:
    """Cost terms of one step [GBP]: system terms ``[*B]`` and per-home terms ``[*B, n]``.

    ``additive`` names the system terms whose sum is the step's cost (the others split one of them, e.g. the
    energy bill and the emissions split the grid cost).
    """

    system: dict[str, torch.Tensor]
    homes: dict[str, torch.Tensor]
    additive: tuple[str, ...] = ("grid_gbp", "distribution_gbp", "storage_gbp")
    extra: dict[str, torch.Tensor] = field(default_factory=dict)

    @property
    def total_gbp(self) -> torch.Tensor:
        return sum(self.system[k] for k in self.additive)


class SubstationCoupling:
    """The substation: ``grid = C_g g + eps max(C_g, 0) g^2`` of the net import ``g = sum_i p_i``, and the
    distribution charge ``C_d max(-p_i, 0)`` on each home's exports (docs/model.md "Costs and reward")."""

    system_terms = ("grid_gbp", "bill_gbp", "emissions_gbp", "distribution_gbp")
    home_terms = ("distribution_gbp",)
    cvx_keys = ("grid_cost_gbp_per_kwh", "loss_weight")

    def __init__(self, grid: GridParams):
        self.grid = grid

    def step(self, p_net_kwh: torch.Tensor, system_row: torch.Tensor) -> tuple[dict, dict]:
        """Terms of one step: ``p_net_kwh`` ``[B, n]``, ``system_row`` ``[B, 3]`` (:data:`SYSTEM_CHANNELS`)."""
        price, carbon_cost = system_row[..., 0], system_row[..., 1]
        bill, emissions = costs.grid_cost(p_net_kwh.sum(-1), price, carbon_cost, self.grid.eps_grid_per_kwh)
        home_distribution = costs.export_charge(p_net_kwh, self.grid.c_distribution_gbp_per_kwh)
        system = {
            "grid_gbp": bill + emissions,
            "bill_gbp": bill,
            "emissions_gbp": emissions,
            "distribution_gbp": home_distribution.sum(-1),
        }
        return system, {"distribution_gbp": home_distribution}

    # ------------------------------------------------------------------ optimiser
    def cvx_data(self, system_table) -> dict:
        """Per-day data ``[days, T]``: ``C_g`` and the loss weight ``sqrt(eps max(C_g, 0))`` (numpy)."""
        import numpy as np

        grid_cost = system_table[..., 2].to(torch.float64).numpy()
        eps = float(self.grid.eps_grid_per_kwh)
        return {
            "grid_cost_gbp_per_kwh": np.ascontiguousarray(grid_cost),
            "loss_weight": np.sqrt(eps * np.maximum(grid_cost, 0.0)),
        }

    def cvx(self, net, parameters, n_steps: int):
        """``(constraints, linear cost, quadratic cost)`` of the net imports ``net`` (a variable ``[n, T]``).

        The substation import ``g`` and the weighted import are variables of their own, so that the parameters
        (``C_g``, the loss weight) only multiply parameter-free terms (DPP) and the quadratic term is
        parameter-free: ``eps max(C_g, 0) g^2 = sum(loss^2)`` with ``loss = sqrt(eps max(C_g, 0)) g``, convex
        for any sign of ``C_g``.
        """
        import cvxpy as cp

        P = parameters
        n = net.shape[0]
        export = cp.Variable((n, n_steps), nonneg=True, name="export_kwh")
        g = cp.Variable(n_steps, name="grid_import_kwh")
        loss = cp.Variable(n_steps, name="weighted_import")
        constraints = [export >= -net, g == cp.sum(net, axis=0), loss == cp.multiply(P["loss_weight"], g)]
        linear = P["grid_cost_gbp_per_kwh"] @ g + self.grid.c_distribution_gbp_per_kwh * cp.sum(export)
        return constraints, linear, cp.sum_squares(loss)
