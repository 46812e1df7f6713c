"""abts on SUMO networks it did not generate (tests/nets/, built by netconvert): sites, placement, rules, errors.

Every test runs real libsumo simulations on the small foreign networks of tests/foreign_nets.py and
checks abts against what SUMO itself reports (internal foes, positions, driving distances, light
states, collisions), not against abts's own arithmetic.
"""

from __future__ import annotations

import itertools
import math
import os

import libsumo
import numpy as np
import pytest
import sumolib
from conftest import SCENARIOS
from foreign_nets import MAIN_JUNCTION, NAMES, build

from abts.control import baselines
from abts.envs.cases import sample_cases
from abts.envs.env import AbtsEnv
from abts.envs.rules import OUTCOMES
from abts.evaluate.runner import make_policy, play
from abts.world.case import CaseError
from abts.world.network import DEFAULT_FOREIGN_SCENARIO, NetworkError
from abts.world.scenario import load_scenario
from abts.world.sites import SITE_COLUMNS, derive_sites, needs_of
from abts.world.vehicle import hold_speed_action
from abts.xp import scalar

SAME_ARRIVAL = {"ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}


@pytest.fixture(scope="session")
def nets(tmp_path_factory):
    """Every foreign network, built once; the site and vType cache in a scratch folder, not ~/.cache."""
    base = tmp_path_factory.mktemp("foreign")
    saved = os.environ.get("ABTS_CACHE")
    os.environ["ABTS_CACHE"] = str(base / "cache")
    try:
        yield {name: build(name, base / "nets") for name in NAMES}
    finally:
        if saved is None:
            os.environ.pop("ABTS_CACHE", None)
        else:
            os.environ["ABTS_CACHE"] = saved


@pytest.fixture
def open_env(nets):
    """AbtsEnv on a foreign network by name, closed after the test (one libsumo simulation per process)."""
    made = []

    def factory(name: str, **kwargs):
        env = AbtsEnv(net=nets[name], **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


def site_case(key, **physical) -> dict:
    """A case dict naming the site ``key`` = (junction, ego_from, ego_to[, foe_from, foe_to])."""
    return {**dict(zip(SITE_COLUMNS, key)), **physical}


def lane_id(path, index: int) -> str:
    return f"{path.edges[index]}_{path.lanes[index]}"


def to_stop_line(vehicle: str, path) -> float:
    """SUMO's driving distance from the vehicle's front bumper to the end of its approach lane."""
    a = path.approach
    return libsumo.vehicle.getDrivingDistance(vehicle, path.edges[a], libsumo.lane.getLength(lane_id(path, a)), path.lanes[a])


def in_ego_frame(x: float, y: float, angle_deg: float):
    """A vector (x east, y north) in the frame of a car at SUMO angle ``angle_deg`` (clockwise from north)."""
    a = math.radians(angle_deg)
    forward, left = (math.sin(a), math.cos(a)), (-math.cos(a), math.sin(a))
    return x * forward[0] + y * forward[1], x * left[0] + y * left[1]


def velocity(vehicle: str):
    speed, a = libsumo.vehicle.getSpeed(vehicle), math.radians(libsumo.vehicle.getAngle(vehicle))
    return speed * math.sin(a), speed * math.cos(a)


def via_chain(net, connection) -> list[str]:
    """The internal lanes a connection drives over (a left turn may wait at an internal junction between two)."""
    chain, via = [], connection.getViaLaneID()
    while via:
        chain.append(via)
        onward = net.getLane(via).getOutgoing()
        via = onward[0].getViaLaneID() if onward else ""
    return chain


def passenger_connections(node):
    return [
        c
        for c in node.getConnections()
        if c.getFrom().getFunction() == ""
        and c.getTo().getFunction() == ""
        and c.getDirection() != "t"
        and c.getFromLane().allows("passenger")
        and c.getToLane().allows("passenger")
    ]


def connection_of(node, path) -> object:
    """The junction connection a site's path takes: from its approach lane to its lane on the next edge."""
    a = path.approach
    found = [
        c
        for c in node.getConnections()
        if c.getFromLane().getID() == lane_id(path, a) and c.getToLane().getID() == lane_id(path, a + 1)
    ]
    assert len(found) == 1, (path.edges, path.lanes, found)
    return found[0]


# -- 1. sites are libsumo's conflicts ------------------------------------------------------------


@pytest.mark.parametrize(
    "name,junction", [(n, MAIN_JUNCTION[n]) for n in ("skew60", "tls4", "rbl", "osm_small")] + [("osm_small", "5")]
)
def test_sites_are_exactly_the_conflicts_libsumo_reports(nets, name, junction):
    path = nets[name]
    needs = needs_of(load_scenario(DEFAULT_FOREIGN_SCENARIO))
    # Every derived site, usable or not: the comparison is about the junction logic, not the run-ups.
    sites = [s for s in derive_sites(path, needs, junctions=[junction]) if s.junction == junction]
    assert sites
    net = sumolib.net.readNet(str(path), withInternal=True)
    node = net.getNode(junction)
    connections = passenger_connections(node)
    chains = {id(c): via_chain(net, c) for c in connections}
    libsumo.start(["sumo", "-n", str(path), "--no-step-log", "true", "--no-warnings", "true"])
    try:
        foes = {id(c): {f for lane in chains[id(c)] for f in libsumo.lane.getInternalFoes(lane)} for c in connections}
        # Each site: its two cars' connections, on the very lanes the site's paths use, are internal foes.
        for site in sites:
            ego, foe = connection_of(node, site.ego), connection_of(node, site.foe)
            assert (ego.getFrom().getID(), ego.getTo().getID(), foe.getFrom().getID(), foe.getTo().getID()) == site.key[1:]
            ego_vias, foe_vias = chains[id(ego)], chains[id(foe)]
            assert ego_vias and foe_vias
            assert set(libsumo.lane.getInternalFoes(ego_vias[0])) & set(foe_vias), site.label()
        # Conversely every conflict libsumo reports is a site, compared at edge level (a site holds one lane pair
        # per edge pair; a left turn that waits at an internal junction has two via lanes, both counted).
        # libsumo also lists as internal foes connections that (a) leave the same approach edge, such as a straight
        # movement and a turn sharing lane E_in_0, and (b) merge into the same outgoing edge; a site's two cars
        # come from different approaches and go to different exits, so both are left out here (and must occur,
        # or the comparison would be vacuous).  Turnarounds are none (--no-turnarounds) and left out.
        conflicts, same_approach, merges = set(), 0, 0
        for a in connections:
            for b in connections:
                if a is b or not foes[id(a)] & set(chains[id(b)]):
                    continue
                if a.getFrom() == b.getFrom():
                    same_approach += 1
                elif a.getTo() == b.getTo():
                    merges += 1
                else:
                    conflicts.add((a.getFrom().getID(), a.getTo().getID(), b.getFrom().getID(), b.getTo().getID()))
        assert same_approach and merges
    finally:
        libsumo.close()
    keys = [s.key[1:] for s in sites]
    assert len(keys) == len(set(keys))
    assert set(keys) == conflicts


# -- 2. exact placement ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,key,roads",
    [
        ("skew60", ("C", "S_in", "N_out", "W_in", "E_out"), ("S_up", "W_up")),  # curved S approach × 60° minor road
        ("skew60", ("C", "E_in", "W_out", "S_in", "N_out"), ("E_up", "S_up")),
        ("tls4", ("C", "W_in", "E_out", "S_in", "N_out"), ("W_in", "S_in")),
        ("rbl", ("C", "W_in", "E_out", "N_in", "S_out"), ("W_in", "N_in")),  # 20 and 25 m/s on an 8.33 m/s street
    ],
)
def test_cars_start_exactly_where_and_how_fast_the_case_says(open_env, name, key, roads):
    env = open_env(name)
    case = site_case(key, ego_speed=20.0, foe_speed=25.0, ego_distance=45.0, foe_distance=45.0)
    obs, info = env.reset(options={"case": case})
    site = env.core.site_for(0, env.case)
    assert site.key == key
    assert info["ego_speed"] == pytest.approx(20.0, abs=1e-6)
    assert info["foe_speed"] == pytest.approx(25.0, abs=1e-6)
    for vehicle, path, speed, road in (("ego.0", site.ego, 20.0, roads[0]), ("foe.0", site.foe, 25.0, roads[1])):
        assert libsumo.vehicle.getSpeed(vehicle) == pytest.approx(speed, abs=1e-6)
        assert to_stop_line(vehicle, path) == pytest.approx(45.0, abs=1e-3)
        # Approach edges shorter than 45 m put the car on the upstream edge: the run-up spans edges.
        assert libsumo.vehicle.getRoadID(vehicle) == road
        approach_lane_m = libsumo.lane.getLength(lane_id(path, path.approach))
        assert (road == path.edges[path.approach]) == (approach_lane_m >= 45.0)
    history = obs.reshape(env.scenario.episode.history_steps, 4)
    assert (history == history[-1]).all()
    angle = libsumo.vehicle.getAngle("ego.0")
    (ex, ey), (fx, fy) = libsumo.vehicle.getPosition("ego.0"), libsumo.vehicle.getPosition("foe.0")  # front bumpers
    (evx, evy), (fvx, fvy) = velocity("ego.0"), velocity("foe.0")
    expected = [*in_ego_frame(fx - ex, fy - ey, angle), *in_ego_frame(fvx - evx, fvy - evy, angle)]
    np.testing.assert_allclose(obs[:4], expected, atol=1e-4)


# -- 3. path following ------------------------------------------------------------------------------


def test_the_ego_follows_its_site_path_and_its_route_coordinate_is_sumos(open_env):
    env = open_env("skew60")
    key = ("C", "S_in", "N_out", "W_in", "E_out")  # the curved approach, a split approach (S_up → S1 → S_in)
    case = site_case(key, ego_speed=10.0, foe_speed=8.33, ego_distance=45.0, foe_distance=100.0)  # the foe comes late
    env.reset(options={"case": case})
    site = env.core.site_for(0, env.case)
    path = site.ego
    end_m = path.edge_start_m[-1] + path.edge_length_m[-1]
    before, lanes, steps = 0, [], 0
    while True:
        _, _, terminated, truncated, info = env.step(np.array([0.3], np.float32))
        steps += 1
        lane = libsumo.vehicle.getLaneID("ego.0")
        lanes.append(lane)
        if not lane.startswith(":"):
            edge = libsumo.lane.getEdgeID(lane)
            assert edge in path.edges, lane
            assert libsumo.vehicle.getLaneIndex("ego.0") == path.lanes[path.edges.index(edge)], lane
        route_m = path.stop_m - 45.0 + libsumo.vehicle.getDistance("ego.0")
        assert env.core.readings.ego_route_m == pytest.approx(route_m, abs=1e-9)
        if route_m < path.stop_m:
            before += 1
            assert path.stop_m - route_m == pytest.approx(to_stop_line("ego.0", path), abs=1e-6)
        # Internal lanes count in route coordinates: the rest of the path is SUMO's distance to its end too.
        to_end = libsumo.vehicle.getDrivingDistance("ego.0", path.edges[-1], path.edge_length_m[-1], path.lanes[-1])
        assert end_m - route_m == pytest.approx(to_end, abs=1e-6)
        if terminated or truncated:
            break
        assert steps <= env.scenario.max_steps
    assert before > 10 and info["outcome"] == "safe"
    visited = [
        edge for edge, _ in itertools.groupby(":" if lane.startswith(":") else libsumo.lane.getEdgeID(lane) for lane in lanes)
    ]
    assert visited == ["S_up", ":", "S_in", ":", "N_out"]  # through node S1 and junction C, onto the exit


# -- 4. the foe runs its red light ------------------------------------------------------------------


def drive_to_sumo_collision(env, site, speed: float, action: float = 0.0):
    """Step with a constant action; return (episode's last info, info of SUMO's first collision report, collisions).

    The safety-box rule ends the episode when both bodies overlap the junction widened by 5 m, about
    0.9 s before the bodies touch; the same simulation is then driven on (the environment allows it)
    until SUMO reports its own collision.  The foe's speed is checked on every step: it never yields.
    """
    final = None
    for _ in range(env.scenario.max_steps + 30):
        _, _, terminated, truncated, info = env.step(np.array([action], np.float32))
        collisions = libsumo.simulation.getCollisions()
        assert info["foe_speed"] == pytest.approx(speed, abs=1e-9)
        if final is None and (terminated or truncated):
            final = info
        if info["sumo_collision"]:
            assert final is not None, "SUMO saw a collision the episode did not end for"
            return final, info, collisions
        if final is not None:
            assert not collisions
    raise AssertionError(f"no SUMO collision at {site.label()}")


def test_the_foe_runs_its_red_light_into_the_ego(open_env):
    env = open_env("tls4")
    key = ("C", "W_in", "E_out", "S_in", "N_out")  # both straight, at right angles
    env.reset(options={"case": site_case(key, **SAME_ARRIVAL)})
    site = env.core.site_for(0, env.case)
    assert site.tls == "C" and site.ego_link >= 0 and site.foe_link >= 0
    links = libsumo.trafficlight.getControlledLinks(site.tls)  # each link index: [(from lane, to lane, via lane)]
    for index, path in ((site.ego_link, site.ego), (site.foe_link, site.foe)):
        assert [link[:2] for link in links[index]] == [(lane_id(path, path.approach), lane_id(path, path.approach + 1))]
    state = libsumo.trafficlight.getRedYellowGreenState(site.tls)
    assert state[site.ego_link] == "G" and state[site.foe_link] == "r"
    final, _, collisions = drive_to_sumo_collision(env, site, 15.0)
    assert libsumo.trafficlight.getRedYellowGreenState(site.tls)[site.foe_link] == "r"  # still red as it crossed
    assert final["outcome"] == "collision"
    assert any(c.type == "junction" and {c.collider, c.victim} == {"ego.0", "foe.0"} for c in collisions), collisions


# -- 5. right of way ignored --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,key,foe_must_yield",
    [
        ("skew60", ("C", "S_in", "N_out", "W_in", "E_out"), True),  # ego on the major road, foe on the minor
        ("skew60", ("C", "W_in", "E_out", "S_in", "N_out"), False),  # the other way round
        ("rbl", ("C", "W_in", "E_out", "N_in", "S_out"), True),  # the ego comes from the foe's right
    ],
)
def test_the_foe_ignores_the_right_of_way(open_env, nets, name, key, foe_must_yield):
    node = sumolib.net.readNet(str(nets[name]), withInternal=True).getNode("C")
    connection = {(c.getFrom().getID(), c.getTo().getID()): c for c in passenger_connections(node)}
    ego, foe = connection[key[1:3]], connection[key[3:5]]
    assert node.forbids(ego, foe) == foe_must_yield and node.forbids(foe, ego) != foe_must_yield  # the premise
    env = open_env(name)
    env.reset(options={"case": site_case(key, **SAME_ARRIVAL)})
    final, _, collisions = drive_to_sumo_collision(env, env.core.site_for(0, env.case), 15.0)
    assert final["outcome"] == "collision"
    assert any(c.type == "junction" for c in collisions)


