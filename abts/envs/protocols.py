"""Euro NCAP's AEB test grids as abts-eval cases (``--protocol euro-ncap-cpna`` ..., repeatable).

Each protocol is its test's grid of test points on a dry road, on the scenario kind and network abts plays it on
(:data:`ALL_PROTOCOLS`); :func:`protocol_problem` says in one line why a network does not fit.

**Pedestrian crossing tests**, Euro NCAP's AEB VRU test protocol (v4.5.1, 2023): the car at 10–60 km/h in steps of
5 km/h towards a pedestrian target that crosses its path, on the pedestrian kind (``sumo_nets/pedestrian.net.xml``):

* **CPNA** (Car-to-Pedestrian Nearside Adult): an adult walking at 5 km/h from the near side,
  hit at 25 % (CPNA-25) or 75 % (CPNA-75) of the car's width;
* **CPFA** (Farside Adult): an adult running at 8 km/h from the far side, hit at 50 %;
* **CPNC** (Nearside Child; CPNCO, "obstructed", in v4): a child walking at 5 km/h from the near
  side out from behind parked cars, hit at 50 %.

Impact points are shares of the car's width from the side the pedestrian comes from.  Euro NCAP
starts the target 4 m (near side) or 6 m (far side) from the car's centre line and lets it
accelerate over 1–1.5 m; on abts's street (:mod:`abts.world.pedestrian`) a pedestrian starts on its
footpath, so here it starts :data:`START_OUT_M` out along the footpath at full speed and walks a
little farther.  The impact point, both speeds and the obstruction are the protocol's; the ego's
start distance follows from them (it reaches the walking line when the pedestrian reaches the
impact point).

**Car-to-car tests**, Euro NCAP's AEB Car-to-Car test protocol v4.3.1 (2024).  Every test point starts at the
protocol's T0, a time to collision of :data:`T0_S` (4 s) at the test speeds, and is driven at **100 % overlap only**:
abts's control is longitudinal (one brake/throttle value), so the protocol's lateral offsets (−50 … +75 % overlap)
and its steering paths are not abts's to test.

* ``euro-ncap-ccrs`` (Car-to-Car Rear stationary): a stopped car ahead, the ego at 10–80 km/h in 5 km/h steps, on
  the static-obstacle kind (``sumo_nets/static_obstacle.net.xml``): the gap to the stopped car's rear bumper is
  the ego's speed × 4 s.
* ``euro-ncap-cccscp`` (Car-to-Car Crossing Straight Crossing Path): the ego and the target drive straight across a
  90° junction, each at 20–60 km/h in 10 km/h steps, timed so that at constant speeds the ego's front centre would
  strike the target's side at 25 % of its length from its front; on abts's own intersection
  (``sumo_nets/intersection.net.xml``, one right-angle crossing, the target running the ego's right of way).
* ``euro-ncap-ccftap`` (Car-to-Car Front Turn-Across-Path): the ego turns left across the path of an oncoming
  target that drives straight on, the ego at 10/15/20 km/h, the target at 30/45/60 km/h, timed so that both front
  bumpers would reach the crossing point of their lanes' centre lines together; at the site
  :data:`CCFTAP_SITE` of the generated family's junctions (``sumo_nets/family/x090_l1_pri.net.xml``: a 90°
  two-way crossroads), where the ego's link is a left turn and the foe comes straight from the opposite approach.
  The ego's path through the turn is SUMO's internal lane, driven at whatever speed the policy gives.

* ``euro-ncap-ccrm`` (Car-to-Car Rear moving): a car ahead at a constant 20 km/h, the ego at 30–80 km/h in 5 km/h
  steps, on the lead-vehicle kind (``sumo_nets/lead_vehicle.net.xml``): the gap is the closing speed × 4 s.
* ``euro-ncap-ccrb`` (Car-to-Car Rear braking): both at 50 km/h, 12 or 40 m apart, the car ahead braking at 2 or
  6 m/s² down to a stop (4 test points), on the lead-vehicle kind.  It brakes :data:`CCRB_BRAKE_AT_S` after the start,
  at its full deceleration at once (the protocol lets the target reach it within 1 s, so abts's is the harder
  onset); before that both cars run at the test speed, as in the protocol's steady-state phase (at equal speeds the
  time to collision is unbounded, so this grid has no T0 of 4 s).

Test speeds are rounded to whole km/h in the case names (``ccrs-100_50kmh``, ``cccscp-25_40-30kmh``: ego 40,
target 30 km/h).  Sources: the protocols' public OpenSCENARIO models (vectorgrp/OSC-NCAP-scenarios), Euro NCAP's
test protocols (euroncap.com) and the notes the lead merges into docs; the scores are :mod:`abts.evaluate.ncap`'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from abts.world import targets
from abts.world.case import Case
from abts.world.pedestrian import impact_lateral_m, layout
from abts.world.scenario import DRY_FRICTION
from abts.world.sites import SiteError

KMH = 1.0 / 3.6
#: Euro NCAP's car speeds for the crossing tests, km/h.
CAR_SPEEDS_KMH = tuple(range(10, 61, 5))
#: Where on its footpath the pedestrian starts, from the sidewalk (m): out of sight of nothing, on no road.
START_OUT_M = 0.5
#: The car-to-car tests' T0: the time to collision at the test speeds when a test point starts (s).
T0_S = 4.0
CCRS_SPEEDS_KMH = tuple(range(10, 81, 5))
CCCSCP_SPEEDS_KMH = tuple(range(20, 61, 10))
CCFTAP_EGO_KMH, CCFTAP_TARGET_KMH = (10, 15, 20), (30, 45, 60)
#: CCRm: the ego's test speeds and the target's constant speed, km/h.
CCRM_SPEEDS_KMH, CCRM_TARGET_KMH = tuple(range(30, 81, 5)), 20
#: CCRb: both cars' speed (km/h), the target's decelerations (m/s²) and the headways (m, bumper to bumper).
CCRB_SPEED_KMH, CCRB_DECELS_MPS2, CCRB_GAPS_M = 50, (2.0, 6.0), (12.0, 40.0)
#: CCRb: when the target starts braking (s after the start): a second of steady following first.
CCRB_BRAKE_AT_S = 1.0
#: CCCscp: where on the target's side the ego's front centre strikes it, as a share of its length from its front.
CCCSCP_IMPACT_SHARE = 0.25
#: CCFtap's site on the family's crossroads: (junction, ego_from, ego_to, foe_from, foe_to), the ego turning left.
CCFTAP_SITE = ("center", "ego_in", "foe_opp_out", "ego_opp_in", "ego_opp_out")
#: Euro NCAP 2026's crossing cyclist on the family's crossroads, the ego straight on: CBNA's from the ego's right (the
#: near side, the crossing road's far lane), CBFA's from its left (the far side, its near lane).
CBNA_SITE = ("center", "ego_in", "ego_out", "foe_opp_in", "foe_opp_out")
CBFA_SITE = ("center", "ego_in", "ego_out", "foe_in", "foe_out")
_SITE_WORDS = {
    CCFTAP_SITE: "a left turn across an oncoming straight path, the site",
    CBNA_SITE: "a straight path across a road user from the right, the site",
    CBFA_SITE: "a straight path across a road user from the left, the site",
}


@dataclass(frozen=True)
class Test:
    """A pedestrian crossing test: the side it comes from, its speed, where it is hit, whether a parked car hides it."""

    side: str
    speed_kmh: float
    impacts: tuple[float, ...]
    occluded: bool = False


@dataclass(frozen=True)
class Protocol:
    """One ``--protocol``: the Euro NCAP test, the scenario kind and network it plays on, and its grid of cases."""

    test: str
    """Euro NCAP's name of the test (CCRs, CPNA, ...): the score's row."""
    kind: str
    """The scenario kind it plays on."""
    network: str
    """The network it is built for (a shipped name), for the refusal line."""
    grid: Callable
    """(scenario, network, name) → the cases."""
    pedestrian: Test | None = None
    site: tuple[str, ...] | None = None
    """A site the cases name (on a network abts did not generate); None: the network's own site."""
    blocks: tuple[str, ...] = ()
    """Euro NCAP 2026: the calculator template's blocks the protocol plays (:mod:`abts.envs.ncap2026`)."""
    target: str | None = None
    """Euro NCAP 2026: the stopped or leading target when it is not a car (:mod:`abts.world.targets`)."""
    crossing_from: str | None = None
    """Euro NCAP 2026's crossing and turning tests with impact locations: the side of the ego's front (``right`` or
    ``left``) the crossing road user comes from at the impact."""
    turn: tuple[str, str] | None = None
    """Euro NCAP 2026's turning tests: the template rows' (turn, target direction) the part plays, the block's other
    rows being no site's of abts (:func:`plays`)."""


