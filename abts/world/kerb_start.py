"""A pedestrian's kerb start, as the stepper plays it: where the person stands, when it steps out, where it walks.

Plain kinematics in the walk frame of :mod:`abts.world.pedestrian`; :class:`abts.world.stepper.SumoStepper` places
the SUMO person at :meth:`KerbStart.xy` every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from abts.world import pedestrian
from abts.world.case import Case
from abts.world.scenario import Scenario
from abts.world.sites import Site


@dataclass(slots=True)
class KerbStart:
    """A pedestrian that stands (at the kerb, or behind the parked car) and steps out when the ego's time to its walking
    line reaches the case's ``step_out_ttc_s``, accelerating to its speed over
    :data:`abts.world.pedestrian.STEP_OUT_ACCEL_M` (Euro NCAP's target), then walking on across to the other footpath.
    Positions are the walk frame's (:mod:`abts.world.pedestrian`): ``lateral`` to the ego's left on the walking line."""

    case: Case
    origin: tuple[float, float]
    along: tuple[float, float]
    line_m: float
    """The walking line's route coordinate on the ego's path."""
    start_m: float
    """Where it stands (lateral)."""
    sign: float
    walk_m: float
    """How far it walks before it stops, on the other footpath."""
    started_s: float | None = None
    """The simulation time it stepped out (None: still standing)."""

    @classmethod
    def of(cls, scenario: Scenario, case: Case, site: Site) -> KerbStart:
        street, sign = pedestrian.layout(scenario), pedestrian.walk_sign(case.pedestrian_side)
        start = pedestrian.step_out_start_lateral_m(scenario, case)
        end = street.far_footpath_m + 1.0 if sign > 0 else street.near_footpath_m - 1.0
        walk = site.walk
        return cls(case, walk.origin_xy, walk.along_xy, site.target_m, start, sign, abs(end - start))

    def walked_m(self, time_s: float) -> float:
        if self.started_s is None:
            return 0.0
        return min(pedestrian.stepped_m(self.case, time_s - self.started_s)[0], self.walk_m)

    def speed_mps(self, time_s: float) -> float:
        if self.started_s is None or self.walked_m(time_s) >= self.walk_m:
            return 0.0
        return pedestrian.stepped_m(self.case, time_s - self.started_s)[1]

    def xy(self, walked_m: float) -> tuple[float, float]:
        lateral = self.start_m + self.sign * walked_m
        (ox, oy), (ax, ay) = self.origin, self.along
        return ox - ay * lateral, oy + ax * lateral  # the left normal of the lane's direction is (-ay, ax)

    @property
    def heading(self) -> float:
        """Its walking direction (radians counter-clockwise from east), standing or walking."""
        ax, ay = self.along
        return math.atan2(self.sign * ax, -self.sign * ay)

    @property
    def sumo_angle_deg(self) -> float:
        return 90.0 - math.degrees(self.heading)
