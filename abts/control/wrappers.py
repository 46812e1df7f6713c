"""Policies combined with filters: a trained policy as a controller, any controller behind a safety filter.

A policy spec names a controller and optionally a filter: ``pretrained``, ``idm+shield``, ``runs/x/best.pt+rss``.
A policy trained as a residual on a rule (``abts-train --residual idm``) drives as that rule plus its scaled output
(:class:`Residual`, :func:`learned`), alone and behind a filter.
"""

from __future__ import annotations

import numpy as np

from abts.control.baselines import Idm
from abts.control.geometry import box_view
from abts.control.rss import RssShield
from abts.control.shield import Shield
from abts.world.case import Case
from abts.world.scenario import Scenario

#: Safety filters a policy spec may end in: ``P+shield`` (:mod:`abts.control.shield`: the foe's future as a bounded set,
#: ramped escapes, the nearest certified action), ``P+shield-const`` (the filter of before, for comparison: the foe keeps
#: its speed, sudden constant escapes), ``P+rss`` (:mod:`abts.control.rss`).
FILTERS = ("shield", "shield-const", "rss")


def split_filter(spec: str) -> tuple[str, str | None]:
    """``("pretrained", "shield")`` for ``pretrained+shield``; ``(spec, None)`` without a filter."""
    base, plus, name = spec.rpartition("+")
    return (base, name) if plus and base and name in FILTERS else (spec, None)


class Learned:
    """A trained :class:`abts.control.policy.Policy` (it sees only the observation, like in training, and μ if it was
    trained to)."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self, case: Case, info: dict) -> None:
        pass

    def act(self, obs, info: dict, view) -> float:
        return float(np.asarray(self.policy(self.policy.inputs(obs, info["friction"]))).reshape(-1)[0])


RESIDUAL_BASES = {"idm": Idm}
"""The rules a policy may be trained as a residual on (``abts-train --residual``): name → controller class
(``reset(case, info)``, ``act(obs, info, view)``)."""


def compose(base, residual, scale: float):
    """The action a residual policy applies: ``clip(base + scale · residual, -1, 1)`` (scalars or arrays)."""
    return np.clip(np.asarray(base) + scale * np.asarray(residual), -1.0, 1.0)


def residual_of(applied, base, scale: float):
    """The residual in [-1, 1] nearest to one that makes ``base`` apply ``applied`` (:func:`compose`'s inverse,
    for an action a filter replaced)."""
    return np.clip((np.asarray(applied) - np.asarray(base)) / scale, -1.0, 1.0)


def residual_base(name: str, scenario: Scenario):
    """A new controller of the rule ``name`` (one of :data:`RESIDUAL_BASES`) for ``scenario``."""
    if name not in RESIDUAL_BASES:
        raise ValueError(f"residual base {name!r} is not one of {', '.join(RESIDUAL_BASES)}")
    return RESIDUAL_BASES[name](scenario)


class _StartCase:
    """What a rule's ``reset`` reads of a case (its initial ego speed) when only the reset's ``info`` is at hand."""

    def __init__(self, info: dict):
        self.ego_speed = float(info["ego_speed"])


class Residual:
    """A residual policy (Silver et al. 2018; Johannink et al. 2019): the rule's action plus the scaled learned one,
    ``clip(rule(info, view) + scale · policy(obs), -1, 1)``.  ``inner``: the learned part (:class:`Learned`);
    ``base``: the rule's name; ``scale``: the residual's weight, as trained (``--residual-scale``)."""

    def __init__(self, inner, scenario: Scenario, base: str, scale: float):
        self.inner, self.base, self.scale = inner, residual_base(base, scenario), float(scale)

    def reset(self, case: Case | None, info: dict | None) -> None:
        self.inner.reset(case, info)
        if case is None and info is not None:  # abts.policy.load(..., shield=True)'s reset may have no case
            case = _StartCase(info)
        if case is not None:
            self.base.reset(case, info)

    def act(self, obs, info: dict, view) -> float:
        view = box_view(info) if view is None else view
        return float(compose(self.base.act(obs, info, view), self.inner.act(obs, info, view), self.scale))


def learned(policy, scenario: Scenario):
    """The evaluation controller of a trained :class:`abts.control.policy.Policy` in ``scenario``: :class:`Learned`,
    or for a residual policy the rule plus its output (:class:`Residual`)."""
    spec = getattr(policy, "residual", None)
    if spec is None:
        return Learned(policy)
    return Residual(Learned(policy), scenario, spec["base"], spec["scale"])


class Shielded:
    """Any evaluation policy (``reset(case, info)``, ``act(obs, info, view)``) behind a filter; counts its overrides.

    ``shield``: anything with ``filter(action, info) -> (action, overridden)`` and ``reset()``; by default this
    module's :class:`Shield` (``P+shield``), or RSS's (:class:`abts.control.rss.RssShield`, ``P+rss``).
    """

    def __init__(self, inner, scenario: Scenario, shield=None):
        self.inner, self.shield = inner, shield or Shield(scenario)
        self.steps = self.overrides = 0

    def reset(self, case, info: dict) -> None:
        self.inner.reset(case, info)
        self.shield.reset()
        self.steps = self.overrides = 0

    def act(self, obs, info: dict, view) -> float:
        action, overridden = self.shield.filter(self.inner.act(obs, info, view), info)
        self.steps += 1
        self.overrides += overridden
        return action

    @property
    def shield_rate(self) -> float:
        """The share of this episode's steps the filter overrode."""
        return self.overrides / self.steps if self.steps else 0.0


class ShieldedPolicy(Shielded):
    """A trained :class:`abts.control.policy.Policy` behind the filter: ``action = policy(obs, info)`` (a residual
    policy's: its rule plus its output, then the filter).

    ``info`` is the environment's info dict of the step that gave ``obs`` (the filter needs the state:
    speeds, distances to the box, μ).  Call :meth:`reset` at every episode's start to restart the count.
    """

    def __init__(self, policy, scenario: Scenario):
        super().__init__(learned(policy, scenario), scenario)
        self.policy = policy

    def reset(self, case=None, info: dict | None = None) -> None:
        super().reset(case, info)

    def __call__(self, obs, info: dict) -> float:
        return self.act(obs, info, None)


def behind_filter(policy, name: str, scenario: Scenario):
    """``policy`` behind the safety filter ``name`` (one of :data:`FILTERS`)."""
    if name == "rss":
        return Shielded(policy, scenario, RssShield(scenario))
    if name == "shield-const":
        return Shielded(policy, scenario, Shield.constant_speed(scenario))
    return Shielded(policy, scenario)