def plays(protocol: Protocol, cell) -> bool:
    """Whether a 2026 part plays this cell of its blocks (a turning test plays the rows of its turn only)."""
    return protocol.turn is None or (cell.turn, cell.target_direction) == protocol.turn


def _pedestrian_grid(scenario, network, name: str) -> list[Case]:
    """Every car speed × impact point, named ``<test>-<impact %>_<km/h>``."""
    test = ALL_PROTOCOLS[name].pedestrian
    label = name.removeprefix("euro-ncap-")
    return [
        pedestrian_case(scenario, test, impact, kmh, f"{label}-{round(impact * 100):d}_{kmh:02d}kmh")
        for impact in test.impacts
        for kmh in CAR_SPEEDS_KMH
    ]


def pedestrian_case(scenario, test: Test, impact: float, kmh: float, name: str, night: bool = False) -> Case:
    """One crossing test point: the car at ``kmh`` towards ``test``'s pedestrian, hit at ``impact`` (a share of the
    car's width from the pedestrian's side) if neither changed speed; ``night``: in the dark (the sensor's night
    range)."""
    street = layout(scenario)
    start = street.near_footpath_m - START_OUT_M if test.side == "near" else street.far_footpath_m + START_OUT_M
    walk_mps = test.speed_kmh * KMH
    walked_m = abs(impact_lateral_m(scenario, test.side, impact) - start)
    ego_mps = kmh * KMH
    return Case(
        ego_speed=round(ego_mps, 4),
        ego_distance=round(ego_mps * walked_m / walk_mps, 4),
        pedestrian_speed=round(walk_mps, 4),
        pedestrian_side=test.side,
        impact_offset=round(impact, 4),
        occluded=test.occluded,
        friction=DRY_FRICTION,  # Euro NCAP tests on dry asphalt
        night=True if night else None,
        case=name,
    )


