"""Euro NCAP's car-to-pedestrian crossing tests as abts-eval case grids (``--protocol euro-ncap-cpna`` ...).

Euro NCAP's AEB VRU test protocol (v4.5.1, 2023) drives the car at 10–60 km/h in steps of 5 km/h
towards a pedestrian target that crosses its path:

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
impact point).  Sources: the protocol's public OpenSCENARIO models (vectorgrp/OSC-NCAP-scenarios)
and Euro NCAP's test protocol, euroncap.com.
"""

from __future__ import annotations

from dataclasses import dataclass

from abts.world.case import Case
from abts.world.pedestrian import impact_lateral_m, layout
from abts.world.scenario import DRY_FRICTION

KMH = 1.0 / 3.6
#: Euro NCAP's car speeds for the crossing tests, km/h.
CAR_SPEEDS_KMH = tuple(range(10, 61, 5))
#: Where on its footpath the pedestrian starts, from the sidewalk (m): out of sight of nothing, on no road.
START_OUT_M = 0.5


@dataclass(frozen=True)
class Test:
    side: str
    speed_kmh: float
    impacts: tuple[float, ...]
    occluded: bool = False


PROTOCOLS = {
    "euro-ncap-cpna": Test("near", 5.0, (0.25, 0.75)),
    "euro-ncap-cpfa": Test("far", 8.0, (0.5,)),
    "euro-ncap-cpnc": Test("near", 5.0, (0.5,), occluded=True),
}


def protocol_cases(scenario, name: str) -> list[Case]:
    """The protocol's grid: every car speed × impact point, named ``<test>-<impact %>_<km/h>``."""
    test = PROTOCOLS[name]
    street = layout(scenario)
    start = street.near_footpath_m - START_OUT_M if test.side == "near" else street.far_footpath_m + START_OUT_M
    walk_mps = test.speed_kmh * KMH
    cases = []
    for impact in test.impacts:
        walked_m = abs(impact_lateral_m(scenario, test.side, impact) - start)
        for kmh in CAR_SPEEDS_KMH:
            ego_mps = kmh * KMH
            cases.append(
                Case(
                    ego_speed=round(ego_mps, 4),
                    ego_distance=round(ego_mps * walked_m / walk_mps, 4),
                    pedestrian_speed=round(walk_mps, 4),
                    pedestrian_side=test.side,
                    impact_offset=impact,
                    occluded=test.occluded,
                    friction=DRY_FRICTION,  # Euro NCAP tests on dry asphalt
                    case=f"{name.removeprefix('euro-ncap-')}-{round(impact * 100):d}_{kmh:02d}kmh",
                )
            )
    return cases
