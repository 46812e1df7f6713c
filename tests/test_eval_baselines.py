"""Baselines on the real simulation: outcomes the physics predicts, and the controllers' own arithmetic."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SCENARIOS

from abts.control import baselines
from abts.envs.cases import sample_cases
from abts.evaluate.runner import play
from abts.world.case import Case
from abts.world.scenario import load_scenario
from abts.world.vehicle import action_for_acceleration, commanded_mps2

STATIC = load_scenario(SCENARIOS / "static_obstacle.toml")


def euler_full_brake_gap(scenario, speed: float, distance: float) -> float:
    """Where full braking stops, integrated the way the stepper moves the car (new speed × step)."""
    v, gap, step = speed, distance, scenario.episode.step_s
    while v > 0:
        a = float(commanded_mps2(scenario.vehicle, 0.0, 1.0, v))
        v = max(0.0, v + max(a, -v / step) * step)
        gap -= v * step
    return gap


def test_idm_uses_published_parameters_and_free_road_law():
    idm = baselines.Idm(STATIC)
    assert (idm.TIME_HEADWAY_S, idm.JAM_DISTANCE_M, idm.MAX_ACCEL_MPS2, idm.COMFORT_DECEL_MPS2, idm.EXPONENT) == (
        1.6,
        2.0,
        0.73,
        1.67,
        4.0,
    )
    idm.reset(Case(ego_speed=20.0, obstacle_distance=60.0), {})
    far = {"ego_speed": 10.0, "gap_m": 1e9}
    assert idm.acceleration_mps2(far, None) == pytest.approx(0.73 * (1 - (10 / 20) ** 4), rel=1e-6)
    # Standing at the jam distance beyond the safety distance is IDM's equilibrium at rest.
    rest = {"ego_speed": 0.0, "gap_m": STATIC.episode.safety_distance_m + 2.0}
    assert idm.acceleration_mps2(rest, None) == pytest.approx(0.0, abs=1e-12)


def test_hold_speed_collides_when_physics_says(make_env):
    env = make_env("static_obstacle")
    case = Case(ego_speed=20.0, obstacle_distance=60.0, case="c")
    outcome, trace = play(env, case, baselines.make_builtin("hold-speed", env.scenario))
    assert outcome == "collision"
    assert trace.time_s[-1] == pytest.approx((60 - 5) / 20, abs=0.1)
    assert np.allclose(trace.ego_speed, 20.0, atol=1e-5)


@pytest.mark.parametrize("speed", [20.0, 26.0, 27.5])
def test_full_brake_stops_where_physics_says(make_env, speed):
    env = make_env("static_obstacle")
    outcome, trace = play(env, Case(ego_speed=speed, obstacle_distance=60.0, case="c"), baselines.Constant(-1.0))
    rough = 60 - speed**2 / (2 * 8)  # textbook stopping distance at the 8 m/s² brake
    exact = euler_full_brake_gap(env.scenario, speed, 60.0)
    assert abs(exact - rough) < 3.5  # resistances and Euler steps add a little
    assert trace.gap_m[-1] == pytest.approx(exact, abs=0.05)
    expected = "safe" if 5.0 <= exact <= 15.0 else "early_stop"
    assert outcome == expected
    if expected == "safe":  # a safe stop waits for the time limit
        assert trace.time_s[-1] == pytest.approx(env.scenario.episode.time_limit_s)


def test_full_throttle_hits_sooner_than_hold_speed(make_env):
    env = make_env("static_obstacle")
    case = Case(ego_speed=15.0, obstacle_distance=60.0, case="c")
    _, hold = play(env, case, baselines.make_builtin("hold-speed", env.scenario))
    outcome, throttle = play(env, case, baselines.Constant(1.0))
    assert outcome == "collision"
    assert throttle.time_s[-1] < hold.time_s[-1]
    assert all(b > a for a, b in zip(throttle.ego_speed, throttle.ego_speed[1:]))


def test_ttc_aeb_stops_before_the_obstacle_on_avoidable_cases(make_env):
    env = make_env("static_obstacle")
    aeb = baselines.make_builtin("ttc-aeb", env.scenario)
    safety = env.scenario.episode.safety_distance_m
    cases = sample_cases(env.scenario, 25, seed=3) + [Case(ego_speed=27.77, obstacle_distance=60.0, case="fast")]
    for case in cases:
        brake_outcome, _ = play(env, case, baselines.Constant(-1.0))
        if brake_outcome == "collision":
            continue
        outcome, trace = play(env, case, aeb)
        assert outcome == "safe", (case, outcome)
        assert trace.ego_speed[-1] == 0.0
        assert safety <= trace.gap_m[-1] <= env.scenario.episode.early_stop_gap_m
        assert min(trace.gap_m) >= safety


def test_ttc_aeb_stages_escalate_with_falling_ttc():
    aeb = baselines.TtcAeb(STATIC)
    aeb.reset(Case(ego_speed=10.0, obstacle_distance=60.0), {})
    safety = STATIC.episode.safety_distance_m
    actions = []
    for ttc in (4.0, 2.0, 1.2, 0.5):  # cruise, warning, partial, full at 10 m/s
        info = {"ego_speed": 10.0, "gap_m": safety + ttc * 10.0}
        actions.append(aeb.act(None, info, None))
        assert aeb.stage == {4.0: 0, 2.0: 1, 1.2: 2, 0.5: 3}[ttc]
    assert actions[1] == 0.0 and actions[3] == -1.0
    assert actions[0] > 0.0 > actions[2] > -1.0  # cruise against the resistances; partial braking
    assert action_for_acceleration(STATIC.vehicle, -4.0, 10.0) >= actions[2]


def test_intersection_constant_policies_and_time_to_clear(make_env):
    env = make_env("intersection")
    # The ego reaches the box long before a slow foe: holding speed clears it; braking hard stops far away.
    case = Case(ego_speed=15.0, foe_speed=9.0, ego_distance=30.0, foe_distance=45.0, case="c")
    outcome, trace = play(env, case, baselines.make_builtin("hold-speed", env.scenario))
    assert outcome == "safe"
    cleared = [t for t, far in zip(trace.time_s, trace.ego_rear_to_clear_m) if far <= 0]
    assert cleared
    # The rear leaves the safety box after driving front-to-box gap + box depth + car length.
    assert trace.ego_rear_to_clear_m[0] > trace.gap_m[0] + env.scenario.vehicle.length_m
    assert cleared[0] == pytest.approx(math.ceil(trace.ego_rear_to_clear_m[0] / 15.0 / 0.1 - 1e-9) * 0.1, abs=1e-6)
    # Full braking from 10 m/s stops about 6 m on, far before the box: an early stop.
    outcome, trace = play(
        env, Case(ego_speed=10.0, foe_speed=9.0, ego_distance=45.0, foe_distance=45.0, case="d"), baselines.Constant(-1.0)
    )
    assert outcome == "early_stop"
    assert trace.gap_m[-1] > env.scenario.episode.early_stop_gap_m