def _ccrs_grid(scenario, network, name: str) -> list[Case]:
    """The stopped car T0 × the ego's speed ahead (its rear bumper), at every test speed."""
    return [stopped_car_case(kmh, f"ccrs-100_{kmh:02d}kmh") for kmh in CCRS_SPEEDS_KMH]


def _ccrm_grid(scenario, network, name: str) -> list[Case]:
    """The car ahead at a constant 20 km/h, T0 × the closing speed ahead, at every test speed."""
    return [car_ahead_case(kmh, CCRM_TARGET_KMH, f"ccrm-100_{kmh:02d}kmh") for kmh in CCRM_SPEEDS_KMH]


def _ccrb_grid(scenario, network, name: str) -> list[Case]:
    """Both at 50 km/h; every deceleration × headway."""
    return [
        braking_car_case(CCRB_SPEED_KMH, decel, gap, f"ccrb-100_{decel:g}mps2_{gap:g}m")
        for decel in CCRB_DECELS_MPS2
        for gap in CCRB_GAPS_M
    ]


def stopped_car_case(kmh: float, name: str, target: str | None = None) -> Case:
    """CCRs's test point: the ego at ``kmh``, the stopped car's (``target``'s) rear bumper T0 × its speed ahead."""
    return Case(
        ego_speed=round(kmh * KMH, 4),
        obstacle_distance=round(kmh * KMH * T0_S, 4),
        friction=DRY_FRICTION,
        case=name,
        target=target,
    )