# -- 6. gzipped networks -------------------------------------------------------------------------------


def test_a_gzipped_network_plays_like_the_plain_one(open_env):
    case = site_case(
        ("C", "S_in", "N_out", "W_in", "E_out"), ego_speed=17.0, foe_speed=22.0, ego_distance=41.0, foe_distance=30.5
    )
    observations, keys = [], []
    for name in ("skew60", "skew60_gz"):
        env = open_env(name)
        obs, _info = env.reset(options={"case": case})
        observations.append(obs)
        keys.append([s.key for s in env.core.network.sites])
        env.close()
    np.testing.assert_array_equal(observations[0], observations[1])
    assert keys[0] == keys[1]


# -- 7. baselines and the oracle ---------------------------------------------------------------------


def test_baselines_and_the_oracle_play_sampled_cases_on_a_foreign_network(open_env):
    env = open_env("tls4")
    cases = sample_cases(env.scenario, 3, seed=11, sites=env.core.sampling_sites)
    keys = {s.key for s in env.core.network.sites}
    for case in cases:
        assert tuple(getattr(case, column) for column in SITE_COLUMNS) in keys
        for name in baselines.BUILTINS:  # ttc-aeb, idm and the oracle's constant policies
            outcome, trace = play(env, case, make_policy(name, env.scenario))
            assert outcome in OUTCOMES, (case, name)
            assert 2 <= len(trace.time_s) <= env.scenario.max_steps + 1
            assert trace.time_s[-1] <= env.scenario.episode.time_limit_s + 1e-9


