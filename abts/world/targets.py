"""What a stopped or leading target is: a car of the scenario's size, or a motorcycle, a bicycle or a person.

A static-obstacle or lead-vehicle case may name its ``target`` (Euro NCAP 2026's CMRs and CMRb run into a
motorcycle, CPLA and CBLA into a person walking and a cyclist riding along the lane).  Each is a SUMO vehicle of its
own vClass, with the size SUMO 1.28 gives that class by default (read off ``libsumo.vehicletype`` for a vType that
names only its vClass): the route files of abts's static-obstacle and car-ahead networks carry one vType each
(:func:`abts.world.generate.write_vtypes`), so FCD replays show them.  The target's rear stands where a car's would
(the site's ``target_m``): its front is placed its length ahead of that point.  The rules read the rear, so a
target's kind changes what is seen and shown, not the gap.

At the intersection a case's ``target`` (a motorcycle or a bicycle, :data:`CROSSING`) is the crossing road user
that ignores the ego's right of way: its size shapes the conflict zone (:func:`abts.world.sites.needs_of`): the car's
stretch is its lengthened body against the narrower one's corridor, the target's its own lengthened body against the
car's (:mod:`abts.world.conflict`).

A case's ``target_offset_m`` stands the target off the ego's lane centre (m, + to the ego's left): Euro NCAP 2026's
impact locations, where the ego's front would strike the target's centre line.  The offset moves the point the
sensor sees, the observation and the rules read (the target's rear centre), so it decides when the target leaves a
narrow field of view close ahead.  SUMO keeps the target itself on the lane centre (abts runs SUMO without its
sublane model), so FCD shows it there; that changes nothing judged, because an offset must leave the target
overlapping the ego's front (:func:`max_offset_m`) and the gap is judged along the ego's path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Target:
    vclass: str
    length_m: float
    width_m: float


#: The targets besides a car, with SUMO 1.28's default sizes of their vClass.
TARGETS = {
    "motorcycle": Target("motorcycle", 2.2, 0.9),
    "bicycle": Target("bicycle", 1.6, 0.65),
    "pedestrian": Target("pedestrian", 0.215, 0.478),
}
#: The kinds whose obstacle can be one of :data:`TARGETS`.
KINDS = ("static_obstacle", "lead_vehicle")
#: The targets that can be the intersection's crossing road user (Euro NCAP 2026's CMFtap and CMCscp: a motorcycle).
CROSSING = ("motorcycle", "bicycle")
CAR = "car"


def of_kind(kind: str) -> tuple[str, ...]:
    """The targets a scenario kind's cases may name (its route files carry their vTypes)."""
    return tuple(TARGETS) if kind in KINDS else CROSSING if kind == "intersection" else ()


def type_id(target: str | None) -> str:
    """The vType a target drives as (a car: the scenario's ``other_type``)."""
    return "other_type" if target in (None, CAR) else f"target_{target}"


def length_m(scenario, target: str | None) -> float:
    """A target's length: a car is the scenario's vehicle."""
    return scenario.vehicle.length_m if target in (None, CAR) else TARGETS[target].length_m


def width_m(scenario, target: str | None) -> float:
    """A target's width: a car is the scenario's vehicle."""
    return scenario.vehicle.width_m if target in (None, CAR) else TARGETS[target].width_m


def max_offset_m(scenario, target: str | None) -> float:
    """The largest lateral offset (m, either side) at which the target still overlaps the ego's front: half the
    sum of both widths."""
    return (scenario.vehicle.width_m + width_m(scenario, target)) / 2.0


def offset_of_impact_location(scenario, location: float) -> float:
    """The target's offset from the ego's centre line (m, + left) for an impact location across the ego's front:
    0 at its left edge, 1 at its right, beyond them outside (Euro NCAP 2026's columns run from −0.25 to 1.25,
    :mod:`abts.envs.ncap2026`)."""
    return (0.5 - location) * scenario.vehicle.width_m


def rear_centre(x, y, heading, length_m, offset_m):
    """A target's rear centre from a point ``length_m`` ahead of it on the lane centre (the front bumper SUMO reads; 0:
    the point itself), the lane's heading (rad) and the target's offset to the left (m); floats or arrays."""
    c, s = np.cos(heading), np.sin(heading)
    return x - length_m * c - offset_m * s, y - length_m * s + offset_m * c
