"""Shared feeders for the network tests (built once per session; pandapower imported lazily)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ieee():
    pytest.importorskip("pandapower")
    from local_flex.network import load_feeder

    return load_feeder("ieee_eu_lv")


@pytest.fixture(scope="session")
def kerber():
    pytest.importorskip("pandapower")
    from local_flex.network import load_feeder

    return load_feeder("kerber_vorstadt")


@pytest.fixture(scope="session")
def dorf():
    pytest.importorskip("pandapower")
    from local_flex.network import load_feeder

    return load_feeder("kerber_dorf")


def three_bus_net(*, tap_pos: int = 0, tap_side: str = "hv"):
    """Slack (10 kV) -> 0.4 MVA transformer -> LV busbar -> 100 m cable -> bus 2.

    Hand values on a 1 MVA base: z_base(0.4 kV) = 0.16 ohm; transformer r = 0.01 / 0.4 = 0.025 pu,
    x = sqrt(0.04^2 - 0.01^2) / 0.4 = 0.0968246 pu; cable r = 0.2 * 0.1 / 0.16 = 0.125 pu, x = 0.08 * 0.1 / 0.16
    = 0.05 pu, rating sqrt(3) * 0.4 kV * 0.2 kA = 138.56 kVA.
    """
    import pandapower as pp

    net = pp.create_empty_network(name="three_bus")
    hv = pp.create_bus(net, vn_kv=10.0)
    lv = pp.create_bus(net, vn_kv=0.4)
    end = pp.create_bus(net, vn_kv=0.4)
    pp.create_ext_grid(net, hv, vm_pu=1.0)
    pp.create_transformer_from_parameters(
        net, hv, lv, sn_mva=0.4, vn_hv_kv=10.0, vn_lv_kv=0.4, vk_percent=4.0, vkr_percent=1.0, pfe_kw=0.0,
        i0_percent=0.0, tap_side=tap_side, tap_pos=tap_pos, tap_neutral=0, tap_step_percent=2.5, tap_min=-2, tap_max=2,
        tap_changer_type="Ratio",
    )  # fmt: skip
    pp.create_line_from_parameters(net, lv, end, length_km=0.1, r_ohm_per_km=0.2, x_ohm_per_km=0.08, c_nf_per_km=0.0,
                                   max_i_ka=0.2)  # fmt: skip
    pp.create_load(net, end, p_mw=0.005)
    return net
