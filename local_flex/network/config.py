"""The configuration of the LV feeder under the homes (the jobs' ``network`` group, docs/network.md).

:class:`NetworkConfig` says whether the system has a feeder, which one, where the homes connect and how the
network is priced. The system's coupling stage (:class:`local_flex.system.couplings.FeederCoupling`) builds the
feeder, the placement and the :class:`~local_flex.network.linear.NetworkModel` from it.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

from local_flex.checks import flag, number, text, whole

from .errors import NetworkError
from .feeders import BUILT_IN_FEEDERS, Feeder, load_feeder
from .params import NetworkParams
from .placement import Placement, place_homes

_PARAM_FIELDS = tuple(f.name for f in fields(NetworkParams))


@dataclass(frozen=True)
class NetworkConfig:
    """The LV feeder under the homes, its placement and its prices (``network.*`` on the command line).

    Off by default: without a feeder every result is what it was before the network existed. On, every step's net
    imports go through LinDistFlow on the feeder and the network penalties join the system's cost (the reward, the
    optimum, the baselines and every report). Builds :class:`~local_flex.network.params.NetworkParams`
    (:attr:`params`).

    Attributes:
        enabled: model the LV feeder (voltages, transformer loading, network penalties); false: no feeder.
        feeder: a built-in feeder (ieee_eu_lv, kerber_vorstadt, kerber_dorf, cigre_lv_residential) or the path of a
            pandapower JSON file (pandapower.to_json).
        placement_seed: seed of the placement of homes on the feeder's buses (load buses first, then free LV buses).
        bus_ids: an explicit pandapower bus index per home (null: placed from placement_seed); e.g. the bus_ids of
            a run's placement.json.
        allow_free_buses: homes beyond the feeder's load buses go to free LV buses (false: an error).
        slack_pu: voltage of the slack (the transformer's HV bus) [pu]; 1.0 as in the paper's code.
        v_min_pu: lower voltage limit at a home [pu] (GB statutory -6 %).
        v_max_pu: upper voltage limit at a home [pu] (GB statutory +10 %).
        voltage_penalty_gbp_per_pu2_h: price of squared-voltage violation per home and hour [GBP / (pu^2 h)].
        transformer_penalty_gbp_per_kvah: price of transformer loading above its rating [GBP/kVAh].
        import_limit_pu: aggregate import limit of the feeder [kW per kVA of transformer rating].
        export_limit_pu: aggregate export limit of the feeder [kW per kVA of transformer rating].
        limit_penalty_gbp_per_kwh: price of energy beyond the aggregate limits [GBP/kWh].
        power_factor: power factor of every home, imports and exports alike (q = tan(acos(pf)) p) [-].
        ac_check: evaluations also run exact AC power flow on every step (power-grid-model, else pandapower) and
            report its voltage metrics beside LinDistFlow's (``ac_`` keys).
    """

    enabled: bool = False
    feeder: str = "ieee_eu_lv"
    placement_seed: int = 0
    bus_ids: tuple[int, ...] | None = None
    allow_free_buses: bool = True
    slack_pu: float = 1.0
    v_min_pu: float = NetworkParams.v_min_pu
    v_max_pu: float = NetworkParams.v_max_pu
    voltage_penalty_gbp_per_pu2_h: float = NetworkParams.voltage_penalty_gbp_per_pu2_h
    transformer_penalty_gbp_per_kvah: float = NetworkParams.transformer_penalty_gbp_per_kvah
    import_limit_pu: float = NetworkParams.import_limit_pu
    export_limit_pu: float = NetworkParams.export_limit_pu
    limit_penalty_gbp_per_kwh: float = NetworkParams.limit_penalty_gbp_per_kwh
    power_factor: float = NetworkParams.power_factor
    ac_check: bool = False

    def __post_init__(self) -> None:
        g = "network"
        flag(g, "enabled", self.enabled)
        text(g, "feeder", self.feeder)
        whole(g, "placement_seed", self.placement_seed, 0)
        if self.bus_ids is not None:
            ids = self.bus_ids
            if isinstance(ids, (str, bytes)) or not hasattr(ids, "__len__") or not ids:
                raise ValueError(f"network.bus_ids = {ids!r}: must be a non-empty list of bus indices (or null)")
            for b in ids:
                whole(g, "bus_ids", b, 0)
            object.__setattr__(self, "bus_ids", tuple(ids))
        flag(g, "allow_free_buses", self.allow_free_buses)
        number(g, "slack_pu", self.slack_pu, 0.5, 1.5)
        for name, low, high, closed in (("v_min_pu", 0.5, 1.0, "[0.5, 1)"), ("v_max_pu", 1.0, 1.5, "(1, 1.5]")):
            value = getattr(self, name)
            ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
            if not (ok and (low <= value < high if name == "v_min_pu" else low < value <= high)):
                raise ValueError(f"network.{name} = {value!r}: must be a number in {closed}")
        for name in ("voltage_penalty_gbp_per_pu2_h", "transformer_penalty_gbp_per_kvah", "limit_penalty_gbp_per_kwh"):
            number(g, name, getattr(self, name), 0.0)
        for name in ("import_limit_pu", "export_limit_pu"):
            number(g, name, getattr(self, name), 0.0, strict=True)
        number(g, "power_factor", self.power_factor, 0.0, 1.0, strict=True)
        flag(g, "ac_check", self.ac_check)

    @property
    def params(self) -> NetworkParams:
        """The voltage band, prices, limits and power factor as :class:`NetworkParams`."""
        return NetworkParams(**{name: getattr(self, name) for name in _PARAM_FIELDS})

    def load(self) -> Feeder:
        """The feeder (loaded once per source, slack and file content).

        Raises:
            ValueError: one line naming ``network.feeder``, the value and what went wrong.
        """
        try:
            return _feeder(self.feeder, float(self.slack_pu), source_digest(self.feeder))
        except NetworkError as err:
            raise ValueError(f"network.feeder = {self.feeder!r}: {_line(err)}") from None

    def place(self, feeder: Feeder, n_homes: int) -> Placement:
        """Where the ``n_homes`` homes connect on ``feeder``.

        Raises:
            ValueError: one line naming ``network.bus_ids`` or ``network.feeder`` and why (a bus the feeder lacks,
                one on the HV side, more homes than buses, a list of another length than the fleet).
        """
        if self.bus_ids is not None and len(self.bus_ids) != n_homes:
            raise ValueError(
                f"network.bus_ids has {len(self.bus_ids)} entries for {n_homes} homes: give one bus index per home"
            )
        try:
            return place_homes(
                feeder, n_homes, seed=self.placement_seed, bus_ids=self.bus_ids, allow_free_buses=self.allow_free_buses
            )
        except NetworkError as err:
            key, value = ("bus_ids", list(self.bus_ids)) if self.bus_ids is not None else ("feeder", self.feeder)
            raise ValueError(f"network.{key} = {value!r}: {_line(err)}") from None


def source_digest(source: str) -> str:
    """The sha256 of a feeder file's bytes (``""`` for a built-in name): part of the system's fingerprint, so a
    file changed on disk never reuses the results of its old content."""
    if source in BUILT_IN_FEEDERS:
        return ""
    path = Path(source)
    if not path.is_file():
        return ""
    stat = path.stat()
    return _file_digest(os.fspath(path.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=16)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.lru_cache(maxsize=8)
def _feeder(source: str, slack_pu: float, digest: str) -> Feeder:
    return load_feeder(source, slack_pu=slack_pu)


def _line(err: Exception) -> str:
    text_ = str(err).strip().splitlines()
    return text_[0] if text_ else type(err).__name__
