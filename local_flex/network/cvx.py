"""LinDistFlow on the reduced tree as cvxpy constraints and convex penalties, for the omniscient optimum.

Given the homes' net imports ``p_net_kwh [n, T]`` (kWh per step, any cvxpy expression), the branch flows
``P [m-1, T]`` [kW] and the squared node voltages ``W [m-1, T]`` [pu^2] become variables tied by two sparse
equalities per branch and step,

    P_b = sum of the homes at node b + sum of P over b's child branches          (flow balance, lossless)
    W_b = W_parent(b) - 2 (r_b + k x_b) P_b / s_base,   W_root = (slack / ratio)^2  (LinDistFlow, q = k p)

so the problem grows linearly with the tree (about 2 (m-1) variables and rows per step; ``m - 1`` is 110 for 55
homes on the IEEE feeder), not with ``n^2`` as the dense sensitivities would. The penalties are those of
:mod:`local_flex.network.costs` written as convex terms: one slack per home and step above both voltage limits,
and ``pos`` of ``|P_transformer|`` against the rating. Only constant matrices multiply variables, so a problem
built once with ``cp.Parameter`` data stays DPP and Clarabel re-solves it for each day without recompiling. The
voltages are LinDistFlow's, the same numbers as :meth:`NetworkModel.lindistflow` (at or above AC by up to ~0.005
pu at heavy load: tighten ``v_min_pu`` by 0.002-0.003 pu where the optimum leans on the limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from .errors import NetworkError
from .linear import NetworkModel
from .params import NetworkParams


@dataclass(frozen=True)
class CvxNetwork:
    """The network part of a cvxpy problem.

    Attributes:
        constraints: the LinDistFlow equalities (and the voltage band, with hard limits).
        penalty_gbp: the network penalty of the day, a scalar convex expression [GBP]: add it to the objective.
        voltage_gbp, transformer_gbp, limit_gbp: its three parts [GBP].
        v2_home_pu: squared voltage at each home, ``[n, T]`` [pu^2] (affine expression).
        v2_node_pu: squared voltage at every non-root node, ``[m-1, T]`` [pu^2] (variable).
        p_branch_kw: active flow into each branch's downstream node, ``[m-1, T]`` [kW] (variable).
        p_transformer_kw: net import of the feeder through the transformer, ``[T]`` [kW] (affine expression).
    """

    constraints: list
    penalty_gbp: cp.Expression
    voltage_gbp: cp.Expression
    transformer_gbp: cp.Expression
    limit_gbp: cp.Expression
    v2_home_pu: cp.Expression
    v2_node_pu: cp.Variable
    p_branch_kw: cp.Variable
    p_transformer_kw: cp.Expression


def lindistflow_cvx(
    model: NetworkModel,
    p_net_kwh: cp.Expression,
    dt_h: float,
    params: NetworkParams,
    *,
    v2_lv_pu: float | cp.Parameter | None = None,
    hard_voltage_limits: bool = False,
) -> CvxNetwork:
    """LinDistFlow constraints and network penalties for a day of home net imports.

    Args:
        model: the feeder with its homes (its tree and power factor are used).
        p_net_kwh: net import of each home per step, ``[n, T]`` [kWh] (positive: import), a cvxpy expression.
        dt_h: length of a step [h].
        params: prices, limits and the voltage band; ``params.power_factor`` must equal ``model.power_factor``.
        v2_lv_pu: squared LV no-load voltage ``(slack / ratio)^2`` [pu^2], a float or a scalar ``cp.Parameter``
            (a day-varying tap); None: from the feeder's ``slack_pu``.
        hard_voltage_limits: constrain ``v_min^2 <= v^2 <= v_max^2`` at the homes instead of penalising (may be
            infeasible when the base load alone violates the band).

    Returns:
        The :class:`CvxNetwork`.

    Raises:
        NetworkError: a shape or a power factor that does not match the model, or a non-positive ``dt_h``.
    """
    tree = model.tree
    n, nb = tree.n_homes, tree.n_branches
    if len(p_net_kwh.shape) != 2 or p_net_kwh.shape[0] != n:
        raise NetworkError(f"p_net_kwh must have shape [{n}, T], got {tuple(p_net_kwh.shape)}")
    if not (isinstance(dt_h, (int, float)) and dt_h > 0):
        raise NetworkError(f"dt_h must be positive, got {dt_h!r}")
    if not math.isclose(params.power_factor, model.power_factor):
        raise NetworkError(
            f"params.power_factor {params.power_factor} differs from the model's {model.power_factor}: build the "
            "NetworkModel with power_factor=params.power_factor"
        )
    n_steps = p_net_kwh.shape[1]
    if v2_lv_pu is None:
        v2_lv_pu = (model.feeder.slack_pu / tree.ratio) ** 2
    s_base = model.feeder.s_base_kva
    k = model.q_per_p

    flow = cp.Variable((nb, n_steps), name="p_branch_kw")
    v2 = cp.Variable((nb, n_steps), name="v2_node_pu")
    children = tree.children()
    eye = sp.identity(nb, format="csr")
    incidence = tree.home_incidence() / dt_h  # kWh per step -> kW at each branch's node
    coef = sp.diags(2.0 * (tree.r_pu[1:] + k * tree.x_pu[1:]) / s_base)  # pu^2 per kW
    fed_by_root = (tree.parent[1:] == 0).astype(float)[:, None]  # branches hanging from the slack
    constraints = [
        (eye - children) @ flow == incidence @ p_net_kwh,
        (eye - children.T) @ v2 + coef @ flow == fed_by_root @ (v2_lv_pu * np.ones((1, n_steps))),
    ]
    select = sp.csr_matrix((np.ones(n), (np.arange(n), tree.home_node - 1)), shape=(n, nb))
    v2_home = select @ v2
    p_tr = flow[tree.transformer_node - 1, :]

    v_lo, v_hi = params.v_min_pu**2, params.v_max_pu**2
    if hard_voltage_limits:
        constraints += [v2_home >= v_lo, v2_home <= v_hi]
        voltage = cp.Constant(0.0)
    elif params.voltage_penalty_gbp_per_pu2_h > 0:
        # One slack per home and step for both sides (v_min < v_max, so at most one is positive): the optimum
        # sets it to max(v^2 - v_max^2, 0) + max(v_min^2 - v^2, 0), with half the variables of two pos() terms.
        violation = cp.Variable((n, n_steps), nonneg=True, name="voltage_violation_pu2")
        constraints += [violation >= v2_home - v_hi, violation >= v_lo - v2_home]
        voltage = params.voltage_penalty_gbp_per_pu2_h * dt_h * cp.sum(violation)
    else:
        voltage = cp.Constant(0.0)
    rating = model.transformer_rating_kva
    # |S| = sqrt(1 + k^2) |P| at a fixed power factor (lossless), so the overload is convex in P
    transformer = (
        params.transformer_penalty_gbp_per_kvah * dt_h * cp.sum(cp.pos(math.sqrt(1.0 + k * k) * cp.abs(p_tr) - rating))
    )
    limit = (
        params.limit_penalty_gbp_per_kwh
        * dt_h
        * cp.sum(cp.pos(p_tr - params.import_limit_pu * rating) + cp.pos(-p_tr - params.export_limit_pu * rating))
    )
    return CvxNetwork(
        constraints=constraints,
        penalty_gbp=voltage + transformer + limit,
        voltage_gbp=voltage,
        transformer_gbp=transformer,
        limit_gbp=limit,
        v2_home_pu=v2_home,
        v2_node_pu=v2,
        p_branch_kw=flow,
        p_transformer_kw=p_tr,
    )
