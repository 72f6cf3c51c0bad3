"""Placement: seeded and deterministic, load buses first, a saved mapping that round-trips, clear errors."""

import json

import numpy as np
import pytest

pytest.importorskip("pandapower")

from local_flex.network import NetworkError, Placement, free_bus_ids, place_homes  # noqa: E402


def test_same_seed_same_mapping_and_load_buses_first(ieee):
    a, b = place_homes(ieee, 30, seed=3), place_homes(ieee, 30, seed=3)
    assert a == b and a.seed == 3 and a.feeder == "ieee_eu_lv"
    assert a != place_homes(ieee, 30, seed=4)
    assert set(a.bus_ids) <= set(ieee.load_bus_ids.tolist()) and len(set(a.bus_ids)) == 30


def test_all_load_buses_then_free_buses(ieee):
    placement = place_homes(ieee, 100, seed=0)
    assert sorted(placement.bus_ids[:55]) == sorted(ieee.load_bus_ids.tolist())
    free = set(free_bus_ids(ieee).tolist())
    assert set(placement.bus_ids[55:]) <= free and len(set(placement.bus_ids[55:])) == 45
    assert ieee.transformer.lv_bus not in free and not free & set(ieee.load_bus_ids.tolist())
    assert place_homes(ieee, 100, seed=0) == placement


def test_free_buses_refused(ieee):
    with pytest.raises(NetworkError, match="55 load buses for 56 homes"):
        place_homes(ieee, 56, allow_free_buses=False)
    with pytest.raises(NetworkError, match="too few for 1000 homes"):
        place_homes(ieee, 1000)


def test_explicit_buses(ieee):
    buses = [int(ieee.load_bus_ids[0])] * 2 + [int(ieee.load_bus_ids[5])]
    placement = place_homes(ieee, bus_ids=buses)
    assert placement.bus_ids == tuple(buses) and placement.seed is None
    np.testing.assert_array_equal(placement.positions(ieee), ieee.position(buses))
    incidence = placement.incidence(ieee)
    assert incidence.shape == (907, 3) and incidence.sum() == 3 and incidence[ieee.position(buses[:1])[0]].sum() == 2


def test_explicit_bus_errors_name_the_bus(ieee):
    with pytest.raises(NetworkError, match="has no bus 5000"):
        place_homes(ieee, bus_ids=[34, 5000])
    with pytest.raises(NetworkError, match="bus 0 is not on the LV side"):
        place_homes(ieee, bus_ids=[0])
    with pytest.raises(NetworkError, match="n_homes 3 but 1 bus_ids"):
        place_homes(ieee, 3, bus_ids=[34])
    for bad in (0, -1, 2.5, None, True):
        with pytest.raises(NetworkError, match="n_homes must be a positive integer"):
            place_homes(ieee, bad)


def test_saved_mapping_round_trip(ieee):
    placement = place_homes(ieee, 70, seed=7)
    text = json.dumps(placement.to_dict())
    again = Placement.from_dict(json.loads(text))
    assert again == placement
    np.testing.assert_array_equal(again.positions(ieee), placement.positions(ieee))


def test_from_dict_errors():
    with pytest.raises(NetworkError, match=r"missing keys \['bus_ids'\]"):
        Placement.from_dict({"feeder": "x"})
    with pytest.raises(NetworkError, match=r"unexpected keys \['buses'\]"):
        Placement.from_dict({"feeder": "x", "bus_ids": [1], "buses": [1]})
    with pytest.raises(NetworkError, match="seed must be an integer"):
        Placement.from_dict({"feeder": "x", "bus_ids": [1], "seed": "0"})
    with pytest.raises(NetworkError, match="bus_ids must be integers"):
        Placement.from_dict({"feeder": "x", "bus_ids": [1.5]})
    with pytest.raises(NetworkError, match="at least one home"):
        Placement.from_dict({"feeder": "x", "bus_ids": []})


def test_placement_for_another_feeder(ieee, dorf):
    with pytest.raises(NetworkError, match="made for feeder 'kerber_dorf', not 'ieee_eu_lv'"):
        place_homes(dorf, 3).positions(ieee)
