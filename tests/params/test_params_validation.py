import pytest
import torch

from local_flex.scenario.params import (
    BuildingParams,
    ComfortParams,
    EVParams,
    FlexParams,
    GridParams,
    ParameterError,
    PVParams,
    SystemParams,
)


def test_defaults_are_the_model_values():
    p = SystemParams()
    homes = p.home_tensors(torch.float64)
    assert p.n_steps == 24
    assert float(homes["e_capacity_kwh"]) == 39.0 and float(homes["e_initial_kwh"]) == 39.0
    assert float(homes["e_min_kwh"]) == pytest.approx(3.9)
    assert float(homes["e_charge_max_kwh"]) == 6.6 and float(homes["e_discharge_max_kwh"]) == 7.0
    assert float(homes["eta_charge"]) == pytest.approx(0.93274) and float(homes["eta_charge"]) ** 2 == pytest.approx(
        0.87, abs=1e-4
    )
    assert float(homes["flexible_share_pu"]) == 0.1 and p.flex_window_steps == 5
    assert p.grid.scc_gbp_per_tco2 == 70.0 and p.grid.c_distribution_gbp_per_kwh == 0.01
    assert p.grid.c_storage_gbp_per_kwh == 0.0152 and p.grid.eps_grid_per_kwh == pytest.approx(0.084 / 415**2, rel=1e-3)
    assert float(homes["t_mass_initial_degc"]) == 16.0


def test_half_hour_steps_scale_energies_per_step():
    homes = SystemParams(dt_h=0.5).home_tensors(torch.float64)
    assert SystemParams(dt_h=0.5).n_steps == 48
    assert float(homes["e_charge_max_kwh"]) == pytest.approx(3.3)
    assert SystemParams(dt_h=0.5).flex_window_steps == 10


def test_heterogeneous_homes_from_lists():
    p = SystemParams(
        n_homes=3,
        ev=EVParams(e_capacity_kwh=[39.0, 60.0, 0.0]),
        pv=PVParams(p_peak_kwp=[0.0, 2.5, 4.0]),
        building=BuildingParams(has_heating=[True, False, True]),
    )
    homes = p.home_tensors()
    assert homes.batch_size == torch.Size([3])
    assert homes["e_capacity_kwh"].tolist() == [39.0, 60.0, 0.0]
    assert homes["has_heating"].tolist() == [True, False, True]
    assert homes["kappa_air"].shape == (3, 5) and homes["t_upper_degc"].shape == (3, 24)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(ev=EVParams(e_capacity_kwh=-1.0)), r"ev.e_capacity_kwh = -1: must lie in \[0, inf\)"),
        (dict(ev=EVParams(eta_charge=0.0)), r"ev.eta_charge = 0: must lie in \(0, 1\]"),
        (dict(ev=EVParams(eta_discharge=1.2)), r"ev.eta_discharge = 1.2"),
        (dict(n_homes=2, ev=EVParams(soc_min_pu=[0.1, 1.5])), r"ev.soc_min_pu\[1\] = 1.5"),
        (dict(comfort=ComfortParams(t_lower_offset_k=1.0)), r"comfort.t_lower_offset_k = 1"),
        (dict(comfort=ComfortParams(t_upper_offset_k=-0.5)), r"comfort.t_upper_offset_k = -0.5"),
        (dict(dt_h=0.7), r"dt_h = 0.7 h does not divide 24 h"),
        (dict(dt_h=0.0), r"dt_h = 0.0"),
        (
            dict(dt_h=0.5, flex=FlexParams(window_h=1.25)),
            r"flex.window_h = 1.25 h is not a whole number of steps",
        ),
        (dict(comfort=ComfortParams(high_periods_h=((7.5, 10.0),))), r"comfort.high_periods_h\[0\] start"),
        (dict(comfort=ComfortParams(high_periods_h=((10.0, 7.0),))), r"comfort.high_periods_h\[0\]"),
        (
            dict(n_homes=2, pv=PVParams(p_peak_kwp=[1.0, 2.0, 3.0])),
            r"pv.p_peak_kwp = \[1.0, 2.0, 3.0\] has 3 values but n_homes = 2",
        ),
        (dict(n_homes=0), r"n_homes = 0"),
        (dict(grid=GridParams(c_storage_gbp_per_kwh=-0.1)), r"grid.c_storage_gbp_per_kwh = -0.1"),
        (dict(building=BuildingParams(floor_area_m2=float("nan"))), r"building.floor_area_m2 = nan"),
        (dict(building=BuildingParams(u_wall_w_per_m2k=100.0)), r"building of home 0: opaque conductance"),
        (dict(n_homes=2, building=BuildingParams(has_heating=[True, 1])), r"building.has_heating\[1\] = 1"),
        (dict(flex=FlexParams(flexible_share_pu=1.5)), r"flex.flexible_share_pu = 1.5"),
    ],
)
def test_bad_values_name_the_field_and_value(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        SystemParams(**kwargs)


def test_from_dict_round_trip_and_unknown_keys():
    p = SystemParams(n_homes=2, ev=EVParams(e_capacity_kwh=[39.0, 60.0]))
    assert SystemParams.from_dict(p.to_dict()) == p
    with pytest.raises(ParameterError, match="unknown field ev.capacity"):
        SystemParams.from_dict({"ev": {"capacity": 3}})
    with pytest.raises(ParameterError, match="unknown parameter group or field 'evs'"):
        SystemParams.from_dict({"evs": {}})
