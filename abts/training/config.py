"""Trainer configuration: one typed, frozen dataclass, its presets and its command line.

Every field of :class:`TrainConfig` is a flag of ``abts-train`` (``actor_lr`` is
``--actor-lr``); the help text is the field's docstring, read from the source (this
file, and :mod:`abts.agent.ddpg` for the agent's fields, which TrainConfig inherits
from ``DDPGConfig``), so it cannot drift from the code.  ``--preset paper`` is the paper's table (the
dataclass defaults); ``--preset td3``, the default, is what made every shipped
policy.  What the paper leaves open is marked "ours" with the reason.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import re
import textwrap
import typing
from dataclasses import dataclass

import numpy as np

from abts.agent.ddpg import DDPGConfig
from abts.envs.observation import LAYOUTS, PAPER, scale
from abts.world.scenario import MAX_FRICTION, ZONES
from abts.world.sensor import PRESETS as SENSORS


class ConfigError(ValueError):
    """A configuration value is out of range; the message names the flag."""


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


REWARD_FIELDS = (
    "reward_brake_effort",
    "reward_jerk",
    "reward_hard_brake",
    "reward_hard_brake_need_share",
    "reward_peak_decel",
    "reward_comfort_speed_power",
    "reward_progress",
)
"""The reward weights a run may set; unset (None) keeps the scenario file's weight."""
BEST_BY = ("success", "collisions")
"""The rules that pick best.pt among a run's evaluations (TrainConfig.best_by)."""


