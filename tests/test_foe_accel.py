"""A crossing car that speeds up or brakes (the case key ``foe_accel``), and the safety filter's guarantee for a bounded
foe (abts.control.shield): where it holds, on real libsumo episodes, and one test per assumption that breaks it."""

from __future__ import annotations

import tomllib

import libsumo
import numpy as np
import pytest
from conftest import ROOT

from abts.control.baselines import Constant, make_builtin
from abts.control.shield import ESCAPES, Shield, escape_collides
from abts.control.wrappers import Shielded
from abts.envs.cases import read_cases_csv, sample_cases
from abts.evaluate.metrics import episode_columns
from abts.evaluate.runner import play
from abts.world.case import Case, CaseError, case_from_mapping, foe_top_speed_mps
from abts.world.scenario import load_scenario, scenario_from_dict

INTERSECTION = ROOT / "scenarios" / "intersection.toml"
CASE = {"ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}


def _with_foe_accel(share: float, low: float = -3.0, high: float = 2.0):
    data = tomllib.loads(INTERSECTION.read_text())
    data["cases"] |= {"foe_accel": [low, high], "foe_accel_share": share}
    return data


@pytest.fixture(scope="module")
def foe_scenario_file(tmp_path_factory):
    """The intersection with every sampled crossing car accelerating or braking at −3 … 2 m/s²."""
    path = tmp_path_factory.mktemp("foe") / "intersection_foe.toml"
    extra = "friction = 0.9\nfoe_accel = [-3.0, 2.0]\nfoe_accel_share = 1.0"
    text = INTERSECTION.read_text().replace("friction = 0.9", extra, 1)
    path.write_text(text)
    return path


def test_foe_accel_is_an_optional_intersection_case_key(tmp_path):
    scenario = load_scenario(INTERSECTION)
    assert case_from_mapping(scenario, CASE).foe_accel is None
    assert case_from_mapping(scenario, CASE | {"foe_accel": ""}).foe_accel is None
    case = case_from_mapping(scenario, CASE | {"foe_accel": "-2.5"})
    assert case.foe_accel == -2.5 and case.values()["foe_accel"] == -2.5
    with pytest.raises(CaseError, match="foe_accel"):
        case_from_mapping(scenario, CASE | {"foe_accel": 30.0})
    with pytest.raises(CaseError, match="unknown key 'foe_accel'"):
        case_from_mapping(load_scenario(ROOT / "scenarios" / "static_obstacle.toml"), {"ego_speed": 10.0, "foe_accel": 1.0})
    csv = tmp_path / "cases.csv"
    csv.write_text("case,ego_speed,foe_speed,ego_distance,foe_distance,foe_accel\na,15,15,45,45,1.5\nb,15,15,45,45,\n")
    assert [c.foe_accel for c in read_cases_csv(scenario, csv)] == [1.5, None]
    columns = episode_columns(scenario)
    assert columns.index("foe_accel") == columns.index("friction") + 1


def test_sampled_cases_are_unchanged_without_a_share_and_drawn_from_the_range_with_one():
    plain = scenario_from_dict(tomllib.loads(INTERSECTION.read_text()), INTERSECTION)
    assert sample_cases(scenario_from_dict(_with_foe_accel(0.0), "x"), 50, 3) == sample_cases(plain, 50, 3)
    drawn = [c.foe_accel for c in sample_cases(scenario_from_dict(_with_foe_accel(0.3), "x"), 400, 3)]
    given = [a for a in drawn if a is not None]
    assert 0.2 < len(given) / len(drawn) < 0.4 and all(-3.0 <= a <= 2.0 for a in given)
    with pytest.raises(Exception, match="foe_accel"):
        scenario_from_dict(_with_foe_accel(0.3, -3.0, 5.0), "x")  # beyond the car's 3.5 m/s² drive


@pytest.mark.parametrize("accel, speed", [(2.0, 15.0), (-9.0, 8.0), (3.0, 32.0)])
def test_the_crossing_car_changes_speed_by_foe_accel_stops_at_0_and_is_capped(make_env, accel, speed):
    env = make_env("intersection")
    case = CASE | {"foe_speed": speed, "foe_accel": accel}
    info = env.reset(options={"case": case})[1]
    top = foe_top_speed_mps(env.scenario, speed)
    expected, box = speed, info["foe_to_box_m"]
    for _ in range(20):
        info = env.step(np.array([-1.0]))[4]
        expected = min(top, max(0.0, expected + accel * 0.1))
        assert info["foe_speed"] == pytest.approx(expected, abs=1e-9)
        assert box - info["foe_to_box_m"] == pytest.approx(expected * 0.1, abs=1e-6)  # moved by the new speed × step
        box = info["foe_to_box_m"]
        if info["outcome"] != "safe":
            break


def test_the_oracle_plays_the_same_foe_and_the_exact_model_predicts_it(make_env, foe_scenario_file):
    """The oracle's escapes play the case, so its crossing car is the case's; the forward model told that car's
    foe_accel (what escape_collides uses) predicts each escape's outcome."""
    env = make_env("intersection", scenario=str(foe_scenario_file))
    checked = 0
    for case in sample_cases(env.scenario, 12, 5):
        info = env.reset(options={"case": case})[1]
        assert info["case"]["foe_accel"] == case.foe_accel
        exact = Shield(env.scenario, foe_accel_mps2=(case.foe_accel, case.foe_accel), jerk_mps3=None, search=False)
        threat = exact.threat(info)
        for escape in ESCAPES:
            outcome = play(env, case, make_builtin(escape, env.scenario))[0]
            if outcome == "high_speed" or threat is None:
                continue
            assert exact.rollout(threat, None, escape)[0] == (outcome == "collision"), (case, escape, outcome)
            assert escape_collides(env.scenario, info, escape) == (outcome == "collision")
            checked += 1
    assert checked >= 15


def _escape_at_start(shield, env, case) -> bool:
    threat = shield.threat(env.reset(options={"case": case})[1])
    return threat is not None and any(not shield.rollout(threat, None, e)[0] for e in ESCAPES)


def test_within_the_bound_no_crossing_car_is_hit(make_env, foe_scenario_file):
    """Sampled crossing cars at −3 … 2 m/s², the filter's bound from the scenario: behind it neither full throttle
    nor holding speed is hit in any case where an escape exists at the start."""
    env = make_env("intersection", scenario=str(foe_scenario_file))
    shield = Shield(env.scenario)
    assert shield.foe_accel_mps2 == (-3.0, 2.0)
    guarded = 0
    for case in sample_cases(env.scenario, 16, 21):
        if not _escape_at_start(shield, env, case):
            continue
        guarded += 1
        for proposer in (Constant(1.0), make_builtin("hold-speed", env.scenario)):
            assert play(env, case, Shielded(proposer, env.scenario, shield))[0] != "collision", case
    assert guarded >= 6


def test_within_the_bound_no_pedestrian_is_hit(make_env):
    env = make_env("pedestrian")
    shield = Shield(env.scenario)
    guarded = 0
    for case in sample_cases(env.scenario, 10, 8):
        if case.occluded or not _escape_at_start(shield, env, case):
            continue
        guarded += 1
        assert play(env, case, Shielded(Constant(1.0), env.scenario, shield))[0] != "collision", case
    assert guarded >= 4


def test_a_crossing_car_accelerating_beyond_the_bound_defeats_it(make_env):
    """Assumption 1 for the car: at 2 m/s² (the default bound) the filter keeps holding speed out of the crossing car's
    way; the same car at 6 m/s² hits it."""
    env = make_env("intersection")
    shield = Shield(env.scenario)
    assert shield.foe_accel_mps2 == (0.0, 2.0)
    hold = make_builtin("hold-speed", env.scenario)
    within = Case(ego_speed=22.0, foe_speed=14.0, ego_distance=45.0, foe_distance=45.0, case="probe", foe_accel=2.0)
    beyond = Case(ego_speed=22.0, foe_speed=14.0, ego_distance=45.0, foe_distance=45.0, case="probe", foe_accel=6.0)
    assert _escape_at_start(shield, env, beyond)
    assert play(env, within, Shielded(hold, env.scenario, shield))[0] != "collision"
    assert play(env, beyond, Shielded(hold, env.scenario, shield))[0] == "collision"


def test_a_road_icier_than_the_filter_believes_defeats_it(make_env):
    """Assumption 2: the filter knows μ.  Told dry asphalt on μ 0.3, it lets full throttle run too long."""
    env = make_env("static_obstacle")
    case = Case(ego_speed=20.0, obstacle_distance=80.0, case="probe", friction=0.3)
    assert play(env, case, Shielded(Constant(1.0), env.scenario, Shield(env.scenario)))[0] != "collision"
    assert play(env, case, Shielded(Constant(1.0), env.scenario, Shield(env.scenario, friction=0.9)))[0] == "collision"


def test_a_pedestrian_faster_than_the_bound_defeats_it(make_env):
    """Assumption 1 for the pedestrian: behind the filter full throttle passes ahead of a person walking at 1.7 m/s
    (the bound: 2.22); the same person sprinting at 9 m/s once the ego is about to pass hits it."""
    env = make_env("pedestrian")
    case = Case(
        ego_speed=5.113741638578511,
        ego_distance=26.605491532933804,
        pedestrian_speed=1.7108617583745016,
        pedestrian_side="far",
        impact_offset=0.7202541892467359,
        occluded=False,
        friction=0.9,
        case="probe",
    )  # sampled case s5_49
    shield = Shield(env.scenario)
    assert shield.pedestrian_speed_mps == pytest.approx(2.22)
    assert _escape_at_start(shield, env, case)
    assert play(env, case, Shielded(Constant(1.0), env.scenario, shield))[0] != "collision"

    class Sprints(Shielded):
        def act(self, obs, info, view):
            if info["gap_m"] < 3.0 and info["foe_to_box_m"] > 0.0:
                libsumo.person.setSpeed(env.core.stepper._persons[0], 9.0)
            return super().act(obs, info, view)

    assert play(env, case, Sprints(Constant(1.0), env.scenario, shield))[0] == "collision"


def test_the_bound_comes_from_the_scenario(foe_scenario_file):
    assert Shield(load_scenario(foe_scenario_file)).foe_accel_mps2 == (-3.0, 2.0)
    assert Shield(load_scenario(INTERSECTION)).foe_accel_mps2 == (0.0, 2.0)
    assert Shield(load_scenario(ROOT / "scenarios" / "pedestrian.toml")).pedestrian_speed_mps == 2.22


def test_where_the_set_leaves_no_escape_the_constant_speed_certificate_still_guards(make_env, foe_scenario_file):
    """A fast ego 45 m out can neither stop nor beat a crossing car that may speed up: no escape for the set.  The
    filter then falls back to the foe keeping its speed, which this car does, and IDM behind it is not hit."""
    env = make_env("intersection", scenario=str(foe_scenario_file))
    case = Case(ego_speed=27.085899328638348, foe_speed=19.458517936035808, ego_distance=45.0, foe_distance=45.0, case="c")
    shield = Shield(env.scenario)
    assert not _escape_at_start(shield, env, case) and [s.foe for s in shield.fallbacks] == ["constant", "constant"]
    idm = make_builtin("idm", env.scenario)
    assert play(env, case, idm)[0] == "collision"
    assert play(env, case, Shielded(idm, env.scenario, shield))[0] != "collision"
