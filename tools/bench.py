#!/usr/bin/env python3
"""Speed of abts, measured side by side in one run on this machine.

    python tools/bench.py                 # everything available
    python tools/bench.py --only env      # simulation figures only
    python tools/bench.py --steps 20000 --net sumo_nets/static_obstacle.net.xml

Prints steps per second for: a bare libsumo loop (two cars, reading position,
speed and angle, commanding an acceleration: the floor of any SUMO environment),
the single Gymnasium environment, and the vectorised environment (K copies in one
simulation, counted in scenario-steps); then the trainer's figures when the
trainer's (a real ``abts-train`` run, and the pure update rate), Stable-Baselines3's
DDPG on the same environment and highway-env's ``intersection-v1`` (both from the
``bench`` extra: ``pip install -e '.[bench]'``), and the ratios between them.  Each figure is the best of
``--repeats`` runs, since a noisy machine only ever slows a run down.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def get_options(args=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--net", default=str(ROOT / "sumo_nets" / "intersection.net.xml"))
    parser.add_argument("--steps", type=int, default=20_000, help="environment steps per measurement")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--copies", type=int, nargs="*", default=[8, 32], help="K for the vectorised environment")
    parser.add_argument("--only", choices=["env", "train", "peers", "shield"], action="append",
                        help="restrict to some groups (repeatable; default all)")
    parser.add_argument("--train-episodes", type=int, default=60, help="episodes of the measured abts-train runs")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    return parser.parse_args(args)


def best_rate(fn, steps: int, repeats: int) -> float:
    return max(fn(steps) for _ in range(repeats))


# -- each measurement runs in a fresh subprocess: libsumo holds one simulation per process ---------

def _bare_loop(net: str, steps: int) -> float:
    import libsumo

    position, speed, angle = libsumo.vehicle.getPosition, libsumo.vehicle.getSpeed, libsumo.vehicle.getAngle
    rou = net.replace(".net.xml", ".rou.xml")
    libsumo.start(["sumo", "-n", net, "-r", rou, "--step-length", "0.1", "--no-step-log", "true",
                   "--no-warnings", "true", "--collision.action", "warn", "--collision.check-junctions", "true",
                   "--emergency-insert", "true"])
    routes = libsumo.route.getIDList()
    ego_route, other_route = routes[0], routes[-1]

    def place():
        for vehicle in libsumo.vehicle.getIDList():
            libsumo.vehicle.remove(vehicle)
        for vehicle, route, pos in (("ego", ego_route, "10"), ("other", other_route, "40" if other_route != ego_route else "80")):
            libsumo.vehicle.add(vehicle, route, departPos=pos, departSpeed="10")
            libsumo.vehicle.setParameter(vehicle, "insertionChecks", "none")
            libsumo.vehicle.setSpeedMode(vehicle, 32)
        libsumo.simulationStep()

    place()
    start = time.perf_counter()
    for i in range(steps):
        if i % 50 == 49:  # an episode boundary every 5 s, as in the environments
            place()
        libsumo.vehicle.setAcceleration("ego", -0.5, 0.1)
        libsumo.simulationStep()
        for vehicle in ("ego", "other"):  # plain getters: cheaper than subscriptions in libsumo
            position(vehicle), speed(vehicle), angle(vehicle)
    rate = steps / (time.perf_counter() - start)
    libsumo.close()
    return rate


def _single_env(net: str, steps: int) -> float:
    import numpy as np

    from abts.env import AbtsEnv

    env = AbtsEnv(net=net)
    env.reset(seed=0)
    action = np.zeros(1, np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def _vector_env(net: str, steps: int, copies: int) -> float:
    import numpy as np

    from abts.vector import AbtsVectorEnv

    env = AbtsVectorEnv(num_envs=copies, net=net)
    env.reset(seed=0)
    actions = np.zeros((copies, 1), np.float32)
    rounds = max(1, steps // copies)
    start = time.perf_counter()
    for _ in range(rounds):
        env.step(actions)
    rate = rounds * copies / (time.perf_counter() - start)
    env.close()
    return rate


def _in_subprocess(name: str, *args) -> float:
    code = f"import tools.bench as b; print(b.{name}(*{args!r}))"  # run from ROOT: tools/ is a package there
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return float(out.stdout.strip().splitlines()[-1])


def _shield_cost(net: str, steps: int) -> str:
    """Per-step microseconds of the environment step, the shipped policy's action and the safety filter's check
    of it, timed side by side over the same episodes (sampled cases; JSON)."""
    import numpy as np

    from abts.env import AbtsEnv
    from abts.evaluate.cli import shipped_policy
    from abts.evaluate.runner import make_policy
    from abts.shield import Shield

    env = AbtsEnv(net=net)
    policy = make_policy(str(shipped_policy(env.scenario)), env.scenario)
    shield = Shield(env.scenario)
    spent = {"env": 0.0, "policy": 0.0, "shield": 0.0}
    obs, info = env.reset(seed=0)
    action, overrides = np.zeros(1), 0
    for _ in range(steps):
        t0 = time.perf_counter()
        proposed = policy.act(obs, info, None)
        t1 = time.perf_counter()
        action[0], overridden = shield.filter(proposed, info)
        t2 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(action)
        t3 = time.perf_counter()
        spent["policy"] += t1 - t0
        spent["shield"] += t2 - t1
        spent["env"] += t3 - t2
        overrides += overridden
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    return json.dumps({f"{key}_us_per_step": value / steps * 1e6 for key, value in spent.items()}
                      | {"shield_rate": overrides / steps})


def measure_shield(options) -> dict:
    """The safety filter's cost beside the step it guards (the lowest of --repeats runs per figure)."""
    runs = []
    for _ in range(options.repeats):
        code = f"import tools.bench as b; print(b._shield_cost({options.net!r}, {options.steps}))"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return {key: min(run[key] for run in runs) for key in runs[0]}