@dataclass(frozen=True)
class TrainConfig(DDPGConfig):
    """Everything that decides a training run's result (the run folder's ``config.json``).

    The agent's settings are :class:`abts.agent.ddpg.DDPGConfig`'s fields, inherited (their docstrings are there);
    the fields below are the run's: its length and seeds, replay, exploration, reward terms, evaluations.
    """

    episodes: int = 2000
    """Training episodes (paper: 2000 per scenario)."""
    seed: int = 0
    """The run's one seed. It seeds NumPy (replay sampling, noise, case sampling), torch (network initialisation)
    and SUMO's --seed."""
    buffer_size: int = 20_000
    """Replay buffer capacity in transitions (paper: 20000)."""
    batch_size: int = 16
    """Minibatch size of one update (paper: 16)."""
    learning_starts: int = 16
    """Transitions collected before the first update (ours: one minibatch; the paper states no warm-up)."""
    random_steps: int = 0
    """Steps at the start taken with uniformly random actions (paper: none). A warm-up that fills the buffer with
    varied experience instead of the actor's."""
    updates_per_step: int = 1
    """Gradient updates per environment step (paper, DDPG: 1)."""
    ou_theta: float = 0.15
    """Ornstein-Uhlenbeck mean reversion θ per unit of ou_dt (ours: the DDPG paper's, 2015; the braking paper
    names the process only)."""
    ou_sigma: float = 0.2
    """Ornstein-Uhlenbeck volatility σ in action units (ours: the DDPG paper's, 2015)."""
    ou_dt: float = 1.0
    """Ornstein-Uhlenbeck time step, in control steps. With θ=0.15 the noise stays correlated for ~7 steps (0.7 s)."""
    noise_scale: float = 1.0
    """Multiplier on the OU noise at the first episode (paper: 1, the process as given)."""
    noise_decay: float = 1.0
    """Per-episode multiplicative decay of noise_scale (paper: none)."""
    noise_scale_min: float = 0.0
    """Lower bound of the decayed noise_scale."""
    obs_scale_position_m: float = 50.0
    """Divisor of the relative-position inputs (m).  Ours: a fixed linear rescaling of the input, equivalent to
    rescaling the first layer's weights, so the networks can represent exactly the same policies; it only
    conditions the optimisation (inputs of order 1 instead of 60 m).  Saved in the policy."""
    obs_scale_velocity_mps: float = 30.0
    """Divisor of the relative-velocity inputs (m/s). See obs_scale_position_m."""
    zone: str = "box"
    """The intersection: what "both cars at once" is judged on in training, box (paper: the junction widened by the
    safety distance) or conflict (ours: the two paths' conflict zone, abts.world.conflict, which does not grow with
    the junction). It replaces the scenario file's."""
    observation: str = PAPER
    """What the agent observes per history step (abts.envs.observation): paper (the paper's 4: the obstacle's or
    foe's relative position and velocity) or invariant (ours: those 4, the ego's speed, both movers' distances to
    the start and end of their stretches of the conflict zone, the foe's speed and whether it is seen, which mean
    the same at every junction and for every kind). Saved in the policy."""
    friction_min: float | None = None
    """Lowest road friction μ of training and evaluation cases: with friction_max, every network's cases draw μ
    uniformly from [friction_min, friction_max] instead of its scenario file's (e.g. 0.3 snow to 0.9 dry asphalt;
    ours). Unset: the scenario files'."""
    friction_max: float | None = None
    """Highest road friction μ of training and evaluation cases (see friction_min)."""
    scenario_weights: str | None = None
    """How often a mixture's episodes play each scenario, as name=weight pairs (e.g. intersection=2); a scenario not
    named weighs 1. Unset: each scenario as often, whatever its number of networks (abts.envs.network_choice.NetworkChoice)."""
    sensor: str | None = None
    """The sensor and brake of training and evaluation (abts.world.sensor): a preset's name, ideal or production,
    replacing every scenario file's [sensor] and [actuator]. Unset: the scenario files' (ideal in the shipped ones)."""
    residual: str | None = None
    """Learn a residual on a rule (residual policy learning, Silver et al. 2018; Johannink et al. 2019; ours): idm,
    the Intelligent Driver Model (abts.control.baselines.Idm). The environment applies clip(idm + residual_scale ·
    actor, -1, 1) while the actor, its noise, the critic and the replay work on the residual; the policy file records
    it, and abts-eval drives it as idm plus the residual. Unset: the actor drives alone (the paper's). Needs envs 1."""
    residual_scale: float = 0.25
    """Weight of the residual on the rule's action (see residual). Ours: at 0.25 the residual moves idm's command by
    at most a quarter of the pedal (2 m/s² of brake), so idm's command stays the larger part; at 0.5, seed 0 alone
    collided on 5.7 % of avoidable cases at abts's intersection, against 0.6 % at 0.25 (docs/experiments.md)."""
    observe_friction: bool = False
    """The agent also sees the road's friction μ: one input after the paper's 40, as from a road-condition estimate
    (ours; the paper's state has none). Saved in the policy, which then needs it wherever it drives."""
    reward_brake_effort: float | None = None
    """Weight of the comfort term −w·brake² per step. Unset keeps the scenario file's (the paper's 0);
    abts.world.scenario.RewardWeights.brake_effort."""
    reward_jerk: float | None = None
    """Weight of the comfort term −w·(Δaction)² per step. Unset keeps the scenario file's (the paper's 0)."""
    reward_hard_brake: float | None = None
    """Weight of the comfort term −w·excess² per step. Excess is the brake beyond the scenario's comfortable
    deceleration (3.4 m/s², about 0.43 of full brake); unset keeps the scenario file's (the paper's 0)."""
    reward_hard_brake_need_share: float | None = None
    """Share of the needed deceleration that reward_hard_brake does not charge. Braking up to this share of the
    deceleration the situation needs, v²/(2·room), costs nothing, so emergency stops are not made costly for comfort
    (abts.world.scenario.RewardWeights); unset keeps the scenario file's (0, off: the paper's)."""
    reward_peak_decel: float | None = None
    """Weight of the comfort term that charges the episode's peak deceleration. Per step −w·rise/max_brake, rise =
    how far the deceleration exceeds the episode's largest so far: over an episode −w·peak/max_brake, which alone
    (undiscounted) makes a stop of constant deceleration
    the cheapest (abts.world.scenario.RewardWeights.peak_decel); unset keeps the scenario file's (the paper's 0)."""
    reward_comfort_speed_power: float | None = None
    """Speed power of the brake_effort and hard_brake charges. They are charged per step times
    (v / comfort_ref_speed_mps)^power (the scenario's, 20 m/s),
    so that fast braking costs more than slow; about 0.75 makes the cheapest stop one of constant deceleration
    (abts.world.scenario.RewardWeights.comfort_speed_power); unset keeps the scenario file's (0: per step)."""
    reward_progress: float | None = None
    """Weight of scenario 2's progress term. +w·min(v_ego, limit)/limit per step once the crossing car has left the
    safety box (limit: the intersection's speed limit); unset keeps the scenario file's (the paper's 0)."""
    shield: bool = False
    """Explore behind the safety filter (abts.control.shield, ours): every action tried, noise included, passes the filter
    before the environment, and the replay stores the action applied. The greedy evaluations and best.pt are of the
    policy alone unless eval_shield."""
    eval_shield: bool = False
    """The greedy evaluations, and so best.pt, play the policy behind the safety filter (P+shield), as it ships (ours);
    off: the policy alone. Worth it with shield, whose policy learns to lean on the filter. Needs envs 1."""
    fast_case_share: float = 0.0
    """Share of training episodes drawn from the fastest quarter of ego speeds. Braking is hardest there
    (abts.envs.cases.sample_training_case); evaluation cases stay uniform; 0: uniform (the paper's)."""
    eval_every: int = 100
    """Greedy evaluation every this many training episodes (0: never). Also after the last episode."""
    eval_cases: int = 50
    """Cases in the fixed evaluation set."""
    best_by: str = "success"
    """What makes an evaluation the new best.pt: 'success' or 'collisions'. 'success' ranks by the success rate,
    then the mean return; 'collisions' by the fewest collisions, then the success rate, then the mean return: a crash
    ranks below speeding or stopping)."""
    eval_seed: int = 12_345
    """Seed of the evaluation cases. Fixed and independent of --seed, so runs of different seeds compare on one set."""
    checkpoint_every: int = 10
    """Write last.pt every this many episodes. Also at every evaluation, on Ctrl-C and at the end."""
    torch_threads: int = 1
    """torch intra-op threads. 1 when runs share the cores (tools/results.py --jobs 2); a lone run on idle cores
    may train faster with more (docs/performance.md)."""
    envs: int = 1
    """Scenario copies stepped in one libsumo simulation (abts.envs.vector). 1 is the paper's single environment."""

    def reward_overrides(self) -> dict[str, float]:
        """The reward weights this configuration sets, by abts.world.scenario.RewardWeights name (for
        abts.world.scenario.with_reward).

        Only weights that are set (0 included: a term switched off) override the scenario file's.
        """
        prefix = "reward_"
        return {
            f.name[len(prefix) :]: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name.startswith(prefix) and getattr(self, f.name) is not None
        }

    def agent_config(self) -> DDPGConfig:
        """The agent's settings (:class:`abts.agent.ddpg.DDPGConfig`) in this configuration."""
        return DDPGConfig(**{f.name: getattr(self, f.name) for f in dataclasses.fields(DDPGConfig)})

    def residual_spec(self) -> dict | None:
        """What a policy file records of the residual: ``{"base", "scale"}``, or None without one."""
        return None if self.residual is None else {"base": self.residual, "scale": self.residual_scale}

    def friction_range(self) -> tuple[float, float] | None:
        """(friction_min, friction_max), or None when the scenario files decide."""
        return None if self.friction_min is None else (self.friction_min, self.friction_max)

    def scenario_weight_map(self) -> dict[str, float] | None:
        """scenario_weights as {scenario name: weight}, or None when unset."""
        return None if self.scenario_weights is None else parse_weights(self.scenario_weights)

    def observation_scale(self, history_steps: int) -> np.ndarray:
        """Per-input divisor of the observation: distances by obs_scale_position_m, velocities and speeds by
        obs_scale_velocity_mps (and "seen" and μ, with observe_friction, by 1)."""
        divisor = scale(self.observation, history_steps, self.obs_scale_position_m, self.obs_scale_velocity_mps)
        return np.append(divisor, np.float32(1.0)) if self.observe_friction else divisor

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise ConfigError(f"{flag(name)} {what}, got {getattr(self, name)!r}")

        for name in (
            "episodes",
            "buffer_size",
            "batch_size",
            "updates_per_step",
            "eval_cases",
            "checkpoint_every",
            "torch_threads",
            "envs",
        ):
            need(getattr(self, name) >= 1, name, "must be at least 1")
        for name in ("learning_starts", "random_steps", "eval_every", "seed", "eval_seed"):
            need(getattr(self, name) >= 0, name, "must be 0 or more")
        for name in ("actor_lr", "critic_lr", "obs_scale_position_m", "obs_scale_velocity_mps", "ou_dt", "caps_spatial_std"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) > 0, name, "must be a positive number")
        for name in (
            "ou_theta",
            "ou_sigma",
            "noise_scale",
            "target_noise",
            "target_noise_clip",
            "pre_activation_weight",
            "caps_temporal",
            "caps_spatial",
            "noise_scale_min",
            *REWARD_FIELDS,
        ):
            value = getattr(self, name)
            need(value is None or (math.isfinite(value) and value >= 0), name, "must be 0 or more")
        need(0 <= self.fast_case_share <= 1, "fast_case_share", "must lie in [0, 1]")
        need(self.critics in (1, 2), "critics", "must be 1 (DDPG) or 2 (TD3)")
        need(self.best_by in BEST_BY, "best_by", f"must be one of {', '.join(BEST_BY)}")
        need(self.zone in ZONES, "zone", f"must be one of {', '.join(ZONES)}")
        need(self.observation in LAYOUTS, "observation", f"must be one of {', '.join(LAYOUTS)}")
        need(self.sensor is None or self.sensor in SENSORS, "sensor", f"must be one of {', '.join(SENSORS)}")
        need(
            (self.friction_min is None) == (self.friction_max is None),
            "friction_max",
            "needs --friction-min (both or neither)",
        )
        if self.friction_min is not None:
            need(0 < self.friction_min <= MAX_FRICTION, "friction_min", f"must lie in (0, {MAX_FRICTION}]")
            need(self.friction_min <= self.friction_max <= MAX_FRICTION, "friction_max", "must lie in [--friction-min, 1.5]")
        if self.scenario_weights is not None:
            try:
                parse_weights(self.scenario_weights)
            except ValueError as err:
                raise ConfigError(f"--scenario-weights {err}") from None
        need(0 <= self.gamma <= 1, "gamma", "must lie in [0, 1]")
        need(0 < self.tau <= 1, "tau", "must lie in (0, 1]")
        need(0 < self.noise_decay <= 1, "noise_decay", "must lie in (0, 1]")
        need(len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden), "hidden", "must be positive layer sizes")
        need(math.isfinite(self.residual_scale) and 0 < self.residual_scale <= 2, "residual_scale", "must lie in (0, 2]")
        if self.residual is not None:
            from abts.control.wrappers import RESIDUAL_BASES

            need(self.residual in RESIDUAL_BASES, "residual", f"must be one of {', '.join(RESIDUAL_BASES)}")
            if self.envs > 1:
                raise ConfigError(
                    "--residual plays its rule one copy at a time: it needs --envs 1 (--preset td3 runs K copies)"
                )
        if self.eval_shield and self.envs > 1:
            raise ConfigError("--eval-shield plays the evaluations one copy at a time: it needs --envs 1")
        if self.batch_size > self.buffer_size:
            raise ConfigError(f"--batch-size {self.batch_size} is larger than --buffer-size {self.buffer_size}")

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["hidden"] = list(self.hidden)
        return data

    @classmethod
    def from_dict(cls, data: dict, where: str = "config") -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{where}: unknown setting(s) {unknown}")
        values = dict(data)
        if "hidden" in values:
            values["hidden"] = tuple(values["hidden"])
        return cls(**values)


