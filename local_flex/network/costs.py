"""Network penalties and metrics as pure tensor functions, batched over any leading dims.

Penalties (per step of ``dt_h`` hours; prices in :class:`NetworkParams`):

- voltage: ``c_v dt_h [max(v^2 - v_max^2, 0) + max(v_min^2 - v^2, 0)]`` per home connection point [GBP];
- transformer: ``c_t dt_h max(loading - 1, 0) S_n`` [GBP] with ``S_n`` its rating [kVA];
- aggregate limits: ``c_l dt_h [max(P - L_imp, 0) + max(-P - L_exp, 0)]`` [GBP] with ``P`` the feeder's net import
  through the transformer [kW] and the limits ``L = limit_pu * S_n`` [kW].

The same terms, in the same units, are the convex penalties of :mod:`local_flex.network.cvx`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .params import NetworkParams


@dataclass(frozen=True)
class NetworkCosts:
    """Network penalties of a batch of steps ``[*B]`` with ``n`` homes.

    Attributes:
        voltage_gbp: voltage penalty of each home's connection point, ``[*B, n]`` [GBP].
        transformer_gbp: transformer overload penalty, ``[*B]`` [GBP].
        limit_gbp: penalty for import or export beyond the aggregate limits, ``[*B]`` [GBP].
        total_gbp: their sum, ``[*B]`` [GBP].
    """

    voltage_gbp: torch.Tensor
    transformer_gbp: torch.Tensor
    limit_gbp: torch.Tensor
    total_gbp: torch.Tensor


def voltage_violation_pu2(v2_pu: torch.Tensor, params: NetworkParams) -> torch.Tensor:
    """Squared-voltage violation ``max(v^2 - v_max^2, 0) + max(v_min^2 - v^2, 0)``.

    Args:
        v2_pu: squared voltage at each home, ``[*B, n]`` [pu^2].
        params: the voltage band.

    Returns:
        The violation, ``[*B, n]`` [pu^2] (0 inside the band).

    Examples:
        >>> import torch
        >>> v = torch.tensor([0.93, 1.0, 1.12], dtype=torch.float64)
        >>> voltage_violation_pu2(v**2, NetworkParams()).round(decimals=4).tolist()  # 0.94^2-0.93^2, 0, 1.12^2-1.1^2
        [0.0187, 0.0, 0.0444]
    """
    return (v2_pu - params.v_max_pu**2).clamp_min(0.0) + (params.v_min_pu**2 - v2_pu).clamp_min(0.0)


def transformer_overload_kva(transformer_loading_pu: torch.Tensor, transformer_rating_kva: float) -> torch.Tensor:
    """Loading above the rating, ``max(loading - 1, 0) S_n``, ``[*B]`` [kVA]."""
    return (transformer_loading_pu - 1.0).clamp_min(0.0) * transformer_rating_kva


def limit_excess_kw(
    p_transformer_kw: torch.Tensor, transformer_rating_kva: float, params: NetworkParams
) -> torch.Tensor:
    """Net import above the import limit plus net export above the export limit, ``[*B]`` [kW].

    Args:
        p_transformer_kw: net import of the feeder through the transformer, ``[*B]`` [kW] (positive: import).
        transformer_rating_kva: the transformer rating [kVA] (the limits are fractions of it).
        params: the limits.
    """
    import_kw = params.import_limit_pu * transformer_rating_kva
    export_kw = params.export_limit_pu * transformer_rating_kva
    return (p_transformer_kw - import_kw).clamp_min(0.0) + (-p_transformer_kw - export_kw).clamp_min(0.0)


def network_costs(
    v2_pu: torch.Tensor,
    transformer_loading_pu: torch.Tensor,
    p_transformer_kw: torch.Tensor,
    *,
    transformer_rating_kva: float,
    params: NetworkParams,
    dt_h: float,
) -> NetworkCosts:
    """Network penalties of a batch of steps (the module docstring gives the formulas).

    Args:
        v2_pu: squared voltage at each home, ``[*B, n]`` [pu^2] (``FlowResult.v2_pu``).
        transformer_loading_pu: transformer loading, ``[*B]`` [pu of rating].
        p_transformer_kw: net import through the transformer, ``[*B]`` [kW].
        transformer_rating_kva: the transformer rating [kVA] (``NetworkModel.transformer_rating_kva``).
        params: prices and limits.
        dt_h: length of a step [h].

    Returns:
        The :class:`NetworkCosts`, on the device and dtype of the inputs.
    """
    voltage = params.voltage_penalty_gbp_per_pu2_h * dt_h * voltage_violation_pu2(v2_pu, params)
    transformer = (
        params.transformer_penalty_gbp_per_kvah
        * dt_h
        * transformer_overload_kva(transformer_loading_pu, transformer_rating_kva)
    )
    limit = params.limit_penalty_gbp_per_kwh * dt_h * limit_excess_kw(p_transformer_kw, transformer_rating_kva, params)
    return NetworkCosts(
        voltage_gbp=voltage,
        transformer_gbp=transformer,
        limit_gbp=limit,
        total_gbp=voltage.sum(-1) + transformer + limit,
    )


def network_metrics(
    v_pu: torch.Tensor,
    transformer_loading_pu: torch.Tensor,
    *,
    params: NetworkParams,
    dt_h: float,
    penalty_gbp: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Day (or episode) metrics, reduced over steps and homes.

    Args:
        v_pu: voltage at each home, ``[*B, T, n]`` [pu].
        transformer_loading_pu: transformer loading, ``[*B, T]`` [pu of rating].
        params: the voltage band.
        dt_h: length of a step [h].
        penalty_gbp: network penalty per step, ``[*B, T]`` [GBP] (``NetworkCosts.total_gbp``), summed if given.

    Returns:
        Tensors of shape ``[*B]``: ``under_voltage_home_h`` and ``over_voltage_home_h`` (home-hours outside the
        band), ``v_min_pu`` and ``v_max_pu`` (over homes and steps), ``transformer_overload_h`` (hours above 100 %),
        ``transformer_loading_max_pu``, and ``network_penalty_gbp`` when ``penalty_gbp`` is given.
    """
    out = {
        "under_voltage_home_h": (v_pu < params.v_min_pu).sum((-2, -1)).to(v_pu.dtype) * dt_h,
        "over_voltage_home_h": (v_pu > params.v_max_pu).sum((-2, -1)).to(v_pu.dtype) * dt_h,
        "v_min_pu": v_pu.amin((-2, -1)),
        "v_max_pu": v_pu.amax((-2, -1)),
        "transformer_overload_h": (transformer_loading_pu > 1.0).sum(-1).to(v_pu.dtype) * dt_h,
        "transformer_loading_max_pu": transformer_loading_pu.amax(-1),
    }
    if penalty_gbp is not None:
        out["network_penalty_gbp"] = penalty_gbp.sum(-1)
    return out
