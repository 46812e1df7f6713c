"""K copies in one simulation behave exactly as K single environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import net_path

import abts  # noqa: F401  (registers the ids)
from abts.envs.env import AbtsEnv


def run_vector(env_id: str, copies: int, seed: int, actions: np.ndarray, reward: dict | None = None, **kwargs):
    venv = gym.make_vec(env_id, num_envs=copies, reward=reward, **kwargs)
    try:
        obs, _ = venv.reset(seed=seed)
        cases = list(venv.cases)
        traces = [[obs[i]] for i in range(copies)]
        rewards = [[] for _ in range(copies)]
        outcomes = [None] * copies
        done = np.zeros(copies, bool)
        for step_actions in actions:
            obs, reward, terminated, truncated, info = venv.step(step_actions)
            for i in np.flatnonzero(~done):
                traces[i].append(obs[i])
                rewards[i].append(reward[i])
                if terminated[i] or truncated[i]:
                    done[i] = True
                    outcomes[i] = info["outcome"][i]
            if done.all():
                break
        return cases, traces, rewards, outcomes
    finally:
        venv.close()


def test_copy_i_info_is_the_single_environment_info():
    """The info is built once for both (abts.envs.env.step_info): copy i's entries are the single env's values."""
    copies = 4
    cases = [
        {"ego_speed": v, "foe_speed": 14.0, "ego_distance": 45.0, "foe_distance": 45.0, "case": f"c{i}"}
        for i, v in enumerate((8.0, 14.0, 20.0, 26.0))
    ]
    actions = np.random.default_rng(3).uniform(-1, 1, (12, copies, 1))
    venv = gym.make_vec("abts/Intersection-v0", num_envs=copies)
    try:
        vector = [venv.reset(options={"cases": cases})[1]] + [venv.step(a)[4] for a in actions]
    finally:
        venv.close()
    env = AbtsEnv(net=net_path("intersection"))
    try:
        for i, case in enumerate(cases):
            single = [env.reset(options={"case": case})[1]] + [env.step(a[i])[4] for a in actions]
            for step, (one, many) in enumerate(zip(single, vector)):
                assert set(one) - {"case"} == set(many), step
                for key, value in many.items():  # positions 10 km apart: equal to rounding
                    if key == "reward_terms":
                        expected = {term: pytest.approx(float(v[i]), abs=1e-9) for term, v in value.items()}
                        assert one[key] == expected, (step, key)
                    elif key in ("outcome", "sumo_collision"):
                        assert one[key] == value[i], (step, key)
                    else:
                        assert one[key] == pytest.approx(float(value[i]), abs=1e-9), (step, key)
                if one["outcome"] != "safe":
                    break  # the vector env resets this copy next step (a sampled case)
    finally:
        env.close()


#: Every optional term switched on (the td3 preset's comfort weights, the need share, the peak and a progress term).
ALL_TERMS = {
    "brake_effort": 0.5,
    "jerk": 0.5,
    "hard_brake": 2.0,
    "hard_brake_need_share": 1.0,
    "comfort_speed_power": 0.5,
    "peak_decel": 10.0,
    "progress": 0.5,
}


@pytest.mark.parametrize(
    "reward,layout", [(None, "paper"), (ALL_TERMS, "paper"), (None, "invariant")], ids=["paper", "all-terms", "invariant"]
)
@pytest.mark.parametrize(
    "env_id,name",
    [
        ("abts/Intersection-v0", "intersection"),
        ("abts/StaticObstacle-v0", "static_obstacle"),
        ("abts/Pedestrian-v0", "pedestrian"),
        ("abts/LeadVehicle-v0", "lead_vehicle"),
    ],
)
def test_copies_match_single_environment(env_id, name, reward, layout):
    copies, seed = 4, 10
    actions = np.random.default_rng(0).uniform(-1, 1, (130, copies, 1))
    cases, traces, rewards, outcomes = run_vector(env_id, copies, seed, actions, reward, observation=layout)
    env = AbtsEnv(net=net_path(name), reward=reward, observation=layout)
    try:
        for i in range(copies):
            obs, info = env.reset(seed=seed + i)
            assert env.case == cases[i]  # copy i samples as a single env seeded seed + i
            single_obs, single_rewards = [obs], []
            for t in range(len(rewards[i])):
                obs, reward, terminated, truncated, info = env.step(actions[t, i])
                single_obs.append(obs)
                single_rewards.append(reward)
            assert terminated or truncated
            assert info["outcome"] == outcomes[i]
            np.testing.assert_array_equal(np.array(single_obs), np.array(traces[i]))
            np.testing.assert_allclose(single_rewards, rewards[i], rtol=0, atol=1e-12)
    finally:
        env.close()


def test_next_step_autoreset_starts_a_new_episode():
    venv = gym.make_vec("abts/StaticObstacle-v0", num_envs=2)
    try:
        venv.reset(
            options={"cases": [{"ego_speed": 20.0, "obstacle_distance": 60.0}, {"ego_speed": 12.0, "obstacle_distance": 60.0}]}
        )
        for _ in range(200):
            obs, reward, terminated, truncated, info = venv.step(np.ones((2, 1)))
            if terminated[0]:
                break
        assert terminated[0] and info["outcome"][0] == "collision"
        obs, reward, terminated, truncated, info = venv.step(np.ones((2, 1)))
        assert reward[0] == 0.0 and not terminated[0] and not truncated[0]
        assert info["time_s"][0] == 0.0
        history = obs[0].reshape(10, 4)
        assert (history == history[0]).all()  # a new episode's history is filled with its first reading
        assert venv.core.stepper.vehicle_count() == 4  # two copies × (ego + obstacle), nothing leaked
    finally:
        venv.close()


def test_a_new_episode_charges_its_own_peak_deceleration_not_the_last_episodes():
    venv = gym.make_vec("abts/StaticObstacle-v0", num_envs=2, reward={"peak_decel": 10.0})
    try:
        venv.reset(
            options={"cases": [{"ego_speed": 20.0, "obstacle_distance": 30.0}, {"ego_speed": 12.0, "obstacle_distance": 60.0}]}
        )
        for _ in range(3):  # a hard brake sets copy 0's peak near the full 8 m/s², then throttle into the car
            venv.step(np.array([[-1.0], [0.0]]))
        for _ in range(200):
            terminated = venv.step(np.array([[1.0], [0.0]]))[2]
            if terminated[0]:
                break
        assert terminated[0]
        venv.step(np.zeros((2, 1)))  # copy 0's reset step
        info = venv.step(np.array([[-0.3], [0.0]]))[4]
        decel = -info["acceleration_mps2"][0]
        assert 2.0 < decel < 4.0  # a light brake, far below the last episode's peak
        assert info["reward_terms"]["peak_decel"][0] == pytest.approx(-10.0 * decel / 8.0, rel=1e-6)
    finally:
        venv.close()


def test_fast_case_share_samples_the_same_cases_in_copies_and_single_environments():
    share, seed = 0.5, 3
    venv = gym.make_vec("abts/StaticObstacle-v0", num_envs=3, fast_case_share=share)
    try:
        venv.reset(seed=seed)
        cases = list(venv.cases)
    finally:
        venv.close()
    env = AbtsEnv(net=net_path("static_obstacle"), fast_case_share=share)
    try:
        for i, case in enumerate(cases):
            env.reset(seed=seed + i)
            assert env.case == case
        lo, hi = env.scenario.cases.ego_speed
        env.fast_case_share = 1.0
        assert all(env.reset(seed=s)[1]["case"]["ego_speed"] >= hi - 0.25 * (hi - lo) for s in range(20))
    finally:
        env.close()
    with pytest.raises(ValueError, match="fast_case_share must lie in"):
        AbtsEnv(net=net_path("static_obstacle"), fast_case_share=2.0)