# The paper's hyperparameters with TD3's three fixes (Fujimoto et al. 2018) and milder comfort terms:
_TD3 = {
    "zone": "conflict",  # paper: the safety box, which grows with the junction; the two paths' conflict zone does not
    "observation": "invariant",  # paper: 4 inputs per step; + the ego's speed and where the conflict is
    "critics": 2,  # paper: one critic; the smaller of two target critics' values curbs overestimation
    "target_noise": 0.2,  # paper: none; TD3's target policy smoothing (σ 0.2, clipped at ±0.5): no bang-bang
    "policy_delay": 2,  # paper: 1; the actor and targets follow every second critic step (TD3's value)
    "pre_activation_weight": 0.01,  # paper: none; keeps the actor's tanh responsive (a pedal pinned at −1 learns nothing)
    "reward_brake_effort": 0.5,  # paper: no comfort term; its aim "apply control smoothly": brake early and gently
    "reward_jerk": 0.5,  # paper: no comfort term; penalises sudden pedal changes
    "reward_hard_brake": 2.0,  # paper: no comfort term; braking harder than 3.4 m/s² costs quadratically more,
    # so a stop spreads its braking more evenly over its length
    "eval_cases": 200,  # ours, not the paper's (trainer default 50): on 50 cases good checkpoints all reach
    # 100 % safe and best.pt cannot tell them apart; 200 separate them
}

