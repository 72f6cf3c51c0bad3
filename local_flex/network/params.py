"""Parameters of the network penalties and metrics, with units and defaults (docs/network.md explains them)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from .errors import NetworkError


@dataclass(frozen=True)
class NetworkParams:
    """Voltage band, penalty prices and limits of the LV network coupling.

    Used by :mod:`local_flex.network.costs` (env side) and :mod:`local_flex.network.cvx` (optimum), so the two
    price the network identically. Voltage penalties count **home connection points** only (cable joints would
    multiply the count tenfold without meaning anything to a customer).

    Attributes:
        v_min_pu: lower voltage limit at a home [pu] (0.94: GB statutory -6 % at 230 V).
        v_max_pu: upper voltage limit at a home [pu] (1.10: GB statutory +10 %).
        voltage_penalty_gbp_per_pu2_h: price of squared-voltage violation ``max(v^2 - v_max^2, 0) + max(v_min^2 -
            v^2, 0)`` per home and hour [GBP / (pu^2 h)]. Default 100: one home 0.01 pu below 0.94 pu for an hour
            (0.0187 pu^2) costs 1.9 GBP; on the IEEE feeder one more kW at a home lowers its own v^2 by ~0.001 pu^2
            and the sum over all 55 homes by ~0.03, so deepening a violation costs 0.1-3 GBP/kWh, at or above the
            import price: the optimum shifts load rather than violate.
        transformer_penalty_gbp_per_kvah: price of transformer loading above 100 % per kVA of excess and hour
            [GBP/kVAh] (1.0: several times the energy price, overload ages the transformer).
        import_limit_pu: aggregate import limit of the feeder, as a fraction of the transformer rating in kW per
            kVA [pu] (0.8: ~84 % of the rating in apparent power at power factor 0.95).
        export_limit_pu: aggregate export limit, same unit [pu].
        limit_penalty_gbp_per_kwh: price of energy imported or exported beyond those limits [GBP/kWh] (0.2; the
            paper's 6 kW at 0.01 GBP/kWh never bound anything plausible).
        power_factor: power factor of every home, ``q = tan(acos(pf)) p`` for imports and exports alike [-].
    """

    v_min_pu: float = 0.94
    v_max_pu: float = 1.10
    voltage_penalty_gbp_per_pu2_h: float = 100.0
    transformer_penalty_gbp_per_kvah: float = 1.0
    import_limit_pu: float = 0.8
    export_limit_pu: float = 0.8
    limit_penalty_gbp_per_kwh: float = 0.2
    power_factor: float = 0.95

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise NetworkError(f"NetworkParams.{f.name} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if not 0.5 <= self.v_min_pu < 1.0:
            raise NetworkError(f"NetworkParams.v_min_pu must be in [0.5, 1), got {self.v_min_pu!r}")
        if not 1.0 < self.v_max_pu <= 1.5:
            raise NetworkError(f"NetworkParams.v_max_pu must be in (1, 1.5], got {self.v_max_pu!r}")
        for name in ("voltage_penalty_gbp_per_pu2_h", "transformer_penalty_gbp_per_kvah", "limit_penalty_gbp_per_kwh"):
            if getattr(self, name) < 0:
                raise NetworkError(f"NetworkParams.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("import_limit_pu", "export_limit_pu"):
            if getattr(self, name) <= 0:
                raise NetworkError(f"NetworkParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.power_factor <= 1:
            raise NetworkError(f"NetworkParams.power_factor must be in (0, 1], got {self.power_factor!r}")

    @property
    def q_per_p(self) -> float:
        """Reactive per active power of a home, ``tan(acos(power_factor))`` [kvar/kW]."""
        return math.tan(math.acos(self.power_factor))
