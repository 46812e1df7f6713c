"""The lead vehicle: a car ahead in the ego's lane that drives at its own speed and brakes at the case's deceleration."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import net_path
from gymnasium.utils.env_checker import check_env

import abts  # noqa: F401  (registers the ids)
from abts.control.baselines import make_builtin
from abts.control.geometry import box_view
from abts.control.shield import Shield
from abts.envs.cases import sample_cases
from abts.envs.env import AbtsEnv
from abts.envs.protocols import protocol_cases
from abts.world import lead
from abts.world.case import CaseError, case_from_mapping, case_ttc_s
from abts.world.scenario import ScenarioError, load_scenario, scenario_from_dict

#: Euro NCAP CCRb's hard point: both at 50 km/h, 12 m apart, the car ahead braking at 6 m/s² after a second.
CCRB = {"ego_speed": 13.89, "lead_speed": 13.89, "lead_gap": 12.0, "lead_decel": 6.0, "lead_brake_at_s": 1.0}


def drive(env, case, policy, shield=None):
    """One episode of ``policy`` (a built-in's name); (outcome, smallest gap, the infos)."""
    controller = make_builtin(policy, env.scenario)
    obs, info = env.reset(options={"case": case})
    controller.reset(env.case, info)
    infos = [info]
    while True:
        action = controller.act(obs, info, box_view(info))
        if shield is not None:
            action = shield.filter(action, info)[0]
        obs, _, terminated, truncated, info = env.step([action])
        infos.append(info)
        if terminated or truncated:
            return info["outcome"], min(i["gap_m"] for i in infos), infos


def test_gymnasium_env_checker():
    env = gym.make("abts/LeadVehicle-v0")
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_the_car_ahead_drives_its_speed_then_brakes_at_its_deceleration_to_a_stop(make_env):
    env = make_env("lead_vehicle")
    _, _, infos = drive(env, CCRB, "full-brake")  # the ego falls back: an early stop once it is far behind
    env.reset(options={"case": CCRB})
    speeds = [env.step([-1.0])[4]["foe_speed"] for _ in range(60)]
    step = env.scenario.episode.step_s
    expected = [lead.speed_after_mps(13.89, 6.0, 1.0, n, step) for n in range(1, 61)]
    np.testing.assert_allclose(speeds, expected, atol=1e-9)
    assert speeds[9] == pytest.approx(13.89) and speeds[-1] == 0.0
    assert infos[-1]["outcome"] == "early_stop"


def test_a_car_ahead_braking_at_6_is_hit_by_hold_speed_and_not_by_ttc_aeb_or_idm(make_env):
    env = make_env("lead_vehicle")
    outcome, gap, _ = drive(env, CCRB, "hold-speed")
    assert outcome == "collision" and gap < env.scenario.episode.safety_distance_m
    for policy in ("ttc-aeb", "idm"):
        outcome, gap, infos = drive(env, CCRB, policy)
        assert outcome == "safe", policy
        assert infos[-1]["foe_speed"] == 0.0 and infos[-1]["ego_speed"] < 0.5  # both stopped, the ego behind
        assert gap >= env.scenario.episode.safety_distance_m


def test_idm_follows_a_slower_car_ahead_at_its_speed(make_env):
    env = make_env("lead_vehicle")
    case = {"ego_speed": 22.22, "lead_speed": 5.56, "lead_gap": 66.67, "lead_decel": 0.0, "lead_brake_at_s": 0.0}
    outcome, _, infos = drive(env, case, "idm")
    assert outcome == "safe"
    assert infos[-1]["ego_speed"] == pytest.approx(5.56, abs=0.5)
    assert 10.0 < infos[-1]["gap_m"] < 30.0


def test_falling_far_back_behind_a_moving_car_is_an_early_stop(make_env):
    env = make_env("lead_vehicle")
    case = {"ego_speed": 13.89, "lead_speed": 13.89, "lead_gap": 40.0, "lead_decel": 2.0, "lead_brake_at_s": 1.0}
    outcome, _, infos = drive(env, case, "full-brake")
    e = env.scenario.episode
    last = infos[-1]
    assert outcome == "early_stop" and last["foe_speed"] > 0.0 and last["ego_speed"] < last["foe_speed"]
    assert last["gap_m"] > e.early_stop_gap_m + e.fall_back_headway_s * last["foe_speed"]
    assert all(i["gap_m"] <= e.early_stop_gap_m + e.fall_back_headway_s * i["foe_speed"] for i in infos[:-1])


def test_the_safety_filter_keeps_hold_speed_clear_of_a_braking_car_ahead(make_env):
    env = make_env("lead_vehicle")
    shield = Shield(env.scenario)
    outcome, gap, _ = drive(env, CCRB, "hold-speed", shield)
    assert outcome == "safe" and gap >= env.scenario.episode.safety_distance_m


def _observed(layout: str, actions) -> tuple[list, list]:
    """The observations and infos of CCRB under ``actions`` (one environment at a time: libsumo runs one simulation)."""
    env = AbtsEnv(net=net_path("lead_vehicle"), observation=layout)
    try:
        obs, info = env.reset(options={"case": CCRB})
        observed, infos = [obs], [info]
        for action in actions:
            obs, _, terminated, truncated, info = env.step([action])
            observed.append(obs)
            infos.append(info)
            if terminated or truncated:
                break
        return observed, infos
    finally:
        env.close()


def test_the_paper_observation_is_the_first_four_invariant_features_per_step():
    actions = np.random.default_rng(1).uniform(-1, 0.3, 60)
    paper, _ = _observed("paper", actions)
    invariant, infos = _observed("invariant", actions)
    scenario = load_scenario("lead_vehicle")
    safety, steps = scenario.episode.safety_distance_m, scenario.episode.history_steps
    assert len(paper) == len(invariant) > 10
    for obs_p, obs_i, info in zip(paper, invariant, infos):
        rich = obs_i.reshape(steps, 11)
        np.testing.assert_array_equal(obs_p.reshape(steps, 4), rich[:, :4])
        newest = rich[-1]
        assert newest[4] == pytest.approx(info["ego_speed"], abs=1e-4)
        assert newest[5] == pytest.approx(min(info["gap_m"] - safety, 150.0), abs=1e-4)
        assert newest[7] == pytest.approx(info["foe_speed"], abs=1e-4)  # the car ahead's real speed
        assert tuple(newest[[6, 8, 9, 10]]) == (150.0, 0.0, 150.0, 1.0)
        assert newest[0] == pytest.approx(info["gap_m"], abs=1e-3)  # its rear bumper, straight ahead
        assert newest[2] == pytest.approx(info["foe_speed"] - info["ego_speed"], abs=1e-4)


def test_sampled_cases_keep_the_constant_speed_time_to_collision_in_the_window():
    scenario = load_scenario("lead_vehicle")
    cases = sample_cases(scenario, 200, seed=5)
    lo, hi = scenario.cases.ttc_s
    assert all(lo <= case_ttc_s(scenario, c)[0] <= hi for c in cases)
    assert min(c.lead_speed for c in cases) < 3.0 and max(c.lead_speed for c in cases) > 20.0
    assert min(c.lead_decel for c in cases) < 1.0 and max(c.lead_decel for c in cases) > 7.0


def test_time_to_breach_matches_a_fine_simulation():
    for ego, gap, speed, decel, at in [(20, 40, 10, 0, 0), (14, 12, 14, 6, 1), (25, 50, 20, 3, 2), (10, 30, 12, 8, 0.5)]:
        t = np.arange(0, 30, 1e-4)
        gaps = gap + np.array([lead.travel_m(speed, decel, at, x) for x in t[::100]]) - ego * t[::100]
        crossing = t[::100][np.argmax(gaps < 5.0)] if (gaps < 5.0).any() else np.inf
        assert lead.time_to_breach_s(ego, gap, speed, decel, at, 5.0) == pytest.approx(crossing, abs=0.011)


def test_bad_cases_and_files_say_what_is_wrong():
    scenario = load_scenario("lead_vehicle")
    with pytest.raises(CaseError, match="lead_gap=3.0 m is outside"):
        case_from_mapping(scenario, {**CCRB, "lead_gap": 3.0})
    with pytest.raises(CaseError, match="lead_decel=-1.0"):
        case_from_mapping(scenario, {**CCRB, "lead_decel": -1.0})
    with pytest.raises(CaseError, match="missing key 'lead_brake_at_s'"):
        case_from_mapping(scenario, {k: v for k, v in CCRB.items() if k != "lead_brake_at_s"})
    import tomllib

    data = tomllib.loads(scenario.path.read_text())
    del data["episode"]["fall_back_headway_s"]
    with pytest.raises(ScenarioError, match="fall_back_headway_s: required for kind 'lead_vehicle'"):
        scenario_from_dict(data)
    data["episode"]["fall_back_headway_s"], data["road"]["exit_length_m"] = 3.0, 100.0
    with pytest.raises(ScenarioError, match="exit_length_m: 100.0 m is too short"):
        scenario_from_dict(data)


def test_the_rear_protocols_grids():
    scenario = load_scenario("lead_vehicle")
    ccrm, ccrb = protocol_cases(scenario, "euro-ncap-ccrm"), protocol_cases(scenario, "euro-ncap-ccrb")
    assert [round(c.ego_speed * 3.6) for c in ccrm] == list(range(30, 81, 5))
    assert all(round(c.lead_speed * 3.6) == 20 and c.lead_decel == 0.0 for c in ccrm)
    assert all(case_ttc_s(scenario, c)[0] == pytest.approx(4.0 - 5.0 / (c.ego_speed - c.lead_speed), abs=1e-3) for c in ccrm)
    assert sorted((c.lead_decel, c.lead_gap) for c in ccrb) == [(2.0, 12.0), (2.0, 40.0), (6.0, 12.0), (6.0, 40.0)]


@pytest.mark.slow
def test_a_short_training_run_plays_the_lead_vehicle_end_to_end(tmp_path):
    """abts-train on the lead vehicle writes its run folder and greedy evaluations.  Whether it learns to keep clear of
    a braking car ahead takes far more than a test's episodes: the figures of a longer run are in the notes, not
    asserted here."""
    import csv

    from abts.training.train import main

    out = tmp_path / "run"
    args = ["--net", str(net_path("lead_vehicle")), "--episodes", "12", "--eval-every", "6", "--eval-cases", "5"]
    assert main([*args, "--out", str(out)]) == 0
    with (out / "eval.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["episode"]) for r in rows] == [6, 12]
    assert all(0.0 <= float(r["collision_rate"]) <= 1.0 for r in rows)
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()
