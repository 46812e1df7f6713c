"""The safety-box view for the rule-based baselines (scenarios 2 and 3), taken from the environment's ``info``.

The environment reports, along the ego's and the foe's (the crossing car's, the pedestrian's) paths, how far
each is from entering the safety box and from its rear leaving it (:func:`abts.envs.rules.situation`); yielding
and "time to clear" need exactly that, so the baselines see what the rules judge.

A pedestrian the ego's sensor does not see (``info["visible"]`` false) is no threat to a baseline:
it brakes for what it can see, as the learned policy does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class BoxView:
    """Scenarios 2 and 3, along the ego's and the foe's paths (m, m/s); negative distances lie behind one's front."""

    ego_near_m: float
    """Ego front bumper to the safety box's near side (= ``info["gap_m"]``)."""
    ego_far_m: float
    """Distance the ego still drives until its rear bumper leaves the safety box (≤ 0: cleared)."""
    foe_near_m: float
    """The foe's front to the safety box (= ``info["foe_to_box_m"]``)."""
    foe_far_m: float
    """Distance the foe still goes until its rear leaves the safety box (≤ 0: cleared)."""
    foe_speed: float
    sensed: bool = True
    """Whether the ego's sensor sees the foe now (a pedestrian behind a parked car: not yet)."""

    @property
    def ego_cleared(self) -> bool:
        return self.ego_far_m <= 0.0

    @property
    def foe_cleared(self) -> bool:
        return self.foe_far_m <= 0.0

    def ego_clears_first(self, ego_speed: float) -> bool:
        """At constant speeds, the ego's rear leaves the box before the foe's front enters it."""
        if self.ego_cleared:
            return True
        if ego_speed <= 0.0:
            return False
        foe_in = math.inf if self.foe_speed <= 0.0 else max(self.foe_near_m, 0.0) / self.foe_speed
        return self.ego_far_m / ego_speed < foe_in


def box_view(info: dict) -> BoxView | None:
    """The box geometry of one step's ``info`` (None in scenario 1, which has no safety box; ``visible`` is in the
    pedestrian's ``info`` only, the one foe that can be hidden)."""
    if "ego_to_clear_m" not in info:
        return None
    return BoxView(
        info["gap_m"],
        info["ego_to_clear_m"],
        info["foe_to_box_m"],
        info["foe_to_clear_m"],
        info["foe_speed"],
        info.get("visible", True),
    )