# td3 as a residual on idm with CAPS's smoothness terms, the shipped recipe: behind the filter, two of three seeds
# ride safer than the better rule and smoother than both at abts's junction and SUMO's cross, A10KW and DRT
_RESIDUAL = {
    **_TD3,
    "residual": "idm",  # ours: the learned part corrects idm's command (residual policy learning)
    "residual_scale": 0.25,  # ours: at most a quarter of the pedal; 0.5 lost idm's distance-keeping alone
    "caps_temporal": 10.0,  # ours: CAPS's λ_T; 1 moved nothing, 10 cut seed 0's jerk on every set
    "caps_spatial": 10.0,  # ours: CAPS's λ_S, as λ_T
}

PRESETS: dict[str, dict] = {
    # The paper's table (docs/design.md); the open choices are TrainConfig's defaults.
    "paper": {},
    # The same with the raw inputs the paper feeds (metres, m/s), to compare conditioning.
    "paper-unscaled": {"obs_scale_position_m": 1.0, "obs_scale_velocity_mps": 1.0},
    # What a practitioner would change, field by field against the paper (docs/results.md reports both):
    "tuned": {
        "episodes": 1000,  # paper 2000: learning levels off well before (the paper: after 700–750)
        "actor_lr": 1e-4,  # paper 5e-5; 1e-4 / 1e-3 are Lillicrap et al.'s DDPG values
        "critic_lr": 1e-3,  # paper 5e-4
        "batch_size": 64,  # paper 16; Lillicrap et al.'s 64: less noisy gradients for a dearer update
        "random_steps": 2000,  # paper: none; a uniformly random warm-up before the actor acts
        "learning_starts": 2000,  # paper: not stated (ours 16); first update after the warm-up
        "noise_decay": 0.997,  # paper: constant noise; decays to noise_scale_min
        "noise_scale_min": 0.1,  # ... reached after ~770 episodes
        "reward_brake_effort": 0.2,  # paper: no comfort term; its aim "apply control smoothly": brake early and gently
        "reward_jerk": 1.0,  # paper: no comfort term; penalises sudden pedal changes
    },
    "td3": _TD3,
    "residual": _RESIDUAL,
    # `make train`'s: the shipped recipe on two hidden layers of 128 (paper: 400, 200, 100, 200, 400), whose update
    # costs a seventh as much, so 2000 episodes take minutes, not ten; best.pt the evaluation with the fewest
    # collisions (by success, two of three seeds kept one that collided alone on 1.2–1.4 % of the avoidable cases)
    "residual-fast": {**_RESIDUAL, "hidden": (128, 128), "best_by": "collisions"},
}


