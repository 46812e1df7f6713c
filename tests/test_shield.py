"""The safety filter (abts.control.shield): its forward model is the environment's, it saves what it promises to save,
and it fails where its assumptions are broken.  Real libsumo simulations throughout."""

from __future__ import annotations

import csv
import json

import libsumo
import numpy as np
import pytest
from conftest import ROOT, net_path

from abts.control.baselines import Constant, make_builtin
from abts.control.shield import ESCAPES, Shield, escape_collides, filter_state, state_keys, threat_from_info
from abts.control.wrappers import Shielded
from abts.evaluate.runner import play
from abts.world.case import Case


def _episode(env, case, action_of):
    """Play ``case`` with ``action_of(info) -> action``; the infos of every state, reset included."""
    _obs, info = env.reset(options={"case": case})
    infos = [info]
    while True:
        _obs, _, terminated, truncated, info = env.step(np.array([action_of(info)]))
        infos.append(info)
        if terminated or truncated:
            return infos


@pytest.mark.parametrize(
    "name, case",
    [
        ("static_obstacle", Case(ego_speed=22.0, obstacle_distance=60.0, case="probe")),
        ("intersection", Case(ego_speed=14.0, foe_speed=18.0, ego_distance=45.0, foe_distance=45.0, case="probe")),
    ],
)
def test_forward_model_predicts_the_simulation_step_by_step(make_env, name, case):
    env = make_env(name)
    shield = Shield(env.scenario)
    infos = _episode(env, case, lambda info: -1.0)
    start = threat_from_info(env.scenario, infos[0])
    # The model's speed and distance after every step of full braking, against SUMO's.
    model = shield._model
    model.applied_mps2, model.friction = start.actuator_mps2, start.friction
    v, x = start.ego_speed, 0.0
    for info in infos[1:]:
        v = max(0.0, v + model.acceleration_mps2(-1.0, v) * shield.step_s)
        x += v * shield.step_s
        assert info["ego_speed"] == pytest.approx(v, abs=1e-6)
        assert infos[0]["gap_m"] - info["gap_m"] == pytest.approx(x, abs=1e-4)


def test_forward_model_agrees_with_the_oracle_on_sampled_intersection_cases(make_env):
    """The constant-speed model with sudden escapes is the oracle's world exactly (its foes keep their speed)."""
    env = make_env("intersection")
    shield = Shield.constant_speed(env.scenario)
    from abts.envs.cases import sample_cases

    checked = 0
    for case in sample_cases(env.scenario, 40, 11):
        info = env.reset(options={"case": case})[1]
        threat = threat_from_info(env.scenario, info)
        for escape in ESCAPES:
            outcome = play(env, case, make_builtin(escape, env.scenario))[0]
            if outcome == "high_speed":
                continue  # the episode ends before the collision the model can still see coming
            assert shield.rollout(threat, None, escape)[0] == (outcome == "collision"), (case, escape, outcome)
            checked += 1
    assert checked > 60


def test_the_filter_saves_full_throttle_from_the_static_obstacle(make_env):
    env = make_env("static_obstacle")
    case = Case(ego_speed=20.0, obstacle_distance=50.0, case="probe")
    assert play(env, case, Constant(1.0))[0] == "collision"
    shielded = Shielded(Constant(1.0), env.scenario)
    outcome, trace = play(env, case, shielded)
    assert outcome != "collision"
    assert min(trace.gap_m) >= env.scenario.episode.safety_distance_m
    assert 0.0 < shielded.shield_rate < 1.0


@pytest.mark.parametrize("ego, foe", [(12.0, 12.0), (14.0, 10.0), (16.0, 14.0)])
def test_the_filter_saves_hold_speed_at_the_intersection(make_env, ego, foe):
    """Arrival times that meet: holding speed alone is hit; behind the filter it yields or crosses first."""
    env = make_env("intersection")
    case = Case(ego_speed=ego, foe_speed=foe, ego_distance=45.0, foe_distance=45.0, case="probe")
    hold = make_builtin("hold-speed", env.scenario)
    assert play(env, case, hold)[0] == "collision"
    assert play(env, case, Shielded(hold, env.scenario))[0] != "collision"


def test_the_filter_saves_the_pedestrian_from_a_car_that_keeps_its_speed(make_env):
    env = make_env("pedestrian")
    case = Case(
        ego_speed=15.17,
        ego_distance=72.29,
        pedestrian_speed=1.78,
        pedestrian_side="near",
        impact_offset=0.64,
        occluded=False,
        case="probe",
    )  # sampled case s3_00
    hold = make_builtin("hold-speed", env.scenario)
    assert play(env, case, hold)[0] == "collision"
    assert play(env, case, Shielded(hold, env.scenario))[0] != "collision"


