"""Scenario files: the paper's numbers, strict loading, errors that name the key."""

from __future__ import annotations

import tomllib

import pytest
from conftest import NAMES, SCENARIOS

from abts.world.scenario import ScenarioError, load_scenario, scenario_from_dict


@pytest.mark.parametrize("name", [n for n in NAMES if n != "pedestrian"])  # the paper has no pedestrian
def test_paper_numbers(name):
    s = load_scenario(SCENARIOS / f"{name}.toml")
    assert s.episode.step_s == 0.1 and s.episode.history_steps == 10
    assert s.cases.ego_speed == (8.33, 27.77)
    assert s.cases.ttc_s == (1.5, 5.0)
    assert s.episode.safety_distance_m == 5.0
    w = s.reward
    assert (w.alpha, w.beta, w.eta, w.lambda_, w.mu, w.delta) == (0.01, 0.1, 0.01, 50.0, 30.0, 0.5)
    if s.is_static:
        assert s.cases.obstacle_distance == (60.0, 60.0) and w.gamma == 15.0
    elif s.follows_lead:  # scenario 1's task and weights with a car ahead that moves (not the paper's)
        assert w.gamma == 15.0 and s.episode.time_limit_s == 12.0
    else:
        assert s.cases.ego_distance == s.cases.foe_distance == (45.0, 45.0)
        assert s.cases.foe_speed == (8.33, 27.77)
        assert w.gamma == 20.0 and s.episode.time_limit_s == 7.5


def test_scenarios_are_frozen():
    s = load_scenario(SCENARIOS / "intersection.toml")
    with pytest.raises(AttributeError):
        s.episode.safety_distance_m = 1.0


def raw(name="static_obstacle"):
    return tomllib.loads((SCENARIOS / f"{name}.toml").read_text())


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda d: d["episode"].update(safty_distance_m=5.0), "[episode] unknown key 'safty_distance_m'"),
        (lambda d: d.update(colour="red"), "unknown key 'colour'"),
        (lambda d: d["episode"].update(time_limit_s="long"), "[episode] time_limit_s: expected a finite number"),
        (lambda d: d["cases"].update(ego_speed=[-3.0, 10.0]), "[cases] ego_speed: must be > 0"),
        (lambda d: d["reward"].update(comfort_ref_speed_mps=0.0), "[reward] comfort_ref_speed_mps: must be > 0"),
        (lambda d: d["cases"].update(ego_speed=[20.0, 10.0]), "[cases] ego_speed: low 20.0 is above high 10.0"),
        (
            lambda d: d["episode"].update(safety_distance_m=70.0),
            "[cases] obstacle_distance: low end 60.0 m is inside the safety distance",
        ),
        (lambda d: d["cases"].update(ttc_s=[8.0, 9.0]), "[cases] ttc_s: window [8.0, 9.0] s admits no case"),
        (lambda d: d["episode"].pop("step_s"), "[episode] missing key 'step_s'"),
        (lambda d: d["episode"].update(history_steps=2.5), "[episode] history_steps: expected an integer"),
        (lambda d: d.update(kind="roundabout"), "kind 'roundabout' is not one of"),
        (lambda d: d["road"].update(approach_length_m=50.0), "[road] approach_length_m: 50.0 m is too short"),
        (lambda d: d["cases"].update(foe_speed=[8.0, 9.0]), "[cases] foe_speed: does not apply to kind 'static_obstacle'"),
    ],
)
def test_bad_values_name_the_key(edit, message):
    data = raw()
    edit(data)
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, source="scenarios/x.toml")
    assert message in str(err.value)
    assert str(err.value).startswith("scenarios/x.toml")


def test_intersection_needs_its_thresholds():
    data = raw("intersection")
    data["episode"].pop("intersection_speed_limit_mps")
    with pytest.raises(ScenarioError, match=r"\[episode\] intersection_speed_limit_mps: required"):
        scenario_from_dict(data)


def test_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: not valid TOML"):
        load_scenario(bad)
