"""Collecting experience: one loop for 1 or K scenario copies, with exploration, replay and the updates.

The loop (:meth:`Rollout.episodes`) steps a vector of copies with Gymnasium's
``NEXT_STEP`` autoreset: the step after a copy's episode ends starts its next
episode (its action is ignored); that step is not a transition, is not stored and
draws no noise.  :class:`OneCopy` gives a single :class:`abts.envs.env.AbtsEnv` the same
interface, so one copy runs the same loop as K, and makes the same random draws
as a run of its own.  Every stored transition is followed by ``updates_per_step``
updates once the buffer holds a minibatch (SB3's ``collect_rollouts``, CleanRL's
one loop).

With ``residual`` (``--residual idm``) the actor's action, noise included, is a residual: the environment (and the
filter, with ``shield``) gets the rule's action plus the scaled residual (:class:`ResidualActions`), while the
replay stores the residual, so the critic learns the value of the agent's own action.
"""

from __future__ import annotations

import time

import numpy as np

from abts.agent.ddpg import DDPG
from abts.agent.noise import OrnsteinUhlenbeckNoise
from abts.agent.replay_buffer import ReplayBuffer
from abts.control import wrappers
from abts.control.geometry import box_view
from abts.training.config import TrainConfig


class OneCopy:
    """A single environment seen as a vector of one copy with ``NEXT_STEP`` autoreset."""

    num_envs = 1

    def __init__(self, env, full_info: bool = False):
        """``full_info``: step and reset give every value of ``info`` (the safety filter reads the state), not
        only the outcome; off, the per-step loop builds no arrays it does not read."""
        self.env = env
        self.scenario = env.scenario
        self.full_info = full_info
        self._ended = False

    @property
    def playing(self):
        """The scenario of the episode under way (a mixture of networks plays one at a time)."""
        return getattr(self.env, "current", self.env).scenario

    @property
    def cases(self) -> list:
        """The case of the episode under way (a list of one, as K copies would give K)."""
        return [getattr(self.env, "current", self.env).case]

    @property
    def case_rngs(self) -> list[np.random.Generator]:
        if self.env._np_random is None:  # before the first reset: give the checkpoint a generator to restore into
            self.env.np_random = np.random.Generator(np.random.PCG64())
        return [self.env.np_random]

    def _batched(self, info: dict) -> dict:
        """The single environment's info as a vector environment of one copy gives it: values as (1,) arrays."""
        if not self.full_info:
            return {"outcome": [info["outcome"]]}
        return {key: np.array([value]) for key, value in info.items() if not isinstance(value, dict)}

    def reset(self, seed: int | None = None):
        obs, info = self.env.reset(seed=seed)
        self._ended = False
        return obs[None], self._batched(info)

    def step(self, actions: np.ndarray):
        if self._ended:  # the autoreset step
            obs, info = self.env.reset()
            self._ended = False
            return obs[None], np.zeros(1), np.zeros(1, bool), np.zeros(1, bool), self._batched(info)
        obs, reward, terminated, truncated, info = self.env.step(actions[0])
        self._ended = terminated or truncated
        return obs[None], np.array([reward]), np.array([terminated]), np.array([truncated]), self._batched(info)

    def close(self) -> None:
        self.env.close()


def _copy(info: dict, i: int) -> dict:
    """Copy ``i``'s values of a batched ``info`` (:meth:`OneCopy._batched` with ``full_info``)."""
    return {key: value[i] for key, value in info.items()}


class ResidualActions:
    """The training side of a residual policy: one rule controller per copy and scenario, reset at each episode's
    start with its case, turns the copies' residuals into the actions applied (:func:`abts.control.wrappers.compose`).
    """

    def __init__(self, base: str, scale: float, copies: int):
        self.base, self.scale, self.copies = base, scale, copies
        self._rules: dict[str, list] = {}

    def _rules_for(self, scenario) -> list:
        if scenario.name not in self._rules:
            self._rules[scenario.name] = [wrappers.residual_base(self.base, scenario) for _ in range(self.copies)]
        return self._rules[scenario.name]

    def rule_actions(self, env, info: dict, live: np.ndarray, begun: np.ndarray) -> np.ndarray:
        """The rule's actions (K, 1) of the ``live`` copies (0 for the others); ``begun``: copies whose episode
        starts at this ``info`` (their rule is reset first)."""
        rules = self._rules_for(getattr(env, "playing", env.scenario))
        base = np.zeros((self.copies, 1), np.float32)
        for i in np.flatnonzero(live):
            one = _copy(info, i)
            if begun[i]:
                rules[i].reset(env.cases[i], one)
            base[i, 0] = rules[i].act(None, one, box_view(one))
        return base


