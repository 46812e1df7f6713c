"""``abts-train``: DDPG on an abts scenario, with a run folder, checkpoints and resume.

    abts-train --net sumo_nets/intersection.net.xml            # paper preset, 2000 episodes
    abts-train --net sumo_nets/stop_sign.net.xml --episodes 300 --seed 3 --out runs/try
    abts-train --resume runs/try                               # after a kill or Ctrl-C
    abts-train --net sumo_nets/stop_sign.net.xml --init-from runs/try --reward-jerk 1 --out runs/fine
                                                               # a new run that starts from runs/try's networks

The run folder holds ``config.json`` (the resolved configuration), ``metrics.csv``
(one row per training episode), ``eval.csv`` (greedy evaluation on a fixed, seeded
case set: outcome rates, return, and abts-eval's comfort figures), ``tb/``
(TensorBoard), ``last.pt`` and ``best.pt`` (checkpoints; ``abts.policy.load`` reads
their ``"policy"`` entry), ``evals/`` (the policy at every evaluation,
``ep<episode>.pt``, 0.9 MB each, for choosing a checkpoint on cases of one's own with
``abts-eval``) and ``reward_curve.png`` (the paper's Figure 3).

Resume is exact.  A checkpoint is taken at an episode boundary and restores the
networks, targets, optimisers, replay buffer, noise and every generator (the
replay's, the noise's, torch's and the environment's ``np_random``); rows that
``metrics.csv`` and ``eval.csv`` gained after it are dropped and recomputed.
So a run killed at any moment and resumed ends with the same rows (apart from
wall-clock columns) and the same weights as one that never stopped.  Every
file except the append-only CSVs is written to a temporary file and renamed.

With ``--envs K`` (K > 1) the copies are mid-episode at a checkpoint; a resumed
run restarts every copy's episode (networks, buffer, noise and case generators
are restored), so it continues correctly but is not bit-identical to an
uninterrupted one.

``--init-from RUN`` starts a new run whose actor, critics and targets are those of
another run's checkpoint (its ``last.pt``, or a ``.pt`` checkpoint such as ``best.pt``):
a fine-tune, e.g. with changed reward weights.  Everything else starts afresh (replay
buffer, optimisers, noise, counters, ``best.pt``); the networks' shape and the
observation scaling must be the source's, the scenario need not be (only the size of its
observation).  ``config.json`` and the checkpoints record the source's path, episode
count, scenario and SHA-256.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import io
import json
import math
import signal
import sys
import time
from collections import Counter, deque
from dataclasses import replace
from datetime import datetime
from pathlib import Path

import numpy as np
import torch

from abts import __version__, atomic
from abts.cases import CaseError, check_fast_share, sample_cases
from abts.config import PRESETS, ConfigError, TrainConfig, field_docs, field_types, flag, parse_field, preset
from abts.ddpg import DDPG
from abts.evaluate.metrics import jerk_rms_mps3, peak_decel_mps2
from abts.network import NetworkError, scenario_path_for
from abts.noise import OrnsteinUhlenbeckNoise
from abts.policy import Policy, PolicyError, describe_scenario
from abts.policy import from_dict as policy_from_dict
from abts.policy import save as save_policy
from abts.replay import ReplayBuffer
from abts.rules import OBS_FEATURES, OUTCOMES
from abts.scenario import Scenario, ScenarioError

PROG = "abts-train"
CHECKPOINT_FORMAT = "abts-train-1"
METRICS_COLUMNS = ("episode", "return", "steps", "outcome", "actor_loss", "critic_loss", "noise_scale", "wall_clock_s",
                   "env_steps_per_s")
WALL_CLOCK_COLUMNS = ("wall_clock_s", "env_steps_per_s")
EVAL_COLUMNS = ("episode", "success_rate", *(f"{o}_rate" for o in OUTCOMES), "mean_return", "mean_steps",
                "jerk_rms_mps3", "peak_decel_p95_mps2")
"""eval.csv; the comfort figures are abts-eval's (mean per-episode RMS jerk, 95th percentile of the peak
deceleration), so a run's curves compare with its evaluations."""
RECENT = 100
"""Episodes the progress bar's outcome rates are taken over."""


class TrainError(ValueError):
    """Bad input to the trainer (paths, run folders); printed as one line."""