# -- 8. bad input ----------------------------------------------------------------------------------

RBL_SITE = ("C", "W_in", "E_out", "S_in", "N_out")


@pytest.mark.parametrize(
    "change,words",
    [
        ({"junction": "Z9"}, ["junction", "'Z9'"]),
        ({"ego_from": "nope"}, ["ego_from", "'nope'"]),
        ({"foe_from": "E_in", "foe_to": "W_out"}, ["W_in→E_out", "E_in→W_out", "do not conflict"]),  # opposite straights
        ({"ego_distance": 5000.0}, ["ego_distance", "run-up"]),
        ({"foe_distance": 5000.0}, ["foe_distance", "run-up"]),
        ({"ego_to": None, "foe_from": None, "foe_to": None}, ["ego_to", "foe_from", "foe_to"]),
        ({column: None for column in SITE_COLUMNS}, ["must name its site"]),
    ],
)
def test_bad_cases_on_a_foreign_network_name_the_key_at_fault(open_env, change, words):
    env = open_env("rbl")
    case = {k: v for k, v in {**site_case(RBL_SITE, **SAME_ARRIVAL), **change}.items() if v is not None}
    with pytest.raises(CaseError) as caught:
        env.reset(options={"case": case})
    message = str(caught.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message
    _, info = env.reset(options={"case": site_case(RBL_SITE, **SAME_ARRIVAL)})  # the environment is still usable
    assert info["outcome"] == "safe"


def test_an_unknown_junction_is_refused_by_name(nets):
    with pytest.raises(NetworkError, match="'nope'") as caught:
        AbtsEnv(net=nets["rbl"], junctions=["nope"])
    assert "\n" not in str(caught.value)


# -- 9. the static kinds -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["stop_sign", "static_obstacle"])
def test_static_kinds_sample_a_site_and_start_at_the_case_distance(open_env, kind):
    env = open_env("tls4", scenario=SCENARIOS / f"{kind}.toml")
    _, info = env.reset(seed=0)
    case = info["case"]
    assert case["junction"] == "C" and case["ego_from"] and case["ego_to"]
    assert case["foe_from"] is None and case["foe_to"] is None
    assert (case["junction"], case["ego_from"], case["ego_to"]) in {s.key[:3] for s in env.core.network.sites}
    assert info["gap_m"] == pytest.approx(case["obstacle_distance"], abs=1e-4)
    site = env.core.site_for(0, env.case)
    length = env.scenario.vehicle.length_m
    stop_line = to_stop_line("ego.0", site.ego)
    if kind == "stop_sign":
        assert libsumo.vehicle.getIDList() == ("ego.0",)
        assert stop_line == pytest.approx(case["obstacle_distance"], abs=1e-4)
    else:  # the stopped car's front bumper on the stop line, the gap to its rear bumper the case's
        lane = lane_id(site.ego, site.ego.approach)
        assert libsumo.vehicle.getLaneID("obstacle.0") == lane
        assert libsumo.vehicle.getLanePosition("obstacle.0") == pytest.approx(libsumo.lane.getLength(lane), abs=1e-4)
        assert libsumo.vehicle.getSpeed("obstacle.0") == 0.0
        assert stop_line - length == pytest.approx(case["obstacle_distance"], abs=1e-4)
    while True:
        action = hold_speed_action(env.scenario.vehicle, info["ego_speed"], scalar)
        _, _, terminated, truncated, info = env.step(np.array([action], np.float32))
        if terminated or truncated:
            break
    assert info["outcome"] == "collision"
    assert info["ego_speed"] == pytest.approx(case["ego_speed"], abs=1e-4)


# -- 10. seeded sampling ---------------------------------------------------------------------------


def test_sampling_on_a_foreign_network_is_seeded_and_draws_its_sites(open_env):
    first, second = open_env("osm_small"), open_env("osm_small")
    _, a = first.reset(seed=5)
    _, b = second.reset(seed=5)  # takes the one libsumo simulation over from the first
    assert a["case"] == b["case"]
    case = a["case"]
    assert tuple(case[column] for column in SITE_COLUMNS) in {s.key for s in first.core.network.sites}
    assert all(case[k] is not None for k in ("ego_speed", "foe_speed", "ego_distance", "foe_distance"))


def test_step_after_a_rejected_first_reset_asks_for_a_reset(open_env):
    env = open_env("rbl")
    with pytest.raises(CaseError, match="'Z9'"):
        env.reset(options={"case": site_case(("Z9", *RBL_SITE[1:]), **SAME_ARRIVAL)})
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(1, np.float32))
