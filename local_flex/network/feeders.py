"""Feeders as data: a pandapower network reduced to the radial tree, in per unit, that the network models need.

``load_feeder`` takes a built-in name, a pandapower JSON file or a pandapower net, checks that the models can
represent it (one slack, one transformer at the slack, radial), and returns a :class:`Feeder`: numpy arrays in
breadth-first order from the slack, plus a prepared copy of the pandapower net (the dataset's own loads and
generators dropped; homes replace them) for the AC reference.

Per unit: every impedance is in pu on the power base ``s_base_kva`` (default 1000 kVA = 1 MVA) and the nominal
voltage of its bus (``v_base_kv``), as pandapower computes it; a power ``p_kw`` is ``p_kw / s_base_kva`` pu.
"""

from __future__ import annotations

import copy
import functools
import math
import os
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import NetworkError

S_BASE_KVA = 1000.0

# Tables of elements that inject power: the dataset's own rows are dropped (homes replace them). The load
# tables also give the candidate home buses.
_LOAD_TABLES = ("load", "asymmetric_load")
_INJECTION_TABLES = ("load", "asymmetric_load", "sgen", "asymmetric_sgen", "storage", "motor")
# Tables of elements the linear models cannot represent; an in-service row is an error.
_UNSUPPORTED_TABLES = (
    "gen", "shunt", "ward", "xward", "impedance", "trafo3w", "dcline", "svc", "tcsc", "ssc", "vsc",
)  # fmt: skip


@dataclass(frozen=True)
class Transformer:
    """The substation transformer: the branch from the slack (its HV bus) to the LV busbar.

    Attributes:
        r_pu: series resistance [pu on ``s_base_kva`` and the LV bus's voltage].
        x_pu: series reactance [pu, same base].
        rating_kva: rated apparent power (x parallel units) [kVA].
        ratio: off-nominal voltage ratio (tap and rated voltages against the buses' nominal voltages); the LV
            no-load voltage is ``slack_pu / ratio`` [-].
        hv_bus, lv_bus: pandapower indices of its HV and LV buses.
        index: its pandapower index in ``net.trafo``.
        current_factor: loading = ``|I_lv| [pu] * s_base_kva / rating_kva * current_factor``: pandapower's
            current-based loading, the larger of ``I_hv * vn_hv`` and ``I_lv * vn_lv`` at the rated voltages
            (1 when those equal the buses' nominal voltages and there is no tap) [-].
    """

    r_pu: float
    x_pu: float
    rating_kva: float
    ratio: float
    hv_bus: int
    lv_bus: int
    index: int
    current_factor: float = 1.0