# -- command line -----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Train the paper's DDPG braking/throttle controller on an abts SUMO scenario.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    run = parser.add_argument_group("run")
    run.add_argument("--net", help="network made by tools/make_nets.py, e.g. sumo_nets/intersection.net.xml")
    run.add_argument("--scenario", help="scenario file (default: the one the network records)")
    run.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="starting configuration")
    run.add_argument("--out", help="run folder (default: runs/<scenario>__<seed>__<time>)")
    run.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its last.pt")
    run.add_argument("--init-from", metavar="RUN", help="start a new run from the networks of this run's last.pt "
                     "(or of this .pt checkpoint); replay, optimisers and counters start afresh")
    hyper = parser.add_argument_group("configuration (defaults: the paper preset)")
    docs, types = field_docs(), field_types()
    defaults = TrainConfig()
    for name, kind in types.items():
        default = getattr(defaults, name)
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        metavar = "N,N,..." if kind == tuple[int, ...] else name.split("_")[-1].upper()

        def convert(text, kind=kind):
            return parse_field(kind, text)

        convert.__name__ = "integers" if kind == tuple[int, ...] else kind.__name__
        # SUPPRESS: only flags the user gave reach the config, so --resume can tell what was changed.
        hyper.add_argument(flag(name), dest=name, type=convert, default=argparse.SUPPRESS, metavar=metavar,
                           help=f"{docs.get(name, '')} [paper: {shown}]")
    return parser


def _overrides(args: argparse.Namespace) -> dict:
    return {name: getattr(args, name) for name in field_types() if hasattr(args, name)}


# -- files ------------------------------------------------------------------------------------------