def car_ahead_case(kmh: float, target_kmh: float, name: str, target: str | None = None, night: bool = False) -> Case:
    """CCRm's test point: the car ahead (``target``) at a constant ``target_kmh``, T0 × the closing speed ahead."""
    ego, speed = kmh * KMH, target_kmh * KMH
    return Case(
        ego_speed=round(ego, 4),
        lead_speed=round(speed, 4),
        lead_gap=round((ego - speed) * T0_S, 4),
        lead_decel=0.0,
        lead_brake_at_s=0.0,
        friction=DRY_FRICTION,
        case=name,
        target=target,
        night=True if night else None,
    )


def braking_car_case(kmh: float, decel_mps2: float, gap_m: float, name: str, target: str | None = None) -> Case:
    """CCRb's test point: both at ``kmh``, ``gap_m`` apart; the car ahead (``target``) brakes at ``decel_mps2`` to a
    stop :data:`CCRB_BRAKE_AT_S` after the start."""
    speed = round(kmh * KMH, 4)
    return Case(
        ego_speed=speed,
        lead_speed=speed,
        lead_gap=round(gap_m, 4),
        lead_decel=decel_mps2,
        lead_brake_at_s=CCRB_BRAKE_AT_S,
        friction=DRY_FRICTION,
        case=name,
        target=target,
    )


def _site_of(network, key: tuple[str, ...] | None):
    """The site a protocol plays at: the one it names, else the network's own (abts's generated networks have one)."""
    if key is None:
        return network.sites[0]
    return network.sites[network.site_index(Case(ego_speed=0.0, **_site_keys(key)), 0)]


def _site_keys(key: tuple[str, ...] | None) -> dict:
    return {} if key is None else dict(zip(("junction", "ego_from", "ego_to", "foe_from", "foe_to"), key))


def _crossing_grid(scenario, network, name: str) -> list[Case]:
    """CCCscp and CCFtap: every pair of the test's speeds (:func:`crossing_case`)."""
    protocol = ALL_PROTOCOLS[name]
    if protocol.test == "CCCscp":
        grid = [(e, f) for e in CCCSCP_SPEEDS_KMH for f in CCCSCP_SPEEDS_KMH]
        label = f"cccscp-{round(CCCSCP_IMPACT_SHARE * 100)}"
    else:
        grid, label = [(e, f) for e in CCFTAP_EGO_KMH for f in CCFTAP_TARGET_KMH], "ccftap"
    return [
        crossing_case(scenario, network, protocol, ego_kmh, foe_kmh, f"{label}_{ego_kmh:02d}-{foe_kmh:02d}kmh")
        for ego_kmh, foe_kmh in grid
    ]


def crossing_case(
    scenario, network, protocol: Protocol, ego_kmh: float, foe_kmh: float, name: str, impact: float | None = None
) -> Case:
    """A crossing or turning test point: each car's stop-line distance such that, at constant speeds, the impact of
    the protocol happens :data:`T0_S` after the start (both cars' lane centre lines meet at their paths'
    ``conflict_m``; CCCscp: the ego's front centre strikes the target's side :data:`CCCSCP_IMPACT_SHARE` of its
    length from its front; the turning test: both front bumpers reach the crossing point together; a test point
    with an ``impact`` location: :func:`_impact_shifts`)."""
    site = _site_of(network, protocol.site)
    ego_to_conflict = site.ego.conflict_m - site.ego.stop_m
    foe_to_conflict = site.foe.conflict_m - site.foe.stop_m
    ego_extra, foe_extra = _impact_shifts(scenario, protocol, impact)
    ego_mps, foe_mps = ego_kmh * KMH, foe_kmh * KMH
    return Case(
        ego_speed=round(ego_mps, 4),
        foe_speed=round(foe_mps, 4),
        ego_distance=round(ego_mps * T0_S - ego_to_conflict + ego_extra, 4),
        foe_distance=round(foe_mps * T0_S - foe_to_conflict + foe_extra, 4),
        friction=DRY_FRICTION,
        case=name,
        target=protocol.target,
        **_site_keys(protocol.site),
    )