def test_a_road_icier_than_the_filter_believes_defeats_it(make_env):
    """Assumption 2: the filter knows μ.  Told dry asphalt on ice, it lets full throttle run too long."""
    env = make_env("static_obstacle")
    case = Case(ego_speed=20.0, obstacle_distance=80.0, case="probe", friction=0.3)
    assert play(env, case, Shielded(Constant(1.0), env.scenario))[0] != "collision"
    fooled = Shield(env.scenario, friction=0.9)
    assert play(env, case, Shielded(Constant(1.0), env.scenario, fooled))[0] == "collision"


def test_a_crossing_car_that_speeds_up_defeats_the_constant_speed_filter(make_env):
    """The constant-speed filter's assumption 1: the other mover keeps its speed.  Behind it, holding speed crosses
    ahead of a slower crossing car; when that car speeds up once the ego is committed, it is hit."""
    env = make_env("intersection")
    case = Case(ego_speed=14.0, foe_speed=10.0, ego_distance=45.0, foe_distance=45.0, case="probe")
    hold = make_builtin("hold-speed", env.scenario)
    constant = Shield.constant_speed(env.scenario)
    assert play(env, case, Shielded(hold, env.scenario, constant))[0] != "collision"

    class CrossingCarSpeedsUp(Shielded):
        def act(self, obs, info, view):
            if info["ego_to_clear_m"] < 10.0:  # the ego is in the box, committed to crossing first
                libsumo.vehicle.setSpeed(env.core.stepper._other[0], 25.0)
            return super().act(obs, info, view)

    assert play(env, case, CrossingCarSpeedsUp(hold, env.scenario, constant))[0] == "collision"


def test_a_person_hidden_behind_the_parked_car_is_the_phantom_the_filter_brakes_for(make_env):
    """Assumption 3: while a person may be hidden, the filter keeps the phantom at the parked car's corner, so full
    throttle behind it is safe from the start; the constant-speed filter sees the person too late."""
    env = make_env("pedestrian")
    case = Case(
        ego_speed=12.0,
        ego_distance=55.2,
        pedestrian_speed=1.39,
        pedestrian_side="near",
        impact_offset=0.5,
        occluded=True,
        case="hidden",
    )
    assert env.reset(options={"case": case})[1]["phantom"] is True
    assert play(env, case, Shielded(Constant(1.0), env.scenario, Shield.constant_speed(env.scenario)))[0] == "collision"
    behind = Shielded(Constant(1.0), env.scenario)
    assert play(env, case, behind)[0] != "collision" and behind.overrides > 0


def test_an_unseen_pedestrian_is_no_threat_to_the_constant_speed_filter(make_env):
    """The constant-speed filter acts on what the sensor sees: it has no phantom."""
    env = make_env("pedestrian")
    case = Case(
        ego_speed=8.0,
        ego_distance=40.0,
        pedestrian_speed=1.39,
        pedestrian_side="near",
        impact_offset=0.5,
        occluded=True,
        case="probe",
    )
    info = env.reset(options={"case": case})[1]
    assert info["visible"] is False
    assert threat_from_info(env.scenario, info) is None
    assert Shield.constant_speed(env.scenario).threat(info) is None
    assert Shield(env.scenario).threat(info) is not None  # the phantom


def test_a_high_speed_end_that_runs_into_the_crossing_car_is_no_escape(make_env):
    """The oracle's full throttle ends at high speed on the crossing, before the crossing car arrives; played on
    by the forward model it is hit, so the case is not avoidable."""
    env = make_env("intersection")
    case = Case(ego_speed=27.68, foe_speed=23.74, ego_distance=45.0, foe_distance=45.0, case="probe")
    infos = _episode(env, case, lambda info: 1.0)
    assert infos[-1]["outcome"] == "high_speed"
    assert escape_collides(env.scenario, infos[-1], "full-throttle")


def test_the_filter_passes_what_it_cannot_improve_on(make_env):
    """Where no constant escape is left, it does not override the policy."""
    env = make_env("intersection")
    case = Case(ego_speed=27.68, foe_speed=23.74, ego_distance=45.0, foe_distance=45.0, case="probe")
    info = env.reset(options={"case": case})[1]
    shield = Shield(env.scenario)
    assert shield.best_escape(threat_from_info(env.scenario, info), 0.3) is None
    assert shield.filter(0.3, info) == (0.3, False)


