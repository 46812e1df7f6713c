"""tools/feasibility.py sorts intersection cases by what any plan can do, in the real simulation."""

from __future__ import annotations

import pytest
from conftest import net_path

from abts.control.baselines import ORACLE, TargetSpeed, make_builtin
from abts.envs.env import AbtsEnv
from abts.world.case import Case
from tools import feasibility


@pytest.fixture(scope="module")
def env():
    e = AbtsEnv(net=str(net_path("intersection")), zone="box")  # the survey's probe cases were picked under the box
    yield e
    e.close()


def plans(env):
    limit = env.scenario.episode.intersection_speed_limit_mps
    return [TargetSpeed(env.scenario, u, limit - 0.5) for u in (0.0, 4.0, 8.0, 12.0, 16.0)]


def constants(env):
    return [make_builtin(name, env.scenario) for name in ORACLE]


@pytest.mark.parametrize(
    "ego, foe, expected",
    [
        (12.0, 12.0, "safe"),  # arrival times matched: yield, then go
        (
            27.6,
            21.7,
            "only unsafely",
        ),  # cannot stop short of the box before the crossing car is in it, nor slow to 60 km/h and clear it first
    ],
)
def test_classes_of_known_cases(env, ego, foe, expected):
    case = Case(ego_speed=ego, foe_speed=foe, ego_distance=45.0, foe_distance=45.0, case="probe")
    assert feasibility.classify(env, case, plans(env), constants(env)) == expected


def test_a_case_only_a_rule_based_controller_drives_safely_counts_as_drivable(env):
    # Fast ego, fast crossing car: no target speed gets through, ttc-aeb's "brake hard, then go gently" does
    # (validation case s12345_016).
    case = Case(ego_speed=26.447853740483517, foe_speed=22.41974965962887, ego_distance=45.0, foe_distance=45.0, case="probe")
    assert feasibility.classify(env, case, plans(env), constants(env)) == "only unsafely"
    rules = [make_builtin(name, env.scenario) for name in feasibility.RULE_BASED]
    assert feasibility.classify(env, case, plans(env) + rules, constants(env)) == "safe"


def test_a_safe_plan_yields_and_resumes(env):
    from abts.evaluate.runner import play

    case = Case(ego_speed=12.0, foe_speed=12.0, ego_distance=45.0, foe_distance=45.0, case="probe")
    outcomes = {u: play(env, case, TargetSpeed(env.scenario, u, 16.0))[0] for u in (0.0, 4.0, 16.0)}
    assert outcomes[4.0] == "safe"  # slow down, let it pass, go on
    assert outcomes[0.0] == "early_stop"  # stopping dead 45 m out is farther than 15 m before the box
    assert outcomes[16.0] == "collision"  # keeping on at the junction speed meets the crossing car


def test_static_scenario_is_refused():
    with pytest.raises(SystemExit, match="scenario 2"):
        feasibility.survey(str(net_path("static_obstacle")), 1, 0, 4.0)


def test_survey_takes_another_scenario_file(tmp_path):
    from conftest import SCENARIOS

    text = (SCENARIOS / "intersection.toml").read_text()
    assert "intersection_speed_limit_mps = 16.67" in text
    faster = tmp_path / "intersection.toml"
    faster.write_text(text.replace("intersection_speed_limit_mps = 16.67", "intersection_speed_limit_mps = 22.22"))
    result = feasibility.survey(str(net_path("intersection")), 2, 0, 4.0, scenario_path=str(faster))
    assert result["intersection_speed_limit_mps"] == 22.22 and result["scenario"] == str(faster)
    assert result["target_speeds_mps"][-1] == 20.0  # targets up to just under the file's limit, not 16.67's
    assert sum(result["counts"].values()) == 2


def test_a_missing_scenario_file_is_one_line_and_exit_2(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    assert feasibility.main(["--scenario", str(missing), "--episodes", "1"]) == 2
    assert capsys.readouterr().err.strip() == f"feasibility.py: error: {missing}: scenario file not found"
