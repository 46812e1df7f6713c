"""Road friction μ: the vehicle model's grip limit, in the real simulation, and how a user sets it."""

from __future__ import annotations

import csv
import json

import libsumo
import pytest
from conftest import SCENARIOS, net_path

from abts.control.baselines import make_builtin
from abts.envs.env import AbtsEnv
from abts.evaluate import cli as eval_cli
from abts.evaluate.runner import play
from abts.world.case import CaseError, case_from_mapping
from abts.world.scenario import load_scenario


def stop_distance_m(scenario_file, friction: float) -> float:
    """Metres a full stop from 20 m/s takes on a road of friction μ, played by the full-brake baseline."""
    env = AbtsEnv(net=net_path("static_obstacle"), scenario=scenario_file)
    try:
        case = case_from_mapping(env.scenario, {"ego_speed": 20.0, "obstacle_distance": 90.0, "friction": friction})
        outcome, trace = play(env, case, make_builtin("full-brake", env.scenario))
        assert outcome in ("safe", "early_stop") and trace.ego_speed[-1] < 0.5  # stopped (far short: an early stop)
        assert libsumo.lane.getFriction("road_0") == pytest.approx(friction)  # the network shows the surface
        return trace.gap_m[0] - min(trace.gap_m)
    finally:
        env.close()


def test_stop_distances_follow_the_grip(tmp_path):
    # v²/(2·μ·g) less half a step's travel (SUMO moves a car by its new speed × step): 68.0 − 1.0 m at μ 0.3.
    assert stop_distance_m(SCENARIOS / "static_obstacle.toml", 0.3) == pytest.approx(67.0, abs=1.0)
    # On a grippy road the 8 m/s² brake binds first: 20²/(2·8.2) − 1.0 m (resistances help a little).
    assert stop_distance_m(SCENARIOS / "static_obstacle.toml", 1.0) == pytest.approx(23.4, abs=1.0)
    # With a brake stronger than the tyres, the grip binds: 20.4 − 1.0 m at μ 1.0.
    strong = tmp_path / "strong_brake.toml"
    strong.write_text(
        (SCENARIOS / "static_obstacle.toml").read_text().replace("max_brake_mps2 = 8.0", "max_brake_mps2 = 12.0")
    )
    assert stop_distance_m(strong, 1.0) == pytest.approx(19.4, abs=1.0)


def test_friction_in_a_case_is_checked():
    scenario = load_scenario(SCENARIOS / "static_obstacle.toml")
    assert case_from_mapping(scenario, {"ego_speed": 20.0, "obstacle_distance": 60.0}).friction == 0.9  # the scenario's
    for bad in (0.0, -0.2, 1.6, "wet"):
        with pytest.raises(CaseError, match="friction"):
            case_from_mapping(scenario, {"ego_speed": 20.0, "obstacle_distance": 60.0, "friction": bad})


def test_a_friction_range_is_sampled_and_needs_explicit_cases_to_say(tmp_path):
    ranged = tmp_path / "wet.toml"
    text = (SCENARIOS / "static_obstacle.toml").read_text()
    ranged.write_text(text.replace("\nfriction = 0.9 ", "\nfriction = [0.3, 0.7] ", 1))
    env = AbtsEnv(net=net_path("static_obstacle"), scenario=ranged)
    try:
        frictions = {env.reset(seed=seed)[1]["friction"] for seed in range(5)}
        assert len(frictions) == 5 and all(0.3 <= mu <= 0.7 for mu in frictions)
        with pytest.raises(CaseError, match="missing key 'friction'"):
            env.reset(options={"case": {"ego_speed": 20.0, "obstacle_distance": 60.0}})
    finally:
        env.close()


def test_abts_eval_friction_replays_the_same_cases_on_ice(tmp_path, capsys):
    out = tmp_path / "ice"
    assert (
        eval_cli.main(
            [
                "--net",
                str(net_path("static_obstacle")),
                "--policy",
                "ttc-aeb",
                "--policy",
                "hold-speed",
                "--episodes",
                "5",
                "--workers",
                "1",
                "--plots",
                "0",
                "--friction",
                "0.1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert {r["friction"] for r in rows} == {"0.1"}
    assert "friction 0.1 for every case" in json.loads((out / "summary.json").read_text())["cases_source"]
    assert eval_cli.main(["--net", str(net_path("static_obstacle")), "--friction", "0", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.strip().endswith("--friction must lie in (0, 1.5], got 0")


def test_an_agent_that_observes_friction_gets_it_after_the_papers_40():
    import numpy as np

    from abts.agent.actor_critic import Actor
    from abts.control.policy import Policy, describe_scenario

    case = {"ego_speed": 20.0, "obstacle_distance": 60.0, "friction": 0.4}
    plain, seeing = (AbtsEnv(net=net_path("static_obstacle"), observe_friction=flag) for flag in (False, True))
    try:
        obs, _ = plain.reset(options={"case": case})
        plain.close()
        obs_mu, info = seeing.reset(options={"case": case})
        assert seeing.observation_space.shape == (41,) and obs_mu.shape == (41,)
        np.testing.assert_array_equal(obs_mu[:40], obs)
        assert obs_mu[40] == pytest.approx(0.4) and info["friction"] == pytest.approx(0.4)
    finally:
        seeing.close()
    policy = Policy(Actor(np.ones(41, np.float32)), describe_scenario(seeing.scenario, observes_friction=True), {})
    assert policy.observes_friction and policy.inputs(obs, 0.4).shape == (41,)
    assert policy.inputs(np.stack([obs, obs]), np.array([0.4, 0.7])).tolist()[1][40] == pytest.approx(0.7)
    assert policy.inputs(obs_mu, 0.4) is not None and policy.inputs(obs_mu, 0.4).shape == (41,)  # already there


@pytest.mark.slow
def test_train_observing_friction_and_evaluate_beside_a_plain_policy(tmp_path):
    from abts.training import train

    out = tmp_path / "run"
    assert (
        train.main(
            [
                "--net",
                str(net_path("static_obstacle")),
                "--observe-friction",
                "true",
                "--episodes",
                "4",
                "--eval-every",
                "2",
                "--eval-cases",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (
        eval_cli.main(
            [
                "--net",
                str(net_path("static_obstacle")),
                "--policy",
                str(out / "best.pt"),
                "--policy",
                "pretrained",
                "--episodes",
                "3",
                "--workers",
                "1",
                "--plots",
                "0",
                "--friction",
                "0.4",
                "--out",
                str(tmp_path / "eval"),
            ]
        )
        == 0
    )
    with pytest.raises(SystemExit) as stop:  # argparse's own one-line error, as for every flag
        train.main(["--net", str(net_path("static_obstacle")), "--observe-friction", "maybe", "--out", str(tmp_path / "bad")])
    assert stop.value.code == 2