def test_filter_batch_is_the_single_filter_copy_by_copy():
    import gymnasium as gym

    venv = gym.make_vec("abts/Intersection-v0", num_envs=4)
    try:
        cases = [
            Case(ego_speed=v, foe_speed=14.0, ego_distance=45.0, foe_distance=45.0, case=f"c{i}")
            for i, v in enumerate((8.0, 14.0, 20.0, 26.0))
        ]
        _obs, info = venv.reset(options={"cases": cases})
        shield = Shield(venv.unwrapped.scenario if hasattr(venv.unwrapped, "scenario") else venv.scenario)
        for _ in range(20):
            actions = np.ones((4, 1), np.float32)
            filtered, overridden = shield.filter_batch(actions, info)
            for i in range(4):
                assert (filtered[i, 0], overridden[i]) == pytest.approx(shield.filter(1.0, info, i))
            _obs, _, _, _, info = venv.step(filtered)
    finally:
        venv.close()


def test_eval_writes_shield_rate_and_drivable(tmp_path):
    from abts.evaluate.cli import main

    out = tmp_path / "eval"
    assert (
        main(
            [
                "--policy",
                "idm+shield",
                "--policy",
                "full-throttle+shield",
                "--policy",
                "ttc-aeb",
                "--net",
                str(net_path("intersection")),
                "--episodes",
                "12",
                "--seed",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["policies"]) == {"idm+shield", "full-throttle+shield", "ttc-aeb"}
    assert summary["policies"]["full-throttle+shield"]["shield_rate"] > 0.0
    assert summary["policies"]["ttc-aeb"]["shield_rate"] is None
    assert summary["drivable_cases"] <= summary["avoidable_cases"] <= 12
    for stats in summary["policies"].values():
        assert stats["high_speed_rate_drivable"] is not None
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert {r["drivable"] for r in rows} <= {"True", "False"}
    assert all(r["shield_rate"] == "" for r in rows if r["policy"] == "ttc-aeb")
    assert all(0.0 <= float(r["shield_rate"]) <= 1.0 for r in rows if r["policy"].endswith("+shield"))


def test_an_unknown_filter_is_a_clear_error(capsys):
    from abts.evaluate.cli import main

    assert (
        main(
            [
                "--policy",
                "idm+shieldd",
                "--net",
                str(net_path("intersection")),
                "--episodes",
                "2",
                "--out",
                "/tmp/abts_never_written",
            ]
        )
        == 2
    )
    assert "+shield" in capsys.readouterr().err


def test_a_trained_policy_loads_behind_the_filter(make_env):
    from abts.control.policy import load

    env = make_env("static_obstacle")
    policy = load(ROOT / "policies" / "static_obstacle.pt", shield=True)
    case = Case(ego_speed=20.0, obstacle_distance=50.0, case="probe")
    obs, info = env.reset(options={"case": case})
    policy.reset()
    while True:
        obs, _, terminated, truncated, info = env.step(np.array([policy(obs, info)]))
        if terminated or truncated:
            break
    assert info["outcome"] != "collision"
    assert 0.0 <= policy.shield_rate <= 1.0


@pytest.mark.parametrize("friction", [0.9, 0.3])
def test_the_closed_form_shortcut_is_sound(friction):
    """Where the filter skips the rollouts (far from the box), full braking after any action does stop short."""
    from abts.world.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "static_obstacle.toml")
    for shield in (Shield(scenario), Shield.constant_speed(scenario)):  # with the brake's ramp, and without
        shortcuts = 0
        for v in np.linspace(0.0, 30.0, 31):
            for gap in np.linspace(6.0, 150.0, 49):
                for applied in (-8.0, 0.0, 3.5):
                    info = {"ego_speed": v, "actuator_mps2": applied, "friction": friction, "gap_m": gap}
                    threat = threat_from_info(scenario, info)
                    if shield.surely_stops_short(threat):
                        shortcuts += 1
                        assert not shield.rollout(threat, 1.0, "full-brake")[0], (v, gap, applied)
        assert shortcuts > 1000


def _scenario(name):
    from abts.world.scenario import load_scenario

    return load_scenario(ROOT / "scenarios" / f"{name}.toml")


INTERSECTION_INFO = {
    "ego_speed": 14.0,
    "actuator_mps2": 0.0,
    "friction": 0.9,
    "gap_m": 30.0,
    "ego_to_clear_m": 45.0,
    "foe_to_box_m": 25.0,
    "foe_to_clear_m": 40.0,
    "foe_speed": 12.0,
}


@pytest.mark.parametrize("key", sorted(INTERSECTION_INFO))
def test_an_info_without_a_key_the_filter_reads_is_refused_by_name(key):
    """No silent default: a renamed or dropped key would otherwise read as 0 and the filter certify a false state."""
    scenario = _scenario("intersection")
    info = {k: v for k, v in INTERSECTION_INFO.items() if k != key}
    with pytest.raises(KeyError, match=repr(key)):
        filter_state(scenario, info)
    with pytest.raises(KeyError, match=repr(key)):
        Shield(scenario).filter(1.0, info)


def test_a_nan_in_the_state_is_refused_by_name():
    scenario = _scenario("intersection")
    info = {k: np.array([v, v]) for k, v in INTERSECTION_INFO.items()}
    info["foe_to_box_m"][1] = np.nan
    assert filter_state(scenario, info, 0).foe_near_m == 25.0
    with pytest.raises(ValueError, match=r"copy 1.*'foe_to_box_m'"):
        filter_state(scenario, info, 1)


def test_the_pedestrian_state_needs_visible():
    scenario = _scenario("pedestrian")
    with pytest.raises(KeyError, match="'visible'"):
        filter_state(scenario, INTERSECTION_INFO)
    assert filter_state(scenario, INTERSECTION_INFO | {"visible": False}).visible is False
    assert threat_from_info(scenario, INTERSECTION_INFO | {"visible": False}) is None
    assert threat_from_info(scenario, INTERSECTION_INFO | {"visible": True}) is not None


@pytest.mark.parametrize("name", ["static_obstacle", "intersection", "pedestrian"])
def test_the_environment_reports_every_key_the_filter_reads(make_env, name):
    env = make_env(name)
    _obs, info = env.reset(seed=1)
    assert set(state_keys(env.scenario)) <= set(info)
    _obs, _, _, _, info = env.step(np.array([0.0]))
    state = filter_state(env.scenario, info)
    assert state.ego_speed == info["ego_speed"] and state.friction == info["friction"]


def test_the_escapes_ramp_and_the_override_is_the_nearest_certified_action(make_env):
    """With the jerk limit every step of an escape changes the commanded acceleration by at most jerk × step; the
    override lies between the proposal and an escape's first step, and is certified by one step of it, then
    that escape."""
    env = make_env("intersection")
    case = Case(ego_speed=14.0, foe_speed=14.0, ego_distance=45.0, foe_distance=45.0, case="probe")
    shield = Shield(env.scenario)
    shielded = Shielded(Constant(1.0), env.scenario, shield)
    outcome, trace = play(env, case, shielded)
    assert outcome != "collision" and shielded.shield_rate > 0.0
    # Behind the filter full throttle ends in gentler braking than the sudden escapes give.
    sudden = Shielded(Constant(1.0), env.scenario, Shield.constant_speed(env.scenario))
    _, before = play(env, case, sudden)
    jerk = np.abs(np.diff(trace.acceleration_mps2)) / shield.step_s
    assert jerk.max() < np.abs(np.diff(before.acceleration_mps2)).max() / shield.step_s
    # One state, taken apart: the override and its certificate.
    info = env.reset(options={"case": case})[1]
    for _ in range(60):
        threat = shield.threat(info)
        if threat is not None and not shield.keeps_escape(threat, 1.0):
            break
        info = env.step(np.array([1.0]))[4]
    applied, overridden = shield.filter(1.0, info)
    assert overridden and -1.0 <= applied < 1.0
    threat = shield.threat(info)
    assert any(not shield.rollout(threat, applied, e)[0] for e in ESCAPES)
    firsts = [shield.first_action(threat, e) for e in ESCAPES if not shield.rollout(threat, None, e)[0]]
    assert firsts and min(firsts) <= applied


def test_the_constant_speed_filter_is_a_filter_spec(make_env):
    from abts.control.wrappers import FILTERS, behind_filter, split_filter

    env = make_env("intersection")
    assert "shield-const" in FILTERS and split_filter("idm+shield-const") == ("idm", "shield-const")
    wrapped = behind_filter(make_builtin("idm", env.scenario), "shield-const", env.scenario)
    assert wrapped.shield.foe == "constant" and wrapped.shield.jerk_mps3 is None and not wrapped.shield.search
