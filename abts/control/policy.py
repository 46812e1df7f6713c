"""A trained policy as a file and a callable (public as ``abts.policy.load(path)``).

A policy file (or the ``"policy"`` entry of a training checkpoint) is a dict
saved with ``torch.save`` and read without running code (:mod:`abts.safe_pt`):

====================  ==========================================================
``format``            ``"abts-policy-1"``
``actor_state``       the actor's ``state_dict``; its ``obs_scale`` buffer may be absent (the shipped
                      intersection, static_obstacle and stop_sign policies hold none)
``hidden``            hidden layer sizes
``obs_scale``         per-feature divisor the actor applies to the raw observation (list of floats),
                      which the actor is built with
``scenario``          ``{"name", "kind", "history_steps", "features", "observation"}``: ``features`` per step
                      of the ``observation`` layout (:mod:`abts.envs.observation`; files without the key are
                      the paper's, 4); a policy trained on a mixture has kind ``"unified"`` and lists its
                      ``"scenarios"``
``config``            the resolved training configuration (a plain dict)
``residual``          optional: ``{"base": "idm", "scale": 0.5}`` for a policy trained as a residual on a rule
                      (``abts-train --residual``): it drives as ``clip(rule + scale · actor, -1, 1)``
                      (:class:`abts.control.wrappers.Residual`); absent: the actor drives alone
====================  ==========================================================

A :class:`Policy` called on observations gives its actor's output; for a residual policy that is the residual,
and the controller of :func:`abts.control.wrappers.learned` (or ``load(..., shield=True)``) adds the rule.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from abts import atomic, safe_pt
from abts.agent.actor_critic import Actor
from abts.control.wrappers import RESIDUAL_BASES, ShieldedPolicy
from abts.data import SCENARIOS_DIR
from abts.envs.observation import PAPER, features_per_step, layout_for, project
from abts.safe_pt import UnsafeFileError
from abts.world.scenario import Scenario, load_scenario

FORMAT = "abts-policy-1"
UNIFIED = "unified"
"""The name and kind of a policy trained on a mixture of scenarios (``abts-train`` over networks of several)."""


class PolicyError(ValueError):
    """A policy file is missing, unreadable or trained for something else."""


class Policy:
    """Maps an observation (shape (steps · F,), F features per step of its layout) or a batch (N, steps · F) to
    actions in [-1, 1]."""

    def __init__(self, actor: Actor, scenario: dict, config: dict, path: Path | None = None, residual: dict | None = None):
        """``residual``: ``{"base", "scale"}`` of a policy trained as a residual on a rule; None: the actor drives."""
        self.actor = actor
        self.scenario = dict(scenario)
        self.config = dict(config)
        self.path = path
        self.obs_dim = actor.obs_dim
        self.residual = None if residual is None else {"base": str(residual["base"]), "scale": float(residual["scale"])}

    @property
    def observes_friction(self) -> bool:
        """The policy's input is its layout's observation with the road's μ appended."""
        return bool(self.scenario.get("observes_friction", False))

    @property
    def layout(self) -> str:
        """Its observation layout (:mod:`abts.envs.observation`): ``paper`` or ``invariant``."""
        return self.scenario.get("observation") or layout_for(int(self.scenario.get("features", 4)))

    def inputs(self, obs, friction=None):
        """The policy's input from an environment's observation(s) and the road's μ.

        The environment's layout may be richer than the policy's (an ``invariant`` environment feeds a ``paper``
        policy its first 4 features per step); a μ the environment appends is dropped when the policy does not
        read it, and taken (or ``friction``, if given) when it does.
        """
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape[-1] == self.obs_dim:
            return obs
        steps = int(self.scenario["history_steps"])
        width = obs.shape[-1] - (obs.shape[-1] % steps)  # the history; a remainder is μ
        history = project(obs[..., :width], steps, self.layout)
        if not self.observes_friction:
            return history
        if friction is None:
            if width == obs.shape[-1]:
                raise PolicyError(f"{self.path or 'policy'}: reads the road's μ, and the observation carries none")
            mu = obs[..., width : width + 1]
        else:
            mu = np.broadcast_to(np.asarray(friction, np.float32), obs.shape[:-1])[..., None]
        return np.concatenate([history, mu], axis=-1)

    @torch.no_grad()
    def __call__(self, obs) -> np.ndarray:
        """The action(s) for observation(s) of the policy's layout, or of a richer one (:meth:`inputs`)."""
        obs = self.inputs(obs)
        single = obs.ndim == 1
        action = self.actor(torch.from_numpy(np.atleast_2d(obs))).numpy()
        return action[0] if single else action

    def to_dict(self) -> dict:
        data = {
            "format": FORMAT,
            "actor_state": self.actor.state_dict(),
            "hidden": self.actor.hidden,
            "obs_scale": self.actor.obs_scale.tolist(),
            "scenario": self.scenario,
            "config": self.config,
        }
        return data if self.residual is None else data | {"residual": dict(self.residual)}

    def check_compatible(self, scenario: Scenario, where: str = "") -> None:
        """Refuse a scenario of another kind or observation layout, with a clear message."""
        expected = describe_scenario(scenario)
        label = where or str(self.path or "policy")
        if self.scenario.get("kind") != expected["kind"] and self.scenario.get("kind") != UNIFIED:
            raise PolicyError(
                f"{label}: trained for {self.scenario.get('name')} (kind {self.scenario.get('kind')}), "
                f"not for {scenario.name} (kind {scenario.kind})"
            )
        self.check_layout(scenario, label)

    def check_layout(self, scenario: Scenario, label: str) -> None:
        """Refuse a scenario whose observation history has another length (an environment of a richer layout
        than the policy's feeds it through :meth:`inputs`)."""
        expected = describe_scenario(scenario)
        for key in ("history_steps",):
            if self.scenario.get(key) != expected[key]:
                raise PolicyError(
                    f"{label}: observation layout {key}={self.scenario.get(key)} does not match {scenario.name}'s "
                    f"{expected[key]}"
                )


