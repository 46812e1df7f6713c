"""The Gymnasium environments on the real libsumo simulation."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import sumolib
from conftest import ROOT
from gymnasium.utils.env_checker import check_env

import abts
from abts.world.case import CaseError
from abts.world.scenario import load_scenario
from abts.world.vehicle import hold_speed_action, resistance_mps2
from abts.xp import scalar

STATIC = {"ego_speed": 20.0, "obstacle_distance": 60.0}


def run(env, policy, case=None, seed=None):
    """Roll out one episode; ``policy(info) -> action``.  Returns (infos, rewards, observations)."""
    obs, info = env.reset(seed=seed, options={"case": case} if case else None)
    infos, rewards, observations = [info], [], [obs]
    while True:
        obs, reward, terminated, truncated, info = env.step(np.array([policy(info)], np.float32))
        infos.append(info)
        rewards.append(reward)
        observations.append(obs)
        if terminated or truncated:
            return infos, rewards, observations


def hold(env):
    return lambda info: hold_speed_action(env.scenario.vehicle, info["ego_speed"], scalar)


@pytest.mark.parametrize("env_id", list(abts.ENV_IDS))
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize(
    "name,case",
    [
        ("static_obstacle", {"ego_speed": 23.4, "obstacle_distance": 47.0}),
        ("stop_sign", {"ego_speed": 11.0, "obstacle_distance": 33.3}),
        ("intersection", {"ego_speed": 17.0, "foe_speed": 22.0, "ego_distance": 41.0, "foe_distance": 30.5}),
    ],
)
def test_first_observation_shows_requested_speed_and_distance(make_env, name, case):
    env = make_env(name)
    obs, info = env.reset(options={"case": case})
    assert info["ego_speed"] == pytest.approx(case["ego_speed"], abs=1e-9)
    history = obs.reshape(10, 4)
    assert (history == history[-1]).all()  # filled with the first reading, not zeros
    if env.scenario.is_static:
        assert info["gap_m"] == pytest.approx(case["obstacle_distance"], abs=1e-4)
        np.testing.assert_allclose(history[-1], [case["obstacle_distance"], 0.0, -case["ego_speed"], 0.0], atol=1e-4)
    else:
        net = sumolib.net.readNet(str(env.core.network.path))
        # ego front at its stop line (the end of its approach lane) minus ego_distance; the foe's likewise
        ego_front_y = net.getLane("ego_in_0").getShape()[-1][1] - case["ego_distance"]
        foe_front_x = net.getLane("foe_in_0").getShape()[-1][0] - case["foe_distance"]
        np.testing.assert_allclose(
            history[-1], [0.0 - ego_front_y, 0.0 - foe_front_x, -case["ego_speed"], -case["foe_speed"]], atol=1e-4
        )
        # the gap runs to the ego's stretch of the conflict zone, which starts 4.3 m before its stop line here
        site = env.core.network.sites[0]
        assert env.scenario.episode.zone == "conflict"
        assert info["gap_m"] == pytest.approx(case["ego_distance"] + site.ego.zone_m[0] - site.ego.stop_m, abs=1e-4)
        assert site.ego.stop_m - site.ego.zone_m[0] == pytest.approx(env.scenario.episode.safety_distance_m - 0.7, abs=0.05)


def test_holding_speed_into_the_obstacle_collides_on_time(make_env):
    env = make_env("static_obstacle")
    infos, rewards, _ = run(env, hold(env), STATIC)
    final = infos[-1]
    assert final["outcome"] == "collision"
    # the gap falls below 5 m after (60 − 5) / 20 = 2.75 s, i.e. at the 28th step
    assert final["time_s"] == pytest.approx(math.floor(55.0 / 20.0 / 0.1 + 1) * 0.1)
    w = env.scenario.reward
    d, a = final["distance_m"], hold_speed_action(env.scenario.vehicle, 20.0, scalar)
    assert rewards[-1] == pytest.approx(-(w.alpha * d**2 + w.beta) * a - (w.eta * 20.0**2 + w.lambda_), rel=1e-6)
    assert all(r == w.delta for r in rewards[:-1])
    assert final["reward_terms"]["collision"] == rewards[-1]


@pytest.mark.parametrize("name", ["static_obstacle", "stop_sign"])
def test_braking_hard_from_the_start_stops_in_the_safe_zone(make_env, name):
    env = make_env(name)
    case = {"ego_speed": 27.77, "obstacle_distance": 60.0}  # stops after ≈ 27.77²/16 = 48.2 m: gap ≈ 12 m
    infos, rewards, _ = run(env, lambda info: -1.0, case)
    final = infos[-1]
    assert final["outcome"] == "safe" and final["time_s"] == pytest.approx(env.scenario.episode.time_limit_s)
    assert env.scenario.episode.safety_distance_m < final["gap_m"] < env.scenario.episode.early_stop_gap_m
    # the resistances (at most their value at 27.77 m/s) and Euler's "new speed × dt" shorten v²/(2b)
    v, b = 27.77, env.scenario.vehicle.max_brake_mps2
    r = resistance_mps2(env.scenario.vehicle, v, scalar)
    assert 60.0 - v**2 / (2 * b) <= final["gap_m"] <= 60.0 - v**2 / (2 * (b + r)) + v * 0.1
    assert final["ego_speed"] == 0.0
    assert sum(rewards) == pytest.approx(env.scenario.max_steps * env.scenario.reward.delta)


def test_stopping_40_m_short_is_an_early_stop(make_env):
    env = make_env("static_obstacle")
    case = {"ego_speed": 16.0, "obstacle_distance": 56.0}  # full brake stops after 16 m: 40 m short
    infos, rewards, _ = run(env, lambda info: -1.0, case)
    final = infos[-1]
    assert final["outcome"] == "early_stop"
    assert 40.0 <= final["gap_m"] <= 41.5
    w = env.scenario.reward
    assert rewards[-1] == pytest.approx(-(w.alpha * final["distance_m"] ** 2 + w.gamma))


def test_crawling_far_from_the_obstacle_is_an_early_stop_at_the_time_limit(make_env):
    env = make_env("static_obstacle")

    # brake to a crawl above the stopped threshold, then hold it: never "stopped", never arrives
    def policy(info):
        return -1.0 if info["ego_speed"] > 2.0 else hold_speed_action(env.scenario.vehicle, info["ego_speed"], scalar)

    infos, _, _ = run(env, policy, {"ego_speed": 14.0, "obstacle_distance": 60.0})
    assert infos[-1]["outcome"] == "early_stop"
    assert infos[-1]["time_s"] == pytest.approx(env.scenario.episode.time_limit_s)


MATCHED = {"ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}


def test_intersection_matched_arrivals_collide_unless_braking(make_env):
    env = make_env("intersection")
    infos, _, _ = run(env, hold(env), MATCHED)
    assert infos[-1]["outcome"] == "collision"
    assert infos[-1]["time_s"] < 45.0 / 15.0  # the safety box is breached before the centre
    infos, _, _ = run(env, lambda info: -1.0, MATCHED)
    assert infos[-1]["outcome"] != "collision"
    assert min(i["ttc_s"] for i in infos) < 3.0


def test_crossing_fast_is_high_speed(make_env):
    env = make_env("intersection")
    case = {"ego_speed": 25.0, "foe_speed": 9.0, "ego_distance": 45.0, "foe_distance": 45.0}  # ego crosses first
    infos, rewards, _ = run(env, hold(env), case)
    final = infos[-1]
    assert final["outcome"] == "high_speed"
    w = env.scenario.reward
    assert rewards[-1] == pytest.approx(-(w.alpha * final["ego_speed"] ** 2 + w.mu))


def test_waiting_after_the_foe_has_passed_is_an_early_stop(make_env):
    env = make_env("intersection")
    case = {"ego_speed": 12.0, "foe_speed": 20.0, "ego_distance": 40.0, "foe_distance": 45.0}
    infos, _, _ = run(env, lambda info: -1.0, case)  # stops ≈ 31 m before the box and never goes
    assert infos[-1]["outcome"] == "early_stop"


def test_same_seed_same_episode(make_env):
    env = make_env("intersection")
    actions = iter(np.random.default_rng(5).uniform(-1, 1, 1000))
    first = run(env, lambda info: next(actions), seed=42)
    actions = iter(np.random.default_rng(5).uniform(-1, 1, 1000))
    second = run(env, lambda info: next(actions), seed=42)
    assert first[0][0]["case"] == second[0][0]["case"]
    np.testing.assert_array_equal(np.array(first[2]), np.array(second[2]))
    assert first[1] == second[1]


def test_positions_and_speeds_match_the_models_integration(make_env):
    env = make_env("static_obstacle")
    actions = np.random.default_rng(1).uniform(-1, 1, 200)
    env.reset(options={"case": {"ego_speed": 18.0, "obstacle_distance": 58.0}})
    gap, speed = 58.0, 18.0
    for a in actions.astype(np.float32):
        accel = env.core.model.acceleration_mps2(float(a), speed)
        env.core.model.applied_mps2 = 0.0  # undo the probe's effect on the (disabled) lag state
        _, _, terminated, truncated, info = env.step(np.array([a], np.float32))
        speed = speed + accel * 0.1
        gap -= speed * 0.1
        assert info["acceleration_mps2"] == pytest.approx(accel, abs=1e-12)
        assert info["ego_speed"] == pytest.approx(speed, abs=1e-6)
        assert info["gap_m"] == pytest.approx(gap, abs=1e-4)
        if terminated or truncated:
            break


def test_a_thousand_episodes_leave_no_stray_vehicles(make_env):
    env = make_env("intersection")
    env.reset(seed=0)
    start_time = env.core.stepper.simulation_time_s()
    steps = 0
    for _episode in range(1000):
        env.reset()
        for _ in range(3):
            env.step(np.array([0.5], np.float32))
            steps += 1
        assert env.core.stepper.vehicle_count() == 2
    assert env.core.stepper.simulation_time_s() - start_time == pytest.approx((steps + 1000) * 0.1, abs=1e-6)


def test_reset_rejects_bad_cases(make_env):
    env = make_env("intersection")
    with pytest.raises(CaseError, match="unknown key 'obstacle_distance'"):
        env.reset(options={"case": {**MATCHED, "obstacle_distance": 10.0}})
    with pytest.raises(CaseError, match="foe_speed=-2.0 m/s is outside"):
        env.reset(options={"case": {**MATCHED, "foe_speed": -2.0}})
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"cases": []})


def test_environments_take_net_and_scenario_paths(tmp_path):
    from conftest import NETS, SCENARIOS

    env = gym.make("abts/StopSign-v0", net=str(NETS / "stop_sign.net.xml"), scenario=str(SCENARIOS / "stop_sign.toml"))
    try:
        assert env.unwrapped.scenario.kind == "stop_sign"
    finally:
        env.close()
    from abts.world.network import NetworkError

    with pytest.raises(NetworkError, match="built for kind 'stop_sign'"):
        gym.make("abts/Intersection-v0", net=str(NETS / "stop_sign.net.xml"), scenario=str(SCENARIOS / "intersection.toml"))


def test_a_second_environment_takes_the_simulation_over(make_env):
    from abts.world.stepper import SimulationTakenOver

    first = make_env("static_obstacle")
    first.reset(options={"case": STATIC})
    second = make_env("intersection")
    second.reset(options={"case": MATCHED})
    with pytest.raises(SimulationTakenOver, match="one simulation per process"):
        first.step(np.zeros(1, np.float32))
    second.close()
    first.reset(options={"case": STATIC})  # a closed-over environment can start again
    assert first.step(np.zeros(1, np.float32))[4]["outcome"] == "safe"


def test_comfort_terms_are_off_in_the_paper_reward_and_computed_when_set(make_env):
    paper = make_env("static_obstacle")
    _, info = paper.reset(options={"case": STATIC})
    _, reward, _, _, info = paper.step(np.array([-0.5], np.float32))
    assert info["reward_terms"]["brake_effort"] == 0.0 and info["reward_terms"]["jerk"] == 0.0 and reward == 0.5
    paper.close()
    tuned = make_env("static_obstacle", reward={"brake_effort": 0.2, "jerk": 2.0})
    tuned.reset(options={"case": STATIC})
    _, reward, _, _, info = tuned.step(np.array([-0.5], np.float32))
    assert info["reward_terms"]["brake_effort"] == pytest.approx(-0.2 * 0.25)
    assert info["reward_terms"]["jerk"] == pytest.approx(-2.0 * 0.25)  # from 0 (reset) to −0.5
    assert reward == pytest.approx(0.5 - 0.05 - 0.5)
    _, _, _, _, info = tuned.step(np.array([0.3], np.float32))
    assert info["reward_terms"]["brake_effort"] == 0.0 and info["reward_terms"]["jerk"] == pytest.approx(-2.0 * 0.64)
    assert info["reward_terms"]["hard_brake"] == 0.0
    tuned.close()


def test_hard_brake_costs_only_braking_beyond_the_comfortable_deceleration(make_env):
    env = make_env("static_obstacle", reward={"hard_brake": 3.0})
    comfort = env.scenario.reward.comfort_decel_mps2 / env.scenario.vehicle.max_brake_mps2  # 3.4 / 8 of full brake
    env.reset(options={"case": STATIC})
    for brake, expected in ((comfort - 0.1, 0.0), (0.9, -3.0 * (0.9 - comfort) ** 2), (1.0, -3.0 * (1.0 - comfort) ** 2)):
        info = env.step(np.array([-brake], np.float32))[4]
        assert info["reward_terms"]["hard_brake"] == pytest.approx(expected, rel=1e-5, abs=1e-9)
    env.close()


def test_hard_brake_spares_the_braking_the_situation_needs_when_asked(make_env):
    env = make_env("static_obstacle", reward={"hard_brake": 2.0, "hard_brake_need_share": 1.0})
    e, v = env.scenario.episode, env.scenario.vehicle
    env.reset(options={"case": {"ego_speed": 27.0, "obstacle_distance": 60.0}})  # needs about 7 m/s²: an emergency
    for _ in range(5):
        info = env.step(np.array([-1.0], np.float32))[4]
        need = info["ego_speed"] ** 2 / (2 * (info["gap_m"] - e.safety_distance_m))
        assert need > env.scenario.reward.comfort_decel_mps2 + 2.5  # far above the comfortable 3.4 m/s²
        expected = -2.0 * max(1.0 - need / v.max_brake_mps2, 0.0) ** 2
        assert info["reward_terms"]["hard_brake"] == pytest.approx(expected, rel=1e-5)
        without_share = -2.0 * (1.0 - env.scenario.reward.comfort_decel_mps2 / v.max_brake_mps2) ** 2
        assert expected > without_share / 5
    env.close()


def test_comfort_speed_power_charges_braking_by_speed_and_nothing_at_rest(make_env):
    weights = {"brake_effort": 0.5, "jerk": 0.5, "hard_brake": 2.0}

    def braking_steps(reward):  # one simulation per process (libsumo): one episode after the other
        env = make_env("static_obstacle", reward=reward)
        env.reset(options={"case": {"ego_speed": 27.0, "obstacle_distance": 60.0}})
        infos = [env.step(np.array([-0.9], np.float32))[4] for _ in range(45)]
        env.close()
        return infos

    plain, charged = braking_steps(weights), braking_steps({**weights, "comfort_speed_power": 0.5})
    reference_mps = load_scenario(ROOT / "scenarios" / "static_obstacle.toml").reward.comfort_ref_speed_mps  # 20 m/s
    assert plain[-1]["ego_speed"] == 0.0  # the car came to rest
    for a, b in zip(plain, charged):
        assert b["ego_speed"] == a["ego_speed"]
        factor = (b["ego_speed"] / reference_mps) ** 0.5
        for term in ("brake_effort", "hard_brake"):
            assert b["reward_terms"][term] == pytest.approx(factor * a["reward_terms"][term], rel=1e-5, abs=1e-9)
        assert b["reward_terms"]["jerk"] == a["reward_terms"]["jerk"]  # jerk stays per step
    assert charged[-1]["reward_terms"]["brake_effort"] == 0.0 and plain[-1]["reward_terms"]["brake_effort"] < 0.0


def test_peak_decel_charges_each_rise_of_the_episode_peak_once_and_sums_to_the_peak(make_env):
    env = make_env("static_obstacle", reward={"peak_decel": 10.0})
    max_brake = env.scenario.vehicle.max_brake_mps2
    for _episode in range(2):  # the second episode's peak starts from zero again
        env.reset(options={"case": {"ego_speed": 27.0, "obstacle_distance": 60.0}})
        peak, total = 0.0, 0.0
        for brake in (0.3, 0.6, 0.6, 0.4, 0.8, 0.5, 0.8):
            info = env.step(np.array([-brake], np.float32))[4]
            decel = -info["acceleration_mps2"]
            expected = -10.0 * max(decel - peak, 0.0) / max_brake
            assert info["reward_terms"]["peak_decel"] == pytest.approx(expected, rel=1e-5, abs=1e-9)
            peak, total = max(peak, decel), total + info["reward_terms"]["peak_decel"]
        assert peak > 0.8 * max_brake  # resistances included: the car's deceleration, as the metric measures it
        assert total == pytest.approx(-10.0 * peak / max_brake, rel=1e-5)
        assert info["reward_terms"]["peak_decel"] == 0.0  # holding the same brake again: the peak did not rise


def test_progress_pays_for_speed_once_the_crossing_car_has_passed_and_nothing_in_scenario_1(make_env):
    env = make_env("intersection", reward={"progress": 0.5})
    limit = env.scenario.episode.intersection_speed_limit_mps
    for speed in (8.0, 25.0):  # below and above the junction's speed limit; the fast foe is gone within a second
        env.reset(options={"case": {"ego_speed": speed, "foe_speed": 27.0, "ego_distance": 45.0, "foe_distance": 10.0}})
        paid = []
        for _ in range(15):
            info = env.step(np.array([0.0], np.float32))[4]
            expected = 0.5 * min(info["ego_speed"], limit) / limit if info["foe_to_clear_m"] <= 0 else 0.0
            assert info["reward_terms"]["progress"] == pytest.approx(expected, rel=1e-6)
            paid.append(expected > 0)
        assert not paid[0] and paid[-1]  # nothing while the crossing car is still to pass, then every step
    env.close()
    static = make_env("static_obstacle", reward={"progress": 0.5})
    static.reset(options={"case": STATIC})
    assert static.step(np.array([0.0], np.float32))[4]["reward_terms"]["progress"] == 0.0
    static.close()


def test_reward_overrides_are_checked(make_env):
    from abts.world.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="unknown key 'comfort'"):
        make_env("static_obstacle", reward={"comfort": 1.0})
    with pytest.raises(ScenarioError, match=r"\[reward\] jerk: must be ≥ 0"):
        make_env("static_obstacle", reward={"jerk": -1.0})


def test_intersection_early_stop_is_measured_to_the_safety_box(make_env):
    env = make_env("intersection")
    case = {"ego_speed": 12.0, "foe_speed": 20.0, "ego_distance": 40.0, "foe_distance": 45.0}
    infos, rewards, _ = run(env, lambda info: -1.0, case)
    final, w = infos[-1], env.scenario.reward
    assert final["outcome"] == "early_stop" and final["distance_m"] > final["gap_m"] + 10.0  # the crossing car has gone on
    assert rewards[-1] == pytest.approx(-(w.alpha * final["gap_m"] ** 2 + w.gamma))


@pytest.mark.parametrize("name", ["static_obstacle", "intersection"])
def test_info_holds_plain_python_values(make_env, name):
    """NumPy scalars would print as ``np.float64(…)`` in CSV files and JSON."""
    env = make_env(name)
    _, info = env.reset(seed=0)
    _, reward, *_, info = env.step(0.0)
    assert type(reward) is float
    for key, value in info.items():
        if not isinstance(value, (dict, str)):
            assert type(value) in (float, bool), (key, type(value))
