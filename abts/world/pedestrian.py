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


#: How far a standing pedestrian takes to reach its walking speed (m), at constant acceleration, by side: Euro NCAP's
#: pedestrian target accelerates over 1 m from the near side (5 km/h) and 1.5 m from the far side (8 km/h).
STEP_OUT_ACCEL_M = {"near": 1.0, "far": 1.5}


def step_out_accel_mps2(case) -> float:
    """The standing pedestrian's acceleration when it steps out: its speed reached over :data:`STEP_OUT_ACCEL_M`."""
    return case.pedestrian_speed**2 / (2.0 * STEP_OUT_ACCEL_M[case.pedestrian_side])


def stepped_m(case, t_s: float) -> tuple[float, float]:
    """(distance walked, speed) ``t_s`` after a standing pedestrian stepped out: accelerating, then at its speed."""
    if t_s <= 0.0:
        return 0.0, 0.0
    speed, accel = case.pedestrian_speed, step_out_accel_mps2(case)
    ramp_s = speed / accel
    if t_s <= ramp_s:
        return 0.5 * accel * t_s * t_s, accel * t_s
    return STEP_OUT_ACCEL_M[case.pedestrian_side] + speed * (t_s - ramp_s), speed


def step_out_start_lateral_m(scenario: Scenario, case) -> float:
    """Where a kerb-start pedestrian stands (walk frame): what it walks in ``step_out_ttc_s`` from standing before the
    impact point, so that it is there when a constant-speed ego reaches the walking line."""
    walked, _ = stepped_m(case, case.step_out_ttc_s)
    return impact_lateral_m(scenario, case.pedestrian_side, case.impact_offset) - walk_sign(case.pedestrian_side) * walked


def standing_range_m(scenario: Scenario, side: str) -> tuple[float, float]:
    """Where a kerb-start pedestrian may stand (walk frame lateral, low to high): from the far end of its footpath
    to the road's edge.  Near side: the footpath, the sidewalk and the parking lane (at the kerb, or out of sight
    behind the parked car), its body clear of the ego's lane; far side: the far footpath and sidewalk (the oncoming
    lane is no place to stand)."""
    street, lane = layout(scenario), scenario.road.lane_width_m
    half, length = scenario.street.pedestrian_width_m / 2, scenario.street.footpath_length_m
    if side == "near":
        return street.near_footpath_m - length, -lane / 2 - half
    return 1.5 * lane + half, street.far_footpath_m + length


def step_out_problem(scenario: Scenario, case) -> str | None:
    """Why a kerb-start case (``step_out_ttc_s`` set) cannot be played (None: it can)."""
    tau, line_s = case.step_out_ttc_s, time_to_line_s(case)
    if not 0.0 < tau <= line_s:
        return f"step_out_ttc_s={tau:g} s must lie in (0, {line_s:.2f}] s, the ego's time to the walking line at the start"
    start = step_out_start_lateral_m(scenario, case)
    low, high = standing_range_m(scenario, case.pedestrian_side)
    road_edge, inside = (high, start > high) if case.pedestrian_side == "near" else (low, start < low)
    if inside:
        return (
            f"the pedestrian would stand at {start:.2f} m across the street, on the road (it may stand up to "
            f"{road_edge:.2f} m): step out earlier (a larger step_out_ttc_s), walk faster, or be hit nearer its side"
        )
    if not low <= start <= high:
        return f"the pedestrian would stand at {start:.2f} m across the street, beyond its footpath: step out later"
    return None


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
    if getattr(case, "step_out_ttc_s", None) is not None:
        return step_out_problem(scenario, case)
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
