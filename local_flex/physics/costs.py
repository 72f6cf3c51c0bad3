"""Costs of a step and the global reward (model.md §3).

``grid = C_g g + eps max(C_g, 0) g^2``: the quadratic loss term is priced at ``max(C_g, 0)`` so that the cost
stays convex when real tariffs go negative (at C_g >= 0 it is the paper's ``C_g (g + eps g^2)``).
"""

from __future__ import annotations

from typing import NamedTuple

import torch


def grid_cost_coefficient(
    price_gbp_per_kwh: torch.Tensor, carbon_g_per_kwh: torch.Tensor, scc_gbp_per_tco2: float
) -> torch.Tensor:
    """``C_g = price + carbon intensity x social cost of carbon`` [GBP/kWh].

    Examples:
        >>> grid_cost_coefficient(torch.tensor(0.15), torch.tensor(200.0), 70.0)
        tensor(0.1640)
    """
    return price_gbp_per_kwh + carbon_cost_per_kwh(carbon_g_per_kwh, scc_gbp_per_tco2)


def carbon_cost_per_kwh(carbon_g_per_kwh: torch.Tensor, scc_gbp_per_tco2: float) -> torch.Tensor:
    """Emissions cost of one kWh [GBP/kWh] (g/kWh x GBP/t x 1e-6 t/g)."""
    return carbon_g_per_kwh * (scc_gbp_per_tco2 * 1e-6)


def grid_cost(
    g_kwh: torch.Tensor, price_gbp_per_kwh: torch.Tensor, carbon_cost_gbp_per_kwh: torch.Tensor, eps_grid_per_kwh: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Energy bill and emissions of a substation import ``g`` (any shape broadcasting with the coefficients).

    ``bill = price (g + L)``, ``emissions = cc (g + L)`` with the loss term ``L = eps g^2`` where ``C_g > 0``.
    """
    c_grid = price_gbp_per_kwh + carbon_cost_gbp_per_kwh
    energy_with_losses = g_kwh + eps_grid_per_kwh * (c_grid > 0).to(g_kwh.dtype) * g_kwh * g_kwh
    return price_gbp_per_kwh * energy_with_losses, carbon_cost_gbp_per_kwh * energy_with_losses


class StepCosts(NamedTuple):
    """Cost terms of one step [GBP]; system terms ``[*B]``, per-home terms ``[*B, n]``."""

    grid_gbp: torch.Tensor
    bill_gbp: torch.Tensor
    emissions_gbp: torch.Tensor
    distribution_gbp: torch.Tensor
    storage_gbp: torch.Tensor
    home_distribution_gbp: torch.Tensor
    home_storage_gbp: torch.Tensor

    @property
    def total_gbp(self) -> torch.Tensor:
        return self.grid_gbp + self.distribution_gbp + self.storage_gbp


def step_costs(
    p_net_kwh: torch.Tensor,
    throughput_kwh: torch.Tensor,
    price_gbp_per_kwh: torch.Tensor,
    carbon_cost_gbp_per_kwh: torch.Tensor,
    c_distribution_gbp_per_kwh: float,
    c_storage_gbp_per_kwh: float,
    eps_grid_per_kwh: float,
) -> StepCosts:
    """All cost terms of one step.

    Args:
        p_net_kwh: net import per home, ``[*B, n]`` [kWh].
        throughput_kwh: battery throughput per home ``b_in + b_out + driving``, ``[*B, n]`` [kWh].
        price_gbp_per_kwh: import price, ``[*B]``.
        carbon_cost_gbp_per_kwh: carbon intensity x SCC, ``[*B]``.
        c_distribution_gbp_per_kwh: charge on each home's exports.
        c_storage_gbp_per_kwh: battery depreciation per kWh of throughput.
        eps_grid_per_kwh: quadratic loss factor.

    Examples:
        >>> c = step_costs(torch.tensor([[2.0, -1.0]]), torch.tensor([[1.0, 0.0]]), torch.tensor([0.1]),
        ...                torch.tensor([0.02]), 0.01, 0.015, 0.0)
        >>> [round(float(x), 4) for x in (c.grid_gbp, c.distribution_gbp, c.storage_gbp, c.total_gbp)]
        [0.12, 0.01, 0.015, 0.145]
    """
    bill, emissions = grid_cost(p_net_kwh.sum(-1), price_gbp_per_kwh, carbon_cost_gbp_per_kwh, eps_grid_per_kwh)
    home_distribution = c_distribution_gbp_per_kwh * (-p_net_kwh).clamp(min=0.0)
    home_storage = c_storage_gbp_per_kwh * throughput_kwh
    return StepCosts(
        grid_gbp=bill + emissions,
        bill_gbp=bill,
        emissions_gbp=emissions,
        distribution_gbp=home_distribution.sum(-1),
        storage_gbp=home_storage.sum(-1),
        home_distribution_gbp=home_distribution,
        home_storage_gbp=home_storage,
    )