def measure_env(options) -> dict:
    figures = {}
    figures["bare_libsumo_steps_per_s"] = best_rate(lambda n: _in_subprocess("_bare_loop", options.net, n), options.steps, options.repeats)
    figures["env_steps_per_s"] = best_rate(lambda n: _in_subprocess("_single_env", options.net, n), options.steps, options.repeats)
    for k in options.copies:
        figures[f"vector_env_K{k}_scenario_steps_per_s"] = best_rate(
            lambda n, k=k: _in_subprocess("_vector_env", options.net, n, k), options.steps, options.repeats)
    return figures


def _update_rate(updates: int, preset_name: str = "paper") -> float:
    """Pure updates per second of a preset's agent (paper: DDPG; td3: TD3) on the paper's networks, no environment."""
    import numpy as np
    import torch

    from abts.config import preset
    from abts.replay import ReplayBuffer
    from abts.ddpg import DDPG

    config = preset(preset_name)
    torch.set_num_threads(config.torch_threads)  # as the trainer does: 2 threads on 2 busy cores spin-wait badly
    torch.manual_seed(0)
    agent = DDPG(config.observation_scale(10), config.agent_config())
    buffer = ReplayBuffer(config.buffer_size, 40, 1, config.batch_size, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for _ in range(2000):
        buffer.add(rng.normal(size=40), rng.uniform(-1, 1, 1), 0.5, rng.normal(size=40), False)
    for _ in range(200):  # warm-up
        agent.update(buffer.sample())
    start = time.perf_counter()
    for _ in range(updates):
        agent.update(buffer.sample())
    return updates / (time.perf_counter() - start)


def _trainer_rate(net: str, episodes: int, envs: int) -> float:
    """Environment steps per second of a real ``abts-train`` run (paper preset), from its metrics.csv."""
    import csv
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "abts.train", "--net", net, "--episodes", str(episodes), "--seed", "0",
               "--out", f"{out}/run", "--envs", str(envs), "--eval-every", "0"]
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
        rows = list(csv.DictReader(open(f"{out}/run/metrics.csv")))
    steps = sum(int(r["steps"]) for r in rows)
    return steps / float(rows[-1]["wall_clock_s"])


