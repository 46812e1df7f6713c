"""The observation layouts on real libsumo episodes: the paper's 40 inside the invariant 110, the zone features'
meaning for every kind, the phantom behind the parked car, and policies fed their own layout."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import NAMES, net_path

from abts.agent.actor_critic import Actor
from abts.control.policy import Policy, describe_scenario
from abts.envs.env import AbtsEnv
from abts.envs.observation import FEATURES, RANGE_M, LayoutError, project, scale
from abts.training.config import preset

F = len(FEATURES)
COLUMN = {name: i for i, name in enumerate(FEATURES)}
OCCLUDED = {
    "ego_speed": 10.0,
    "ego_distance": 45.0,
    "pedestrian_speed": 1.39,
    "pedestrian_side": "near",
    "impact_offset": 0.5,
    "occluded": True,
}


def episode(name: str, layout: str, steps: int = 60, case=None):
    """(observations, infos) of one episode with a fixed action sequence: throttle, then brake."""
    env = AbtsEnv(net=net_path(name), observation=layout)
    try:
        obs, info = env.reset(seed=3, options={"case": case} if case else None)
        assert env.observation_space.contains(obs)
        seen, infos = [obs], [info]
        for t in range(steps):
            obs, _, terminated, truncated, info = env.step([0.3 if t < 20 else -0.5])
            assert env.observation_space.contains(obs), (t, obs.reshape(-1, F)[-1])
            seen.append(obs)
            infos.append(info)
            if terminated or truncated:
                break
        return np.array(seen), infos
    finally:
        env.close()


@pytest.mark.parametrize("name", NAMES)
def test_the_papers_observation_is_the_invariant_ones_first_four_features_bit_for_bit(name):
    paper, _ = episode(name, "paper")
    invariant, infos = episode(name, "invariant")
    assert paper.shape[1] == 40 and invariant.shape[1] == 10 * F
    np.testing.assert_array_equal(paper, project(invariant, 10, "paper"))
    last = invariant[:, -F:]
    speeds = [info["ego_speed"] for info in infos]
    np.testing.assert_allclose(last[:, COLUMN["ego_speed_mps"]], speeds, rtol=1e-6)


def test_the_intersections_zone_features_are_the_infos_distances():
    obs, infos = episode("intersection", "invariant")
    for row, info in zip(obs[:, -F:], infos):
        for column, key in (
            ("ego_to_zone_m", "gap_m"),
            ("ego_to_clear_m", "ego_to_clear_m"),
            ("foe_to_zone_m", "foe_to_box_m"),
            ("foe_to_clear_m", "foe_to_clear_m"),
            ("foe_speed_mps", "foe_speed"),
        ):
            assert row[COLUMN[column]] == pytest.approx(np.clip(info[key], -RANGE_M, RANGE_M), abs=1e-4), column
        assert row[COLUMN["seen"]] == 1.0


def test_a_stopped_cars_stretch_starts_a_safety_distance_before_it_and_has_no_end():
    obs, infos = episode("static_obstacle", "invariant")
    row, info = obs[0, -F:], infos[0]
    assert row[COLUMN["ego_to_zone_m"]] == pytest.approx(info["gap_m"] - 5.0, abs=1e-4)  # the safety distance, 5 m
    assert row[COLUMN["ego_to_clear_m"]] == RANGE_M and row[COLUMN["foe_to_clear_m"]] == RANGE_M
    assert row[COLUMN["foe_speed_mps"]] == 0.0 and row[COLUMN["foe_to_zone_m"]] == 0.0


def test_a_person_who_may_be_hidden_is_a_phantom_at_the_parked_cars_corner_until_seen():
    obs, infos = episode("pedestrian", "invariant", steps=45, case=OCCLUDED)
    rows = obs[:, -F:]
    hidden = [not info["visible"] for info in infos]
    assert hidden[0] and not hidden[-1], "the case starts hidden and the person steps out before the end"
    first_seen = hidden.index(False)
    for row, info, unseen in zip(rows, infos, hidden):
        assert info["phantom"] == unseen
        if unseen:  # the phantom, walking in at the scenario's highest speed; the paper's 4 read "nothing"
            assert row[COLUMN["seen"]] == 0.0 and row[COLUMN["rel_x_m"]] == 150.0
            assert row[COLUMN["foe_speed_mps"]] == pytest.approx(2.22)
            assert row[COLUMN["ego_to_zone_m"]] == pytest.approx(info["phantom_gap_m"], abs=1e-4)
            assert row[COLUMN["foe_to_zone_m"]] == pytest.approx(info["phantom_to_box_m"], abs=1e-4)
        else:  # the real person
            assert row[COLUMN["seen"]] == 1.0
            assert row[COLUMN["foe_speed_mps"]] == pytest.approx(info["foe_speed"], abs=1e-4)
            assert row[COLUMN["ego_to_zone_m"]] == pytest.approx(info["gap_m"], abs=1e-4)
    # The phantom stands nearer than the person walks (at the car's front, 1 m short of the walking line).
    assert infos[first_seen - 1]["phantom_gap_m"] < infos[first_seen - 1]["gap_m"]


def test_without_a_parked_car_there_is_no_phantom():
    _, infos = episode("pedestrian", "invariant", steps=5, case={**OCCLUDED, "occluded": False})
    assert not any(info["phantom"] for info in infos)
    assert all(info["phantom_gap_m"] == np.inf and info["phantom_speed"] == 0.0 for info in infos)


def _policy(layout: str, scenario) -> Policy:
    config = preset("paper")
    divisor = scale(layout, 10, config.obs_scale_position_m, config.obs_scale_velocity_mps)
    return Policy(Actor(divisor, (16, 16)), describe_scenario(scenario, layout=layout), {})


def test_a_paper_policy_plays_the_same_from_an_invariant_environment_and_an_invariant_one_refuses_the_papers():
    paper_obs, _ = episode("intersection", "paper", steps=15)
    invariant_obs, infos = episode("intersection", "invariant", steps=15)
    env = AbtsEnv(net=net_path("intersection"))
    scenario = env.scenario
    env.close()
    paper_policy, invariant_policy = _policy("paper", scenario), _policy("invariant", scenario)
    assert paper_policy.layout == "paper" and invariant_policy.layout == "invariant"
    friction = infos[0]["friction"]
    np.testing.assert_array_equal(
        paper_policy(paper_policy.inputs(paper_obs, friction)), paper_policy(paper_policy.inputs(invariant_obs, friction))
    )
    np.testing.assert_array_equal(paper_policy(paper_obs), paper_policy(invariant_obs))  # the call projects too
    assert invariant_policy(invariant_policy.inputs(invariant_obs, friction)).shape == (len(invariant_obs), 1)
    with pytest.raises(LayoutError, match="cannot give the invariant layout"):
        invariant_policy.inputs(paper_obs, friction)


def test_a_policy_file_without_a_layout_is_the_papers():
    policy = Policy(Actor(np.ones(40, np.float32), (8,)), {"name": "x", "kind": "intersection", "history_steps": 10}, {})
    assert policy.layout == "paper"
