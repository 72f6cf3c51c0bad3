"""Exact (balanced) AC power flow for given home powers, many steps at once: the reference for the linear models.

Two backends on the feeder's prepared pandapower net (the dataset's loads dropped; one constant-power load per
home at its bus; the slack at ``feeder.slack_pu``): pandapower's Newton-Raphson ``runpp`` one scenario at a time,
and power-grid-model's batch Newton-Raphson (through power-grid-model-io's converter), about 100x faster, used by
default when both packages are installed. Both model what the linear models neglect (line capacitance, the
transformer's magnetising branch), so their difference is the linear models' whole error.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .errors import NetworkError
from .feeders import Feeder
from .placement import Placement

BACKENDS = ("auto", "pandapower", "power_grid_model")


@dataclass(frozen=True)
class ACResult:
    """AC power-flow results of ``S`` scenarios (numpy, float64).

    Attributes:
        v_pu: voltage at each home's bus, ``[S, n]`` [pu].
        v_bus_pu: voltage at every feeder bus, in feeder position order, ``[S, n_bus]`` [pu].
        transformer_loading_pu: transformer current in pu of its rating (the larger side), ``[S]``.
        p_transformer_kw, q_transformer_kvar: power into the transformer's HV side, ``[S]`` [kW], [kvar].
        backend: ``"pandapower"`` or ``"power_grid_model"``.
    """

    v_pu: np.ndarray
    v_bus_pu: np.ndarray
    transformer_loading_pu: np.ndarray
    p_transformer_kw: np.ndarray
    q_transformer_kvar: np.ndarray
    backend: str


def has_power_grid_model() -> bool:
    """Whether power-grid-model and power-grid-model-io are importable."""
    try:
        import power_grid_model  # noqa: F401
        import power_grid_model_io  # noqa: F401
    except ImportError:
        return False
    return True


def ac_power_flow(
    feeder: Feeder,
    placement: Placement,
    p_kw,
    q_kvar=None,
    *,
    power_factor: float = 0.95,
    backend: str = "auto",
    tolerance_kva: float = 1e-5,
) -> ACResult:
    """AC power flow of ``S`` scenarios of home powers.

    Args:
        feeder: the feeder (needs its prepared pandapower net: built by :func:`load_feeder`).
        placement: where the homes connect.
        p_kw: net active import of each home, ``[S, n]`` (or ``[n]``) [kW], numpy or torch (positive: import).
        q_kvar: reactive import, same shape [kvar]; None: ``tan(acos(power_factor)) * p_kw`` (as the linear models).
        power_factor: used when ``q_kvar`` is None [-].
        backend: ``"auto"`` (power-grid-model when installed, else pandapower), ``"pandapower"`` or
            ``"power_grid_model"``.
        tolerance_kva: power-mismatch tolerance of Newton-Raphson [kVA].

    Returns:
        The :class:`ACResult`.

    Raises:
        NetworkError: bad shapes or values, an unknown or missing backend, a feeder without a net, or a power
            flow that does not converge (naming the scenario index and its total load).
    """
    if backend not in BACKENDS:
        raise NetworkError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if feeder.net is None:
        raise NetworkError(f"feeder {feeder.name!r} has no pandapower net (built from arrays): no AC reference")
    if not (0 < power_factor <= 1):
        raise NetworkError(f"power_factor must be in (0, 1], got {power_factor!r}")
    p = _as_array(p_kw, "p_kw")
    if p.ndim == 1:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != placement.n_homes:
        raise NetworkError(f"p_kw must have shape [S, {placement.n_homes}], got {tuple(np.shape(p_kw))}")
    q = math.tan(math.acos(power_factor)) * p if q_kvar is None else _as_array(q_kvar, "q_kvar").reshape(p.shape)
    positions = placement.positions(feeder)
    if backend == "auto":
        backend = "power_grid_model" if has_power_grid_model() else "pandapower"
    if backend == "power_grid_model":
        if not has_power_grid_model():
            raise NetworkError("backend 'power_grid_model' needs power-grid-model and power-grid-model-io installed")
        v_bus, loading, p_tr, q_tr = _pgm(feeder, placement, p, q, tolerance_kva)
    else:
        v_bus, loading, p_tr, q_tr = _pandapower(feeder, placement, p, q, tolerance_kva)
    return ACResult(
        v_pu=v_bus[:, positions],
        v_bus_pu=v_bus,
        transformer_loading_pu=loading,
        p_transformer_kw=p_tr,
        q_transformer_kvar=q_tr,
        backend=backend,
    )


def _as_array(x, name: str) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    out = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise NetworkError(f"{name} must be finite")
    return out


def _net_with_homes(feeder: Feeder, placement: Placement, p_kw: np.ndarray, q_kvar: np.ndarray):
    import copy

    import pandapower as pp

    net = copy.deepcopy(feeder.net)
    bus = feeder.bus_ids[placement.positions(feeder)]
    index = pp.create_loads(
        net, bus, p_mw=p_kw / 1000.0, q_mvar=q_kvar / 1000.0, name=[f"home {h}" for h in range(len(bus))]
    )
    return net, np.asarray(index)


def _diverged(s: int, p_kw: np.ndarray, backend: str) -> NetworkError:
    return NetworkError(
        f"AC power flow ({backend}) did not converge for scenario {s} (total home load {p_kw[s].sum():.1f} kW, "
        f"largest {p_kw[s].max():.1f} kW): probably past voltage collapse"
    )


def _pandapower(feeder, placement, p, q, tolerance_kva):
    import pandapower as pp

    net, loads = _net_with_homes(feeder, placement, p[0], q[0])
    n_s = len(p)
    v_bus = np.empty((n_s, feeder.n_bus))
    loading, p_tr, q_tr = np.empty(n_s), np.empty(n_s), np.empty(n_s)
    trafo = feeder.transformer.index
    for s in range(n_s):
        net.load.loc[loads, "p_mw"] = p[s] / 1000.0
        net.load.loc[loads, "q_mvar"] = q[s] / 1000.0
        try:
            pp.runpp(net, tolerance_mva=tolerance_kva / 1000.0, numba=False)
        except pp.LoadflowNotConverged:
            raise _diverged(s, p, "pandapower") from None
        v_bus[s] = net.res_bus.vm_pu.loc[feeder.bus_ids].to_numpy()
        loading[s] = net.res_trafo.loading_percent.at[trafo] / 100.0
        p_tr[s] = net.res_trafo.p_hv_mw.at[trafo] * 1000.0
        q_tr[s] = net.res_trafo.q_hv_mvar.at[trafo] * 1000.0
    return v_bus, loading, p_tr, q_tr


def _pgm(feeder, placement, p, q, tolerance_kva):
    from power_grid_model import CalculationMethod, ComponentType, PowerGridModel, initialize_array
    from power_grid_model.errors import PowerGridBatchError, PowerGridError
    from power_grid_model_io.converters import PandaPowerConverter

    net, loads = _net_with_homes(feeder, placement, p[0], q[0])
    for column in ("vk0_percent", "vkr0_percent", "si0_hv_partial"):
        if column in net.trafo:  # zero-sequence data: unused by a balanced calculation, and the converter warns
            net.trafo[column] = np.nan
    # the converter clips a no-load current below the iron losses (i0 < pfe / sn) and says so; clip it first
    net.trafo["i0_percent"] = np.maximum(net.trafo.i0_percent, 0.1 * net.trafo.pfe_kw / net.trafo.sn_mva)
    converter = PandaPowerConverter(log_level=logging.ERROR)
    data, _ = converter.load_input_data(net, make_extra_info=False)
    # pandapower's ext_grid is an ideal source; power-grid-model's default has 10 GVA short-circuit power
    data[ComponentType.source]["sk"] = 1e15
    load_ids = np.array([converter.get_id("load", int(i), name="const_power") for i in loads])
    node_ids = np.array([converter.get_id("bus", int(b)) for b in feeder.bus_ids])
    trafo_id = converter.get_id("trafo", feeder.transformer.index)
    update = initialize_array("update", ComponentType.sym_load, p.shape)
    update["id"] = load_ids[None, :]
    update["p_specified"] = p * 1000.0  # W
    update["q_specified"] = q * 1000.0  # var
    model = PowerGridModel(data)
    try:
        out = model.calculate_power_flow(
            update_data={ComponentType.sym_load: update},
            symmetric=True,
            error_tolerance=1e-8,  # power-grid-model's tolerance is on the voltage update [pu]
            max_iterations=30,
            calculation_method=CalculationMethod.newton_raphson,
        )
    except PowerGridBatchError as exc:
        failed = getattr(exc, "failed_scenarios", None)
        s = int(failed[0]) if failed is not None and len(failed) else -1
        raise _diverged(s, p, "power_grid_model") from exc
    except PowerGridError as exc:
        if len(p) == 1:
            raise _diverged(0, p, "power_grid_model") from exc
        raise NetworkError(f"power_grid_model failed: {exc}") from exc
    node = out[ComponentType.node]
    order = {int(i): k for k, i in enumerate(node["id"][0])}
    v_bus = node["u_pu"][:, [order[int(i)] for i in node_ids]]
    tr = out[ComponentType.transformer]
    k = int(np.flatnonzero(tr["id"][0] == trafo_id)[0])
    t_in = data[ComponentType.transformer]
    row = int(np.flatnonzero(t_in["id"] == trafo_id)[0])
    sn, u1, u2 = t_in["sn"][row], t_in["u1"][row], t_in["u2"][row]
    # current-based loading as pandapower's default (trafo_loading="current"): the larger side
    loading = np.maximum(tr["i_from"][:, k] * u1, tr["i_to"][:, k] * u2) * math.sqrt(3) / sn
    return v_bus, loading, tr["p_from"][:, k] / 1000.0, tr["q_from"][:, k] / 1000.0
