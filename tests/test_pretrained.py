"""The shipped policies keep their promises on a small fixed set of cases in the real simulation.

A later change to the environment, the vehicle model or the policy format that
breaks a shipped policy fails here.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import NAMES, net_path

from abts.control import policy as policies
from abts.control.baselines import Constant, HoldSpeed
from abts.control.wrappers import learned
from abts.data import POLICIES_DIR
from abts.envs.env import AbtsEnv
from abts.envs.observation import RICHEST
from abts.evaluate.runner import play
from abts.world.case import case_from_mapping

SPEEDS = (9.0, 12.5, 16.0, 20.0, 24.0, 27.5)


def cases(name):
    if name == "intersection":
        return [
            {"ego_speed": e, "foe_speed": f, "ego_distance": 45.0, "foe_distance": 45.0}
            for e in SPEEDS[::2]
            for f in SPEEDS[1::2]
        ] + [{"ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}]
    if name == "pedestrian":  # seen from the start; near and far side, the person's centre or edge in the car's path
        return [
            {
                "ego_speed": v,
                "ego_distance": 5.5 * v,
                "pedestrian_speed": 1.4,
                "pedestrian_side": side,
                "impact_offset": offset,
                "occluded": False,
            }
            for v in (8.0, 11.0, 14.0)
            for side, offset in (("near", 0.5), ("far", 0.25))
        ]
    if name == "lead_vehicle":  # a car ahead that keeps its speed, slows, or stops hard
        return [
            {"ego_speed": v, "lead_speed": lead, "lead_gap": 40.0, "lead_decel": decel, "lead_brake_at_s": 1.0}
            for v in SPEEDS[::2]
            for lead, decel in ((8.0, 0.0), (14.0, 4.0), (20.0, 6.0))
        ]
    return [{"ego_speed": v, "obstacle_distance": 60.0} for v in SPEEDS]


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_avoids_avoidable_collisions_and_early_stops(name):
    path = POLICIES_DIR / f"{name}.pt"
    env = AbtsEnv(net=net_path(name), observation=RICHEST)  # each policy takes its own layout's features
    try:
        shipped = policies.load(path, env.scenario)
        oracle = [Constant(-1.0), Constant(1.0), HoldSpeed(env.scenario)]
        for values in cases(name):
            case = case_from_mapping(env.scenario, values)
            outcome, _ = play(env, case, learned(shipped, env.scenario))  # a residual drives as its rule plus it
            avoidable = any(play(env, case, p)[0] != "collision" for p in oracle)
            if avoidable:
                assert outcome != "collision", (name, case)
            assert outcome != "early_stop", (name, case)
    finally:
        env.close()


def test_policies_refuse_another_scenario():
    from conftest import SCENARIOS

    from abts.world.scenario import load_scenario

    with pytest.raises(policies.PolicyError, match="trained for intersection"):
        policies.load(POLICIES_DIR / "intersection.pt", load_scenario(SCENARIOS / "static_obstacle.toml"))
    shipped = policies.load(POLICIES_DIR / "intersection.pt")
    assert shipped(np.zeros((3, shipped.obs_dim), np.float32)).shape == (3, 1)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("friction", ["0.9", "0.7"])
def test_shipped_policy_behind_the_filter_collides_on_no_avoidable_case(name, friction, tmp_path):
    """The revised bar's first point on a small sample, dry and wet: abts-eval's own oracle and accounting."""
    import json

    from abts.evaluate.cli import main

    out = tmp_path / "eval"
    assert (
        main(
            [
                "--policy",
                "pretrained+shield",
                "--net",
                str(net_path(name)),
                "--episodes",
                "40",
                "--seed",
                "99",
                "--friction",
                friction,
                "--plots",
                "0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["avoidable_cases"] > 30
    assert summary["policies"]["pretrained+shield"]["avoidable_collision_rate"] == 0.0


def test_a_truncated_policy_file_is_one_line_naming_it(tmp_path, capsys):
    """A policy file cut short (a copy or download that stopped) is refused in one line, not torch's traceback."""
    from abts.evaluate.cli import main

    whole = (POLICIES_DIR / "intersection.pt").read_bytes()
    cut = tmp_path / "intersection.pt"
    cut.write_bytes(whole[: len(whole) // 2])
    status = main(["--policy", str(cut), "--net", str(net_path("intersection")), "--out", str(tmp_path / "eval")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1, err
    assert err[0].startswith(f"abts-eval: error: {cut}: ") and "truncated or corrupt" in err[0]
    assert not (tmp_path / "eval").exists()  # refused before the output folder is made