def _format(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def check_columns(path: Path, columns: tuple[str, ...]) -> None:
    """A log abts-train appends to must have this abts's columns (a run from an older abts has others)."""
    with path.open(encoding="utf-8") as handle:
        header = tuple(handle.readline().strip().split(","))
    if header != columns:
        raise TrainError(f"{path}: its columns {','.join(header)} are not this abts's {','.join(columns)};"
                         " continue the run with the abts version that started it")


class CsvLog:
    """An append-only CSV; on resume it is cut back to the rows the checkpoint knows about.

    ``fresh``: a run starting at episode 0 writes a new header, whatever a run killed before
    its first checkpoint (possibly by an older abts, with other columns) left in the file.
    """

    def __init__(self, path: Path, columns: tuple[str, ...], fresh: bool = False):
        self.path, self.columns = path, columns
        if fresh or not path.exists():
            atomic.write_bytes(path, (",".join(columns) + "\n").encode())
        check_columns(path, columns)
        self._handle = open(path, "a", encoding="utf-8", newline="")

    def truncate(self, keep) -> list[dict]:
        """Keep the header and the complete rows for which ``keep(row, index)`` holds, in order; return them."""
        self._handle.close()
        lines = self.path.read_text(encoding="utf-8").split("\n")
        kept: list[dict] = []
        text = [",".join(self.columns)]
        for line in lines[1:]:
            values = line.split(",")
            if len(values) != len(self.columns) or not line.strip():
                break  # a row cut short by a kill: it and anything after it are recomputed
            row = dict(zip(self.columns, values))
            if not keep(row, len(kept)):
                break
            kept.append(row)
            text.append(line)
        atomic.write_bytes(self.path, ("\n".join(text) + "\n").encode())
        self._handle = open(self.path, "a", encoding="utf-8", newline="")
        return kept

    def append(self, row: dict) -> None:
        self._handle.write(",".join(_format(row[c]) for c in self.columns) + "\n")  # one write: one line
        self._handle.flush()

    def close(self) -> None:
        self._handle.close()


def eval_policy_path(run: Path, episode: int) -> Path:
    """Where a run keeps the policy it evaluated after ``episode`` training episodes."""
    return run / "evals" / f"ep{episode:05d}.pt"


def plot_reward_curve(path: Path, returns: list[float], title: str, window: int = 50) -> None:
    """Accumulated reward per episode and its moving average (the paper's Figure 3)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5), dpi=100)
    ax = fig.add_subplot()
    episodes = np.arange(1, len(returns) + 1)
    ax.plot(episodes, returns, lw=0.6, alpha=0.5, color="tab:blue", label="return per episode")
    if len(returns) >= 2:
        w = min(window, len(returns))
        ax.plot(episodes[w - 1:], moving_average(returns, w), lw=2, color="tab:red", label=f"moving average ({w} episodes)")
    ax.set_xlabel("episode")
    ax.set_ylabel("accumulated reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=100)


def moving_average(values, window: int = 50) -> np.ndarray:
    """Mean over each run of ``window`` consecutive values (fewer values: one window of all)."""
    w = max(1, min(window, len(values)))
    return np.convolve(np.asarray(values, float), np.ones(w) / w, mode="valid")


# -- the trainer ------------------------------------------------------------------------------------


def observation_scale(scenario: Scenario, config: TrainConfig) -> np.ndarray:
    """Per-input divisor: positions by obs_scale_position_m, velocities by obs_scale_velocity_mps."""
    per_step = [config.obs_scale_position_m] * 2 + [config.obs_scale_velocity_mps] * 2
    assert len(per_step) == OBS_FEATURES
    return np.tile(np.array(per_step, np.float32), scenario.episode.history_steps)


def algorithm_name(config: TrainConfig) -> str:
    """``DDPG`` for the paper's algorithm, ``TD3`` when any of TD3's three changes is on."""
    plain = config.critics == 1 and config.target_noise == 0 and config.policy_delay == 1
    return "DDPG" if plain else "TD3"


def best_key(result: dict, best_by: str) -> tuple:
    """Sort key of an evaluation under TrainConfig.best_by: larger is better."""
    if best_by == "collisions":
        return -result.get("collision_rate", math.inf), result["success_rate"], result["mean_return"]
    return result["success_rate"], result["mean_return"]


def make_agent(obs_dim: int, config: TrainConfig) -> DDPG:
    """The agent a configuration describes: DDPG, or TD3 with its options set."""
    return DDPG(obs_dim, config.hidden, config.actor_lr, config.critic_lr, config.gamma, config.tau,
                critics=config.critics, target_noise=config.target_noise, target_noise_clip=config.target_noise_clip,
                policy_delay=config.policy_delay, pre_activation_weight=config.pre_activation_weight)


class Trainer:
    """One training run in one folder; :meth:`run` trains until the episode count or a stop request."""

    def __init__(self, config: TrainConfig, run: dict, out: Path, checkpoint: dict | None = None, progress: bool = True,
                 init_agent: dict | None = None):
        """``init_agent``: for a new run (no ``checkpoint``), an agent state whose networks it starts from."""
        from abts.env import AbtsEnv

        self.config, self.run_info, self.out, self.progress = config, run, out, progress
        torch.set_num_threads(config.torch_threads)
        torch.manual_seed(config.seed)
        replay_seed, noise_seed = np.random.SeedSequence(config.seed).spawn(2)
        self.vector = config.envs > 1
        reward = config.reward_overrides()
        if self.vector:
            from abts.vector import AbtsVectorEnv

            self.env = AbtsVectorEnv(num_envs=config.envs, net=run["net"], scenario=run["scenario"], sumo_seed=config.seed,
                                     reward=reward, fast_case_share=config.fast_case_share)
        else:
            self.env = AbtsEnv(net=run["net"], scenario=run["scenario"], sumo_seed=config.seed, reward=reward,
                               fast_case_share=config.fast_case_share)
        self.scenario = self.env.scenario
        self.obs_scale = observation_scale(self.scenario, config)
        obs_dim = self.obs_scale.size
        self.agent = make_agent(obs_dim, config)
        if init_agent is not None:  # a new run's start (a resumed run's checkpoint replaces it below)
            self.agent.load_networks(init_agent)  # prepare() checked that they fit
        self.replay = ReplayBuffer(config.buffer_size, obs_dim, 1, config.batch_size, np.random.default_rng(replay_seed))
        self.noise = OrnsteinUhlenbeckNoise(config.envs, config.ou_theta, config.ou_sigma, config.ou_dt, np.random.default_rng(noise_seed))
        self.eval_cases = sample_cases(self.scenario, config.eval_cases, config.eval_seed)
        self.episodes_done = 0
        self.env_steps = 0
        self.updates = 0
        self.wall_clock_s = 0.0
        self.best = {"success_rate": -1.0, "collision_rate": 1.0, "mean_return": -math.inf, "episode": 0}
        self.env_rng_state = None  # None until the first reset seeds the environment
        self.stop_requested = False
        self._vector_fresh = True  # the copies need a reset before the next training step
        if checkpoint is not None:
            self._restore(checkpoint)
        fresh = checkpoint is None  # prepare() let a fresh start into a folder only if nothing was trained there
        self.metrics = CsvLog(out / "metrics.csv", METRICS_COLUMNS, fresh)
        self.eval_log = CsvLog(out / "eval.csv", EVAL_COLUMNS, fresh)
        (out / "evals").mkdir(exist_ok=True)
        done = self.episodes_done
        rows = self.metrics.truncate(lambda row, i: i < done)
        if len(rows) != done:
            raise TrainError(f"{out / 'metrics.csv'}: has {len(rows)} complete rows, the checkpoint {done} episodes")
        self.eval_log.truncate(lambda row, i: int(row["episode"]) <= done)
        self.returns = [float(r["return"]) for r in rows]
        self.outcomes = deque((r["outcome"] for r in rows[-RECENT:]), maxlen=RECENT)
        self.last_eval: dict | None = None
        from torch.utils.tensorboard import SummaryWriter

        # purge_step drops TensorBoard events written after the checkpoint (they are recomputed).
        self.tb = SummaryWriter(str(out / "tb"), purge_step=done)

    # -- checkpoints --

    def policy(self) -> Policy:
        info = {**self.config.to_dict(), "net": self.run_info["net"], "scenario": self.run_info["scenario"]}
        return Policy(self.agent.actor, self.obs_scale, describe_scenario(self.scenario), info)

    def checkpoint(self) -> dict:
        return {
            "format": CHECKPOINT_FORMAT,
            "policy": self.policy().to_dict(),
            "config": self.config.to_dict(),
            "run": self.run_info,
            "episodes_done": self.episodes_done,
            "env_steps": self.env_steps,
            "updates": self.updates,
            "wall_clock_s": self.wall_clock_s,
            "best": dict(self.best),
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "noise": self.noise.state_dict(),
            "rng": {"torch": torch.get_rng_state(), "env": self.env_rng_state},
        }

    def save(self, name: str = "last.pt") -> None:
        self.tb.flush()
        atomic.torch_save(self.checkpoint(), self.out / name)

    def _restore(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        self.replay.load_state_dict(state["replay"])
        self.noise.load_state_dict(state["noise"])
        torch.set_rng_state(state["rng"]["torch"])
        self.env_rng_state = state["rng"]["env"]
        self.episodes_done, self.env_steps, self.updates = state["episodes_done"], state["env_steps"], state["updates"]
        self.wall_clock_s, self.best = state["wall_clock_s"], dict(state["best"])
        if self.env_rng_state is not None:
            for rng, saved in zip(self._env_rngs(), self.env_rng_state if self.vector else [self.env_rng_state]):
                rng.bit_generator.state = saved

    def _env_rngs(self) -> list[np.random.Generator]:
        """The generators the environment samples cases from (one per copy)."""
        if self.vector:
            return self.env.case_rngs
        if self.env._np_random is None:
            self.env.np_random = np.random.Generator(np.random.PCG64())
        return [self.env.np_random]

    def _save_env_rngs(self) -> None:
        states = [rng.bit_generator.state for rng in self._env_rngs()]
        self.env_rng_state = states if self.vector else states[0]

    # -- acting --

    def noise_scale(self, episode: int) -> float:
        c = self.config
        return max(c.noise_scale_min, c.noise_scale * c.noise_decay**episode)

    def explore(self, greedy: np.ndarray, scale: float, steps_taken: int = 0) -> np.ndarray:
        """The action to try: uniformly random during the warm-up, else μ(s) plus scaled OU noise.

        ``steps_taken``: environment steps of the current episode not yet counted in ``env_steps``.
        The OU process advances either way; the warm-up's uniform draws come from its generator too.
        """
        noise = self.noise()
        if self.env_steps + steps_taken < self.config.random_steps:
            return self.noise.rng.uniform(-1.0, 1.0, np.shape(greedy)).astype(np.float32)
        return np.clip(greedy + scale * noise, -1.0, 1.0).astype(np.float32)

    def train_episode(self) -> dict:
        c, agent, replay, env = self.config, self.agent, self.replay, self.env
        episode = self.episodes_done
        scale = self.noise_scale(episode)
        self.noise.reset()
        start = time.perf_counter()
        obs, info = env.reset(seed=c.seed if episode == 0 else None)
        obs = obs / self.obs_scale
        ready = max(c.learning_starts, c.batch_size)
        total, steps = 0.0, 0
        while True:
            action = self.explore(agent.act(obs), scale, steps)
            next_obs, reward, terminated, truncated, info = env.step(action)
            next_obs = next_obs / self.obs_scale
            # Truncation is not stored: a time limit keeps bootstrapping (abts.replay).
            replay.add(obs, action, reward, next_obs, terminated)
            if len(replay) >= ready:
                for _ in range(c.updates_per_step):
                    agent.update(replay.sample())
                self.updates += c.updates_per_step
            total += reward
            steps += 1
            obs = next_obs
            if terminated or truncated:
                break
        self.env_steps += steps
        self._save_env_rngs()
        elapsed = time.perf_counter() - start
        self.wall_clock_s += elapsed
        actor_loss, critic_loss = agent.read_losses()
        self.episodes_done += 1
        return {"episode": self.episodes_done, "return": float(total), "steps": steps, "outcome": info["outcome"],
                "actor_loss": actor_loss, "critic_loss": critic_loss, "noise_scale": float(scale),
                "wall_clock_s": round(self.wall_clock_s, 3), "env_steps_per_s": round(steps / elapsed, 1)}

    def vector_episodes(self):
        """Rows of the episodes that K copies finish, stepping them together (one batched actor call per step).

        Gymnasium's NEXT_STEP autoreset: the step after a copy's episode ends starts its next
        episode (its action is ignored); that step is not a transition and is not stored.
        After an evaluation every copy starts afresh (partial episodes are dropped, their
        transitions kept).  One update per environment step, so K updates per vector step.
        """
        c, agent, replay, env, k = self.config, self.agent, self.replay, self.env, self.config.envs
        ready = max(c.learning_starts, c.batch_size)
        while True:
            if self._vector_fresh:
                obs, _ = env.reset(seed=c.seed if self.env_rng_state is None else None)
                obs = obs / self.obs_scale
                starting = np.zeros(k, bool)
                returns, steps = np.zeros(k), np.zeros(k, np.int64)
                born_s, born_steps = np.full(k, time.perf_counter()), np.full(k, self.env_steps)
                self.noise.reset()
                self._vector_fresh = False
            tick = time.perf_counter()
            scale = self.noise_scale(self.episodes_done)
            actions = self.explore(agent.act(obs)[:, 0], scale)
            next_obs, reward, terminated, truncated, info = env.step(actions[:, None])
            next_obs = next_obs / self.obs_scale
            live = ~starting
            replay.add_batch(obs[live], actions[live], reward[live], next_obs[live], terminated[live])
            n_live = int(live.sum())
            if len(replay) >= ready:
                for _ in range(c.updates_per_step * n_live):
                    agent.update(replay.sample())
                self.updates += c.updates_per_step * n_live
            self.env_steps += n_live
            returns[live] += reward[live]
            steps[live] += 1
            now = time.perf_counter()
            self.wall_clock_s += now - tick
            ended = np.flatnonzero((terminated | truncated) & live)
            self.noise.reset(starting)  # copies whose new episode began this step start the noise afresh
            starting[:] = False
            if len(ended):
                actor_loss, critic_loss = agent.read_losses()
                self._save_env_rngs()
                for i in ended:
                    self.episodes_done += 1
                    rate = (self.env_steps - born_steps[i]) / max(now - born_s[i], 1e-9)
                    yield {"episode": self.episodes_done, "return": float(returns[i]), "steps": int(steps[i]),
                           "outcome": str(info["outcome"][i]), "actor_loss": actor_loss, "critic_loss": critic_loss,
                           "noise_scale": float(scale), "wall_clock_s": round(self.wall_clock_s, 3),
                           "env_steps_per_s": round(float(rate), 1)}
                    # An evaluation between these rows restarts the copies (at the loop's top);
                    # the rows already ended are complete episodes and are all given.
                starting[ended] = True
                returns[ended], steps[ended] = 0.0, 0
                born_s[ended], born_steps[ended] = now, self.env_steps
            obs = next_obs

    def evaluate(self) -> dict:
        """Greedy (noise-free) episodes on the fixed case set; the training generators are not touched."""
        if self.vector:
            return self._evaluate_vector()
        counts, returns, lengths, accels = Counter(), [], [], []
        for case in self.eval_cases:
            obs, info = self.env.reset(options={"case": case})
            total, steps, done, accel = 0.0, 0, False, [info["acceleration_mps2"]]
            while not done:
                obs, reward, terminated, truncated, info = self.env.step(self.agent.act(obs / self.obs_scale))
                total += reward
                steps += 1
                accel.append(info["acceleration_mps2"])
                done = terminated or truncated
            counts[info["outcome"]] += 1
            returns.append(total)
            lengths.append(steps)
            accels.append(accel)
        return self._eval_result(counts, returns, lengths, accels)

    def _evaluate_vector(self) -> dict:
        """The case set in chunks of K copies; copies past the set's end repeat its last case (not counted).

        Copies that finish before the chunk's slowest are autoreset by the vector env, which samples
        from the training generators: their states are put back afterwards.
        """
        k, counts, returns, lengths, accels = self.config.envs, Counter(), [], [], []
        saved = [rng.bit_generator.state for rng in self.env.case_rngs]
        self._vector_fresh = True
        for start in range(0, len(self.eval_cases), k):
            chunk = self.eval_cases[start:start + k]
            obs, info = self.env.reset(options={"cases": chunk + [chunk[-1]] * (k - len(chunk))})
            total, steps = np.zeros(k), np.zeros(k, np.int64)
            done = np.zeros(k, bool)
            accel = [[a] for a in info["acceleration_mps2"]]
            while not done[: len(chunk)].all():
                obs, reward, terminated, truncated, info = self.env.step(self.agent.act(obs / self.obs_scale))
                total[~done] += reward[~done]
                steps[~done] += 1
                for i in np.flatnonzero(~done):
                    accel[i].append(info["acceleration_mps2"][i])
                for i in np.flatnonzero((terminated | truncated) & ~done):
                    done[i] = True
                    if i < len(chunk):
                        counts[str(info["outcome"][i])] += 1
            returns += total[: len(chunk)].tolist()
            lengths += steps[: len(chunk)].tolist()
            accels += accel[: len(chunk)]
        for rng, state in zip(self.env.case_rngs, saved):
            rng.bit_generator.state = state
        return self._eval_result(counts, returns, lengths, accels)

    def _eval_result(self, counts: Counter, returns: list, lengths: list, accels: list) -> dict:
        n, step_s = len(self.eval_cases), self.scenario.episode.step_s
        return {"episode": self.episodes_done, "success_rate": counts["safe"] / n,
                **{f"{o}_rate": counts[o] / n for o in OUTCOMES},
                "mean_return": float(np.mean(returns)), "mean_steps": float(np.mean(lengths)),
                "jerk_rms_mps3": float(np.mean([jerk_rms_mps3(a, step_s) for a in accels])),
                "peak_decel_p95_mps2": float(np.percentile([peak_decel_mps2(a) for a in accels], 95))}

    # -- the loop --

    def _log_episode(self, row: dict) -> None:
        self.metrics.append(row)
        self.returns.append(row["return"])
        self.outcomes.append(row["outcome"])
        step = row["episode"]
        for key in ("return", "steps", "actor_loss", "critic_loss", "noise_scale", "env_steps_per_s"):
            if not (isinstance(row[key], float) and math.isnan(row[key])):
                self.tb.add_scalar(f"train/{key}", row[key], step)

    def _log_eval(self, result: dict) -> None:
        self.eval_log.append(result)
        self.last_eval = result
        for key, value in result.items():
            if key != "episode":
                self.tb.add_scalar(f"eval/{key}", value, result["episode"])

    def _postfix(self) -> str:
        recent = Counter(self.outcomes)
        n = max(len(self.outcomes), 1)
        mean = np.mean(self.returns[-20:]) if self.returns else float("nan")
        text = f"ret {mean:7.1f} | " + " ".join(f"{o[:4]} {recent[o] / n:4.0%}" for o in OUTCOMES)
        if self.last_eval:
            text += f" | eval safe {self.last_eval['success_rate']:.0%}"
        return text

    def run(self) -> int:
        """Train to ``config.episodes``; 0 when done, 130 when stopped by a signal (checkpoint saved)."""
        from tqdm import tqdm

        c = self.config
        self.save()  # a run killed before its first periodic checkpoint still resumes
        bar = tqdm(total=c.episodes, initial=self.episodes_done, unit="ep", dynamic_ncols=True, mininterval=0.5,
                   disable=not self.progress, file=sys.stderr)
        episodes = self.vector_episodes() if self.vector else iter(self.train_episode, None)
        try:
            while self.episodes_done < c.episodes and not self.stop_requested:
                row = next(episodes)
                self._log_episode(row)
                n = self.episodes_done
                evaluated = c.eval_every > 0 and (n % c.eval_every == 0 or n == c.episodes)
                improved = False
                if evaluated:
                    result = self.evaluate()
                    self._log_eval(result)
                    save_policy(self.policy(), eval_policy_path(self.out, n))
                    if self.best["episode"] == 0 or best_key(result, c.best_by) > best_key(self.best, c.best_by):
                        self.best = {**{k: result[k] for k in ("success_rate", "collision_rate", "mean_return")}, "episode": n}
                        improved = True
                    plot_reward_curve(self.out / "reward_curve.png", self.returns, self._plot_title())
                if evaluated or n % c.checkpoint_every == 0 or n == c.episodes or self.stop_requested:
                    self.save()
                if improved:
                    self.save("best.pt")  # after last.pt: a kill between the two is mended on resume (repair_best)
                bar.update(1)
                bar.set_postfix_str(self._postfix(), refresh=False)
        finally:
            bar.close()
        if self.best["episode"] == 0:
            self.save("best.pt")  # no evaluation ran: the latest policy is the best known
        plot_reward_curve(self.out / "reward_curve.png", self.returns, self._plot_title())
        self.tb.flush()
        return 130 if self.episodes_done < c.episodes else 0

    def _plot_title(self) -> str:
        return f"{self.scenario.name}: {algorithm_name(self.config)}, seed {self.config.seed}"

    def close(self) -> None:
        self.metrics.close()
        self.eval_log.close()
        self.tb.close()
        self.env.close()


# -- main -------------------------------------------------------------------------------------------


def _read_checkpoint(path: Path, data: bytes | None = None):
    """The object in a checkpoint file (``data``: its bytes, if already read)."""
    try:
        return torch.load(io.BytesIO(data) if data is not None else path, map_location="cpu", weights_only=False)
    except Exception as err:  # a foreign or damaged file; torch raises many kinds
        raise TrainError(f"{path}: cannot read checkpoint ({type(err).__name__}: {err})") from None


def _is_checkpoint(state) -> bool:
    return isinstance(state, dict) and state.get("format") == CHECKPOINT_FORMAT


def _load_checkpoint(run_dir: Path) -> dict:
    path = run_dir / "last.pt"
    if not run_dir.is_dir():
        raise TrainError(f"--resume {run_dir}: no such run folder")
    if not path.is_file():
        raise TrainError(f"--resume {run_dir}: no checkpoint last.pt in it (not an abts-train run folder?)")
    state = _read_checkpoint(path)
    if not _is_checkpoint(state):
        raise TrainError(f"{path}: not an abts-train checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return state


def repair_best(out: Path, state: dict) -> None:
    """Finish an improving evaluation's checkpoint that a kill cut short.

    There ``last.pt`` is written first, then ``best.pt``, from the same state.  A kill between
    the two leaves a ``last.pt`` that names its own episode as the best and an older
    ``best.pt``: copy ``last.pt`` over it.
    """
    done = state["episodes_done"]
    if done == 0 or state["best"]["episode"] != done:
        return
    best = out / "best.pt"
    try:
        held = torch.load(best, map_location="cpu", weights_only=False, mmap=True).get("episodes_done")
    except Exception:  # missing, damaged or foreign: last.pt holds the state it should hold
        held = None
    if held != done:
        atomic.write_bytes(best, (out / "last.pt").read_bytes())
        print(f"{PROG}: {best} was cut short by a kill; it now holds episode {done}, as last.pt says")


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise TrainError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        metrics = out / "metrics.csv"
        unstarted = not (out / "last.pt").exists() and not (out / "best.pt").exists() and (
            not metrics.exists() or len(metrics.read_text(encoding="utf-8").splitlines()) <= 1)
        if unstarted and (out / "config.json").exists():
            return  # killed before its first checkpoint: nothing to lose, start it again
        what = "holds another run" if (out / "config.json").exists() or (out / "last.pt").exists() else "is not empty"
        raise TrainError(f"--out {out}: {what}; choose a new folder, or continue it with --resume {out}")


#: What a fine-tune must share with its source: the networks' shape and the scaling of their inputs.
#: The scenario may differ (e.g. static obstacle → stop sign) where the observation has the same size.
INIT_MATCH = ("hidden", "critics", "obs_scale_position_m", "obs_scale_velocity_mps")


def load_init(source: Path, config: TrainConfig, scenario: Scenario) -> tuple[dict, dict]:
    """(agent state, what the run records of it) of ``--init-from SOURCE``: a run folder or a checkpoint file."""
    path = source / "last.pt" if source.is_dir() else source
    if not path.is_file():
        raise TrainError(f"--init-from {source}: no such checkpoint (give a run folder or its last.pt / best.pt)")
    data = path.read_bytes()  # once: the hash recorded is that of the networks loaded
    try:
        state = _read_checkpoint(path, data)
    except TrainError as err:
        raise TrainError(f"--init-from {err}") from None
    if not _is_checkpoint(state):
        raise TrainError(f"--init-from {path}: not an abts-train checkpoint (a policy file such as evals/ or "
                         "policies/ holds no critics: give a run's last.pt or best.pt)")
    source_config = TrainConfig.from_dict(state["config"], where=str(path))
    for name in INIT_MATCH:
        if getattr(source_config, name) != getattr(config, name):
            raise TrainError(f"--init-from {path}: it has {flag(name)} {getattr(source_config, name)!r}, "
                             f"this run {getattr(config, name)!r}; they must match")
    policy_from_dict(state["policy"]).check_layout(scenario, f"--init-from {path}")  # the kind may differ
    try:  # the shapes fit now; a damaged file still may not
        make_agent(observation_scale(scenario, config).size, config).load_networks(state["agent"])
    except (KeyError, RuntimeError) as err:
        raise TrainError(f"--init-from {path}: its networks do not load ({str(err).splitlines()[0]})") from None
    record = {"path": str(path.resolve()), "episodes_done": state["episodes_done"],
              "scenario_name": state["run"].get("scenario_name"), "sha256": hashlib.sha256(data).hexdigest()}
    return state["agent"], record


def prepare(args: argparse.Namespace) -> tuple[TrainConfig, dict, Path, dict | None, dict | None]:
    """Validate everything before a file is written: (config, run info, run folder, checkpoint or None,
    the agent state of ``--init-from`` or None)."""
    from abts.env import load_world

    overrides = _overrides(args)
    if args.resume and args.init_from:
        raise TrainError("--init-from starts a new run and --resume continues one: give one of them")
    if args.resume:
        out = Path(args.resume)
        state = _load_checkpoint(out)
        config = TrainConfig.from_dict(state["config"], where=str(out / "last.pt"))
        changed = {k: v for k, v in overrides.items() if k != "episodes" and getattr(config, k) != v}
        if changed:
            name = next(iter(changed))
            raise TrainError(f"--resume {out}: cannot change {flag(name)} of a run "
                             f"(it has {getattr(config, name)!r}); only --episodes may be raised")
        if args.out and Path(args.out).resolve() != out.resolve():
            raise TrainError("--resume and --out name different folders; the run continues in its own folder")
        for name, given in (("net", args.net), ("scenario", args.scenario)):
            if given and Path(given).resolve() != Path(state["run"][name]).resolve():
                raise TrainError(f"--resume {out}: was trained on --{name} {state['run'][name]}, not {given}")
        if "episodes" in overrides:
            if overrides["episodes"] < state["episodes_done"]:
                raise TrainError(f"--episodes {overrides['episodes']}: the run already has {state['episodes_done']} episodes")
            config = replace(config, episodes=overrides["episodes"])
        run = dict(state["run"])
        load_world(run["net"], run["scenario"])  # the files may have moved or changed since
        for name, columns in (("metrics.csv", METRICS_COLUMNS), ("eval.csv", EVAL_COLUMNS)):
            if (out / name).exists():
                check_columns(out / name, columns)
        return config, run, out, state, None
    if not args.net:
        raise TrainError("--net is required (e.g. --net sumo_nets/intersection.net.xml), or --resume RUN")
    config = preset(args.preset, **overrides)
    scenario_path = Path(args.scenario) if args.scenario else scenario_path_for(args.net)
    scenario, _ = load_world(args.net, scenario_path)
    check_fast_share(scenario, config.fast_case_share)
    if config.envs > 1 and importlib.util.find_spec("abts.vector") is None:
        raise TrainError(f"--envs {config.envs}: several scenario copies need abts.vector, which is not installed")
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}__{config.seed}__{stamp}"
    _check_out(out)
    run = {"net": str(Path(args.net).resolve()), "scenario": str(scenario_path.resolve()), "preset": args.preset,
           "scenario_name": scenario.name}
    init_agent = None
    if args.init_from:
        init_agent, run["init_from"] = load_init(Path(args.init_from), config, scenario)
    return config, run, out, None, init_agent


def describe(config: TrainConfig, run: dict) -> dict:
    """What config.json holds: the run's inputs, every configuration field and the versions."""
    from abts.sumo_stepper import sumo_version

    return {**run, **config.to_dict(),
            "versions": {"abts": __version__, "torch": torch.__version__, "numpy": np.__version__, "sumo": sumo_version()}}


class _StopOnSignal:
    """First Ctrl-C (or SIGTERM): finish the episode, save and stop.  A second Ctrl-C aborts at once."""

    def __init__(self, trainer: Trainer):
        self.trainer = trainer
        self.previous = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.trainer.stop_requested:
            raise KeyboardInterrupt
        self.trainer.stop_requested = True
        print(f"\n{PROG}: stopping after this episode (saving a checkpoint); interrupt again to abort", file=sys.stderr)

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        return False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config, run, out, state, init_agent = prepare(args)
    except (TrainError, ConfigError, NetworkError, ScenarioError, CaseError, PolicyError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    if state is not None:
        repair_best(out, state)
    if state is not None and state["episodes_done"] >= config.episodes:
        print(f"{PROG}: {out} already has {state['episodes_done']} of {config.episodes} episodes; nothing to do")
        return 0
    resolved = describe(config, run)
    print(f"{PROG}: {'resuming' if state else 'starting'} {out} at episode {state['episodes_done'] if state else 0}")
    print(json.dumps(resolved, indent=2))
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_bytes(out / "config.json", (json.dumps(resolved, indent=2) + "\n").encode())
        trainer = Trainer(config, run, out, state, progress=True, init_agent=init_agent)
    except OSError as err:
        print(f"{PROG}: error: {out}: cannot write the run folder ({err.strerror or err})", file=sys.stderr)
        return 2
    except (TrainError, ValueError, RuntimeError) as err:  # the env's NetworkError, ScenarioError, CaseError are ValueErrors
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    try:
        with _StopOnSignal(trainer):
            status = trainer.run()
    except KeyboardInterrupt:
        print(f"{PROG}: aborted; resume from the last checkpoint with: {PROG} --resume {out}", file=sys.stderr)
        return 130
    finally:
        trainer.close()
    if status == 130:
        print(f"{PROG}: stopped after episode {trainer.episodes_done}; continue with: {PROG} --resume {out}", file=sys.stderr)
        return 130
    summary = trainer.last_eval or {}
    print(f"{PROG}: done: {trainer.episodes_done} episodes, {trainer.env_steps} env steps, {trainer.updates} updates, "
          f"{trainer.wall_clock_s:.1f} s ({trainer.env_steps / max(trainer.wall_clock_s, 1e-9):.0f} env steps/s)"
          + (f"; last evaluation: safe {summary['success_rate']:.0%}" if summary else "") + f"; run folder {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
