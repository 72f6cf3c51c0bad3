"""Typed, validated parameters of the residential energy system.

Every default is the value of ``docs/model.md``. A per-home field takes either one number (all homes alike)
or a sequence of ``n_homes`` numbers (heterogeneous homes). Bad values raise :class:`ParameterError` naming
the field, the home where relevant, and the value.

The dataclasses are plain and frozen; :meth:`SystemParams.home_tensors` turns them into the per-home
TensorDict ``[n_homes]`` that the physics and the environment consume.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDict

from local_flex.physics import thermal

PerHome = float | Sequence[float]
PerHomeBool = bool | Sequence[bool]


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the field and the value."""


def _check_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ParameterError(f"{name} = {value!r}: must be a finite number")
    return float(value)


@dataclass(frozen=True)
class EVParams:
    """Vehicle-to-grid electric vehicle (model.md §5). A capacity of 0 means the home has no EV."""

    e_capacity_kwh: PerHome = 39.0
    """Battery capacity [kWh]; 0 = the home has no EV."""
    soc_initial_pu: PerHome = 1.0
    """State of charge at the start of the day, and the end-of-day target (E0 = soc_initial x capacity)."""
    soc_min_pu: PerHome = 0.10
    """Floor of the stored energy while plugged in."""
    p_charge_max_kw: PerHome = 6.6
    """Energy into the battery per hour."""
    p_discharge_max_kw: PerHome = 7.0
    """Decrease of stored energy per hour, driving included."""
    eta_charge: PerHome = 0.93274
    """One-way charging efficiency (energy stored per kWh drawn)."""
    eta_discharge: PerHome = 0.93274
    """One-way discharging efficiency (energy delivered per kWh taken out)."""


@dataclass(frozen=True)
class BuildingParams:
    """Building envelope and heat pump (model.md §6, ISO 13790 5R1C, "medium" class by default)."""

    has_heating: PerHomeBool = True
    """The home has heat-pump space heating (and hence comfort bounds)."""
    floor_area_m2: PerHome = 96.0
    """Heated floor area; the roof area equals it."""
    storey_height_m: PerHome = 2.4
    """Storey height (volume = floor area x height)."""
    wall_area_m2: PerHome = 69.7
    """Opaque wall area."""
    window_area_m2: PerHome = 21.56
    """Window area."""
    door_area_m2: PerHome = 2.8
    """Door area (counted with the windows)."""
    u_wall_w_per_m2k: PerHome = 1.0
    """U-value of the walls."""
    u_window_w_per_m2k: PerHome = 3.9
    """Nominal U of windows and the door; made effective as 1 / (1/U + window_extra_resistance)."""
    window_extra_resistance_m2k_per_w: PerHome = 0.04
    """Extra surface resistance of windows and the door."""
    u_roof_w_per_m2k: PerHome = 1.1
    """U-value of the roof."""
    u_ground_w_per_m2k: PerHome = 1.2
    """U-value of the ground floor."""
    ground_loss_share_pu: PerHome = 0.5
    """Share of the floor area losing heat to the ground (the roof area equals the floor area)."""
    mass_area_factor: PerHome = 2.5
    """A_m / A_f."""
    c_mass_j_per_m2k: PerHome = 165_000.0
    """Thermal capacity per floor area: C_m = c_mass x A_f."""
    total_area_factor: PerHome = 4.5
    """A_tot / A_f."""
    h_is_w_per_m2k: PerHome = 3.45
    """Heat transfer coefficient between the air and the surface node (ISO 13790)."""
    h_ms_w_per_m2k: PerHome = 9.1
    """Heat transfer coefficient between the mass and the surface node (ISO 13790)."""
    air_changes_per_h: PerHome = 1.0
    """Ventilation flow in building volumes per hour (1.0 gives 230.4 m3/h)."""
    air_heat_capacity_wh_per_m3k: PerHome = 0.34
    """Heat capacity of air (ventilation losses)."""
    internal_gains_w_per_m2: PerHome = 3.5
    """Internal heat gains per floor area."""
    internal_gains_air_share_pu: PerHome = 0.5
    """Share of the internal gains delivered to the air node."""
    cop: PerHome = 3.0
    """Coefficient of performance of the heat pump (heat per kWh of electricity)."""
    t_mass_initial_degc: PerHome = 16.0
    """Building mass temperature at the start of every day."""