DEFAULT_PRESET = "residual"
"""abts-train's default: the shipped recipe (docs/results.md)."""

PAPER_FIELDS = (
    "episodes",
    "hidden",
    "actor_lr",
    "critic_lr",
    "buffer_size",
    "batch_size",
    "gamma",
    "tau",
    "random_steps",
    "updates_per_step",
    "critics",
    "target_noise",
    "policy_delay",
    "pre_activation_weight",
    "noise_scale",
    "noise_decay",
    *REWARD_FIELDS,
)
"""The fields whose paper preset value is the paper's own number or choice (plain DDPG, constant OU noise, its
reward); the others are choices the paper leaves open."""

GROUPS = {
    "algorithm": (
        "hidden",
        "actor_lr",
        "critic_lr",
        "buffer_size",
        "batch_size",
        "gamma",
        "tau",
        "learning_starts",
        "updates_per_step",
        "critics",
        "target_noise",
        "target_noise_clip",
        "policy_delay",
        "pre_activation_weight",
        "caps_temporal",
        "caps_spatial",
        "caps_spatial_std",
        "obs_scale_position_m",
        "obs_scale_velocity_mps",
        "observe_friction",
        "residual",
        "residual_scale",
    ),
    "environment": ("zone", "observation", "friction_min", "friction_max", "scenario_weights", "sensor"),
    "exploration": (
        "random_steps",
        "ou_theta",
        "ou_sigma",
        "ou_dt",
        "noise_scale",
        "noise_decay",
        "noise_scale_min",
        "fast_case_share",
        "shield",
    ),
    "reward terms": REWARD_FIELDS,
    "evaluation": ("eval_every", "eval_cases", "best_by", "eval_seed", "eval_shield"),
    "run": ("episodes", "seed", "checkpoint_every", "torch_threads", "envs"),
}
"""abts-train --help's option groups; every field is in exactly one."""


def preset(name: str, **overrides) -> TrainConfig:
    if name not in PRESETS:
        raise ConfigError(f"--preset {name!r} is not one of {sorted(PRESETS)}")
    return TrainConfig(**{**PRESETS[name], **overrides})


