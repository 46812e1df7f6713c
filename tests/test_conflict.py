"""The conflict zone's geometry on paths whose answer is known by hand, and on abts's own junction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from abts.world.conflict import centre_segments, rectangle_segment_distance, stretch
from abts.world.geometry import Polyline

LENGTH_M, WIDTH_M, MARGIN_M = 5.0, 1.8, 5.0


def _straight(x0, y0, x1, y1):
    length = math.hypot(x1 - x0, y1 - y0)
    return Polyline([(0.0, length, [(x0, y0), (x1, y1)])])


def test_a_right_angle_crossing_is_the_body_the_margins_and_the_corridor_long():
    ego = _straight(0.0, -100.0, 0.0, 100.0)  # northbound through (0, 0) at s = 100
    foe = _straight(-100.0, 0.0, 100.0, 0.0)
    first, last = stretch(ego, 50.0, 150.0, centre_segments(foe, 50.0, 150.0), WIDTH_M / 2, LENGTH_M, WIDTH_M, MARGIN_M)
    # the lengthened front reaches the corridor's near edge at s = 100 − 0.9 − 5; its lengthened rear leaves
    # the far edge at s = 100 + 0.9 + 5 + 5
    assert first == pytest.approx(100.0 - WIDTH_M / 2 - MARGIN_M, abs=1e-4)
    assert last == pytest.approx(100.0 + WIDTH_M / 2 + MARGIN_M + LENGTH_M, abs=1e-4)


def test_a_shallow_crossing_has_a_longer_stretch():
    ego = _straight(0.0, -100.0, 0.0, 100.0)
    angle = math.radians(30.0)
    foe = _straight(-100 * math.cos(angle), -100 * math.sin(angle), 100 * math.cos(angle), 100 * math.sin(angle))
    first, last = stretch(ego, 0.0, 200.0, centre_segments(foe, 0.0, 200.0), WIDTH_M / 2, LENGTH_M, WIDTH_M, MARGIN_M)
    # two strips of width W crossing at 60°: along the ego's path they overlap over W·(1 + sin 30°) / cos 30°
    # (the corridor's round ends lie far outside)
    along = WIDTH_M * (1 + math.sin(angle)) / math.cos(angle)
    assert last - first == pytest.approx(LENGTH_M + 2 * MARGIN_M + along, abs=1e-3)


def test_parallel_lanes_side_by_side_never_conflict():
    ego = _straight(0.0, -100.0, 0.0, 100.0)
    oncoming = _straight(3.2, 100.0, 3.2, -100.0)  # the next lane, 3.2 m to the right
    first, last = stretch(ego, 0.0, 200.0, centre_segments(oncoming, 0.0, 200.0), WIDTH_M / 2, LENGTH_M, WIDTH_M, MARGIN_M)
    assert math.isnan(first) and math.isnan(last)


def test_the_corridor_follows_a_bend_without_a_gap():
    bend = Polyline([(0.0, 20.0, [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)])])
    segments = centre_segments(bend, 0.0, 20.0)

    def probe(x, y):  # a tiny square at (x, y)
        return np.array([[[x + d, y + e] for d, e in ((1e-3, 1e-3), (-1e-3, 1e-3), (-1e-3, -1e-3), (1e-3, -1e-3))]])

    inner_corner, outer_corner = probe(9.5, 0.5), probe(10.5, -0.5)
    assert rectangle_segment_distance(inner_corner, segments)[0] <= WIDTH_M / 2
    assert rectangle_segment_distance(outer_corner, segments)[0] == pytest.approx(math.hypot(0.5, 0.5), abs=2e-3)
    assert rectangle_segment_distance(probe(5.0, 2.0), segments)[0] == pytest.approx(2.0, abs=2e-3)


def test_a_segment_inside_a_body_touches_it():
    body = np.array([[[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]])
    assert rectangle_segment_distance(body, np.array([[[-0.5, 0.0], [0.5, 0.0]]]))[0] == 0.0


def test_at_abts_junction_the_stretch_stays_within_2_m_of_the_box():
    from conftest import net_path

    from abts.world.network import read_network
    from abts.world.scenario import load_scenario

    (site,) = read_network(net_path("intersection"), load_scenario("intersection")).sites
    for path in (site.ego, site.foe):
        assert abs(path.zone_m[0] - path.box_m[0]) <= 2.0 and abs(path.zone_m[1] - path.box_m[1]) <= 2.0
        assert path.zone_m[1] - path.zone_m[0] == pytest.approx(LENGTH_M + 2 * MARGIN_M + WIDTH_M, abs=0.05)


@pytest.mark.parametrize("target", ["motorcycle", "bicycle"])
def test_a_crossing_target_has_its_own_zone_its_body_against_the_cars_corridor(target):
    """The car's stretch is its body and margins plus the target's width; the target's, its body plus the car's."""
    import libsumo
    from conftest import net_path

    from abts.envs.env import AbtsEnv
    from abts.world.targets import TARGETS

    size = TARGETS[target]
    env = AbtsEnv(net=net_path("intersection"), zone="conflict")
    try:
        case = {"ego_speed": 10.0, "foe_speed": 10.0, "ego_distance": 40.0, "foe_distance": 40.0}
        env.reset(options={"case": {**case, "target": target}})
        box = env.core.box
        assert box.ego_box_out - box.ego_box_in == pytest.approx(LENGTH_M + 2 * MARGIN_M + size.width_m, abs=0.05)
        assert box.foe_box_out - box.foe_box_in == pytest.approx(size.length_m + 2 * MARGIN_M + WIDTH_M, abs=0.05)
        foe = next(v for v in libsumo.vehicle.getIDList() if not v.startswith("ego"))
        assert libsumo.vehicle.getTypeID(foe) == f"target_{target}"
        assert libsumo.vehicle.getLength(foe) == pytest.approx(size.length_m)
        assert libsumo.vehicletype.getVehicleClass(f"target_{target}") == size.vclass
        env.reset(options={"case": case})  # a car again: the car's zone
        car = env.core.network.sites[0]
        assert (box.ego_box_in, box.ego_box_out, box.foe_box_in, box.foe_box_out) == (*car.ego.zone_m, *car.foe.zone_m)
    finally:
        env.close()


def test_a_crossing_target_whose_paths_never_meet_is_refused_in_one_line_and_a_network_pickles():
    import dataclasses
    import pickle

    from conftest import net_path

    from abts.envs.env import AbtsEnv
    from abts.world.case import CaseError

    env = AbtsEnv(net=net_path("intersection"), zone="conflict")
    try:
        network = env.core.network
        pickle.loads(pickle.dumps(network))  # a Network keeps no parsed tree (its target sites are derived afresh)
        (site,) = network.sites
        apart = dataclasses.replace(site, foe=dataclasses.replace(site.foe, zone_m=(math.nan, math.nan)))
        object.__setattr__(network, "_for_target", {"bicycle": {site.key: apart}})
        case = {"ego_speed": 10.0, "foe_speed": 10.0, "ego_distance": 40.0, "foe_distance": 40.0, "target": "bicycle"}
        with pytest.raises(CaseError, match="a crossing bicycle never meets the ego's path"):
            env.reset(options={"case": case})
    finally:
        env.close()


@pytest.mark.parametrize("zone", ["box", "conflict"])
def test_the_environment_judges_on_the_zone_it_is_given(zone):
    from conftest import net_path

    from abts.envs.env import AbtsEnv

    env = AbtsEnv(net=net_path("intersection"), zone=zone)
    try:
        env.reset(seed=3)
        site = env.core.network.sites[0]
        ego, foe = (site.ego.zone_m, site.foe.zone_m) if zone == "conflict" else (site.ego.box_m, site.foe.box_m)
        box = env.core.box
        assert (box.ego_box_in, box.ego_box_out, box.foe_box_in, box.foe_box_out) == (*ego, *foe)
        assert env.scenario.episode.zone == zone
    finally:
        env.close()


def test_a_zone_is_an_intersection_word():
    from abts.world.scenario import ScenarioError, load_scenario, scenario_from_dict, with_zone

    static = load_scenario("static_obstacle")
    assert with_zone(static, "conflict") is static  # a training preset's zone leaves the other kinds alone
    with pytest.raises(ScenarioError, match="zone: applies to kind 'intersection' only"):
        scenario_from_dict(
            {**_table("static_obstacle"), "episode": {**_table("static_obstacle")["episode"], "zone": "conflict"}}
        )
    with pytest.raises(ScenarioError, match="zone: must be one of"):
        with_zone(load_scenario("intersection"), "square")


def _table(name: str) -> dict:
    import tomllib

    from abts.data import scenario_file

    return tomllib.loads(scenario_file(name).read_text(encoding="utf-8"))
