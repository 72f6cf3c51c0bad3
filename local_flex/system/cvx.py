"""cvxpy building blocks shared by the devices' parts of the optimiser's day program (docs/optimisation.md).

Variables are matrices ``[m, T]`` over a device's member homes; a start-of-step quantity is the end-of-step
variable shifted by one step with the day's initial value in front (:func:`shifted`).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from local_flex.system.devices.base import CvxPart


def col(values) -> np.ndarray:
    """A per-home constant as a column ``[m, 1]`` (broadcasts over the steps)."""
    return np.asarray(values, dtype=np.float64).reshape(-1, 1)


def shifted(initial, x: cp.Variable, rows: int) -> cp.Expression:
    """``[initial, x[:, :-1]]`` along the time axis: the start-of-step value from the end-of-step values."""
    first = np.broadcast_to(np.asarray(initial, dtype=np.float64).reshape(-1, 1), (rows, 1))
    if x.shape[1] == 1:
        return cp.Constant(np.array(first))
    return cp.hstack([cp.Constant(np.array(first)), x[:, :-1]])


def storage_part(
    b_in: cp.Variable,
    b_out: cp.Variable,
    c,
    *,
    driving,
    charge_cap,
    discharge_cap,
    end_min,
    end_max,
    wear_per_kwh,
    energy_name: str,
) -> CvxPart:
    """A battery's part (``c``: ``e_initial_kwh``, ``eta_charge``, ``eta_discharge`` of the member homes, numpy
    ``[m]``): energy balance over the day, charge and discharge caps, end-of-step energy bounds.

    ``e_end = e_start + b_in - b_out - driving``; the home imports ``b_in / eta_ch - eta_dis b_out``; wear is
    ``wear_per_kwh (b_in + b_out)`` (a constant wear of driving is added by the caller's accounting). The convex
    relaxation may charge and discharge in the same step; that only pays at very negative prices (docs).
    """
    m, n_steps = b_in.shape
    e_end = cp.Variable((m, n_steps), name=energy_name)
    e_start = shifted(c["e_initial_kwh"], e_end, m)
    constraints = [
        e_end == e_start + b_in - b_out - driving,
        b_in <= charge_cap,
        b_out <= discharge_cap,
        e_end >= end_min,
        e_end <= end_max,
    ]
    eta_in, eta_out = c["eta_charge"], c["eta_discharge"]
    wear = np.asarray(wear_per_kwh, dtype=np.float64)
    if np.all(wear == wear.flat[0]):
        wear_gbp = float(wear.flat[0]) * (cp.sum(b_in) + cp.sum(b_out))
    else:
        wear_gbp = cp.sum(cp.multiply(col(wear), b_in + b_out))

    def primary() -> np.ndarray:
        return b_in.value.clip(min=0.0) - b_out.value.clip(min=0.0)

    return CvxPart(
        constraints=constraints,
        balance=[cp.multiply(col(1.0 / eta_in), b_in), -cp.multiply(col(eta_out), b_out)],
        wear_gbp=wear_gbp,
        primary=primary,
        variables={"b_in": b_in, "b_out": b_out, energy_name: e_end},
    )
