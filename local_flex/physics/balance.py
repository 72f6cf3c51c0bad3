"""Energy balances of a home and of the substation (model.md §4)."""

from __future__ import annotations

import torch


def home_net_import(
    consumption_kwh: torch.Tensor,
    heat_kwh: torch.Tensor,
    b_in_kwh: torch.Tensor,
    b_out_kwh: torch.Tensor,
    pv_kwh: torch.Tensor,
    eta_charge: torch.Tensor,
    eta_discharge: torch.Tensor,
) -> torch.Tensor:
    """Net import of a home, ``p = c + h + b_in / eta_ch - eta_dis b_out - pv`` [kWh]; negative = export.

    Examples:
        >>> one = torch.tensor(1.0)
        >>> home_net_import(one, one, 2 * one, 0 * one, 0.5 * one, 0.5 * one, one)
        tensor(5.5000)
    """
    return consumption_kwh + heat_kwh + b_in_kwh / eta_charge - eta_discharge * b_out_kwh - pv_kwh


def substation_import(p_net_kwh: torch.Tensor) -> torch.Tensor:
    """Import of the substation ``g = sum_i p_i`` over the last (homes) dimension [kWh]."""
    return p_net_kwh.sum(-1)