def _impact_shifts(scenario, protocol: Protocol, impact: float | None) -> tuple[float, float]:
    """How much farther back (m) the ego and the target start than with both fronts meeting at the crossing point.

    CCCscp and CMCscp: the ego's front meets the target's near side (half its width early) and the target's front is
    :data:`CCCSCP_IMPACT_SHARE` of its length past the ego's centre line.  A test point with an impact location
    (0: the ego's left front corner, 1: its right one; CBNA, CBFA, CBTA): the ego's front meets the target's near
    side, and the target's centre is then at that point across the ego's front, reached from
    :attr:`Protocol.crossing_from` (the protocol's own reference point on a cyclist was not available; abts reads
    its centre, as a pedestrian's).  Turning tests read the ego's front as square to the cyclist's path there."""
    length, width = targets.length_m(scenario, protocol.target), targets.width_m(scenario, protocol.target)
    if protocol.test in ("CCCscp", "CMCscp"):
        return width / 2, -CCCSCP_IMPACT_SHARE * length
    if impact is None:
        return 0.0, 0.0
    if protocol.crossing_from not in ("right", "left"):
        raise ValueError(f"{protocol.test}: a crossing test with impact locations needs crossing_from 'right' or 'left'")
    right_of_centre_m = (impact - 0.5) * scenario.vehicle.width_m
    past_centre_line_m = -right_of_centre_m if protocol.crossing_from == "right" else right_of_centre_m
    return width / 2, -(past_centre_line_m + length / 2)


ALL_PROTOCOLS = {
    "euro-ncap-cpna": Protocol("CPNA", "pedestrian", "pedestrian", _pedestrian_grid, Test("near", 5.0, (0.25, 0.75))),
    "euro-ncap-cpfa": Protocol("CPFA", "pedestrian", "pedestrian", _pedestrian_grid, Test("far", 8.0, (0.5,))),
    "euro-ncap-cpnc": Protocol("CPNC", "pedestrian", "pedestrian", _pedestrian_grid, Test("near", 5.0, (0.5,), occluded=True)),
    "euro-ncap-ccrs": Protocol("CCRs", "static_obstacle", "static_obstacle", _ccrs_grid),
    "euro-ncap-ccrm": Protocol("CCRm", "lead_vehicle", "lead_vehicle", _ccrm_grid),
    "euro-ncap-ccrb": Protocol("CCRb", "lead_vehicle", "lead_vehicle", _ccrb_grid),
    "euro-ncap-cccscp": Protocol("CCCscp", "intersection", "intersection", _crossing_grid),
    "euro-ncap-ccftap": Protocol("CCFtap", "intersection", "family/x090_l1_pri", _crossing_grid, site=CCFTAP_SITE),
}
"""Every ``--protocol`` by name."""
PROTOCOLS = {name: p for name, p in ALL_PROTOCOLS.items() if p.kind == "pedestrian"}
"""The pedestrian grids (the pedestrian scenario's Euro NCAP evaluation plays them all)."""


