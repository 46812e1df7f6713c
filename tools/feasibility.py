#!/usr/bin/env python3
"""How many intersection cases can be driven *safely* at all: the ceiling of the quality bar.

    python tools/feasibility.py                              # 500 cases, seed 2026 (the report's test set)
    python tools/feasibility.py --episodes 200 --json out.json
    python tools/feasibility.py --scenario my_intersection.toml   # e.g. another junction speed limit

abts-eval's avoidability oracle asks whether a *constant* policy (full brake, full
throttle, hold speed) avoids the collision; crossing fast counts as avoiding it.  The
quality bar asks for no collision on those cases *and* at most 1 % high-speed crossings,
which is only possible where some policy avoids both.  This tool searches a richer family
in the real simulation: "drive at target speed u until the crossing car has left the
safety box, then go on at the junction speed", for u from 0 (stop and wait) to just
under the junction's speed limit, with the full brake and throttle of the vehicle model;
and the rule-based controllers ``ttc-aeb`` and ``idm`` (``ttc-aeb``'s "brake hard, then go
gently" gets through a few cases the family does not).  Each case is put in one class:

* ``safe`` — some plan in the family, or a rule-based controller, ends the episode
  safely (no collision, no high speed, no early stop);
* ``only unsafely`` — no plan is safe, but a constant policy avoids the collision: by
  crossing above the junction's speed limit (full throttle, hold speed) or by stopping far
  too early (full brake).  Here the bar's conditions conflict: no collision, and at most
  1 % high-speed crossings and 1 % early stops;
* ``unavoidable`` — nothing tried avoids the collision.

The plans tried are a lower bound on what is possible: a case none of them drives safely
might be driven safely by a plan not among them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from abts.control.baselines import ORACLE, make_builtin, target_speed_family
from abts.envs.cases import sample_cases
from abts.envs.env import AbtsEnv
from abts.evaluate.runner import play

ROOT = Path(__file__).resolve().parent.parent

CLASSES = ("safe", "only unsafely", "unavoidable")
RULE_BASED = ("ttc-aeb", "idm")
"""Controllers tried beside the target-speed family."""


def get_options(args=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--net", default=str(ROOT / "sumo_nets" / "intersection.net.xml"))
    p.add_argument(
        "--scenario",
        help="scenario file (default: the one the network records), e.g. a copy with another intersection_speed_limit_mps",
    )
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=2026, help="case seed (2026: the report's held-out test cases)")
    p.add_argument("--speed-step", type=float, default=0.5, help="spacing of the target speeds tried (m/s)")
    p.add_argument("--json", help="also write the per-case classes and the counts here")
    return p.parse_args(args)


def classify(env, case, plans, constants) -> str:
    for plan in plans:
        if play(env, case, plan)[0] == "safe":
            return "safe"
    if any(play(env, case, policy)[0] != "collision" for policy in constants):
        return "only unsafely"
    return "unavoidable"


def survey(net: str, episodes: int, seed: int, speed_step: float, progress=None, scenario_path: str | None = None) -> dict:
    env = AbtsEnv(net=net, scenario=scenario_path)
    try:
        scenario = env.scenario
        if scenario.is_static:
            raise SystemExit(f"{net}: feasibility is a question of scenario 2 (intersection); this is {scenario.name}")
        limit = scenario.episode.intersection_speed_limit_mps
        family = target_speed_family(scenario, speed_step)
        plans = [*family, *(make_builtin(name, scenario) for name in RULE_BASED)]
        constants = [make_builtin(name, scenario) for name in ORACLE]
        classes = {}
        for case in sample_cases(scenario, episodes, seed):
            classes[case.case] = classify(env, case, plans, constants)
            if progress:
                progress()
    finally:
        env.close()
    counts = {name: sum(c == name for c in classes.values()) for name in CLASSES}
    return {
        "net": net,
        "scenario": str(scenario.path) if scenario.path else None,
        "episodes": episodes,
        "seed": seed,
        "intersection_speed_limit_mps": limit,
        "target_speeds_mps": [plan.target_mps for plan in family],
        "counts": counts,
        "classes": classes,
    }


def main(args=None) -> int:
    options = get_options(args)
    from tqdm import tqdm

    from abts.world.network import NetworkError
    from abts.world.scenario import ScenarioError

    try:
        with tqdm(total=options.episodes, unit="case", disable=None) as bar:
            result = survey(options.net, options.episodes, options.seed, options.speed_step, bar.update, options.scenario)
    except (NetworkError, ScenarioError) as err:
        print(f"feasibility.py: error: {err}", file=sys.stderr)
        return 2
    n = result["episodes"]
    for name in CLASSES:
        k = result["counts"][name]
        print(f"{name:14s} {k:5d}  {k / n:6.1%}")
    if options.json:
        from abts import atomic

        atomic.write_bytes(Path(options.json), (json.dumps(result, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