def _sb3_rate(net: str, steps: int) -> float:
    """Stable-Baselines3's DDPG on the same abts environment, networks, buffer and minibatch."""
    import torch
    from stable_baselines3 import DDPG as SB3DDPG
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    from abts.env import AbtsEnv

    import numpy as np

    torch.set_num_threads(1)
    env = AbtsEnv(net=net)
    hidden = [400, 200, 100, 200, 400]
    model = SB3DDPG("MlpPolicy", env, learning_rate=5e-5, buffer_size=20_000, batch_size=16, gamma=0.99, tau=0.001,
                    train_freq=1, gradient_steps=1, learning_starts=100, seed=0, device="cpu",
                    action_noise=OrnsteinUhlenbeckActionNoise(np.zeros(1), 0.2 * np.ones(1)),
                    policy_kwargs=dict(net_arch=dict(pi=hidden, qf=hidden), activation_fn=torch.nn.LeakyReLU))
    model.learn(total_timesteps=200)  # warm-up: past learning_starts
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def _highway_rate(seconds: float) -> float:
    """highway-env's intersection-v1: simulated seconds per wall-clock second (random actions)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers its environments)

    env = gym.make("intersection-v1")
    env.reset(seed=0)
    policy_hz = env.unwrapped.config["policy_frequency"]
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            env.reset()
    return steps / policy_hz / (time.perf_counter() - start)


def measure_train(options) -> dict:
    figures = {f"{name}_updates_per_s (no env)": best_rate(lambda n, p=preset_name: _in_subprocess("_update_rate", n, p), 3000,
                                                          options.repeats)
               for name, preset_name in (("ddpg", "paper"), ("td3", "td3"))}
    for envs in (1, 8):
        try:
            figures[f"trainer_K{envs}_env_steps_per_s"] = _in_subprocess("_trainer_rate", options.net, options.train_episodes, envs)
        except subprocess.CalledProcessError as err:
            print(f"trainer with --envs {envs}: not measured ({err.stderr.strip().splitlines()[-1] if err.stderr else err})")
    return figures


def measure_peers(options) -> dict:
    figures = {}
    try:
        figures["sb3_ddpg_env_steps_per_s"] = _in_subprocess("_sb3_rate", options.net, 2000)
    except subprocess.CalledProcessError as err:
        print(f"Stable-Baselines3: not measured (pip install -e '.[bench]'): {err.stderr.strip().splitlines()[-1]}")
    try:
        figures["highway_env_intersection_sim_s_per_wall_s"] = _in_subprocess("_highway_rate", 10.0)
    except subprocess.CalledProcessError as err:
        print(f"highway-env: not measured (pip install -e '.[bench]'): {err.stderr.strip().splitlines()[-1]}")
    return figures


def ratios(figures: dict) -> dict:
    bare = figures.get("bare_libsumo_steps_per_s")
    out = {}
    if bare:
        for key in ("env_steps_per_s", *[k for k in figures if k.startswith("vector_env")]):
            if key in figures:
                out[f"{key.removesuffix('_steps_per_s').removesuffix('_scenario')} / bare"] = figures[key] / bare
    sb3 = figures.get("sb3_ddpg_env_steps_per_s")
    for key in ("trainer_K1_env_steps_per_s", "trainer_K8_env_steps_per_s"):
        if sb3 and key in figures:
            out[f"{key.removesuffix('_env_steps_per_s')} / sb3_ddpg"] = figures[key] / sb3
    if "shield_us_per_step" in figures:
        out["shield / env step"] = figures["shield_us_per_step"] / figures["env_us_per_step"]
        out["shield / (env step + policy)"] = figures["shield_us_per_step"] / (figures["env_us_per_step"]
                                                                               + figures["policy_us_per_step"])
    highway = figures.get("highway_env_intersection_sim_s_per_wall_s")
    if highway and "env_steps_per_s" in figures:
        out["abts_env_sim_s_per_wall_s"] = figures["env_steps_per_s"] * 0.1
        out["abts env / highway-env (simulated s per wall s)"] = figures["env_steps_per_s"] * 0.1 / highway
    return out


def machine() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine()}


def main(options) -> int:
    groups = set(options.only or ["env", "train", "peers", "shield"])
    figures: dict = {}
    if "env" in groups:
        figures |= measure_env(options)
    if "train" in groups:
        figures |= measure_train(options)
    if "peers" in groups:
        figures |= measure_peers(options)
    if "shield" in groups:
        figures |= measure_shield(options)
    print(f"machine: {json.dumps(machine())}")
    print(f"network: {options.net}")
    width = max(len(k) for k in figures) if figures else 10
    for key, value in figures.items():
        print(f"{key:<{width}}  {value:12,.0f}" if abs(value) >= 10 else f"{key:<{width}}  {value:12.3f}")
    for key, value in ratios(figures).items():
        print(f"{key:<{width}}  {value:12.2f}")
    if options.json:
        options.json.write_text(json.dumps({"machine": machine(), "figures": figures, "ratios": ratios(figures)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(get_options()))
