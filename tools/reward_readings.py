#!/usr/bin/env python3
"""What the agent is paid for a policy under abts's episode rules and under the paper read literally.

    python tools/reward_readings.py                    # static obstacle, 200 cases
    python tools/reward_readings.py --net sumo_nets/intersection.net.xml --episodes 300

Each policy drives the same sampled cases in the real simulation twice: once under abts's
scenario file, once under a copy with the literal thresholds (so that a trajectory is not
cut by a rule the literal reading does not have).  Each is scored as the discounted return
the critic learns to predict (γ = 0.99; a time-limit truncation bootstraps with the value
of staying safe, δ/(1 − γ)):

* **abts** — the environment's own rewards (``abts/envs/rules.py``): a safe stop continues until
  the time limit, "stopped" is below ``stopped_speed_mps``, and scenario 1 counts a gap still
  above the early-stop gap at the time limit as an early stop;
* **literal** — the paper read literally: "stopped" is below 0.1 m/s, a stop inside
  the early-stop gap is a *terminal* safe stop worth +δ once, a stop beyond it an early stop,
  nothing else ends the episode but a collision or high speed (the trajectory is cut at the
  first literal termination).

``crawl`` brakes to 0.3 m/s and holds it: slower than any reading's sensible "moving", but
above the literal 0.1 m/s "stopped".  A reading under which ``crawl`` out-earns a controller
that stops close to the obstacle (``ttc-aeb``, ``idm``) teaches creeping.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

GAMMA = 0.99
LITERAL_STOPPED_MPS = 0.1
POLICIES = ("ttc-aeb", "idm", "full-brake", "hold-speed", "crawl")


def get_options(args=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--net", default=str(ROOT / "sumo_nets" / "static_obstacle.net.xml"))
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=7)
    return p.parse_args(args)


class Crawl:
    """Brake to a crawl, then hold it."""

    SPEED_MPS = 0.3

    def __init__(self, scenario):
        self.vehicle = scenario.vehicle

    def reset(self, case, info):
        pass

    def act(self, obs, info, view):
        from abts.world.vehicle import action_for_acceleration

        v = info["ego_speed"]
        return action_for_acceleration(self.vehicle, -8.0 if v > self.SPEED_MPS + 0.5 else (self.SPEED_MPS - v) / 0.5, v)


def discounted(rewards: list[float], truncated: bool, delta: float) -> float:
    value = sum(r * GAMMA**t for t, r in enumerate(rewards))
    if truncated:  # the critic's target bootstraps through a time limit: staying safe is worth δ/(1 − γ)
        value += GAMMA ** len(rewards) * delta / (1 - GAMMA)
    return value


def literal_return(scenario, trace: list[dict]) -> tuple[float, str]:
    """Re-score a trajectory under the literal reading; returns (discounted return, outcome)."""
    w, e = scenario.reward, scenario.episode
    rewards = []
    for info in trace[1:]:
        terms = info["reward_terms"]
        if terms["collision"] or terms["high_speed"]:
            rewards.append(terms["collision"] + terms["high_speed"])
            return discounted(rewards, False, w.delta), "collision" if terms["collision"] else "high_speed"
        if info["ego_speed"] < LITERAL_STOPPED_MPS:
            if max(info["gap_m"], 0.0) > e.early_stop_gap_m:  # the paper's distance: to the object
                rewards.append(-(w.alpha * info["distance_m"] ** 2 + w.gamma))
                return discounted(rewards, False, w.delta), "early_stop"
            rewards.append(w.delta)
            return discounted(rewards, False, w.delta), "safe stop (ends)"
        rewards.append(w.delta)
    return discounted(rewards, True, w.delta), "time limit"


class Infos:
    """Keeps every step's info, for :func:`abts.evaluate.runner.play` to record into."""

    def __init__(self):
        self.infos: list[dict] = []

    def record(self, info: dict, reward: float, view) -> None:
        self.infos.append(info)


def rollout(env, case, policy) -> tuple[str, list[dict]]:
    """One episode: its outcome and every step's info (reset state first)."""
    from abts.evaluate.runner import play

    outcome, trace = play(env, case, policy, trace=Infos())
    return outcome, trace.infos


def literal_scenario_file(scenario_path: Path, folder: Path) -> Path:
    """The scenario file with the literal reading's thresholds: stopped below 0.1 m/s, no restart rule."""
    text = scenario_path.read_text(encoding="utf-8")
    text = re.sub(r"(?m)^stopped_speed_mps = [0-9.]+", f"stopped_speed_mps = {LITERAL_STOPPED_MPS}", text)
    text = re.sub(r"(?m)^restart_grace_s = [0-9.]+", "restart_grace_s = 1000.0", text)
    path = folder / scenario_path.name
    path.write_text(text, encoding="utf-8")
    return path


def compare(net: str, episodes: int, seed: int, policies=POLICIES) -> dict:
    """Per policy: (mean return under abts's rules, their outcome shares, mean literal return, its outcome shares)."""
    from abts.control.baselines import make_builtin
    from abts.envs.cases import sample_cases
    from abts.envs.env import AbtsEnv
    from abts.world.network import scenario_path_for

    def shares(outcomes):
        return {k: outcomes.count(k) / len(outcomes) for k in sorted(set(outcomes))}

    with tempfile.TemporaryDirectory(prefix="abts-literal-") as folder:
        literal_file = literal_scenario_file(scenario_path_for(net), Path(folder))
        results = {}
        for name in policies:
            env = AbtsEnv(net=net)
            try:
                scenario = env.scenario
                cases = sample_cases(scenario, episodes, seed)
                policy = Crawl(scenario) if name == "crawl" else make_builtin(name, scenario)
                ours, our_outcomes = [], []
                for case in cases:
                    outcome, infos = rollout(env, case, policy)
                    rewards = [sum(i["reward_terms"].values()) for i in infos[1:]]
                    ours.append(discounted(rewards, outcome == "safe", scenario.reward.delta))
                    our_outcomes.append(outcome)
            finally:
                env.close()
            literal_env = AbtsEnv(net=net, scenario=literal_file)
            try:
                scored = [literal_return(scenario, rollout(literal_env, case, policy)[1]) for case in cases]
            finally:
                literal_env.close()
            results[name] = (
                float(np.mean(ours)),
                shares(our_outcomes),
                float(np.mean([v for v, _ in scored])),
                shares([o for _, o in scored]),
            )
    return results


def main(options) -> int:
    results = compare(options.net, options.episodes, options.seed)
    print(
        f"{Path(options.net).name}: {options.episodes} cases (seed {options.seed}); discounted return, γ = {GAMMA}, "
        "mean over cases"
    )
    print(f"{'policy':<12} {'abts rules':>11}  {'abts outcomes':<40} {'literal':>8}  literal outcomes")
    fmt = lambda counts: ", ".join(f"{k} {v:.0%}" for k, v in counts.items())  # noqa: E731
    for name, (ours, our_shares, theirs, their_shares) in results.items():
        print(f"{name:<12} {ours:11.1f}  {fmt(our_shares):<40} {theirs:8.1f}  {fmt(their_shares)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(get_options()))