@dataclass(frozen=True)
class ComfortParams:
    """Required indoor temperature and the band around it (model.md §6)."""

    t_required_high_degc: PerHome = 20.0
    """Required indoor temperature in the high periods."""
    t_required_low_degc: PerHome = 16.0
    """Required indoor temperature outside the high periods."""
    high_periods_h: tuple[tuple[float, float], ...] = ((7.0, 10.0), (17.0, 22.0))
    """Half-open [start, end) clock hours with the high requirement."""
    t_lower_offset_k: PerHome = -2.0
    """Lower comfort bound relative to the required temperature."""
    t_upper_offset_k: PerHome = 2.0
    """Upper comfort bound relative to the required temperature."""
    preheat_window_h: float = 5.0
    """The upper bound is raised to the highest upper bound of the next ``preheat_window_h`` hours."""


@dataclass(frozen=True)
class FlexParams:
    """Deferrable household load (model.md §7)."""

    flexible_share_pu: PerHome = 0.10
    """Share of each step's demand that may wait (0 = no flexible load)."""
    window_h: float = 5.0
    """Flexible demand may be served up to this many hours after it arises (within the day)."""


@dataclass(frozen=True)
class PVParams:
    """Rooftop PV (model.md §12). ``p_peak_kwp = 0`` means the home has no PV."""

    p_peak_kwp: PerHome = 2.5
    """Scales the generator's per-kWp yield; a UK January gives about 1.5-3 kWh/day at 2.5 kWp."""


@dataclass(frozen=True)
class BatteryParams:
    """Stationary home battery (a fourth device of the device table). A capacity of 0 means no battery (the
    default, so that a fleet without batteries has no battery action)."""

    e_capacity_kwh: PerHome = 0.0
    """Capacity [kWh]; 0 = no home battery."""
    soc_initial_pu: PerHome = 0.5
    """State of charge at the start of the day, and the end-of-day target (days stay independent)."""
    soc_min_pu: PerHome = 0.1
    """Floor of the stored energy at the end of every step."""
    p_charge_max_kw: PerHome = 5.0
    """Energy into the battery per hour."""
    p_discharge_max_kw: PerHome = 5.0
    """Decrease of stored energy per hour."""
    eta_charge: PerHome = 0.9487
    """One-way charging efficiency."""
    eta_discharge: PerHome = 0.9487
    """One-way efficiencies (round trip 0.9)."""
    c_degradation_gbp_per_kwh: PerHome = 0.02
    """Wear cost per kWh of throughput (energy in plus energy out)."""


@dataclass(frozen=True)
class GridParams:
    """System-level costs (model.md §3)."""

    scc_gbp_per_tco2: float = 70.0
    """Social cost of carbon (money per tonne of CO2, the run's currency)."""
    c_distribution_gbp_per_kwh: float = 0.01
    """Distribution charge on each home's exports."""
    c_storage_gbp_per_kwh: float = 0.0152
    """EV battery depreciation per kWh of throughput (driving included)."""
    eps_grid_per_kwh: float = 4.877e-7
    """Quadratic loss factor R/V^2 = 0.084/415^2 with kWh not converted to W, as in the paper (see docs)."""


