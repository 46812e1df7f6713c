"""The pedestrian scenario's street geometry: where a pedestrian starts, where it would be hit, what the ego sees.

Positions here are in the **walk frame** (metres): ``along`` the ego's lane, forward, 0 at the line the
pedestrian walks on; ``lateral`` across it, to the ego's left, 0 on the centre line of the ego's lane.
:mod:`abts.world.generate` lays the street out with the same numbers (:class:`abts.world.scenario.Street`), and
:mod:`abts.world.network` reads the walking line's position back from the network netconvert wrote.

From the ego's right to its left the street is: near footpath, near sidewalk, parking lane, the ego's lane,
the oncoming lane, far sidewalk, far footpath.  A ``near`` pedestrian starts on the near footpath and walks
to the left; a ``far`` one starts on the far footpath and walks to the right, across the oncoming lane first.

A case's ``impact_offset`` says where on the car's front the pedestrian would be hit if neither changed
speed, as a share of the car's width from the side the pedestrian comes from (Euro NCAP's convention:
CPNA-25 is hit a quarter of the way in from the near side).  The start follows from it: the pedestrian
is where it walks to that point in the time the ego needs to reach the walking line.
"""

from __future__ import annotations

from dataclasses import dataclass

from abts.world.scenario import Scenario

SIDES = ("near", "far")
#: The crossing's width along the street, and the footpaths' (m).
CROSSING_WIDTH_M = 2.0


@dataclass(frozen=True)
class Layout:
    """Lateral positions of the street's parts in the walk frame (m, left positive)."""

    near_footpath_m: float
    """Where the near footpath meets the sidewalk (negative: to the ego's right)."""
    far_footpath_m: float
    parked_lateral_m: float
    """The parked car's centre line: the middle of the parking lane."""


@dataclass(frozen=True)
class WalkSite:
    """Where on a network the pedestrian walks (read from the network by :mod:`abts.world.network`)."""

    origin_xy: tuple[float, float]
    """The walk frame's origin: the ego lane's centre line on the walking line (SUMO coordinates, m)."""
    along_xy: tuple[float, float]
    """Unit vector along the ego's lane."""
    near_footpath: str
    """The footpath a near-side pedestrian starts on; it runs towards the street."""
    far_footpath: str
    """The far footpath; it runs away from the street."""
    footpath_length_m: float
    parking_edge: str
    """The edge the parked car stands on (it runs along the ego's) ..."""
    parking_lane: int
    """... and its lane index there."""
    parking_line_m: float
    """The walking line as a position on the parking lane (m from its start)."""


def layout(scenario: Scenario) -> Layout:
    lane, street = scenario.road.lane_width_m, scenario.street
    near_kerb = -lane / 2 - street.parking_lane_width_m
    far_kerb = 1.5 * lane  # across the oncoming lane
    return Layout(
        near_kerb - street.sidewalk_width_m, far_kerb + street.sidewalk_width_m, -lane / 2 - street.parking_lane_width_m / 2
    )


def walk_sign(side: str) -> float:
    """+1: the pedestrian walks to the ego's left (from the near side); −1: to its right."""
    return 1.0 if side == "near" else -1.0


def impact_lateral_m(scenario: Scenario, side: str, offset: float) -> float:
    """Where across the car's front (walk frame) the pedestrian would be hit: ``offset`` of the width in from its side."""
    half = scenario.vehicle.width_m / 2
    return walk_sign(side) * (offset * scenario.vehicle.width_m - half)


def time_to_line_s(case) -> float:
    """The ego's time to reach the walking line at its initial speed (the case's TTC)."""
    return case.ego_distance / case.ego_speed if case.ego_speed > 0 else float("inf")


def start_lateral_m(scenario: Scenario, case) -> float:
    """The pedestrian's start (walk frame): where it is the ego's time to the line before the impact point."""
    walked = case.pedestrian_speed * time_to_line_s(case)
    return impact_lateral_m(scenario, case.pedestrian_side, case.impact_offset) - walk_sign(case.pedestrian_side) * walked


def start_on_footpath_m(scenario: Scenario, case) -> float:
    """How far along its footpath, outwards from the sidewalk, the pedestrian starts (negative: not on it)."""
    end = layout(scenario)
    start = start_lateral_m(scenario, case)
    return end.near_footpath_m - start if case.pedestrian_side == "near" else start - end.far_footpath_m


def start_problem(scenario: Scenario, case) -> str | None:
    """Why the pedestrian of ``case`` cannot start where the case puts it (None: it can).

    A pedestrian starts on its footpath: a start on the sidewalk or the road would mean it was already
    crossing when the episode began (SUMO inserts persons on footpaths and sidewalks, not on crossings).
    """
    if case.ego_speed <= 0:
        return "ego_speed=0: the pedestrian's start follows from the ego's time to its path, which is then infinite"
    on_path = start_on_footpath_m(scenario, case)
    length = scenario.street.footpath_length_m
    if on_path < 0:
        return (
            f"the pedestrian would start {-on_path:.2f} m inside the street (its footpath ends where the sidewalk "
            "begins): the ego must start farther away, or the pedestrian walk faster"
        )
    if on_path > length:
        return (
            f"the pedestrian would start {on_path:.2f} m out along its {length:g} m footpath: the ego must start "
            "nearer, or the pedestrian walk slower"
        )
    return None


def parked_front_m(scenario: Scenario) -> float:
    """The parked car's front bumper in the walk frame (along; it stands ``parked_gap_m`` short of the pedestrian)."""
    return -scenario.street.pedestrian_width_m / 2 - scenario.street.parked_gap_m


def hidden_behind_m(scenario: Scenario) -> float:
    """The parked car's road-side edge (lateral): a near-side pedestrian whose centre is still beyond it is hidden.

    The parked car stands at the head of the kerb-side row of parked cars of Euro NCAP's obstructed-child test:
    the ego's sensor sees nothing on the kerb side of that row (the footpath, the sidewalk, the parking lane), so
    the pedestrian appears when it steps past the car's edge into the road, and not before.
    """
    return layout(scenario).parked_lateral_m + scenario.vehicle.width_m / 2
