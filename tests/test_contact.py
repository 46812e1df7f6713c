"""Where a collision is judged: within the safety distance (the paper's rule) or where the bodies touch (Euro NCAP's
impact), on real libsumo episodes of every kind that brake to a stop between the two."""

from __future__ import annotations

import gymnasium as gym
import pytest
from conftest import net_path

import abts  # noqa: F401  (registers the environments)
from abts.envs.env import load_world
from abts.world.scenario import ScenarioError, load_scenario, with_collision_at

JUDGES = ("safety_distance", "contact")


def _full_brake(env_id: str, case: dict, judge: str, below_gap_m: float = float("inf")) -> dict:
    """The episode's last info: coasting until ``info["gap_m"]`` falls below ``below_gap_m``, then full brake."""
    env = gym.make(env_id, collision_at=judge)
    _, info = env.reset(seed=0, options={"case": case})
    braking = False
    for _ in range(400):
        braking = braking or info["gap_m"] < below_gap_m
        _, _, terminated, truncated, info = env.step([-1.0 if braking else 0.0])
        if terminated or truncated:
            break
    env.close()
    return info


def test_a_stop_2_m_short_of_a_stopped_car_breaks_the_safety_distance_but_touches_nothing():
    case = {"ego_speed": 10.0, "obstacle_distance": 8.0}
    strict, contact = (_full_brake("abts/StaticObstacle-v0", case, judge) for judge in JUDGES)
    assert strict["outcome"] == "collision" and strict["gap_m"] > 0  # judged while still 5 m off, and moving
    assert contact["outcome"] != "collision" and 0 < contact["gap_m"] < 5 and contact["ego_speed"] == 0


def test_a_stop_2_m_short_of_a_stopped_car_ahead_breaks_the_safety_distance_but_touches_nothing():
    case = {"ego_speed": 10.0, "lead_speed": 0.0, "lead_gap": 8.0, "lead_decel": 0.0, "lead_brake_at_s": 0.0}
    strict, contact = (_full_brake("abts/LeadVehicle-v0", case, judge) for judge in JUDGES)
    assert strict["outcome"] == "collision" and strict["gap_m"] > 0
    assert contact["outcome"] != "collision" and 0 < contact["gap_m"] < 5 and contact["ego_speed"] == 0


def test_a_stop_inside_the_conflict_zone_short_of_the_crossing_car_touches_nothing():
    _, network = load_world(net_path("intersection"), collision_at="contact")
    (site,) = network.sites
    # the ego stops about 96.6 m along its path: inside its stretch of the zone (from 94.1), short of contact (99.1)
    assert site.ego.zone_m[0] < 96.6 < site.ego.contact_m[0]
    case = {"ego_speed": 8.0, "foe_speed": 10.0, "ego_distance": site.ego.stop_m - 92.0, "foe_distance": 20.0}
    strict, contact = (_full_brake("abts/Intersection-v0", case, judge) for judge in JUDGES)
    assert strict["outcome"] == "collision"
    assert contact["outcome"] != "collision" and contact["ego_speed"] == 0


def test_the_contact_stretch_is_the_body_against_the_corridor_without_the_safety_distance():
    scenario, network = load_world(net_path("intersection"), collision_at="contact")
    (site,) = network.sites
    margin, car = scenario.episode.safety_distance_m, scenario.vehicle
    for path in (site.ego, site.foe):  # a car against a car's corridor, at a right angle
        assert path.contact_m[1] - path.contact_m[0] == pytest.approx(car.length_m + car.width_m, abs=0.05)
        assert path.contact_m[0] == pytest.approx(path.zone_m[0] + margin, abs=0.05)
        assert path.contact_m[1] == pytest.approx(path.zone_m[1] - margin, abs=0.05)
    bike = network.target_site(site, "bicycle")  # the car's body against a bicycle's narrower corridor
    assert bike.ego.contact_m[1] - bike.ego.contact_m[0] == pytest.approx(car.length_m + 0.65, abs=0.05)


def test_a_stop_short_of_a_crossing_person_breaks_the_safety_box_but_touches_nothing():
    case = {
        "ego_speed": 4.0,
        "ego_distance": 20.0,
        "pedestrian_speed": 1.5,
        "pedestrian_side": "near",
        "impact_offset": 0.5,
        "occluded": False,
    }
    # the gap is to the person's box, the safety distance (1 m) before the body: braking 0.6 m before it stops the
    # ego inside the box, clear of the person's body, as the person walks across its front
    strict, contact = (_full_brake("abts/Pedestrian-v0", case, judge, below_gap_m=0.6) for judge in JUDGES)
    assert strict["outcome"] == "collision"
    assert contact["outcome"] != "collision" and contact["ego_speed"] == 0
    assert -load_scenario("pedestrian").episode.safety_distance_m < contact["gap_m"] < 0


