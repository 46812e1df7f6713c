#!/usr/bin/env python3
"""Speed of abts, measured side by side in one run on this machine.

    python tools/bench.py                 # everything available
    python tools/bench.py --only env      # simulation figures only
    python tools/bench.py --only train --only switch --repeats 1   # updates, trainer runs, network switches
    python tools/bench.py --steps 20000 --net sumo_nets/static_obstacle.net.xml

Prints, each beside what bounds it: steps per second of a bare libsumo loop (two cars per copy,
reading position, speed and angle, commanding an acceleration: the floor of any SUMO environment;
for K copies, on the vectorised environment's network), of the single Gymnasium environment and of
the vectorised one (K copies in one simulation, in scenario-steps), where a step of each goes (the
stepper's libsumo calls against abts's arithmetic) and SUMO's step with every car read by plain
getters against subscriptions; the update of each preset (``paper``'s DDPG, ``td3`` on its
``invariant`` observation of 110 inputs and on the paper's 40; by hand and through autograd) beside
its floors, the matrix products' FLOPs at the measured matmul rate and the memory-bound kernels
(Adam, soft update) timed alone; what a new episode costs when it switches networks (a SUMO restart,
as :class:`abts.envs.network_choice.NetworkChoice` does) against one on the same network; a critic pass for
three seeds stacked (``baddbmm``) against three separate ones; real ``abts-train`` runs at one and
two torch threads; whole runs of ``--peer-episodes`` episodes of ``abts-train`` and of
Stable-Baselines3's DDPG on the same environment, networks, buffer and minibatch, interleaved;
highway-env's ``intersection-v1`` (both from the ``bench`` extra: ``pip install -e '.[bench]'``);
and the ratios between them. Each figure is the best of ``--repeats`` runs, since a noisy machine
only ever slows a run down; an update's figures are all from its quietest run. The runs are
interleaved, each round running every measurement once, so that the figures a ratio compares met the
same spells of the machine's noise.
"""

from __future__ import annotations

