"""A pedestrian stepping off the kerb: it stands until the ego's time to its walking line reaches the case's
``step_out_ttc_s``, then steps out, accelerating as Euro NCAP's target does; sampled cases include such starts."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import gymnasium as gym
import numpy as np
import pytest
from conftest import SCENARIOS, net_path

import abts  # noqa: F401  (registers the environments)
from abts.envs.cases import sample_cases
from abts.world import pedestrian
from abts.world.case import CaseError, case_from_mapping
from abts.world.scenario import load_scenario

#: A child running (8 km/h) out from behind the parked car 1.5 s before a 50 km/h ego reaches its walking line.
KERB = {
    "ego_speed": 13.89,
    "ego_distance": 41.67,
    "pedestrian_speed": 2.22,
    "pedestrian_side": "near",
    "impact_offset": 0.5,
    "occluded": True,
    "step_out_ttc_s": 1.5,
}


def _lateral(walk, x: float, y: float) -> float:
    (ox, oy), (ux, uy) = walk.origin_xy, walk.along_xy
    return (y - oy) * ux - (x - ox) * uy


def _fcd(path):
    """(time, person's (x, y), ego's front (x, y), ego's speed) per FCD step."""
    rows = []
    for step in ET.parse(path).getroot().iter("timestep"):
        person = step.find("person")
        ego = next(v for v in step.iter("vehicle") if v.get("id") == "ego.0")
        rows.append(
            (
                float(step.get("time")),
                (float(person.get("x")), float(person.get("y"))),
                (float(ego.get("x")), float(ego.get("y"))),
                float(ego.get("speed")),
            )
        )
    return rows


def test_a_kerb_start_at_1_5_s_steps_out_when_the_ego_is_1_5_s_from_the_line(tmp_path):
    env = gym.make("abts/Pedestrian-v0", net=str(net_path("pedestrian")))
    try:
        fcd = tmp_path / "kerb.fcd.xml"
        env.reset(seed=0, options={"case": KERB, "fcd": str(fcd)})
        scenario, site = env.unwrapped.scenario, env.unwrapped.core.network.sites[0]
        case = env.unwrapped.case
        outcome = "safe"
        while outcome == "safe":
            _, _, _, truncated, info = env.step([0.0])
            outcome = info["outcome"]
            if truncated:
                break
    finally:
        env.close()  # flushes the FCD file
    rows = _fcd(fcd)
    walk, line_x = site.walk, site.target_xy[0]  # the ego drives along +x on this street
    stand = pedestrian.step_out_start_lateral_m(scenario, case)
    laterals = [_lateral(walk, *p) for _, p, _, _ in rows]
    # it stands where the case puts it (behind the parked car, in the parking lane) ...
    assert laterals[0] == pytest.approx(stand, abs=0.01)  # the FCD's coordinates have two decimals
    lane_edge = -scenario.road.lane_width_m / 2
    assert pedestrian.layout(scenario).near_footpath_m < stand < lane_edge
    # ... until the ego's time to the walking line (distance over its speed) has fallen to 1.5 s
    ttl = [(line_x - ego[0]) / speed for _, _, ego, speed in rows]
    first_ttl = next(i for i, t in enumerate(ttl) if t <= KERB["step_out_ttc_s"])
    first_move = next(i for i, lat in enumerate(laterals) if lat > laterals[0] + 1e-6)
    assert first_ttl <= first_move <= first_ttl + 2  # within a step or two
    # then it accelerates to its speed over 1 m (Euro NCAP's near-side target) and enters the ego's lane on time
    started = rows[first_move - 1][0]
    entered = next(t for (t, _, _, _), lat in zip(rows, laterals) if lat + scenario.street.pedestrian_width_m / 2 > lane_edge)
    ramp_m = lane_edge - scenario.street.pedestrian_width_m / 2 - stand
    accel = KERB["pedestrian_speed"] ** 2 / (2 * pedestrian.STEP_OUT_ACCEL_M["near"])
    assert ramp_m < pedestrian.STEP_OUT_ACCEL_M["near"]
    assert entered - started == pytest.approx(np.sqrt(2 * ramp_m / accel), abs=0.1 + 0.01)
    walking = laterals[first_move + 10 :]  # past the 0.9 s ramp: at its speed
    assert len(walking) >= 3
    assert (walking[-1] - walking[0]) / (0.1 * (len(walking) - 1)) == pytest.approx(KERB["pedestrian_speed"], abs=0.05)
    assert outcome == "collision"  # the ego did nothing: the child it could not see is hit


def test_a_kerb_start_must_stand_off_the_road_and_start_after_the_episode():
    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    case = case_from_mapping(scenario, KERB)
    assert case.step_out_ttc_s == 1.5 and pedestrian.start_problem(scenario, case) is None
    with pytest.raises(CaseError, match="on the road"):  # 5 km/h in 1.5 s cannot reach mid-car from off the road
        case_from_mapping(scenario, {**KERB, "pedestrian_speed": 1.39})
    with pytest.raises(CaseError, match="step_out_ttc_s=3"):  # later than the start: it would be walking already
        case_from_mapping(scenario, {**KERB, "step_out_ttc_s": 3.5})
    with pytest.raises(CaseError, match="step_out_ttc_s='x' is not a number"):
        case_from_mapping(scenario, {**KERB, "step_out_ttc_s": "x"})
    assert case_from_mapping(scenario, {**KERB, "step_out_ttc_s": ""}).step_out_ttc_s is None


def test_sampled_cases_hold_kerb_starts_in_the_stated_share_and_none_by_default():
    scenario = load_scenario(SCENARIOS / "pedestrian.toml")
    assert scenario.cases.step_out_share == 0.0
    plain = sample_cases(scenario, 40, seed=3)
    assert all(c.step_out_ttc_s is None for c in plain)
    cases = dataclasses.replace(scenario.cases, step_out_share=0.5, step_out_ttc_s=(1.0, 2.0))
    kerb_scenario = dataclasses.replace(scenario, cases=cases)
    drawn = sample_cases(kerb_scenario, 200, seed=3)
    kerb = [c for c in drawn if c.step_out_ttc_s is not None]
    assert 0.4 < len(kerb) / len(drawn) < 0.6
    assert all(1.0 <= c.step_out_ttc_s <= 2.0 and pedestrian.start_problem(kerb_scenario, c) is None for c in kerb)
    assert any(c.occluded for c in kerb)
