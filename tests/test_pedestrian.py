"""Scenario 3, the pedestrian crossing: a real SUMO person, placed exactly, stepping out, hit or avoided."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import libsumo
import numpy as np
import pytest
from conftest import SCENARIOS, net_path

import abts  # noqa: F401  (registers the environments)
from abts.control.baselines import make_builtin
from abts.envs.cases import sample_cases
from abts.envs.protocols import PROTOCOLS, protocol_cases
from abts.evaluate import cli as eval_cli
from abts.evaluate.runner import play
from abts.world import pedestrian
from abts.world.case import CaseError, case_from_mapping
from abts.world.scenario import load_scenario

#: Euro NCAP's CPNA-50 at 40 km/h: an adult walking from the near side, hit mid-car at constant speeds.
CPNA50 = {"ego_speed": 11.11, "ego_distance": 62.34, "pedestrian_speed": 1.39, "pedestrian_side": "near", "impact_offset": 0.5}


@pytest.fixture
def ped_env(make_env):
    return make_env("pedestrian")


def walk_frame(env):
    """The pedestrian's position in the walk frame (along the ego's lane, lateral to its left)."""
    walk = env.core.network.sites[0].walk
    x, y = libsumo.person.getPosition("pedestrian.0")
    (ox, oy), (ux, uy) = walk.origin_xy, walk.along_xy
    return (x - ox) * ux + (y - oy) * uy, (y - oy) * ux - (x - ox) * uy


def test_the_pedestrian_is_a_sumo_person_placed_exactly_on_its_footpath(ped_env):
    obs, info = ped_env.reset(options={"case": CPNA50})
    case = ped_env.case
    assert libsumo.person.getIDList() == ("pedestrian.0",)
    assert libsumo.person.getRoadID("pedestrian.0") == "walk_s"
    _, lateral = walk_frame(ped_env)
    assert lateral == pytest.approx(pedestrian.start_lateral_m(ped_env.scenario, case), abs=1e-6)
    # the ego's front bumper ego_distance before the walking line, the pedestrian to its right (ego frame: y < 0)
    site = ped_env.core.network.sites[0]
    assert ped_env.core.readings.ego_route_m - site.target_m == pytest.approx(-CPNA50["ego_distance"], abs=1e-6)
    assert libsumo.vehicle.getPosition("ego.0")[0] == pytest.approx(site.target_xy[0] - CPNA50["ego_distance"], abs=1e-6)
    along, _ = walk_frame(ped_env)  # SUMO's striping model walks it in one of the footpath's stripes
    assert obs[0] == pytest.approx(CPNA50["ego_distance"] + along, abs=1e-4) and abs(along) < 1.0 and obs[1] < -5.0
    assert info["visible"] is True


def test_it_steps_out_at_its_speed_regardless_of_the_cars_priority(ped_env):
    ped_env.reset(options={"case": CPNA50})
    _, start = walk_frame(ped_env)
    roads = set()
    for step in range(1, 51):
        ped_env.step(np.array([-1.0]))  # the ego stops far short; the pedestrian still walks its pace
        roads.add(libsumo.person.getRoadID("pedestrian.0"))
        _, lateral = walk_frame(ped_env)
        assert lateral - start == pytest.approx(CPNA50["pedestrian_speed"] * 0.1 * step, abs=1e-6)
    assert {"walk_s", ":crossing_w1", ":crossing_c0"} <= roads  # from the footpath over the sidewalk onto the crossing


def test_hold_speed_hits_it_at_the_matched_time_and_sumo_reports_the_crash(ped_env):
    outcome, trace = play(ped_env, case_from_mapping(ped_env.scenario, CPNA50), make_builtin("hold-speed", ped_env.scenario))
    assert outcome == "collision"
    # the safety box: the ego's front 1 m + half a body short of the pedestrian, at the matched impact time
    impact_s = CPNA50["ego_distance"] / CPNA50["ego_speed"]
    reach_m = ped_env.scenario.episode.safety_distance_m + ped_env.scenario.street.pedestrian_width_m / 2
    assert trace.time_s[-1] == pytest.approx(impact_s - reach_m / CPNA50["ego_speed"], abs=0.15)
    # and SUMO's own collision check: driving on into the person gives a car-person crash on the crossing
    stepper, crashes = ped_env.core.stepper, []
    for _ in range(10):
        stepper.advance([0.0])
        crashes += [(c.collider, c.victim, c.type) for c in libsumo.simulation.getCollisions()]
    assert ("ego.0", "pedestrian.0", "crossing") in crashes


def test_full_brake_avoids_it_when_there_is_room(ped_env):
    outcome, trace = play(ped_env, case_from_mapping(ped_env.scenario, CPNA50), make_builtin("full-brake", ped_env.scenario))
    assert outcome == "early_stop" and min(trace.gap_m) > 0  # stopped, long before the pedestrian's box


def test_far_side_pedestrian_walks_to_the_right_across_the_oncoming_lane(ped_env):
    case = {**CPNA50, "pedestrian_side": "far", "pedestrian_speed": 2.22, "ego_distance": 70.0}
    obs, _ = ped_env.reset(options={"case": case})
    assert obs[1] > 6.0 and libsumo.person.getRoadID("pedestrian.0") == "walk_n"
    obs, *_ = ped_env.step(np.array([0.0]))
    assert obs[-1] == pytest.approx(-2.22, abs=1e-6)  # moving to the ego's right
    outcome, _ = play(ped_env, case_from_mapping(ped_env.scenario, case), make_builtin("hold-speed", ped_env.scenario))
    assert outcome == "collision"


def test_an_occluded_pedestrian_is_seen_only_once_it_steps_past_the_parked_car(ped_env):
    case = {**CPNA50, "occluded": "true", "ego_speed": 8.33, "ego_distance": 50.0}
    obs, info = ped_env.reset(options={"case": case})
    nothing = [ped_env.scenario.street.sensor_range_m, 0.0, 0.0, 0.0]
    assert not info["visible"] and obs.reshape(10, 4).tolist() == [nothing] * 10
    assert libsumo.vehicle.getLaneID("parked.0") == "road_in_1"  # a real stopped car, in the parking lane
    edge = pedestrian.hidden_behind_m(ped_env.scenario)
    while True:
        _, lateral = walk_frame(ped_env)
        obs, _, terminated, truncated, info = ped_env.step(np.array([0.0]))
        _, lateral = walk_frame(ped_env)
        assert info["visible"] == (lateral >= edge)
        if info["visible"]:
            assert obs[-4:].tolist() != nothing and obs[-4] < 15.0  # the pedestrian, close ahead
            break
        assert obs[-4:].tolist() == nothing
        assert not (terminated or truncated)
    # the next case without occlusion: the parked car is gone
    ped_env.reset(options={"case": CPNA50})
    assert "parked.0" not in libsumo.vehicle.getIDList()


class Seen:
    """A trace of what the sensor saw and how hard the ego braked, step by step."""

    def __init__(self):
        self.visible, self.brake = [], []

    def record(self, info, reward, view):
        self.visible.append(info["visible"])
        self.brake.append(info["brake"])


def test_the_oracle_and_the_baselines_see_only_what_the_sensor_sees(ped_env):
    """An occluded case is avoidable if a constant action from the first sight avoids it; ttc-aeb brakes for the child."""
    cases = {c.case: c for c in protocol_cases(ped_env.scenario, "euro-ncap-cpnc")}
    child = cases["cpnc-50_40kmh"]
    brake = make_builtin("full-brake", ped_env.scenario)
    outcome, trace = play(ped_env, child, brake, trace=Seen())
    assert outcome in ("safe", "early_stop")
    first_sight = trace.visible.index(True)
    assert first_sight > 10 and trace.brake[first_sight - 1] == 0.0 and trace.brake[first_sight + 1] == 1.0
    assert play(ped_env, child, make_builtin("ttc-aeb", ped_env.scenario))[0] == "safe"


def test_sampled_cases_keep_the_euro_ncap_ranges_and_start_on_a_footpath():
    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    cases = sample_cases(scenario, 300, seed=3)
    assert {c.pedestrian_side for c in cases} == {"near", "far"}
    assert 0.05 < sum(c.occluded for c in cases) / len(cases) < 0.25
    for case in cases:
        assert 2.78 <= case.ego_speed <= 16.67 and 1.39 <= case.pedestrian_speed <= 2.22
        assert 0.25 <= case.impact_offset <= 0.75 and 2.0 <= case.ego_distance / case.ego_speed <= 7.0
        assert pedestrian.start_problem(scenario, case) is None
        assert not case.occluded or case.pedestrian_side == "near"


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("pedestrian_side", "left", "pedestrian_side='left' is not one of \\['near', 'far'\\]"),
        ("impact_offset", 1.2, "impact_offset=1.2 is outside \\[0, 1\\]"),
        ("impact_offset", -0.1, "impact_offset=-0.1 is outside"),
        ("friction", 0.0, "friction=0.0 is outside"),
        ("friction", 1.6, "friction=1.6 is outside"),
        ("occluded", "maybe", "occluded='maybe' is not true or false"),
        ("ego_distance", 10.0, "would start .* inside the street"),
    ],
)
def test_bad_pedestrian_cases_name_the_key(key, value, message):
    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    with pytest.raises(CaseError, match=message):
        case_from_mapping(scenario, {**CPNA50, key: value})
    with pytest.raises(CaseError, match="needs pedestrian_side=near"):
        case_from_mapping(scenario, {**CPNA50, "pedestrian_side": "far", "occluded": True})


def test_bad_cases_file_is_one_line_and_exit_2(tmp_path, capsys):
    cases = tmp_path / "cases.csv"
    cases.write_text("ego_speed,ego_distance,pedestrian_speed,pedestrian_side,impact_offset\n11.11,62.34,1.39,left,0.5\n")
    code = eval_cli.main(
        ["--net", str(net_path("pedestrian")), "--policy", "hold-speed", "--cases", str(cases), "--out", str(tmp_path / "out")]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "row 2" in err and "pedestrian_side" in err
    assert not (tmp_path / "out").exists()


def test_protocol_grids_are_euro_ncaps(tmp_path):
    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    grids = {name: protocol_cases(scenario, name) for name in PROTOCOLS}
    assert [len(grids[n]) for n in ("euro-ncap-cpna", "euro-ncap-cpfa", "euro-ncap-cpnc")] == [22, 11, 11]
    speeds_kmh = sorted({round(c.ego_speed * 3.6) for c in grids["euro-ncap-cpna"]})
    assert speeds_kmh == list(range(10, 61, 5))
    assert {
        (c.pedestrian_side, round(c.pedestrian_speed * 3.6), c.impact_offset, c.occluded) for c in grids["euro-ncap-cpfa"]
    } == {("far", 8, 0.5, False)}
    assert all(c.occluded for c in grids["euro-ncap-cpnc"])
    for case in (c for grid in grids.values() for c in grid):  # the car reaches the line as the pedestrian the point
        walked = abs(
            pedestrian.impact_lateral_m(scenario, case.pedestrian_side, case.impact_offset)
            - pedestrian.start_lateral_m(scenario, case)
        )
        assert walked / case.pedestrian_speed == pytest.approx(case.ego_distance / case.ego_speed, rel=1e-3)
        assert pedestrian.start_problem(scenario, case) is None


def test_abts_eval_protocol_with_fcd_of_the_person(tmp_path):
    out = tmp_path / "ped"
    code = eval_cli.main(
        [
            "--net",
            str(net_path("pedestrian")),
            "--policy",
            "ttc-aeb",
            "--policy",
            "hold-speed",
            "--protocol",
            "euro-ncap-cpfa",
            "--fcd-cases",
            "1",
            "--workers",
            "1",
            "--plots",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cases"] == 11 and summary["cases_source"] == "protocol euro-ncap-cpfa"
    assert summary["policies"]["hold-speed"]["collision_rate"] == 1.0
    assert summary["policies"]["ttc-aeb"]["avoidable_collision_rate"] == 0.0
    assert summary["policies"]["hold-speed"]["impact_speed_mean_mps"] == pytest.approx(
        np.mean([c.ego_speed for c in protocol_cases(load_scenario(SCENARIOS / "pedestrian.toml"), "euro-ncap-cpfa")]),
        abs=0.05,
    )
    fcd = (out / "fcd" / "cpfa-50_10kmh__hold-speed.fcd.xml").read_text()
    assert '<person id="pedestrian.0"' in fcd
    with pytest.raises(eval_cli.InputError, match="invalid choice: 'euro-ncap-cpxx'"):
        eval_cli.get_options(["--net", "x", "--out", "y", "--protocol", "euro-ncap-cpxx"])


def test_protocol_needs_the_pedestrian_scenario(tmp_path, capsys):
    code = eval_cli.main(
        [
            "--net",
            str(net_path("static_obstacle")),
            "--policy",
            "hold-speed",
            "--protocol",
            "euro-ncap-cpna",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == 2 and "--protocol" in capsys.readouterr().err


def test_copies_in_one_simulation_each_have_their_pedestrian():
    envs = gym.make_vec("abts/Pedestrian-v0", num_envs=3)
    try:
        obs, info = envs.reset(seed=4)
        assert obs.shape == (3, 40) and len(libsumo.person.getIDList()) == 3
        for _ in range(30):
            obs, _reward, _terminated, _truncated, info = envs.step(np.zeros((3, 1)))
        assert np.all(np.isfinite(obs)) and info["visible"].shape == (3,)
    finally:
        envs.close()


def test_ttc_window_of_the_scenario_admits_every_start():
    """Every sampled case's pedestrian starts on its footpath: the nearest a start at 8 km/h allows is about 2.4 s."""
    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    layout = pedestrian.layout(scenario)
    fastest = scenario.cases.pedestrian_speed[1]
    near_impact = pedestrian.impact_lateral_m(scenario, "near", scenario.cases.impact_offset[0])
    assert (near_impact - layout.near_footpath_m) / fastest > scenario.cases.ttc_s[0]
    assert math.isclose(layout.near_footpath_m, -5.8) and math.isclose(layout.far_footpath_m, 6.8)