import argparse
import importlib.util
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
    parser.add_argument(
        "--only",
        choices=["env", "train", "peers", "shield", "switch"],
        action="append",
        help="restrict to some groups (repeatable; default all)",
    )
    parser.add_argument("--train-episodes", type=int, default=60, help="episodes of the measured abts-train runs")
    parser.add_argument(
        "--peer-episodes", type=int, default=300, help="episodes of each whole run set beside Stable-Baselines3's"
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    return parser.parse_args(args)


# -- each measurement runs in a fresh subprocess: libsumo holds one simulation per process ---------


def _bare_loop(net: str, steps: int, copies: int = 1) -> float:
    """Scenario-steps per second of libsumo alone: per copy two cars, the ego commanded, both read.

    With ``copies`` > 1, on the vectorised environment's network of that many copies (one simulation),
    so that the rate is the SUMO part's bound for :class:`abts.envs.vector.AbtsVectorEnv` of that K.
    """
    import libsumo

    if copies > 1:
        from abts.envs.vector import copies_network

        net = str(copies_network(net, None, copies)[0])
    position, speed, angle = libsumo.vehicle.getPosition, libsumo.vehicle.getSpeed, libsumo.vehicle.getAngle
    rou = net.replace(".net.xml", ".rou.xml")
    libsumo.start(
        [
            "sumo",
            "-n",
            net,
            "-r",
            rou,
            "--step-length",
            "0.1",
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--collision.action",
            "warn",
            "--collision.check-junctions",
            "true",
            "--emergency-insert",
            "true",
        ]
    )
    routes = libsumo.route.getIDList()  # copy i's routes end in ".i" (copy 0: no suffix)
    pairs = []
    for i in range(copies):
        mine = [r for r in routes if (r.rsplit(".", 1)[1] if "." in r else "0") == str(i)]
        pairs.append((f"ego.{i}", mine[0], f"other.{i}", mine[-1]))
    egos = [pair[0] for pair in pairs]
    cars = [car for pair in pairs for car in (pair[0], pair[2])]

    def place():
        for vehicle in libsumo.vehicle.getIDList():
            libsumo.vehicle.remove(vehicle)
        for ego, ego_route, other, other_route in pairs:
            for vehicle, route, pos in (
                (ego, ego_route, "10"),
                (other, other_route, "40" if other_route != ego_route else "80"),
            ):
                libsumo.vehicle.add(vehicle, route, departPos=pos, departSpeed="10")
                libsumo.vehicle.setParameter(vehicle, "insertionChecks", "none")
                libsumo.vehicle.setSpeedMode(vehicle, 32)
        libsumo.simulationStep()

    place()
    rounds = max(1, steps // copies)
    start = time.perf_counter()
    for i in range(rounds):
        if i % 50 == 49:  # an episode boundary every 5 s, as in the environments
            place()
        for ego in egos:
            libsumo.vehicle.setAcceleration(ego, -0.5, 0.1)
        libsumo.simulationStep()
        for vehicle in cars:  # plain getters: cheaper than subscriptions in libsumo
            position(vehicle), speed(vehicle), angle(vehicle)
    rate = rounds * copies / (time.perf_counter() - start)
    libsumo.close()
    return rate


def _single_env(net: str, steps: int) -> float:
    import numpy as np

    from abts.envs.env import AbtsEnv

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

    from abts.envs.vector import AbtsVectorEnv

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


def _timing_stepper(env_core) -> list[float]:
    """Wrap the core's stepper so that the seconds spent in its ``advance`` (libsumo's calls) add up in the list."""
    stepper, spent = env_core.stepper, [0.0]
    advance = stepper.advance

    def timed(*args, **kwargs):
        start = time.perf_counter()
        readings = advance(*args, **kwargs)
        spent[0] += time.perf_counter() - start
        return readings

    stepper.advance = timed
    return spent


def _single_split(net: str, steps: int) -> str:
    """µs per step of :class:`abts.envs.env.AbtsEnv` (resets included) and of its stepper's part in it (JSON), as
    :func:`_vector_split` for one copy."""
    import numpy as np

    from abts.envs.env import AbtsEnv

    env = AbtsEnv(net=net)
    env.reset(seed=0)
    spent, action = _timing_stepper(env.core), np.zeros(1, np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    total = time.perf_counter() - start
    env.close()
    return json.dumps({"round_us": total / steps * 1e6, "stepper_us": spent[0] / steps * 1e6})


def _vector_split(net: str, steps: int, copies: int) -> str:
    """Where a round of :class:`abts.envs.vector.AbtsVectorEnv` goes, in µs (JSON): the stepper's part (placing
    cars, commanding them, SUMO's step and reading every car: libsumo's calls) and the rest (abts's arithmetic:
    rules, reward, history, ``info``).  ``copies`` over the stepper's part is the rate the environment would reach
    if that rest cost nothing: the ceiling of any arithmetic on top of this stepper."""
    import numpy as np

    from abts.envs.vector import AbtsVectorEnv

    env = AbtsVectorEnv(num_envs=copies, net=net)
    env.reset(seed=0)
    spent = _timing_stepper(env.core)
    actions = np.zeros((copies, 1), np.float32)
    rounds = max(1, steps // copies)
    start = time.perf_counter()
    for _ in range(rounds):
        env.step(actions)
    total = time.perf_counter() - start
    env.close()
    return json.dumps({"round_us": total / rounds * 1e6, "stepper_us": spent[0] / rounds * 1e6})


def _reads(net: str, steps: int, copies: int) -> str:
    """µs per round of SUMO's step plus reading position, speed, angle and distance of every car (two per copy, on
    the vectorised environment's network of ``copies``), by plain getters and by subscriptions fetched in one
    ``getAllSubscriptionResults`` call (JSON).  Subscriptions are filled inside the step, so the step is counted."""
    import libsumo
    import numpy as np

    from abts.envs.vector import copies_network

    net = str(copies_network(net, None, copies)[0])
    libsumo.start(
        ["sumo", "-n", net, "-r", net.replace(".net.xml", ".rou.xml"), "--step-length", "0.1"]
        + ["--no-step-log", "true", "--no-warnings", "true", "--collision.action", "warn"]
    )
    routes, cars = libsumo.route.getIDList(), []
    for i in range(copies):
        mine = [r for r in routes if (r.rsplit(".", 1)[1] if "." in r else "0") == str(i)]
        for car, route, depart in ((f"ego.{i}", mine[0], "10"), (f"other.{i}", mine[-1], "40")):
            libsumo.vehicle.add(car, route, departPos=depart, departSpeed="0")
            libsumo.vehicle.setSpeedMode(car, 32)
            libsumo.vehicle.setSpeed(car, 0.2)  # crawl: no car leaves its road during the measurement
            cars.append(car)
    libsumo.simulationStep()
    vehicle, names = (
        libsumo.vehicle,
        (
            libsumo.constants.VAR_POSITION,
            libsumo.constants.VAR_SPEED,
            libsumo.constants.VAR_ANGLE,
            libsumo.constants.VAR_DISTANCE,
        ),
    )

    def getters():
        return (
            np.array([vehicle.getPosition(c) for c in cars]),
            np.array([vehicle.getSpeed(c) for c in cars]),
            np.array([vehicle.getAngle(c) for c in cars]),
            np.array([vehicle.getDistance(c) for c in cars]),
        )

    def subscribed():
        rows = [results[c] for results in (vehicle.getAllSubscriptionResults(),) for c in cars]
        return tuple(np.array([row[name] for row in rows]) for name in names)

    def per_round(read) -> float:
        rounds = max(1, steps // copies)
        start = time.perf_counter()
        for _ in range(rounds):
            libsumo.simulationStep()
            read()
        return (time.perf_counter() - start) / rounds * 1e6

    figures = {"getters_us": per_round(getters)}
    for car in cars:
        vehicle.subscribe(car, list(names))
    figures["subscriptions_us"] = per_round(subscribed)
    libsumo.close()
    return json.dumps(figures)


#: The networks whose episode-switch cost the bench measures (``--only switch``): abts's intersection, one of the
#: generated family and SUMO's own ``cross`` from the eclipse-sumo wheel (found at run time).
SWITCH_NETS = ("intersection", "sumo_nets/family/x090_l1_pri.net.xml", "sumo:cross")


def _switch_net(name: str) -> str:
    if name == "intersection":
        return str(ROOT / "sumo_nets" / "intersection.net.xml")
    if name.startswith("sumo:"):
        from abts.envs.sumo_wheel import sumo_home

        return str(sumo_home() / "tools" / "game" / name.removeprefix("sumo:") / f"{name.removeprefix('sumo:')}.net.xml")
    return str(ROOT / name)


def _switch_cost(name: str, episodes: int = 40, steps: int = 20) -> str:
    """What a new episode costs on one network (JSON, milliseconds per episode): a reset on the network the
    simulation already runs, against a reset that switches to it, as :class:`abts.envs.network_choice.NetworkChoice` does
    when it draws another network (each network's :class:`abts.envs.env.AbtsEnv` owns a simulation; libsumo runs
    one per process, so the switch closes the running one and starts SUMO on the drawn network).  Two
    environments on the same network, reset in turn, make every reset a switch without mixing in a second
    network's cost.  ``steps`` constant-action steps follow each reset (not timed), so that every reset
    replaces cars that drove.  Also: how many SUMO starts a :class:`NetworkChoice` of this network and abts's
    intersection makes over ``episodes`` drawn episodes, against the number of draws that changed network (a
    draw of the network already running must not restart SUMO)."""
    import numpy as np

    import abts.world.stepper as stepper
    from abts.envs.env import AbtsEnv
    from abts.envs.network_choice import NetworkChoice

    net = _switch_net(name)
    action = np.zeros(1, np.float32)

    def play(env) -> None:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break

    def per_reset_ms(envs) -> float:
        spent = 0.0
        for i in range(episodes):
            env = envs[i % len(envs)]
            start = time.perf_counter()
            env.reset()
            spent += time.perf_counter() - start
            play(env)
        return spent / episodes * 1e3

    same = [AbtsEnv(net=net)]
    same[0].reset(seed=0)
    costs = {"same_reset_ms": per_reset_ms(same)}
    same[0].close()
    pair = [AbtsEnv(net=net), AbtsEnv(net=net)]
    pair[0].reset(seed=0), pair[1].reset(seed=1)
    costs["switch_reset_ms"] = per_reset_ms(pair)
    for env in pair:
        env.close()
    starts, real_start = [0], stepper.libsumo.start

    def counting_start(*args, **kwargs):
        starts[0] += 1
        return real_start(*args, **kwargs)

    stepper.libsumo.start = counting_start
    try:
        choice = NetworkChoice(
            [net, _switch_net("intersection")] if name != "intersection" else [net, _switch_net(SWITCH_NETS[1])]
        )
        choice.reset(seed=0)
        starts[0], changes, previous = 0, 0, choice.current
        for _ in range(episodes):
            choice.reset()
            changes += choice.current is not previous
            previous = choice.current
            play(choice)
        choice.close()
    finally:
        stepper.libsumo.start = real_start
    costs |= {"choice_episodes": episodes, "choice_network_changes": changes, "choice_sumo_starts": starts[0]}
    return json.dumps(costs)


def _in_subprocess_text(name: str, *args) -> str:
    code = f"import tools.bench as b; print(b.{name}(*{args!r}))"  # run from ROOT: tools/ is a package there
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return out.stdout.strip().splitlines()[-1]


def _in_subprocess(name: str, *args) -> float:
    return float(_in_subprocess_text(name, *args))


def _shield_cost(net: str, steps: int, name: str = "shield", proposer: str = "pretrained") -> str:
    """Per-step microseconds of the environment step, the proposer's action (the shipped policy, or a built-in such
    as ``full-throttle``, which the filter overrides often) and the safety filter's check of it (``name``: ``shield``
    or ``shield-const``, :data:`abts.control.wrappers.FILTERS`), timed side by side over the same episodes
    (sampled cases); also the share of steps overridden and the filter's mean and worst cost on those (JSON)."""
    import numpy as np

    from abts.control.wrappers import behind_filter
    from abts.envs.env import AbtsEnv
    from abts.envs.observation import RICHEST
    from abts.evaluate.cli import shipped_policy
    from abts.evaluate.runner import make_policy

    env = AbtsEnv(net=net, observation=RICHEST)  # as abts-eval: each policy takes its own layout's features
    source = str(shipped_policy(env.scenario)) if proposer == "pretrained" else proposer
    policy = make_policy(source, env.scenario)
    shield = behind_filter(policy, name, env.scenario).shield
    spent = {"env": 0.0, "policy": 0.0, "shield": 0.0}
    overridden_s = []
    obs, info = env.reset(seed=0)
    policy.reset(None, info)  # a residual policy's rule starts each episode afresh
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
        if overridden:
            overridden_s.append(t2 - t1)
        if terminated or truncated:
            obs, info = env.reset()
            policy.reset(None, info)
    env.close()
    worst = {
        "shield_us_per_overridden_step": float(np.mean(overridden_s)) * 1e6 if overridden_s else 0.0,
        "shield_us_max_step": float(np.max(overridden_s)) * 1e6 if overridden_s else 0.0,
    }
    return json.dumps(
        {f"{key}_us_per_step": value / steps * 1e6 for key, value in spent.items()}
        | {"shield_rate": overrides / steps}
        | worst
    )


# -- the jobs: each a measurement in a fresh subprocess and how its --repeats samples reduce to figures --


def _fastest(name: str):
    return lambda samples: {name: max(samples)}  # a noisy machine only ever slows a run down


def _quietest(prefix: str, key: str):
    """The figures of the sample with the lowest ``key``, whole: its figures side by side."""
    return lambda samples: {f"{prefix}_{k}": v for k, v in min(samples, key=lambda run: run[key]).items()}


def _lowest_each(prefix: str = ""):
    return lambda samples: {f"{prefix}{k}": min(run[k] for run in samples) for k in samples[0]}


def _json_job(name: str, *args):
    return lambda: json.loads(_in_subprocess_text(name, *args))


def env_jobs(options) -> dict:
    net, steps = options.net, options.steps
    jobs = {
        "bare": (lambda: _in_subprocess("_bare_loop", net, steps), _fastest("bare_libsumo_steps_per_s")),
        "env": (lambda: _in_subprocess("_single_env", net, steps), _fastest("env_steps_per_s")),
        "env split": (_json_job("_single_split", net, steps), _quietest("env_K1", "round_us")),
    }
    for k in options.copies:
        jobs[f"bare K{k}"] = (
            lambda k=k: _in_subprocess("_bare_loop", net, steps, k),
            _fastest(f"bare_libsumo_K{k}_scenario_steps_per_s"),
        )
        jobs[f"vector K{k}"] = (
            lambda k=k: _in_subprocess("_vector_env", net, steps, k),
            _fastest(f"vector_env_K{k}_scenario_steps_per_s"),
        )
        jobs[f"vector split K{k}"] = (_json_job("_vector_split", net, steps, k), _quietest(f"vector_env_K{k}", "round_us"))
        jobs[f"reads K{k}"] = (_json_job("_reads", net, steps, k), _lowest_each(f"step_and_read_K{k}_"))
    return jobs


#: The safety filters measured (``P+<name>``) and the proposers they guard: the shipped policy, and full throttle (overridden
#: often: the filter's cost where it works hardest).
SHIELD_RUNS = tuple((name, proposer) for proposer in ("pretrained", "full-throttle") for name in ("shield", "shield-const"))


def shield_jobs(options) -> dict:
    """The safety filter's cost beside the step it guards (the lowest of the samples per figure): the bounded filter
    (``shield``) and the constant-speed one (``shield-const``), each behind the shipped policy and full throttle."""
    jobs = {}
    for name, proposer in SHIELD_RUNS:
        tag = "" if (name, proposer) == ("shield", "pretrained") else f"{name}_{proposer}_".replace("-", "_")
        jobs[f"{name} {proposer}"] = (_json_job("_shield_cost", options.net, options.steps, name, proposer), _lowest_each(tag))
    return jobs


def switch_jobs(options) -> dict:
    """The episode-switch cost on each of :data:`SWITCH_NETS` (the lowest of the samples per figure; the start
    counts are the same in every sample)."""
    jobs = {}
    for name in SWITCH_NETS:
        tag = Path(name.removeprefix("sumo:")).name.removesuffix(".net.xml")
        jobs[f"switch {tag}"] = (_json_job("_switch_cost", name), _lowest_each(f"switch_{tag}_"))
    return jobs


def update_flops(config, obs_dim: int, batch_size: int) -> float:
    """FLOPs (2 per multiply-add) of the matrix products in one update, the actor's share averaged over the
    policy delay: the target pass, each critic's forward and backward, and the actor step through critic 0 (with
    CAPS's terms the actor's passes run on three row blocks, s, s' and s̃)."""

    def layers(in_dim):
        dims = [in_dim, *config.hidden, config.action_dim]
        return list(zip(dims[:-1], dims[1:]))

    def products(shapes, input_columns=0):  # forward, or a backward's d input (layer 0: only input_columns)
        return sum(2 * batch_size * i * o for i, o in shapes[1:]) + 2 * batch_size * input_columns * shapes[0][1]

    actor, critic = layers(obs_dim), layers(obs_dim + config.action_dim)
    forward = {"actor": products(actor, obs_dim), "critic": products(critic, obs_dim + config.action_dim)}
    target = forward["actor"] + config.critics * forward["critic"]
    critic_step = config.critics * (2 * forward["critic"] + products(critic))  # forward, dW, d input (not layer 0)
    rows = 3 if config.caps else 1
    actor_step = rows * (2 * forward["actor"] + products(actor)) + forward["critic"] + products(critic, config.action_dim)
    return target + critic_step + actor_step / config.policy_delay


def _best_us(fn, calls: int, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls * 1e6)
    return best


def _update_costs(preset_name: str = "paper", updates: int = 1000, threads: int = 1, observation: str | None = None) -> str:
    """One update of a preset's agent (its networks and observation layout, or ``observation`` instead; minibatch
    16, ``threads`` torch threads), by hand and through autograd, beside its floors: the matrix products' FLOPs at
    the matmul rate measured here, and the time of the memory-bound kernels alone (fused Adam of both groups, soft
    update of both targets; JSON, microseconds)."""
    import numpy as np
    import torch

    from abts.agent.backprop import adam_step
    from abts.agent.ddpg import DDPG
    from abts.agent.replay_buffer import ReplayBuffer
    from abts.training.config import preset

    config = preset(preset_name, **({"observation": observation} if observation else {}))
    torch.set_num_threads(threads)  # the floor's matmul rate is measured at the same count
    torch.manual_seed(0)
    agent = DDPG(config.observation_scale(10), config.agent_config(), config.batch_size)
    obs_dim = agent.actor.obs_dim
    buffer = ReplayBuffer(config.buffer_size, obs_dim, 1, config.batch_size, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for _ in range(2000):
        buffer.add(rng.normal(size=obs_dim), rng.uniform(-1, 1, 1), 0.5, rng.normal(size=obs_dim), False)
    costs = {}
    for name, update in (("update_us", agent.update), ("autograd_update_us", agent.update_autograd)):
        for _ in range(100):  # warm-up
            update(buffer.sample())
        costs[name] = _best_us(lambda update=update: update(buffer.sample()), updates // 5)
    costs["sample_us"] = _best_us(buffer.sample, 2000)
    costs["obs_dim"] = obs_dim
    # the matmul rate: the paper's widest product, 16×400 · 400×200, weights stored (in, out) as the update does
    x, w, out = torch.randn(config.batch_size, 400), torch.randn(400, 200), torch.empty(config.batch_size, 200)
    product_us = _best_us(lambda: torch.mm(x, w, out=out), 5000)
    costs["matmul_gflop_per_s"] = 2 * config.batch_size * 400 * 200 / product_us / 1e3
    costs["update_mflop"] = update_flops(agent.config, obs_dim, config.batch_size) / 1e6
    costs["matmul_floor_us"] = costs["update_mflop"] / costs["matmul_gflop_per_s"] * 1e3
    delay = agent.config.policy_delay
    critic_adam = _best_us(lambda: adam_step(agent.critic_optimizer), 2000)
    actor_adam = _best_us(lambda: adam_step(agent.actor_optimizer), 2000)
    targets = agent._target_critic_flat.data, agent._critic_flat.data, agent._target_actor_flat.data, agent._actor_flat.data
    soft = _best_us(lambda: (targets[0].lerp_(targets[1], 1e-3), targets[2].lerp_(targets[3], 1e-3)), 2000)
    costs["memory_floor_us"] = critic_adam + (actor_adam + soft) / delay
    floats = agent._critic_flat.data.numel() + agent._actor_flat.data.numel() / delay  # Adam: p, g, m, v in; p, m, v out
    moved = 7 * 4 * floats + 3 * 4 * (agent._target_critic_flat.data.numel() + agent._target_actor_flat.data.numel()) / delay
    costs["memory_gb_per_s"] = moved / costs["memory_floor_us"] / 1e3
    return json.dumps(costs)


def _stacked_costs(seeds: int = 3, threads: int = 1) -> str:
    """A critic's forward pass for ``seeds`` agents at once: their weights stacked, one ``baddbmm`` per layer,
    against one ``addmm`` per layer and seed (paper networks, minibatch 16; JSON, microseconds): what stacking
    the seeds of one process would gain on the products."""
    import torch

    from abts.agent.actor_critic import PAPER_HIDDEN

    torch.set_num_threads(threads)
    dims = [41, *PAPER_HIDDEN, 1]
    shapes = list(zip(dims[:-1], dims[1:]))
    one = [(torch.randn(o), torch.randn(16, i), torch.randn(i, o), torch.empty(16, o)) for i, o in shapes] * seeds
    stacked = [
        (torch.randn(seeds, 1, o), torch.randn(seeds, 16, i), torch.randn(seeds, i, o), torch.empty(seeds, 16, o))
        for i, o in shapes
    ]

    def separate():
        for bias, x, w, out in one:
            torch.addmm(bias, x, w, out=out)

    def together():
        for bias, x, w, out in stacked:
            torch.baddbmm(bias, x, w, out=out)

    return json.dumps({"separate_us": _best_us(separate, 2000), "stacked_us": _best_us(together, 2000)})


def _trainer_rate(net: str, episodes: int, envs: int, threads: int = 1, preset_name: str = "paper") -> float:
    """Environment steps per second of a real ``abts-train`` run (paper preset, or ``preset_name``; no evaluations),
    from its metrics.csv."""
    import csv
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable,
            "-m",
            "abts.training.train",
            "--net",
            net,
            "--episodes",
            str(episodes),
            "--seed",
            "0",
            "--out",
            f"{out}/run",
            "--envs",
            str(envs),
            "--eval-every",
            "0",
            "--torch-threads",
            str(threads),
            "--preset",
            preset_name,
        ]
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
        rows = list(csv.DictReader(open(f"{out}/run/metrics.csv")))
    steps = sum(int(r["steps"]) for r in rows)
    return steps / float(rows[-1]["wall_clock_s"])


def _sb3_rate(net: str, episodes: int, threads: int = 1) -> float:
    """Environment steps per second of a whole Stable-Baselines3 DDPG run of ``episodes`` episodes on the environment
    ``abts-train --preset paper`` trains on, with the paper preset's networks, buffer, minibatch, learning start and
    OU noise, one update per step (SB3 takes one learning rate: the critic's), to set beside :func:`_trainer_rate` of
    the same episodes."""
    import numpy as np
    import torch
    from stable_baselines3 import DDPG as SB3DDPG
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    from abts.envs.env import AbtsEnv
    from abts.training.config import preset

    paper = preset("paper")
    torch.set_num_threads(threads)
    env = AbtsEnv(net=net, zone=paper.zone, observation=paper.observation)
    model = SB3DDPG(
        "MlpPolicy",
        env,
        learning_rate=paper.critic_lr,
        buffer_size=paper.buffer_size,
        batch_size=paper.batch_size,
        gamma=paper.gamma,
        tau=paper.tau,
        train_freq=1,
        gradient_steps=paper.updates_per_step,
        learning_starts=paper.learning_starts,
        seed=0,
        device="cpu",
        action_noise=OrnsteinUhlenbeckActionNoise(np.zeros(1), paper.ou_sigma * np.ones(1), theta=paper.ou_theta),
        policy_kwargs=dict(net_arch=dict(pi=list(paper.hidden), qf=list(paper.hidden)), activation_fn=torch.nn.LeakyReLU),
    )
    start = time.perf_counter()
    model.learn(total_timesteps=10**9, callback=StopTrainingOnMaxEpisodes(episodes))
    rate = model.num_timesteps / (time.perf_counter() - start)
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


#: The updates measured: figure prefix, preset, torch threads, observation layout (None: the preset's).  ``td3`` is
#: the preset as shipped (the ``invariant`` layout, 110 inputs); ``td3_obs40`` the same agent on the paper's 40
#: inputs (the ``td3`` row of the bench before the preset changed layout); ``residual`` the shipped recipe (``td3``
#: with CAPS's terms) and ``residual_fast`` the same on `make train`'s 128 × 128 networks.
UPDATES = (
    ("paper", "paper", 1, None),
    ("td3", "td3", 1, None),
    ("td3_obs40", "td3", 1, "paper"),
    ("paper_t2", "paper", 2, None),
    ("residual", "residual", 1, None),
    ("residual_fast", "residual-fast", 1, None),
)


def train_jobs(options) -> dict:
    jobs = {
        f"update {name}": (_json_job("_update_costs", preset_name, 1000, threads, observation), _quietest(name, "update_us"))
        for name, preset_name, threads, observation in UPDATES
    }
    for threads in (1, 2):
        jobs[f"stacked t{threads}"] = (
            _json_job("_stacked_costs", 3, threads),
            _lowest_each(f"critic_pass_3_seeds_t{threads}_"),
        )
    for envs, threads in ((1, 1), (1, 2), (8, 1)):
        jobs[f"abts-train K{envs} t{threads}"] = (
            lambda envs=envs, threads=threads: _in_subprocess(
                "_trainer_rate", options.net, options.train_episodes, envs, threads
            ),
            _fastest(f"trainer_K{envs}_t{threads}_env_steps_per_s"),
        )
    for name in ("residual", "residual-fast"):  # as `make train-full` and `make train` run them (without evaluations)
        jobs[f"abts-train {name} K1 t1"] = (
            lambda name=name: _in_subprocess("_trainer_rate", options.net, options.train_episodes, 1, 1, name),
            _fastest(f"trainer_{name.replace('-', '_')}_K1_t1_env_steps_per_s"),
        )
    return jobs


def peer_jobs(options) -> dict:
    """Stable-Baselines3 and highway-env, from the ``bench`` extra (left out, with a note, when missing)."""
    jobs = {}
    for module, what in (("stable_baselines3", "Stable-Baselines3"), ("highway_env", "highway-env")):
        if importlib.util.find_spec(module) is None:
            print(f"{what}: not measured (pip install -e '.[bench]')")
    if importlib.util.find_spec("stable_baselines3") is not None:  # whole runs of the same episodes, interleaved
        episodes = options.peer_episodes
        jobs["abts-train whole run"] = (
            lambda: _in_subprocess("_trainer_rate", options.net, episodes, 1, 1),
            _fastest("trainer_run_t1_env_steps_per_s"),
        )
        jobs["sb3 whole run"] = (
            lambda: _in_subprocess("_sb3_rate", options.net, episodes, 1),
            _fastest("sb3_ddpg_run_t1_env_steps_per_s"),
        )
    if importlib.util.find_spec("highway_env") is not None:
        jobs["highway-env"] = (
            lambda: _in_subprocess("_highway_rate", 10.0),
            _fastest("highway_env_intersection_sim_s_per_wall_s"),
        )
    return jobs


def measure(jobs: dict, repeats: int) -> dict:
    """Every job once per round, ``repeats`` rounds: each figure's samples are spread over the whole run, so
    that the figures a ratio compares met the same spells of a noisy machine."""
    samples: dict[str, list] = {name: [] for name in jobs}
    for round_ in range(repeats):
        for name, (job, _) in jobs.items():
            print(f"round {round_ + 1}/{repeats}: {name}", file=sys.stderr, flush=True)
            samples[name].append(job())
    figures = {}
    for name, (_, reduce) in jobs.items():
        figures |= reduce(samples[name])
    return figures


def _env_ratios(figures: dict) -> dict:
    """The simulation's ratios: each environment against the bare loops, and where a vectorised round goes."""
    bare = figures.get("bare_libsumo_steps_per_s")
    rates = [k for k in figures if k.startswith(("vector_env", "bare_libsumo_K")) and k.endswith("_steps_per_s")]
    out = {}
    if bare:
        for key in ("env_steps_per_s", *rates):
            if key in figures:
                out[f"{key.removesuffix('_steps_per_s').removesuffix('_scenario')} / bare"] = figures[key] / bare
    for k in (k for k in rates if k.startswith("vector_env_K")):  # against SUMO's own loop of the same K copies
        copies = k.removeprefix("vector_env_K").split("_")[0]
        if f"bare_libsumo_K{copies}_scenario_steps_per_s" in figures:
            out[f"vector_env_K{copies} / bare_libsumo_K{copies}"] = (
                figures[k] / figures[f"bare_libsumo_K{copies}_scenario_steps_per_s"]
            )
    for k in (k for k in figures if k.startswith(("vector_env_K", "env_K")) and k.endswith("_stepper_us")):
        name = k.removesuffix("_stepper_us")
        copies = int(name.rsplit("_K", 1)[1])
        out[f"{name} stepper share of a round"] = figures[k] / figures[f"{name}_round_us"]
        if bare:  # the rate with abts's arithmetic at zero cost, against the bare single loop
            out[f"{name} ceiling (stepper alone) / bare"] = copies / figures[k] * 1e6 / bare
    for k in (k for k in figures if k.startswith("step_and_read_K") and k.endswith("_subscriptions_us")):
        copies = k.removeprefix("step_and_read_K").split("_")[0]
        out[f"reads K{copies}: subscriptions / getters"] = figures[k] / figures[f"step_and_read_K{copies}_getters_us"]
    return out


def ratios(figures: dict) -> dict:
    out = _env_ratios(figures)
    for preset_name in (name for name, *_ in UPDATES):
        if f"{preset_name}_update_us" in figures:
            update, floor = figures[f"{preset_name}_update_us"], figures[f"{preset_name}_matmul_floor_us"]
            out[f"{preset_name} update / matmul floor"] = update / floor
            out[f"{preset_name} update / (matmul + memory floor)"] = update / (
                floor + figures[f"{preset_name}_memory_floor_us"]
            )
            out[f"{preset_name} autograd update / update"] = figures[f"{preset_name}_autograd_update_us"] / update
    for threads in (1, 2):
        if f"critic_pass_3_seeds_t{threads}_stacked_us" in figures:
            out[f"3 seeds stacked / separate, t{threads}"] = (
                figures[f"critic_pass_3_seeds_t{threads}_stacked_us"] / figures[f"critic_pass_3_seeds_t{threads}_separate_us"]
            )
    if "sb3_ddpg_run_t1_env_steps_per_s" in figures:  # whole runs of the same episodes, one thread each
        out["trainer_run / sb3_ddpg_run"] = (
            figures["trainer_run_t1_env_steps_per_s"] / figures["sb3_ddpg_run_t1_env_steps_per_s"]
        )
    if "shield_us_per_step" in figures:
        out["shield / env step"] = figures["shield_us_per_step"] / figures["env_us_per_step"]
        out["shield / (env step + policy)"] = figures["shield_us_per_step"] / (
            figures["env_us_per_step"] + figures["policy_us_per_step"]
        )
    for key in [k for k in figures if k.startswith("switch_") and k.endswith("_switch_reset_ms")]:
        tag = key.removeprefix("switch_").removesuffix("_switch_reset_ms")
        out[f"switch / same-network reset, {tag}"] = figures[key] / figures[f"switch_{tag}_same_reset_ms"]
    highway = figures.get("highway_env_intersection_sim_s_per_wall_s")
    if highway and "env_steps_per_s" in figures:
        out["abts_env_sim_s_per_wall_s"] = figures["env_steps_per_s"] * 0.1
        out["abts env / highway-env (simulated s per wall s)"] = figures["env_steps_per_s"] * 0.1 / highway
    return out


def machine() -> dict:
    import torch

    model = next(
        (line.split(":", 1)[1].strip() for line in _read("/proc/cpuinfo").splitlines() if line.startswith("model name")),
        platform.processor() or platform.machine(),
    )
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "processor": model,
        "torch": torch.__version__,
        "blas": "mkl" if torch.backends.mkl.is_available() else "other",
    }


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError:
        return ""


def main(options) -> int:
    groups = set(options.only or ["env", "train", "peers", "shield", "switch"])
    builders = {"env": env_jobs, "train": train_jobs, "peers": peer_jobs, "shield": shield_jobs, "switch": switch_jobs}
    jobs = {}
    for group, build in builders.items():
        if group in groups:
            jobs |= build(options)
    figures = measure(jobs, options.repeats)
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