class Rollout:
    """Acts in the copies, stores transitions, runs the updates; owns the counters a checkpoint keeps."""

    def __init__(self, env, agent: DDPG, replay: ReplayBuffer, noise: OrnsteinUhlenbeckNoise, config: TrainConfig):
        self.env, self.agent, self.replay, self.noise, self.config = env, agent, replay, noise, config
        self._shields = {} if config.shield else None  # one safety filter per scenario (a mixture plays several)
        self._residual = ResidualActions(config.residual, config.residual_scale, env.num_envs) if config.residual else None
        self.episodes_done = 0
        self.env_steps = 0
        self.updates = 0
        self.wall_clock_s = 0.0
        self.env_rng_state: list | None = None  # None until the first reset seeds the environment
        self.fresh = True  # every copy needs a reset before the next step

    # -- exploration --

    def noise_scale(self, episode: int) -> float:
        c = self.config
        return max(c.noise_scale_min, c.noise_scale * c.noise_decay**episode)

    def explore(self, greedy: np.ndarray, scale: float, live: np.ndarray) -> np.ndarray:
        """Actions (K, 1) to try: uniformly random during the warm-up, else μ(s) plus scaled OU noise.

        Only the ``live`` copies (not at an autoreset step) advance their noise process; the
        warm-up's uniform draws come from the noise's generator too.
        """
        actions = greedy.astype(np.float32, copy=True)
        if not live.any():
            return actions
        noise = self.noise.advance(live)
        if self.env_steps < self.config.random_steps:
            actions[live, 0] = self.noise.rng.uniform(-1.0, 1.0, int(live.sum()))
        else:
            actions[live, 0] = np.clip(greedy[live, 0] + scale * noise, -1.0, 1.0)
        return actions

    # -- the loop --

    def restart(self) -> None:
        """Start every copy afresh at the next step (after an evaluation used the environment)."""
        self.fresh = True

    def _shield(self):
        """The safety filter of the scenario the copies play now (for a mixture, the current network's)."""
        from abts.control.shield import Shield

        scenario = getattr(self.env, "playing", self.env.scenario)
        if scenario.name not in self._shields:
            self._shields[scenario.name] = Shield(scenario)
        return self._shields[scenario.name]

    def _reset(self):
        obs, info = self.env.reset(seed=self.config.seed if self.env_rng_state is None else None)
        self.noise.reset()
        self.fresh = False
        return obs, info

    def _save_env_rngs(self) -> None:
        self.env_rng_state = [rng.bit_generator.state for rng in self.env.case_rngs]

    def restore_env_rngs(self, states: list) -> None:
        self.env_rng_state = states
        for rng, saved in zip(self.env.case_rngs, states):
            rng.bit_generator.state = saved

    def _learn(self, live_steps: int) -> None:
        if len(self.replay) >= max(self.config.learning_starts, self.config.batch_size):
            count = self.config.updates_per_step * live_steps
            for _ in range(count):
                self.agent.update(self.replay.sample())
            self.updates += count

    def episodes(self):
        """Rows of the episodes the copies finish, in the order they finish (one batched actor call per step)."""
        k, agent, replay, env = self.env.num_envs, self.agent, self.replay, self.env
        while True:
            if self.fresh:
                obs, info = self._reset()
                starting = np.zeros(k, bool)
                returns, steps, overrides = np.zeros(k), np.zeros(k, np.int64), np.zeros(k, np.int64)
                born_s, born_steps = np.full(k, time.perf_counter()), np.full(k, self.env_steps)
                begun = np.ones(k, bool)  # copies whose episode starts at this step's observation
            tick = time.perf_counter()
            live = ~starting
            scale = self.noise_scale(self.episodes_done)
            actions = stored = self.explore(agent.act(obs), scale, live)
            if self._residual is not None:
                rule = self._residual.rule_actions(env, info, live, begun)
                actions = wrappers.compose(rule, stored, self._residual.scale)
            if self._shields is not None:
                actions, overridden = self._shield().filter_batch(actions, info)
                overrides[live] += overridden[live]
                # The replay stores the action applied: a residual the filter replaced, as the residual it came to.
                if self._residual is None:
                    stored = actions
                else:
                    stored = np.where(overridden[:, None], wrappers.residual_of(actions, rule, self._residual.scale), stored)
            next_obs, reward, terminated, truncated, info = env.step(actions)
            replay.add_batch(obs[live], stored[live], reward[live], next_obs[live], terminated[live])
            n_live = int(live.sum())
            self._learn(n_live)
            self.env_steps += n_live
            returns[live] += reward[live]
            steps[live] += 1
            now = time.perf_counter()
            self.wall_clock_s += now - tick
            ended = np.flatnonzero((terminated | truncated) & live)
            self.noise.reset(starting)  # copies whose new episode began this step start the noise afresh
            begun = starting.copy()
            starting[:] = False
            if len(ended):
                actor_loss, critic_loss = agent.read_losses()
                self._save_env_rngs()
                for i in ended:
                    self.episodes_done += 1
                    rate = (self.env_steps - born_steps[i]) / max(now - born_s[i], 1e-9)
                    yield {
                        "episode": self.episodes_done,
                        "return": float(returns[i]),
                        "steps": int(steps[i]),
                        "outcome": str(info["outcome"][i]),
                        "actor_loss": actor_loss,
                        "critic_loss": critic_loss,
                        "noise_scale": float(scale),
                        "wall_clock_s": round(self.wall_clock_s, 3),
                        "env_steps_per_s": round(float(rate), 1),
                        "shield_rate": round(float(overrides[i] / max(steps[i], 1)), 4),
                    }
                    # An evaluation between these rows restarts the copies (at the loop's top);
                    # the rows already ended are complete episodes and are all given.
                starting[ended] = True
                returns[ended], steps[ended], overrides[ended] = 0.0, 0, 0
                born_s[ended], born_steps[ended] = now, self.env_steps
            obs = next_obs

    def state_dict(self) -> dict:
        return {
            "episodes_done": self.episodes_done,
            "env_steps": self.env_steps,
            "updates": self.updates,
            "wall_clock_s": self.wall_clock_s,
        }

    def load_state_dict(self, state: dict) -> None:
        self.episodes_done, self.env_steps, self.updates = state["episodes_done"], state["env_steps"], state["updates"]
        self.wall_clock_s = state["wall_clock_s"]