# Validation rules: field name -> (lower bound, lower inclusive, upper bound, upper inclusive).
_RANGES: dict[str, tuple[float, bool, float, bool]] = {
    "e_capacity_kwh": (0.0, True, math.inf, False),
    "soc_initial_pu": (0.0, True, 1.0, True),
    "soc_min_pu": (0.0, True, 1.0, True),
    "p_charge_max_kw": (0.0, True, math.inf, False),
    "p_discharge_max_kw": (0.0, True, math.inf, False),
    "eta_charge": (0.0, False, 1.0, True),
    "eta_discharge": (0.0, False, 1.0, True),
    "floor_area_m2": (0.0, False, math.inf, False),
    "storey_height_m": (0.0, False, math.inf, False),
    "wall_area_m2": (0.0, True, math.inf, False),
    "window_area_m2": (0.0, True, math.inf, False),
    "door_area_m2": (0.0, True, math.inf, False),
    "u_wall_w_per_m2k": (0.0, True, math.inf, False),
    "u_window_w_per_m2k": (0.0, False, math.inf, False),
    "window_extra_resistance_m2k_per_w": (0.0, True, math.inf, False),
    "u_roof_w_per_m2k": (0.0, True, math.inf, False),
    "u_ground_w_per_m2k": (0.0, True, math.inf, False),
    "ground_loss_share_pu": (0.0, True, 1.0, True),
    "mass_area_factor": (0.0, False, math.inf, False),
    "c_mass_j_per_m2k": (0.0, False, math.inf, False),
    "total_area_factor": (0.0, False, math.inf, False),
    "h_is_w_per_m2k": (0.0, False, math.inf, False),
    "h_ms_w_per_m2k": (0.0, False, math.inf, False),
    "air_changes_per_h": (0.0, False, math.inf, False),
    "air_heat_capacity_wh_per_m3k": (0.0, False, math.inf, False),
    "internal_gains_w_per_m2": (0.0, True, math.inf, False),
    "internal_gains_air_share_pu": (0.0, True, 1.0, True),
    "cop": (0.0, False, math.inf, False),
    "t_mass_initial_degc": (-50.0, True, 60.0, True),
    "t_required_high_degc": (-50.0, True, 60.0, True),
    "t_required_low_degc": (-50.0, True, 60.0, True),
    "t_lower_offset_k": (-math.inf, False, 0.0, True),
    "t_upper_offset_k": (0.0, True, math.inf, False),
    "flexible_share_pu": (0.0, True, 1.0, True),
    "p_peak_kwp": (0.0, True, math.inf, False),
    "scc_gbp_per_tco2": (0.0, True, math.inf, False),
    "c_distribution_gbp_per_kwh": (0.0, True, math.inf, False),
    "c_storage_gbp_per_kwh": (0.0, True, math.inf, False),
    "eps_grid_per_kwh": (0.0, True, math.inf, False),
    "c_degradation_gbp_per_kwh": (0.0, True, math.inf, False),
    "preheat_window_h": (0.0, True, 24.0, True),
    "window_h": (0.0, True, 24.0, True),
}


def _range_text(lo: float, lo_inc: bool, hi: float, hi_inc: bool) -> str:
    left = "[" if lo_inc else "("
    right = "]" if hi_inc else ")"
    return f"{left}{lo:g}, {hi:g}{right}"


def _check_range(name: str, key: str, value: float) -> None:
    lo, lo_inc, hi, hi_inc = _RANGES[key]
    ok_lo = value >= lo if lo_inc else value > lo
    ok_hi = value <= hi if hi_inc else value < hi
    if not (ok_lo and ok_hi):
        raise ParameterError(f"{name} = {value:g}: must lie in {_range_text(lo, lo_inc, hi, hi_inc)}")


def _per_home_values(name: str, key: str, value: Any, n_homes: int, boolean: bool = False) -> list:
    """Expand a scalar-or-sequence field to ``n_homes`` validated values."""
    if isinstance(value, (str, bytes)) or (not isinstance(value, Sequence) and hasattr(value, "__len__")):
        raise ParameterError(f"{name} = {value!r}: must be a number or a list of {n_homes} numbers")
    if isinstance(value, Sequence):
        if len(value) != n_homes:
            raise ParameterError(
                f"{name} = {list(value)!r} has {len(value)} values but n_homes = {n_homes}: give one value or one per "
                "home"
            )
        values = list(value)
        names = [f"{name}[{i}]" for i in range(n_homes)]
    else:
        values = [value] * n_homes
        names = [name] * n_homes
    out = []
    for item_name, item in zip(names, values):
        if boolean:
            if not isinstance(item, bool):
                raise ParameterError(f"{item_name} = {item!r}: must be true or false")
            out.append(item)
        else:
            number = _check_number(item_name, item)
            _check_range(item_name, key, number)
            out.append(number)
    return out


def _steps(name: str, hours: float, dt_h: float) -> int:
    steps = hours / dt_h
    if abs(steps - round(steps)) > 1e-9:
        raise ParameterError(f"{name} = {hours:g} h is not a whole number of steps of dt_h = {dt_h:g} h")
    return int(round(steps))


