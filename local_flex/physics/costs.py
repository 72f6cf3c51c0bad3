"""Costs of a step and the global reward (model.md §3).

``grid = C_g g + eps max(C_g, 0) g^2``: the quadratic loss term is priced at ``max(C_g, 0)`` so that the cost
stays convex when real tariffs go negative (at C_g >= 0 it is the paper's ``C_g (g + eps g^2)``).
"""

from __future__ import annotations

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


def export_charge(p_net_kwh: torch.Tensor, c_distribution_gbp_per_kwh: float) -> torch.Tensor:
    """Distribution charge on each home's exports, ``C_d max(-p, 0)`` [GBP] (same shape as ``p_net_kwh``).

    Examples:
        >>> export_charge(torch.tensor([2.0, -1.0]), 0.01)
        tensor([0.0000, 0.0100])
    """
    return c_distribution_gbp_per_kwh * (-p_net_kwh).clamp(min=0.0)


def storage_wear(throughput_kwh: torch.Tensor, c_storage_gbp_per_kwh: torch.Tensor | float) -> torch.Tensor:
    """Battery depreciation of a throughput (energy in + energy out, driving included for an EV) [GBP].

    Examples:
        >>> storage_wear(torch.tensor([1.0, 0.0]), 0.015)
        tensor([0.0150, 0.0000])
    """
    return c_storage_gbp_per_kwh * throughput_kwh