def _play(env_id: str, case: dict, judge: str, source: str) -> dict:
    """The last info of the episode ``source`` (a built-in, maybe behind the filter) drives."""
    from abts.evaluate.runner import make_policy

    env = gym.make(env_id, collision_at=judge)
    policy = make_policy(source, env.unwrapped.scenario)
    obs, info = env.reset(seed=0, options={"case": case})
    policy.reset(case, info)
    for _ in range(400):
        obs, _, terminated, truncated, info = env.step([policy.act(obs, info, None)])
        if terminated or truncated:
            break
    env.close()
    return info


@pytest.mark.parametrize(
    "env_id, case",
    [
        ("abts/StaticObstacle-v0", {"ego_speed": 10.0, "obstacle_distance": 8.0}),
        # the ego 2.1 m before its stretch of the zone, the crossing car there in 0.5 s: no escape keeps out of the
        # zone, full braking stops short of the contact stretch
        ("abts/Intersection-v0", {"ego_speed": 8.0, "foe_speed": 10.0, "ego_distance": 6.4, "foe_distance": 9.3}),
    ],
)
def test_where_no_escape_keeps_the_safety_distance_the_filter_still_avoids_contact(env_id, case):
    """Judged at contact, the filter's last tier certifies against the bodies themselves: too close to keep the safety
    distance, it still keeps the proposal (hold speed, which would touch) from touching; judged within the safety
    distance it has nothing to certify and lets the proposal pass."""
    assert _play(env_id, case, "contact", "hold-speed")["outcome"] == "collision"
    assert _play(env_id, case, "safety_distance", "hold-speed+shield")["outcome"] == "collision"
    filtered = _play(env_id, case, "contact", "hold-speed+shield")
    assert filtered["outcome"] != "collision" and filtered["ego_speed"] == 0


def test_the_judge_is_checked_in_one_line():
    intersection = load_scenario("intersection")
    assert with_collision_at(intersection, None) is intersection
    assert with_collision_at(intersection, "contact").episode.collision_at == "contact"
    with pytest.raises(ScenarioError, match=r"collision_at: must be one of \['safety_distance', 'contact'\], got 'touch'"):
        with_collision_at(intersection, "touch")


def test_abts_eval_judges_where_it_is_told_and_says_so(tmp_path):
    import csv
    import json

    from abts.evaluate.cli import main

    cases = tmp_path / "cases.csv"
    cases.write_text("ego_speed,obstacle_distance,case\n10,8,short\n")
    outcomes = {}
    for judge in (None, "contact"):
        out = tmp_path / str(judge)
        argv = ["--net", str(net_path("static_obstacle")), "--cases", str(cases), "--policy", "full-brake"]
        assert main([*argv, *(["--collision-at", judge] if judge else []), "--plots", "0", "--out", str(out)]) == 0
        assert json.loads((out / "summary.json").read_text())["collision_at"] == (judge or "safety_distance")
        (row,) = csv.DictReader((out / "episodes.csv").open(newline=""))
        outcomes[judge] = row["outcome"]
    assert outcomes == {None: "collision", "contact": "safe"}  # stopped 2.3 m short of the car, not 15 m short


def test_a_site_whose_bodies_never_touch_gives_the_contact_tier_nothing_to_avoid():
    """Where only the lengthened bodies meet (the contact stretch NaN), the last tier sees no threat instead of
    refusing the NaN, and a site with no contact stretch is not usable for a scenario judged at contact."""
    import dataclasses
    import math

    from abts.control.shield import Shield
    from abts.envs.rules import CONTACT_KEYS
    from abts.world.sites import needs_of, usable

    env = gym.make("abts/Intersection-v0", collision_at="contact")
    case = {"ego_speed": 8.0, "foe_speed": 10.0, "ego_distance": 6.4, "foe_distance": 9.3}
    _, info = env.reset(seed=0, options={"case": case})
    env.close()
    scenario, network = load_world(net_path("intersection"), collision_at="contact")
    (site,) = network.sites
    tier = Shield(scenario, contact=True)
    assert tier.threat(info) is not None  # the case above: the bodies would touch
    never = {**info, **{key: math.nan for key in CONTACT_KEYS}}
    assert tier.threat(never) is None
    needs = needs_of(scenario)
    assert needs.contact and usable(site, needs) == ""
    apart = dataclasses.replace(site, ego=dataclasses.replace(site.ego, contact_m=(math.nan, math.nan)))
    assert "no contact stretch" in usable(apart, needs)
