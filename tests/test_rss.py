"""Responsibility-Sensitive Safety through ad-rss (abts.control.rss): the library as abts feeds it, the rss baseline and
the +rss filter, in real libsumo episodes."""

from __future__ import annotations

import math

import pytest
from conftest import ROOT

from abts.control.baselines import Constant, make_builtin
from abts.control.shield import FilterState
from abts.evaluate.runner import play
from abts.world.case import Case
from abts.world.scenario import load_scenario

pytest.importorskip("ad_rss")

from abts.control.rss import DEFAULT_DYNAMICS, RssMonitor, RssShield
from abts.control.wrappers import Shielded


def rss_safe_distance_m(scenario, speed_mps: float) -> float:
    """RSS's safe distance to a stopped leader, in closed form, plus the scenario's safety distance."""
    v, rho = scenario.vehicle, DEFAULT_DYNAMICS.response_time_s
    a, b = v.max_drive_mps2, v.max_brake_mps2  # dry road: the full brake binds before the grip
    return speed_mps * rho + a * rho * rho / 2 + (speed_mps + rho * a) ** 2 / (2 * b) + scenario.episode.safety_distance_m


@pytest.mark.parametrize("speed", [5.0, 15.0, 27.0])
def test_the_library_draws_the_line_at_rss_safe_distance(speed):
    scenario = load_scenario(ROOT / "scenarios" / "static_obstacle.toml")
    monitor = RssMonitor(scenario)
    line = rss_safe_distance_m(scenario, speed)
    for gap, safe in ((line + 0.05, True), (line - 0.05, False)):
        monitor.reset()
        near = gap - scenario.episode.safety_distance_m
        threat = FilterState(speed, 0.0, 0.9, near, math.inf, -math.inf, math.inf, 0.0, visible=True)
        low, high = monitor.allowed_mps2(threat)
        assert (low, high) == ((-math.inf, math.inf) if safe else (-8.0, -8.0)), (speed, gap)


def test_rss_stops_short_of_the_static_obstacle(make_env):
    env = make_env("static_obstacle")
    case = Case(ego_speed=20.0, obstacle_distance=50.0, case="probe")
    outcome, trace = play(env, case, make_builtin("rss", env.scenario))
    assert outcome != "collision"
    assert min(trace.gap_m) >= env.scenario.episode.safety_distance_m


def test_the_rss_filter_holds_full_throttle_off_the_static_obstacle(make_env):
    env = make_env("static_obstacle")
    case = Case(ego_speed=20.0, obstacle_distance=50.0, case="probe")
    assert play(env, case, Constant(1.0))[0] == "collision"
    filtered = Shielded(Constant(1.0), env.scenario, RssShield(env.scenario))
    assert play(env, case, filtered)[0] != "collision"
    assert 0.0 < filtered.shield_rate < 1.0


def test_rss_stops_for_a_pedestrian_in_its_path(make_env):
    env = make_env("pedestrian")
    case = Case(
        ego_speed=15.17,
        ego_distance=72.29,
        pedestrian_speed=1.78,
        pedestrian_side="near",
        impact_offset=0.64,
        occluded=False,
        case="probe",
    )  # sampled case s3_00: holding speed hits the pedestrian
    assert play(env, case, make_builtin("hold-speed", env.scenario))[0] == "collision"
    assert play(env, case, make_builtin("rss", env.scenario))[0] != "collision"


def test_rss_yields_to_a_crossing_car_in_the_box(make_env):
    """Arrival times matched: RSS's response lets the crossing car through (a car inside the box is a stopped
    leader at its edge; RSS's intersection logic alone let the ego drive in after it)."""
    env = make_env("intersection")
    case = Case(ego_speed=10.0, foe_speed=10.0, ego_distance=45.0, foe_distance=45.0, case="probe")
    assert play(env, case, make_builtin("hold-speed", env.scenario))[0] == "collision"
    assert play(env, case, make_builtin("rss", env.scenario))[0] != "collision"


def test_eval_names_the_rss_filter_as_given(tmp_path):
    import json

    from conftest import net_path

    from abts.evaluate.cli import main

    out = tmp_path / "eval"
    assert (
        main(
            [
                "--policy",
                "rss",
                "--policy",
                "idm+rss",
                "--net",
                str(net_path("static_obstacle")),
                "--episodes",
                "6",
                "--seed",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["policies"]) == {"rss", "idm+rss"}
    assert summary["policies"]["idm+rss"]["shield_rate"] is not None
