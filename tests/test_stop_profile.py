"""tools/stop_profile.py: the stop a preset's reward pays best, computed with abts.envs.rules' own terms."""

from __future__ import annotations

import pytest
import torch
from conftest import ROOT

from abts.training.config import preset
from abts.world.scenario import load_scenario, with_reward
from tools import stop_profile

SPEED_MPS, DISTANCE_M, STEPS = 27.5, 60.0, 80


def world(**overrides):
    config = preset("td3", **overrides)
    return with_reward(load_scenario(ROOT / "scenarios" / "static_obstacle.toml"), config.reward_overrides()), config.gamma


def profiles(scenario):
    """Two stops in the same room: constant deceleration, and a ramp from 8 down to 2.5 m/s² with a long tail."""
    room = DISTANCE_M - scenario.episode.safety_distance_m
    t = torch.arange(STEPS) * scenario.episode.step_s
    constant = torch.full((STEPS,), SPEED_MPS**2 / (2 * room))
    front = torch.where(t < 6.5, 8.0 + (2.5 - 8.0) * t / 6.5, torch.tensor(2.5))
    return torch.stack([constant, front]) / scenario.vehicle.max_brake_mps2


def test_charged_per_step_the_comfort_terms_pay_more_for_a_front_loaded_stop_than_for_a_constant_one():
    scenario, gamma = world()
    comfort, gap, speed = stop_profile.comfort_return(scenario, profiles(scenario), SPEED_MPS, DISTANCE_M, gamma)
    assert (speed == 0).all() and (gap >= scenario.episode.safety_distance_m - 0.1).all()  # both stop in the room
    assert comfort[1] > comfort[0] + 1.5  # the ramp peaks at 8 m/s², the constant stop at 6.9, yet the ramp is cheaper


def test_charged_by_speed_to_the_power_075_the_constant_stop_is_cheaper():
    scenario, gamma = world(reward_comfort_speed_power=0.75)
    comfort, _, _ = stop_profile.comfort_return(scenario, profiles(scenario), SPEED_MPS, DISTANCE_M, gamma)
    assert comfort[0] > comfort[1]


def test_charged_for_its_peak_the_constant_stop_is_cheaper():
    scenario, gamma = world(reward_peak_decel=20.0)
    comfort, _, _ = stop_profile.comfort_return(scenario, profiles(scenario), SPEED_MPS, DISTANCE_M, gamma)
    plain, _, _ = stop_profile.comfort_return(world()[0], profiles(scenario), SPEED_MPS, DISTANCE_M, gamma)
    peaks = profiles(scenario).max(dim=1).values  # brake shares: 6.9 / 8 and 8 / 8
    assert torch.allclose(plain - comfort, 20.0 * peaks, rtol=1e-4)  # the peak, charged once
    assert comfort[0] > comfort[1]


def test_optimise_improves_on_its_starts_and_stops_outside_the_safety_distance():
    scenario, gamma = world()
    start = torch.stack(list(stop_profile.starts(scenario, SPEED_MPS, DISTANCE_M, 60).values()))
    before = stop_profile.objective(scenario, start, SPEED_MPS, DISTANCE_M, gamma)
    brake, names = stop_profile.optimise(scenario, SPEED_MPS, DISTANCE_M, gamma, steps=60, iterations=40)
    assert (stop_profile.objective(scenario, brake, SPEED_MPS, DISTANCE_M, gamma) < before).all()
    rows = stop_profile.report(scenario, brake, names, SPEED_MPS, DISTANCE_M, gamma)
    assert [r["start"] for r in rows] == ["constant", "front", "back"]
    assert rows[0]["final_gap_m"] > scenario.episode.safety_distance_m - 0.3 and rows[0]["final_speed_mps"] < 0.3


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--scenario", str(ROOT / "scenarios" / "intersection.toml")], "intersection.toml"),
        (["--distance", "4"], "--distance 4"),
        (["--preset", "fast"], "--preset 'fast'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, names, capsys):
    assert stop_profile.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and names in err