def field_docs(cls=TrainConfig) -> dict[str, str]:
    """Each field's docstring (the string literal after it in the body of the class that declares it)."""
    docs = {}
    for declaring in reversed([c for c in cls.__mro__ if dataclasses.is_dataclass(c)]):  # DDPGConfig's, then ours
        body = ast.parse(textwrap.dedent(inspect.getsource(declaring))).body[0].body
        for node, after in zip(body, body[1:]):
            doc = after.value.value if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) else None
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(doc, str):
                docs[node.target.id] = " ".join(doc.split())
    return docs


def one_line(doc: str) -> str:
    """A field docstring's first sentence, without the paper/ours remarks the help shows beside it."""
    first = re.split(r"(?<=\S)\. ", doc, maxsplit=1)[0].rstrip(".")
    return re.sub(r"\s*\((?:paper|ours)\b[^()]*(?:\([^()]*\)[^()]*)*\)", "", first).strip()


def show(value, name: str = "") -> str:
    """A field's value as typed on the command line; unset: "the scenario file's" for the fields the scenario
    file decides when unset (the reward weights, friction), else "unset"."""
    if value is None:
        return "the scenario file's" if name in (*REWARD_FIELDS, "friction_min", "friction_max") else "unset"
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def defaults_text(name: str) -> str:
    """``default 200 (td3); paper 50``: the default preset's value, and the paper's where the paper states one."""
    default = getattr(preset(DEFAULT_PRESET), name)
    text = f"default {show(default, name)} ({DEFAULT_PRESET})"
    if name in PAPER_FIELDS:
        paper = getattr(TrainConfig(), name)
        text += f"; paper {0 if paper is None else show(paper)}"  # an unset reward term: the paper has none
    return text


def markdown() -> str:
    """docs/configuration.md: every field by group, with its full docstring and each preset's value."""
    docs, names = field_docs(), sorted(PRESETS)
    lines = [
        "# abts-train configuration",
        "",
        "Generated by `python -m abts.training.config` from `abts/training/config.py` (the field docstrings); do not edit.",
        f'The default preset is `{DEFAULT_PRESET}`; `paper` is the paper\'s table, where "paper" marks the',
        'paper\'s own numbers and "ours" a choice it leaves open. A reward weight that is unset keeps the',
        "scenario file's weight; 0 switches the term off.",
        "",
    ]
    for group, fields in GROUPS.items():
        lines += [f"## {group}", "", "| flag | " + " | ".join(names) + " | meaning |", "|---|" + "---|" * len(names) + "---|"]
        for name in fields:
            values = " | ".join(show(getattr(preset(p), name), name) for p in names)
            lines.append(f"| `{flag(name)}` | {values} | {docs.get(name, '')} |")
        lines.append("")
    return "\n".join(lines)


def parse_weights(text: str) -> dict[str, float]:
    """ "name=weight[,name=weight...]" as a mapping; a weight is a positive number, a name given once."""
    weights = {}
    for part in (p.strip() for p in text.split(",") if p.strip()):
        name, sep, value = part.partition("=")
        try:
            weight = float(value)
        except ValueError:
            weight = math.nan
        if not sep or not name.strip() or not (math.isfinite(weight) and weight > 0):
            raise ValueError(f"expects name=weight pairs with positive weights, got {part!r}")
        if name.strip() in weights:
            raise ValueError(f"names {name.strip()!r} twice")
        weights[name.strip()] = weight
    if not weights:
        raise ValueError(f"expects name=weight pairs, got {text!r}")
    return weights


def parse_field(kind, text: str):
    """Turn a flag's text into the field's type (argparse's ``type=``)."""
    if kind == float | None:
        return float(text)
    if kind == str | None:
        return text
    if kind is bool:
        words = {"true": True, "yes": True, "1": True, "false": False, "no": False, "0": False}
        if text.lower() not in words:
            raise ValueError(f"expected true or false, got {text!r}")
        return words[text.lower()]
    if kind == tuple[int, ...]:
        parts = [p for p in text.replace(" ", "").split(",") if p]
        try:
            return tuple(int(p) for p in parts)
        except ValueError:
            raise ValueError(f"expected comma-separated integers, got {text!r}") from None
    return kind(text)


def field_types(cls=TrainConfig) -> dict[str, typing.Any]:
    return typing.get_type_hints(cls)


if __name__ == "__main__":
    print(markdown())
