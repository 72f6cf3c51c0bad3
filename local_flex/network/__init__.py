"""The LV distribution network under the homes: feeders, placement, power flow, penalties and convex constraints.

Self-contained (torch, numpy, scipy, pandapower, cvxpy; nothing from the env or the optimiser), so that a coupling
stage can wire it in after the homes:

    feeder = load_feeder("ieee_eu_lv")                      # Feeder: radial tree in pu, transformer, load buses
    placement = place_homes(feeder, 55, seed=0)             # Placement: home -> bus (save placement.to_dict())
    model = NetworkModel(feeder, placement)                 # precomputed sensitivities on the reduced tree
    flow = model.lindistflow(p_kw)                          # p_kw [..., n] -> v_pu [..., n], transformer loading
    costs = network_costs(flow.v2_pu, flow.transformer_loading_pu, flow.p_transformer_kw,
                          transformer_rating_kva=model.transformer_rating_kva, params=NetworkParams(), dt_h=1.0)
    exact = ac_power_flow(feeder, placement, p_kw)          # AC reference (power-grid-model batch or pandapower)
    net = lindistflow_cvx(model, p_net_kwh, dt_h, params)   # (local_flex.network.cvx) constraints + convex penalty

Sign convention: positive power is import (a home drawing from the feeder). See docs/network.md.
"""

from .ac import ACResult, ac_power_flow, has_power_grid_model
from .config import NetworkConfig
from .costs import (
    NetworkCosts,
    limit_excess_kw,
    network_costs,
    network_metrics,
    transformer_overload_kva,
    voltage_violation_pu2,
)
from .errors import NetworkError
from .feeders import BUILT_IN_FEEDERS, Feeder, Transformer, load_feeder
from .linear import FlowResult, NetworkModel
from .params import NetworkParams
from .placement import Placement, free_bus_ids, place_homes
from .tree import ReducedTree, reduce_tree

__all__ = [
    "ACResult",
    "BUILT_IN_FEEDERS",
    "Feeder",
    "FlowResult",
    "NetworkConfig",
    "NetworkCosts",
    "NetworkError",
    "NetworkModel",
    "NetworkParams",
    "Placement",
    "ReducedTree",
    "Transformer",
    "ac_power_flow",
    "free_bus_ids",
    "has_power_grid_model",
    "limit_excess_kw",
    "load_feeder",
    "network_costs",
    "network_metrics",
    "place_homes",
    "reduce_tree",
    "transformer_overload_kva",
    "voltage_violation_pu2",
]