#: Euro NCAP 2026's Frontal Collisions: ``--protocol euro-ncap-2026`` plays every part of :data:`PROTOCOLS_2026`.
EURO_NCAP_2026 = "euro-ncap-2026"
#: CCRb in 2026, abts's assumption (the 2026 protocol's figures were not available; its calculator varies them by
#: ±2 m/s² and ±0.5 s of time headway in the robustness layers): v4.3.1's harder deceleration, and its shorter
#: headway (12 m at 50 km/h) as a time headway at every test speed.
CCRB_2026_DECEL_MPS2, CCRB_2026_HEADWAY_S = 6.0, 12.0 / (50 * KMH)
_NEAR, _FAR = Test("near", 5.0, ()), Test("far", 8.0, ())


def _grid_2026(scenario, network, name: str) -> list[Case]:
    """Every cell of the protocol's template blocks, as a case named after the cell (:attr:`ncap2026.Cell.name`)."""
    from abts.envs.ncap2026 import blocks

    protocol = PROTOCOLS_2026[name]
    return [
        _case_2026(scenario, network, protocol, cell)
        for block in protocol.blocks
        for cell in blocks()[block]
        if plays(protocol, cell)
    ]


def _case_2026(scenario, network, protocol: Protocol, cell) -> Case:
    """One 2026 test point.  A pedestrian's impact location runs from the car's left edge (0) to its right (1), abts's
    ``impact_offset`` from the pedestrian's side: a near-side (right) pedestrian's offset is 1 − the location."""
    test, kmh, name = protocol.test, cell.vut_kmh, cell.name
    if test in ("CCRs", "CMRs"):
        return _at_impact_location(scenario, cell, stopped_car_case(kmh, name, protocol.target))
    if test in ("CCRm", "CPLA", "CBLA"):
        return _at_impact_location(
            scenario, cell, car_ahead_case(kmh, cell.target_kmh, name, protocol.target, night=cell.night)
        )
    if test in ("CCRb", "CMRb"):
        case = braking_car_case(kmh, CCRB_2026_DECEL_MPS2, kmh * KMH * CCRB_2026_HEADWAY_S, name, protocol.target)
        return _at_impact_location(scenario, cell, case)
    if protocol.kind == "intersection":
        return crossing_case(scenario, network, protocol, kmh, cell.target_kmh, name, impact=cell.impact)
    side = _FAR if test == "CPFA" else _NEAR
    walker = Test(side.side, cell.target_kmh, (), occluded=test == "CPNCO")
    offset = cell.impact if side is _FAR else 1.0 - cell.impact
    return pedestrian_case(scenario, walker, offset, kmh, name, night=cell.night)


def _at_impact_location(scenario, cell, case: Case) -> Case:
    """A rear test point with its target standing at the cell's impact location across the ego's front
    (:func:`abts.world.targets.offset_of_impact_location`; the centre, 0.5, is no offset)."""
    offset = round(targets.offset_of_impact_location(scenario, cell.impact), 4)
    return dataclasses.replace(case, target_offset_m=offset or None)


def _part(test: str, kind: str, network: str, *blocks: str, **keys) -> Protocol:
    return Protocol(test, kind, network, _grid_2026, blocks=blocks or (test,), **keys)