@dataclass(frozen=True)
class SystemParams:
    """All parameters of one substation of ``n_homes`` homes.

    Examples:
        >>> params = SystemParams(n_homes=3, ev=EVParams(e_capacity_kwh=[39.0, 60.0, 0.0]))
        >>> params.n_steps
        24
        >>> params.home_tensors()["e_capacity_kwh"].tolist()
        [39.0, 60.0, 0.0]
    """

    n_homes: int = 1
    dt_h: float = 1.0
    """Length of a step; 24 h must be a whole number of steps."""
    ev: EVParams = field(default_factory=EVParams)
    building: BuildingParams = field(default_factory=BuildingParams)
    comfort: ComfortParams = field(default_factory=ComfortParams)
    flex: FlexParams = field(default_factory=FlexParams)
    pv: PVParams = field(default_factory=PVParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    grid: GridParams = field(default_factory=GridParams)
    network: Any = None
    """The LV feeder under the homes: a ``local_flex.network.NetworkConfig`` (or a mapping of its fields), built
    into the coupling stage by ``local_flex.system``; ``None``: no feeder (the substation alone)."""

    def __post_init__(self) -> None:
        if isinstance(self.n_homes, bool) or not isinstance(self.n_homes, int) or self.n_homes < 1:
            raise ParameterError(f"n_homes = {self.n_homes!r}: must be a whole number >= 1")
        dt = _check_number("dt_h", self.dt_h)
        if dt <= 0:
            raise ParameterError(f"dt_h = {self.dt_h!r}: must be > 0")
        steps_per_day = 24.0 / dt
        if abs(steps_per_day - round(steps_per_day)) > 1e-9:
            raise ParameterError(f"dt_h = {dt:g} h does not divide 24 h into whole steps")
        for group_name, group_cls in _GROUPS.items():
            if not isinstance(getattr(self, group_name), group_cls):
                raise ParameterError(f"{group_name} must be a {group_cls.__name__}, got {getattr(self, group_name)!r}")
        self._check_building()
        for key in (
            "scc_gbp_per_tco2",
            "c_distribution_gbp_per_kwh",
            "c_storage_gbp_per_kwh",
            "eps_grid_per_kwh",
        ):
            name = f"grid.{key}"
            _check_range(name, key, _check_number(name, getattr(self.grid, key)))
        for key, group in (("preheat_window_h", self.comfort), ("window_h", self.flex)):
            name = f"{'comfort' if group is self.comfort else 'flex'}.{key}"
            hours = _check_number(name, getattr(group, key))
            _check_range(name, key, hours)
            _steps(name, hours, dt)
        periods = self.comfort.high_periods_h
        if not isinstance(periods, Sequence):
            raise ParameterError(f"comfort.high_periods_h = {periods!r}: must be a list of [start, end] hours")
        for k, period in enumerate(periods):
            name = f"comfort.high_periods_h[{k}]"
            if not isinstance(period, Sequence) or len(period) != 2:
                raise ParameterError(f"{name} = {period!r}: must be a pair [start, end] of clock hours")
            start, end = (_check_number(name, v) for v in period)
            if not 0.0 <= start <= end <= 24.0:
                raise ParameterError(f"{name} = {list(period)!r}: need 0 <= start <= end <= 24")
            _steps(name + " start", start, dt)
            _steps(name + " end", end, dt)

    # ------------------------------------------------------------------ derived values
    @property
    def n_steps(self) -> int:
        """Steps per day, ``T = 24 / dt_h``."""
        return int(round(24.0 / self.dt_h))

    @property
    def flex_window_steps(self) -> int:
        return _steps("flex.window_h", self.flex.window_h, self.dt_h)

    @property
    def preheat_window_steps(self) -> int:
        return _steps("comfort.preheat_window_h", self.comfort.preheat_window_h, self.dt_h)

    def _validated_home_fields(self) -> dict[str, list]:
        """Per-home values of every per-home field, validated (computed once, in ``__post_init__``).

        Keys are the field names; the battery's carry the prefix ``battery_`` (its names repeat the EV's).
        """
        cached = self.__dict__.get("_home_fields")
        if cached is not None:
            return {k: list(v) for k, v in cached.items()}
        values: dict[str, list] = {}
        for group_name in _HOME_GROUPS:
            group = getattr(self, group_name)
            prefix = _FLAT_PREFIX.get(group_name, "")
            for f in dataclasses.fields(group):
                if f.name in ("high_periods_h", "preheat_window_h", "window_h"):
                    continue
                values[prefix + f.name] = _per_home_values(
                    f"{group_name}.{f.name}",
                    f.name,
                    getattr(group, f.name),
                    self.n_homes,
                    boolean=f.name == "has_heating",
                )
        object.__setattr__(self, "_home_fields", values)
        return {k: list(v) for k, v in values.items()}

    def _check_building(self) -> None:
        values = self._validated_home_fields()
        building = {
            f.name: torch.tensor(values[f.name], dtype=torch.float64)
            for f in dataclasses.fields(BuildingParams)
            if f.name != "has_heating"
        }
        g = thermal.building_conductances(**building)
        for i in range(self.n_homes):
            if not g["h_op"][i] < g["h_ms"][i]:
                raise ParameterError(
                    f"building of home {i}: opaque conductance H_op = {float(g['h_op'][i]):.4g} W/K must be below "
                    f"the mass coupling H_ms = {float(g['h_ms'][i]):.4g} W/K (check the U-values and areas)"
                )
        # The comfort rule relies on a warmer mass staying warmer when the air is held at its lower bound.
        kappa_mass, kappa_air = thermal.kappa_from_building(dt_h=self.dt_h, **building)
        slope = thermal.heating_monotonicity(kappa_mass, kappa_air)
        for i in range(self.n_homes):
            if values["has_heating"][i] and not slope[i] > 0:
                raise ParameterError(
                    f"building of home {i}: k_mass - gain_mass k_air / gain_air = {float(slope[i]):.4g} must be > 0 "
                    "(the comfort rule needs a warmer mass to stay warmer when the air is held at its lower bound; "
                    "every ISO 13790 class, c_mass_j_per_m2k 80e3-370e3, passes at 30 min and 1 h steps: check "
                    "c_mass_j_per_m2k, h_ms_w_per_m2k and dt_h)"
                )

    def required_temperature(self) -> list[list[float]]:
        """Required indoor temperature per home and step, ``[n_homes][T]`` in degC."""
        values = self._validated_home_fields()
        high_steps = [False] * self.n_steps
        for start, end in self.comfort.high_periods_h:
            for t in range(self.n_steps):
                if start <= t * self.dt_h < end:
                    high_steps[t] = True
        return [
            [hi if is_high else lo for is_high in high_steps]
            for hi, lo in zip(values["t_required_high_degc"], values["t_required_low_degc"])
        ]

    def home_tensors(self, dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> TensorDict:
        """Per-home parameters as a TensorDict of batch size ``[n_homes]`` (keys: docs/nomenclature.md).

        Computed once in float64 (the parameters are validated once, at construction); each call returns a
        copy cast to ``dtype`` on ``device``.
        """
        cached = self.__dict__.get("_home_tensors")
        if cached is None:
            cached = self._build_home_tensors()
            object.__setattr__(self, "_home_tensors", cached)
        floats = {k: val.to(dtype) for k, val in cached.items() if val.is_floating_point()}
        out = cached.clone()
        out.update(floats)
        return out.to(device)

    def _build_home_tensors(self) -> TensorDict:
        v = self._validated_home_fields()
        n, dt = self.n_homes, self.dt_h

        def t(key: str) -> torch.Tensor:
            return torch.tensor(v[key], dtype=torch.float64)

        capacity = t("e_capacity_kwh")
        building = {f.name: t(f.name) for f in dataclasses.fields(BuildingParams) if f.name != "has_heating"}
        kappa_mass, kappa_air = thermal.kappa_from_building(dt_h=dt, **building)
        t_required = torch.tensor(self.required_temperature(), dtype=torch.float64)
        t_lower, t_upper = thermal.comfort_bounds(
            t_required, t("t_lower_offset_k"), t("t_upper_offset_k"), self.preheat_window_steps
        )
        out = TensorDict(
            {
                "e_capacity_kwh": capacity,
                "e_initial_kwh": capacity * t("soc_initial_pu"),
                "e_min_kwh": capacity * t("soc_min_pu"),
                "e_charge_max_kwh": t("p_charge_max_kw") * dt,
                "e_discharge_max_kwh": t("p_discharge_max_kw") * dt,
                "eta_charge": t("eta_charge"),
                "eta_discharge": t("eta_discharge"),
                "has_heating": torch.tensor(v["has_heating"], dtype=torch.bool),
                "kappa_mass": kappa_mass,
                "kappa_air": kappa_air,
                "t_mass_initial_degc": t("t_mass_initial_degc"),
                "t_required_degc": t_required,
                "t_lower_degc": t_lower,
                "t_upper_degc": t_upper,
                "flexible_share_pu": t("flexible_share_pu"),
                "p_peak_kwp": t("p_peak_kwp"),
                "battery_e_capacity_kwh": t("battery_e_capacity_kwh"),
                "battery_e_initial_kwh": t("battery_e_capacity_kwh") * t("battery_soc_initial_pu"),
                "battery_e_min_kwh": t("battery_e_capacity_kwh") * t("battery_soc_min_pu"),
                "battery_e_charge_max_kwh": t("battery_p_charge_max_kw") * dt,
                "battery_e_discharge_max_kwh": t("battery_p_discharge_max_kw") * dt,
                "battery_eta_charge": t("battery_eta_charge"),
                "battery_eta_discharge": t("battery_eta_discharge"),
                "battery_c_degradation_gbp_per_kwh": t("battery_c_degradation_gbp_per_kwh"),
            },
            batch_size=[n],
        )
        return out

    # ------------------------------------------------------------------ construction from configs
    @classmethod
    def from_dict(cls, config: Mapping[str, Any]) -> SystemParams:
        """Build from a nested mapping (e.g. a Hydra/OmegaConf node); unknown keys raise, naming the key."""
        config = dict(config)
        groups = _GROUPS
        allowed = {"n_homes", "dt_h", "network", *groups}
        unknown = sorted(set(config) - allowed)
        if unknown:
            raise ParameterError(f"unknown parameter group or field {unknown[0]!r}; valid: {sorted(allowed)}")
        kwargs: dict[str, Any] = {k: config[k] for k in ("n_homes", "dt_h", "network") if k in config}
        for name, group_cls in groups.items():
            sub = dict(config.get(name) or {})
            names = {f.name for f in dataclasses.fields(group_cls)}
            bad = sorted(set(sub) - names)
            if bad:
                raise ParameterError(f"unknown field {name}.{bad[0]}; valid: {sorted(names)}")
            sub = {k: _plain(v) for k, v in sub.items()}
            if "high_periods_h" in sub:
                periods = sub["high_periods_h"]
                if not isinstance(periods, (list, tuple)) or not all(isinstance(p, (list, tuple)) for p in periods):
                    raise ParameterError(f"comfort.high_periods_h = {periods!r}: must be a list of [start, end] hours")
                sub["high_periods_h"] = tuple(tuple(p) for p in periods)
            kwargs[name] = group_cls(**sub)
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON-serialisable), the inverse of :meth:`from_dict`."""
        return _plain(dataclasses.asdict(self))

    @property
    def home_means(self) -> dict[str, float]:
        """Mean over homes of each per-home numeric field, for reports."""
        return {k: sum(v) / len(v) for k, v in self._validated_home_fields().items() if not isinstance(v[0], bool)}


_GROUPS = {
    "ev": EVParams,
    "building": BuildingParams,
    "comfort": ComfortParams,
    "flex": FlexParams,
    "pv": PVParams,
    "battery": BatteryParams,
    "grid": GridParams,
}
_HOME_GROUPS = ("ev", "building", "comfort", "flex", "pv", "battery")
"""Groups whose fields are per home."""
_FLAT_PREFIX = {"battery": "battery_"}
"""Prefix of a group's fields in the flat per-home dict (where its names repeat another group's)."""


def _plain(value: Any) -> Any:
    """Convert OmegaConf containers and tuples into plain lists/dicts/numbers."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)) or (hasattr(value, "__iter__") and type(value).__name__ == "ListConfig"):
        return [_plain(v) for v in value]
    return value
