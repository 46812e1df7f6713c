"""Policies combined with filters: a trained policy as a controller, any controller behind a safety filter.

A policy spec names a controller and optionally a filter: ``pretrained``, ``idm+shield``, ``runs/x/best.pt+rss``.
"""

from __future__ import annotations

import numpy as np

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
    """A trained :class:`abts.control.policy.Policy` behind the filter: ``action = policy(obs, info)``.

    ``info`` is the environment's info dict of the step that gave ``obs`` (the filter needs the state:
    speeds, distances to the box, μ).  Call :meth:`reset` at every episode's start to restart the count.
    """

    def __init__(self, policy, scenario: Scenario):
        super().__init__(Learned(policy), scenario)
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