@dataclass(frozen=True, eq=False)
class Feeder:
    """A radial LV feeder under one substation transformer, as plain arrays in breadth-first order from the slack.

    Position ``i`` (0 = the slack bus) is pandapower bus ``bus_ids[i]``; the branch into position ``i`` comes
    from ``parent[i]``. Position 0 has no branch (``parent = -1``, zeros). Built by :func:`load_feeder`.

    Attributes:
        name: built-in name, file stem or net name.
        bus_ids: pandapower bus index of each position, ``[n_bus]``.
        parent: position of each bus's parent, ``[n_bus]`` (-1 at the slack).
        r_pu, x_pu: series resistance and reactance of the branch into each position, ``[n_bus]`` [pu].
        rating_kva: rating of that branch, ``[n_bus]`` [kVA]; NaN where the dataset has none that means anything.
        length_km: cable length of that branch, ``[n_bus]`` [km] (0 for the transformer).
        branch: name of that branch, e.g. ``"line 12"`` or ``"trafo 0"`` (``""`` at the slack).
        v_base_kv: nominal voltage of each bus, ``[n_bus]`` [kV].
        transformer: the substation transformer (its branch is the one into ``position(transformer.lv_bus)``).
        load_bus_ids: bus of each of the dataset's loads, in dataset order (``load`` then ``asymmetric_load``),
            ``[n_loads]``: the candidate home buses.
        slack_pu: voltage magnitude of the slack [pu].
        s_base_kva: the power base of every pu value [kVA].
        line_ratings: whether ``rating_kva`` holds real line ratings (False: only the transformer's is real).
        net: a prepared pandapower net for the AC reference (injections dropped, the slack at ``slack_pu``), or
            None for a feeder built from arrays.
        aliases: pandapower buses fused into another by closed bus-bus switches, ``{bus: representative}``.
    """

    name: str
    bus_ids: np.ndarray
    parent: np.ndarray
    r_pu: np.ndarray
    x_pu: np.ndarray
    rating_kva: np.ndarray
    length_km: np.ndarray
    branch: tuple[str, ...]
    v_base_kv: np.ndarray
    transformer: Transformer
    load_bus_ids: np.ndarray
    slack_pu: float = 1.0
    s_base_kva: float = S_BASE_KVA
    line_ratings: bool = True
    net: Any = field(default=None, repr=False)
    aliases: dict[int, int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        n = len(self.bus_ids)
        for attr in ("parent", "r_pu", "x_pu", "rating_kva", "length_km", "v_base_kv"):
            if len(getattr(self, attr)) != n:
                raise NetworkError(f"feeder {self.name!r}: {attr} has {len(getattr(self, attr))} entries, not {n}")
        if n < 2 or self.parent[0] != -1 or np.any(self.parent[1:] < 0) or np.any(self.parent[1:] >= np.arange(1, n)):
            raise NetworkError(f"feeder {self.name!r}: parent must list each bus after its parent, -1 first only")
        if not (math.isfinite(self.slack_pu) and 0.5 <= self.slack_pu <= 1.5):
            raise NetworkError(f"feeder {self.name!r}: slack_pu must be in [0.5, 1.5], got {self.slack_pu!r}")
        if not (math.isfinite(self.s_base_kva) and self.s_base_kva > 0):
            raise NetworkError(f"feeder {self.name!r}: s_base_kva must be positive, got {self.s_base_kva!r}")
        lookup = {int(b): i for i, b in enumerate(self.bus_ids)}
        lookup.update({int(a): lookup[int(r)] for a, r in self.aliases.items()})
        object.__setattr__(self, "_lookup", lookup)
        lv = self.position([self.transformer.lv_bus])[0]
        if self.parent[lv] != 0:
            raise NetworkError(f"feeder {self.name!r}: the transformer's LV bus must be a child of the slack")
        # buses downstream of the transformer (the LV feeder): parents come first, so one pass marks them
        is_lv = np.zeros(n, dtype=bool)
        is_lv[lv] = True
        for i in range(lv + 1, n):
            is_lv[i] = is_lv[self.parent[i]]
        object.__setattr__(self, "is_lv", is_lv)

    @property
    def n_bus(self) -> int:
        """Number of buses (positions) in the tree."""
        return len(self.bus_ids)

    @property
    def lv_position(self) -> int:
        """Position of the transformer's LV busbar."""
        return self._lookup[int(self.transformer.lv_bus)]

    def position(self, bus_ids: Sequence[int] | np.ndarray) -> np.ndarray:
        """Positions of pandapower bus indices (fused buses map to their representative).

        Raises:
            NetworkError: naming the first bus index that the feeder does not have.
        """
        out = np.empty(len(bus_ids), dtype=np.int64)
        for k, b in enumerate(bus_ids):
            try:
                out[k] = self._lookup[int(b)]
            except (KeyError, TypeError, ValueError):
                raise NetworkError(
                    f"feeder {self.name!r} has no bus {b!r} (bus indices are pandapower's; it has {self.n_bus} "
                    f"buses, e.g. {[int(x) for x in self.bus_ids[:5]]})"
                ) from None
        return out

    def distance_km(self) -> np.ndarray:
        """Cable distance of each bus from the transformer, ``[n_bus]`` [km]."""
        out = np.zeros(self.n_bus)
        for i in range(1, self.n_bus):
            out[i] = out[self.parent[i]] + self.length_km[i]
        return out

    def summary(self) -> dict[str, Any]:
        """A few descriptive numbers (JSON-serialisable)."""
        n_children = np.bincount(self.parent[1:], minlength=self.n_bus)
        return {
            "name": self.name,
            "buses": self.n_bus,
            "loads": len(self.load_bus_ids),
            "junctions": int(np.sum(n_children >= 2)),
            "transformer_kva": self.transformer.rating_kva,
            "cable_km": float(self.length_km.sum()),
            "farthest_km": float(self.distance_km().max()),
            "slack_pu": self.slack_pu,
            "line_ratings": self.line_ratings,
        }


# --- built-in feeders ------------------------------------------------------------------------------------------


def _ieee_eu_lv():
    import pandapower.networks as pn

    # The dataset holds positive-sequence data: runpp solves it balanced once asymmetric_load is dropped.
    return pn.ieee_european_lv_asymmetric("on_peak_566")


def _kerber_vorstadt():
    import pandapower.networks as pn

    return pn.create_kerber_vorstadtnetz_kabel_1()


def _kerber_dorf():
    import pandapower.networks as pn

    return pn.create_kerber_dorfnetz()


def _cigre_lv_residential():
    import pandapower.networks as pn
    import pandapower.toolbox as tb

    net = pn.create_cigre_network_lv()
    # keep the MV slack bus and the residential subnetwork (one transformer); drop industrial and commercial
    other = net.bus.index[~net.bus.name.astype(str).str.fullmatch(r"Bus (0|R\d+)")]
    tb.drop_buses(net, other)
    return net


@dataclass(frozen=True)
class _BuiltIn:
    build: Callable[[], Any]
    line_ratings: bool  # False: the dataset's line ratings are placeholders
    about: str


BUILT_IN_FEEDERS: dict[str, _BuiltIn] = {
    "ieee_eu_lv": _BuiltIn(
        _ieee_eu_lv,
        False,
        "IEEE European LV test feeder, balanced (907 buses, 55 loads, 0.8 MVA); line ratings "
        "are a 421 A placeholder, so only the transformer's is used",
    ),
    "kerber_vorstadt": _BuiltIn(
        _kerber_vorstadt, True, "Kerber Vorstadtnetz Kabel 1 (294 buses, 146 loads, 0.63 MVA), NAYY/NYY cables"
    ),
    "kerber_dorf": _BuiltIn(_kerber_dorf, True, "Kerber Dorfnetz (116 buses, 57 loads, 0.4 MVA)"),
    "cigre_lv_residential": _BuiltIn(
        _cigre_lv_residential,
        False,
        "CIGRE LV benchmark, residential subnetwork (19 buses, 6 loads, 0.5 MVA); line ratings are a 1 kA placeholder",
    ),
}


@functools.cache
def _built_in_net_cached(name: str):
    return BUILT_IN_FEEDERS[name].build()


def _built_in_net(name: str):
    """A fresh copy of a built-in net (pandapower takes seconds to build the IEEE one, a copy ~0.1 s)."""
    return copy.deepcopy(_built_in_net_cached(name))


def load_feeder(
    source: str | os.PathLike | Any,
    *,
    slack_pu: float = 1.0,
    s_base_kva: float = S_BASE_KVA,
    line_ratings: bool | None = None,
    name: str | None = None,
) -> Feeder:
    """Load a feeder from a built-in name, a pandapower JSON file or a pandapower net.

    Args:
        source: a name in :data:`BUILT_IN_FEEDERS` (``"ieee_eu_lv"``, ``"kerber_vorstadt"``, ``"kerber_dorf"``,
            ``"cigre_lv_residential"``), a path to a pandapower JSON file (``pandapower.to_json``), or a
            ``pandapowerNet`` (copied, not modified).
        slack_pu: voltage magnitude of the slack (the transformer's HV bus) [pu]; the paper's code used 1.0, the
            IEEE dataset 1.05.
        s_base_kva: power base of every pu value [kVA].
        line_ratings: whether the dataset's line ratings are real; None: True except for the built-ins that carry
            placeholders (IEEE, CIGRE). False sets every line rating to NaN (the transformer's stays).
        name: the feeder's name (default: the built-in name, the file stem or the net's name).

    Returns:
        The :class:`Feeder`.

    Raises:
        NetworkError: an unknown name or a file that does not load (naming it), or a network the models cannot
            represent: not one in-service slack and one transformer at it, not radial (naming the branch that
            closes a loop), loads on buses the slack does not supply, or unsupported elements (naming the table).
    """
    import pandapower as pp

    if isinstance(source, pp.pandapowerNet):
        net = copy.deepcopy(source)
        label = name or (str(net.name) if getattr(net, "name", "") else "net")
        default_ratings = True
    elif isinstance(source, str) and source in BUILT_IN_FEEDERS:
        net, label, default_ratings = _built_in_net(source), name or source, BUILT_IN_FEEDERS[source].line_ratings
    elif isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise NetworkError(
                f"feeder {os.fspath(source)!r} is neither a built-in name ({sorted(BUILT_IN_FEEDERS)}) nor a file"
            )
        try:
            net = pp.from_json(os.fspath(path))
        except Exception as exc:  # pandapower raises many kinds: name the file and what it said
            raise NetworkError(
                f"feeder file {os.fspath(path)!r} does not load as a pandapower JSON net: {exc}"
            ) from exc
        if not isinstance(net, pp.pandapowerNet):
            raise NetworkError(f"feeder file {os.fspath(path)!r} holds a {type(net).__name__}, not a pandapower net")
        label, default_ratings = name or path.stem, True
    else:
        raise NetworkError(f"feeder source must be a name, a path or a pandapower net, got {type(source).__name__}")
    return _from_net(net, label, slack_pu, s_base_kva, default_ratings if line_ratings is None else line_ratings)


def _table(net, name: str):
    """The in-service rows of a table (empty when the net lacks it)."""
    if name not in net or not hasattr(net[name], "columns") or len(net[name]) == 0:
        return None
    frame = net[name]
    return frame[frame["in_service"].astype(bool)] if "in_service" in frame.columns else frame


class _Fuse:
    """Union-find over bus indices (closed bus-bus switches join buses into one electrical node)."""

    def __init__(self) -> None:
        self.up: dict[int, int] = {}

    def find(self, b: int) -> int:
        root = b
        while self.up.get(root, root) != root:
            root = self.up[root]
        while b != root:  # path compression
            self.up[b], b = root, self.up.get(b, b)
        return root

    def join(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.up[max(ra, rb)] = min(ra, rb)


def _from_net(net, label: str, slack_pu: float, s_base_kva: float, line_ratings: bool) -> Feeder:
    import pandapower.toolbox as tb

    where = f"feeder {label!r}"
    for table in _UNSUPPORTED_TABLES:
        rows = _table(net, table)
        if rows is not None and len(rows):
            raise NetworkError(
                f"{where}: {len(rows)} in-service {table!r} element(s); the models support buses, "
                "lines, one 2-winding transformer, one ext_grid and switches"
            )
    bus_in = net.bus.index[net.bus["in_service"].astype(bool)]
    in_service = set(int(b) for b in bus_in)
    load_bus_ids = []
    for table in _LOAD_TABLES:
        rows = _table(net, table)
        if rows is not None:
            load_bus_ids += [int(b) for b in rows["bus"] if int(b) in in_service]
    for table in _INJECTION_TABLES:
        if table in net and len(net[table]):
            net[table] = net[table].iloc[0:0]

    if "tap_dependency_table" not in net.trafo:  # data from before pandapower 3 (the IEEE set): say "no table"
        net.trafo["tap_dependency_table"] = False
    ext = _table(net, "ext_grid")
    if ext is None or len(ext) != 1:
        raise NetworkError(
            f"{where}: needs exactly one in-service ext_grid (the slack), found {0 if ext is None else len(ext)}"
        )
    net.ext_grid.loc[ext.index, "vm_pu"] = slack_pu

    fuse = _Fuse()
    open_lines, open_trafos = set(), set()
    switches = _table(net, "switch")
    if switches is not None:
        for sw in switches.itertuples():
            closed = bool(sw.closed)
            if sw.et == "b" and closed:
                if float(getattr(sw, "z_ohm", 0.0) or 0.0) > 0:
                    raise NetworkError(f"{where}: bus-bus switch {sw.Index} has z_ohm {sw.z_ohm}; only ideal ones")
                if int(sw.bus) in in_service and int(sw.element) in in_service:
                    fuse.join(int(sw.bus), int(sw.element))
            elif sw.et == "l" and not closed:
                open_lines.add(int(sw.element))
            elif sw.et == "t" and not closed:
                open_trafos.add(int(sw.element))

    vn = net.bus["vn_kv"].astype(float)
    # edges: (kind, index, a, b, r_pu, x_pu, rating_kva, length_km)
    edges = []
    lines = _table(net, "line")
    if lines is not None:
        for ln in lines.itertuples():
            a, b = int(ln.from_bus), int(ln.to_bus)
            if ln.Index in open_lines or a not in in_service or b not in in_service:
                continue
            if not math.isclose(vn[a], vn[b], rel_tol=1e-4):
                raise NetworkError(f"{where}: line {ln.Index} joins buses {a} ({vn[a]} kV) and {b} ({vn[b]} kV)")
            z_base_ohm = vn[a] ** 2 / (s_base_kva / 1000.0)
            parallel = float(ln.parallel)
            r_pu = ln.r_ohm_per_km * ln.length_km / parallel / z_base_ohm
            x_pu = ln.x_ohm_per_km * ln.length_km / parallel / z_base_ohm
            rating = math.sqrt(3) * vn[a] * ln.max_i_ka * parallel * float(getattr(ln, "df", 1.0)) * 1000.0
            edges.append(
                ("line", int(ln.Index), a, b, r_pu, x_pu, rating if line_ratings else math.nan, float(ln.length_km))
            )
    trafos = _table(net, "trafo")
    trafos = None if trafos is None else trafos[~trafos.index.isin(list(open_trafos))]
    if trafos is None or len(trafos) != 1:
        raise NetworkError(
            f"{where}: needs exactly one in-service transformer (the substation), found "
            f"{0 if trafos is None else len(trafos)}"
        )
    transformer = _transformer(trafos.iloc[0], int(trafos.index[0]), vn, s_base_kva, where)
    edges.append(
        (
            "trafo",
            transformer.index,
            transformer.hv_bus,
            transformer.lv_bus,
            transformer.r_pu,
            transformer.x_pu,
            transformer.rating_kva,
            0.0,
        )
    )

    slack = fuse.find(int(ext["bus"].iloc[0]))
    if fuse.find(transformer.hv_bus) != slack:
        raise NetworkError(
            f"{where}: the transformer's HV bus {transformer.hv_bus} is not the slack bus {int(ext['bus'].iloc[0])}"
        )
    adjacency: dict[int, list[int]] = {}
    for k, (_, _, a, b, *_rest) in enumerate(edges):
        a, b = fuse.find(a), fuse.find(b)
        if a == b:
            raise NetworkError(f"{where}: {edges[k][0]} {edges[k][1]} joins bus {edges[k][2]} to itself")
        adjacency.setdefault(a, []).append(k)
        adjacency.setdefault(b, []).append(k)

    # breadth-first from the slack: parents before children; an edge to a visited bus closes a loop
    order, parent, via = [slack], {slack: -1}, {slack: -1}
    queue = deque([slack])
    while queue:
        u = queue.popleft()
        for k in adjacency.get(u, []):
            if k == via[u]:
                continue
            kind, index, a, b, *_ = edges[k]
            v = fuse.find(b) if fuse.find(a) == u else fuse.find(a)
            if v in parent:
                raise NetworkError(f"{where}: not radial: {kind} {index} (bus {a} - bus {b}) closes a loop")
            parent[v], via[v] = u, k
            order.append(v)
            queue.append(v)
    reached = set(order)
    unsupplied = sorted(b for b in in_service if fuse.find(b) not in reached)
    stranded = sorted({b for b in load_bus_ids if fuse.find(b) not in reached})
    if stranded:
        raise NetworkError(f"{where}: loads at buses {stranded[:10]} are not connected to the slack")
    if unsupplied:  # isolated buses without loads: drop them so that every AC solver sees one connected network
        tb.drop_buses(net, unsupplied)

    position = {b: i for i, b in enumerate(order)}
    n = len(order)
    parent_pos = np.array([-1] + [position[parent[b]] for b in order[1:]], dtype=np.int64)
    r_pu, x_pu, rating, length = np.zeros(n), np.zeros(n), np.full(n, math.nan), np.zeros(n)
    names = [""] * n
    for i, b in enumerate(order[1:], start=1):
        kind, index, _, _, r, x, s, km = edges[via[b]]
        r_pu[i], x_pu[i], rating[i], length[i], names[i] = r, x, s, km, f"{kind} {index}"
    aliases = {b: fuse.find(b) for b in in_service if fuse.find(b) != b and fuse.find(b) in reached}
    return Feeder(
        name=label,
        bus_ids=np.array(order, dtype=np.int64),
        parent=parent_pos,
        r_pu=r_pu,
        x_pu=x_pu,
        rating_kva=rating,
        length_km=length,
        branch=tuple(names),
        v_base_kv=np.array([vn[b] for b in order]),
        transformer=transformer,
        load_bus_ids=np.array(load_bus_ids, dtype=np.int64),
        slack_pu=float(slack_pu),
        s_base_kva=float(s_base_kva),
        line_ratings=bool(line_ratings),
        net=net,
        aliases=aliases,
    )


def _float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _transformer(row, index: int, vn, s_base_kva: float, where: str) -> Transformer:
    """Series impedance and ratio as pandapower computes them (ratio tap changer; magnetising branch neglected)."""
    table = row.get("tap_dependency_table", False)
    if isinstance(table, (bool, np.bool_)) and bool(table):
        raise NetworkError(f"{where}: transformer {index} uses a tap dependency table, which is not supported")
    vn_hv, vn_lv = float(row["vn_hv_kv"]), float(row["vn_lv_kv"])
    # pandapower >= 3 applies a tap only for a "Ratio" or "Symmetrical" changer ("Ideal" shifts the angle only);
    # nets without the column (older data) apply any finite tap
    changer = row.get("tap_changer_type", "Ratio")
    tap_pos, tap_neutral, step = (_float(row.get(c)) for c in ("tap_pos", "tap_neutral", "tap_step_percent"))
    if changer in ("Ratio", "Symmetrical") and all(math.isfinite(v) for v in (tap_pos, tap_neutral, step)):
        du = (tap_pos - tap_neutral) * step / 100.0
        angle = math.radians(_float(row.get("tap_step_degree")) if math.isfinite(_float(row.get("tap_step_degree")))
                             else 0.0)  # fmt: skip
        factor = math.hypot(1.0 + du * math.cos(angle), du * math.sin(angle))
        if row.get("tap_side") == "hv":
            vn_hv *= factor
        elif row.get("tap_side") == "lv":
            vn_lv *= factor
    hv_bus, lv_bus = int(row["hv_bus"]), int(row["lv_bus"])
    sn_kva = float(row["sn_mva"]) * 1000.0
    parallel = float(row.get("parallel", 1))
    # pandapower refers the impedance to the LV side with the tapped LV voltage (build_branch._calc_r_x_from_dataframe)
    scale = (vn_lv / vn[lv_bus]) ** 2 * s_base_kva / sn_kva / parallel
    z, r = float(row["vk_percent"]) / 100.0 * scale, float(row["vkr_percent"]) / 100.0 * scale
    if not (math.isfinite(z) and 0 <= r <= z and z > 0 and sn_kva > 0):
        raise NetworkError(
            f"{where}: transformer {index} has vk {row['vk_percent']} %, vkr {row['vkr_percent']} %, "
            f"sn {row['sn_mva']} MVA"
        )
    ratio = (vn_hv / vn[hv_bus]) / (vn_lv / vn[lv_bus])
    # I_hv = I_lv / ratio in pu; each side's current counts at its rated (untapped) voltage
    current_factor = max(float(row["vn_lv_kv"]) / vn[lv_bus], float(row["vn_hv_kv"]) / vn[hv_bus] / ratio)
    return Transformer(
        r_pu=float(r),
        x_pu=float(math.sqrt(z * z - r * r)),
        rating_kva=sn_kva * parallel,
        ratio=float(ratio),
        hv_bus=hv_bus,
        lv_bus=lv_bus,
        index=index,
        current_factor=float(current_factor),
    )