def describe_scenario(
    scenario: Scenario, observes_friction: bool = False, mixture: list[str] | None = None, layout: str = PAPER
) -> dict:
    """What a policy was trained on: scenario, kind and its input's layout (``observes_friction``: μ after the
    history); ``mixture``: the names of the scenarios of a mixture, whose layout ``scenario`` shares."""
    described = {
        "name": scenario.name,
        "kind": scenario.kind,
        "history_steps": scenario.episode.history_steps,
        "features": features_per_step(layout),
        "observation": layout,
    }
    if mixture:
        described |= {"name": UNIFIED, "kind": UNIFIED, "scenarios": list(mixture)}
    return described | {"observes_friction": True} if observes_friction else described


def from_dict(data: dict, path: Path | None = None) -> Policy:
    """The policy of a policy file's dict; one :class:`PolicyError` line for anything else."""
    label = path or "policy"
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise PolicyError(f"{label}: not an abts policy (format {found!r}, expected {FORMAT!r})")
    residual = data.get("residual")
    base = residual.get("base") if isinstance(residual, dict) else residual
    if residual is not None and base not in RESIDUAL_BASES:
        known = ", ".join(RESIDUAL_BASES)
        raise PolicyError(f"{label}: a residual on {base!r}, which this abts does not know (it knows {known})")
    try:
        scale = np.asarray(data["obs_scale"], dtype=np.float32)
        actor = Actor(scale, tuple(data["hidden"]))
        actor.load_state_dict({"obs_scale": actor.obs_scale, **data["actor_state"]})  # obs_scale fills a missing buffer
        return Policy(actor.eval(), dict(data["scenario"]), dict(data.get("config", {})), path, residual)
    except (KeyError, TypeError, ValueError, RuntimeError) as err:  # a damaged or hand-made file
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise PolicyError(f"{label}: a damaged abts policy ({type(err).__name__}: {first[:160]})") from None


def load(path: str | Path, scenario: Scenario | None = None, shield: bool = False):
    """Load a policy file or a training checkpoint; with ``scenario``, refuse an incompatible one.

    ``shield=True``: the policy behind the safety filter (:class:`abts.control.wrappers.ShieldedPolicy`), called as
    ``policy(obs, info)`` with the environment's ``info``.  The filter needs the scenario's vehicle and
    thresholds: ``scenario``, or by default the project's scenario file of the name the policy was trained on.
    """
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: policy file not found")
    try:
        data = safe_pt.load(path, "policy file")
    except UnsafeFileError as err:
        raise PolicyError(str(err)) from None
    policy = from_dict(data.get("policy", data), path)
    if scenario is not None:
        policy.check_compatible(scenario)
    if not shield:
        return policy
    return ShieldedPolicy(policy, scenario or _trained_scenario(policy))


def _trained_scenario(policy: Policy) -> Scenario:
    path = SCENARIOS_DIR / f"{policy.scenario.get('name')}.toml"
    if not path.is_file():
        raise PolicyError(
            f"{policy.path}: trained on {policy.scenario.get('name')!r}, which has no scenario file "
            f"{path}; pass scenario= to load it with shield=True"
        )
    return load_scenario(path)


def save(policy: Policy, path: str | Path) -> None:
    """Write atomically: a temporary file beside the target, then rename."""
    atomic.torch_save(policy.to_dict(), path)