@pytest.mark.slow
def test_a_short_real_training_run_on_the_pedestrian_street(tmp_path):
    """abts-train on the pedestrian's street with two copies in one simulation; its policy plays abts-eval's grids."""
    import subprocess
    import sys

    out = tmp_path / "run"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "abts.training.train",
            "--net",
            str(net_path("pedestrian")),
            "--preset",
            "td3",
            "--episodes",
            "12",
            "--envs",
            "2",
            "--eval-every",
            "6",
            "--eval-cases",
            "4",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 13 and json.loads((out / "config.json").read_text())["scenario_name"] == "pedestrian"
    code = eval_cli.main(
        [
            "--net",
            str(net_path("pedestrian")),
            "--policy",
            str(out / "best.pt"),
            "--protocol",
            "euro-ncap-cpnc",
            "--workers",
            "1",
            "--plots",
            "0",
            "--out",
            str(tmp_path / "eval"),
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["cases"] == 11 and set(summary["policies"]) == {"best"}


def test_over_the_crossing_above_the_streets_limit_is_high_speed():
    from types import SimpleNamespace

    from abts.envs import rules
    from abts.xp import scalar

    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    frame = rules.WalkFrame(origin_x=0.0, origin_y=-1.6, along_x=1.0, along_y=0.0, line_m=150.0, sign=-1.0, occluded=False)

    def outcome(front_m, speed_mps):
        readings = SimpleNamespace(
            ego_x=front_m - 150.0,
            ego_y=-1.6,
            ego_speed=speed_mps,
            ego_heading=0.0,
            foe_x=0.3,
            foe_y=22.0,
            foe_speed=1.39,
            foe_heading=-math.pi / 2,
            sumo_collision=False,
            ego_route_m=front_m,
        )
        sit = rules.situation(scenario, readings, frame, scalar)
        return rules.OUTCOMES[rules.outcomes(scenario, sit, speed_mps, False, False, 0, scalar)]

    limit = scenario.episode.intersection_speed_limit_mps
    assert outcome(150.5, limit + 0.5) == "high_speed"  # the body over the 2 m crossing, faster than 60 km/h
    assert outcome(150.5, limit - 0.5) == "safe"
    assert outcome(140.0, limit + 5.0) == "safe"  # before the crossing any speed is the driver's business
    assert outcome(156.5, limit + 5.0) == "safe"  # the rear bumper past it