#: The kind and network of the 2026 tests at the family's 90° crossroads (turning, and the crossing cyclist).
_X090 = ("intersection", "family/x090_l1_pri")
PROTOCOLS_2026 = {
    "euro-ncap-2026-ccrs": _part("CCRs", "static_obstacle", "static_obstacle"),
    "euro-ncap-2026-ccrm": _part("CCRm", "lead_vehicle", "lead_vehicle"),
    "euro-ncap-2026-ccrb": _part("CCRb", "lead_vehicle", "lead_vehicle"),
    "euro-ncap-2026-cmrs": _part("CMRs", "static_obstacle", "static_obstacle", target="motorcycle"),
    "euro-ncap-2026-cmrb": _part("CMRb", "lead_vehicle", "lead_vehicle", target="motorcycle"),
    "euro-ncap-2026-cccscp": _part("CCCscp", "intersection", "intersection"),
    "euro-ncap-2026-ccftap": _part("CCFtap", *_X090, site=CCFTAP_SITE),
    "euro-ncap-2026-cmcscp": _part("CMCscp", "intersection", "intersection", target="motorcycle"),
    "euro-ncap-2026-cmftap": _part("CMFtap", *_X090, site=CCFTAP_SITE, target="motorcycle"),
    "euro-ncap-2026-cpla": _part("CPLA", "lead_vehicle", "lead_vehicle", "CPLA day", "CPLA night", target="pedestrian"),
    "euro-ncap-2026-cbla": _part("CBLA", "lead_vehicle", "lead_vehicle", target="bicycle"),
    "euro-ncap-2026-cpna": _part("CPNA", "pedestrian", "pedestrian", "CPNA day", "CPNA night"),
    "euro-ncap-2026-cpfa": _part("CPFA", "pedestrian", "pedestrian", "CPFA day", "CPFA night"),
    "euro-ncap-2026-cpnco": _part("CPNCO", "pedestrian", "pedestrian", "CPNCO day", "CPNCO night"),
    "euro-ncap-2026-cbna": _part("CBNA", *_X090, site=CBNA_SITE, target="bicycle", crossing_from="right"),
    "euro-ncap-2026-cbfa": _part("CBFA", *_X090, site=CBFA_SITE, target="bicycle", crossing_from="left"),
    "euro-ncap-2026-cbta": _part(
        "CBTA",
        *_X090,
        "CBTAfs & CBTAns",
        "CBTAfo & CBTAno",
        site=CCFTAP_SITE,
        target="bicycle",
        crossing_from="right",
        turn=("farside", "opposite"),
    ),
}
"""Euro NCAP 2026's Frontal Collisions tests abts plays, each on its kind's network; scored together by Euro NCAP's
calculator (:mod:`abts.evaluate.workbook2026`), not by :mod:`abts.evaluate.ncap`."""


def protocol_of(name: str) -> Protocol:
    """The ``--protocol`` of this name: a v4.3.1 / v4.5.1 grid or a part of Euro NCAP 2026."""
    return ALL_PROTOCOLS.get(name) or PROTOCOLS_2026[name]


def expand_protocols(names: list[str]) -> list[str]:
    """``--protocol`` names with :data:`EURO_NCAP_2026` replaced by its parts."""
    return [part for name in names for part in (PROTOCOLS_2026 if name == EURO_NCAP_2026 else (name,))]


def protocol_problem(name: str, scenario, network) -> str | None:
    """Why protocol ``name`` cannot play on this scenario and network, in one line (None: it can)."""
    protocol = protocol_of(name)
    where = f"{network.path.name} ({scenario.kind})"
    wanted = f"sumo_nets/{protocol.network}.net.xml"
    if scenario.kind != protocol.kind:
        return f"--protocol {name} plays on the {protocol.kind} kind ({wanted}), not on {where}"
    if protocol.site is None and not network.generated:
        return f"--protocol {name} plays on abts's own {protocol.kind} network ({wanted}), not on {where}"
    if protocol.site is not None:
        try:
            _site_of(network, protocol.site)
        except SiteError:
            junction, ego_from, ego_to, foe_from, foe_to = protocol.site
            return (
                f"--protocol {name} needs {_SITE_WORDS.get(protocol.site, 'the site')} {junction}: "
                f"{ego_from}→{ego_to} against {foe_from}→{foe_to} of {wanted}; {network.path.name} has none"
            )
    return None


def protocol_cases(scenario, name: str, network=None) -> list[Case]:
    """The protocol's grid of cases (``network``: the one it plays on; the crossing tests read their site from it)."""
    return protocol_of(name).grid(scenario, network, name)


def test_of(name: str) -> Test:
    """A pedestrian protocol's test (side, speed, impact points, occlusion)."""
    return ALL_PROTOCOLS[name].pedestrian
