"""One episode's initial conditions (:class:`Case`) and their checks: the case keys users write, in SI units.

Column names are the case keys users rely on and carry SI units: ``ego_speed`` (m/s),
``obstacle_distance`` (m, scenario 1), ``foe_speed`` (m/s), ``ego_distance`` and
``foe_distance`` (m, front bumper to the stop line; scenario 2), an optional ``case``
that names the row, an optional ``friction`` (the road's μ; default the scenario's) and an optional ``night``
(true/false, default false: the case plays at night, where the sensor sees as far as its ``night_range_m``,
:mod:`abts.world.sensor`); a static-obstacle or lead-vehicle case an optional ``target`` (``car``, the default,
``motorcycle``, ``bicycle`` or ``pedestrian``: :mod:`abts.world.targets`; an intersection's crossing road user a
``motorcycle`` or ``bicycle``) and an optional ``target_offset_m`` (m,
+ to the ego's left: the target stands off the lane centre, still overlapping the ego's front).
The intersection's optional ``foe_accel`` (m/s², from the start; below 0 it brakes) makes the crossing car
speed up or brake: it stops at 0 and drives at most :func:`foe_top_speed_mps`; without it (or at 0) it keeps
its speed, as before.
The pedestrian kind's keys are ``ego_speed``, ``ego_distance`` (m, front bumper to the
pedestrian's walking line), ``pedestrian_speed`` (m/s), ``pedestrian_side`` (``near``: from
the kerb on the ego's right, or ``far``), ``impact_offset`` (0–1, :mod:`abts.world.pedestrian`) and
``occluded`` (true/false, optional: a parked car hides a near-side pedestrian).
The lead vehicle's keys are ``ego_speed``, ``lead_speed`` (m/s, the car ahead's), ``lead_gap`` (m, the ego's front
bumper to its rear bumper), ``lead_decel`` (m/s², ≥ 0: it brakes at this down to a stop; 0: it keeps its speed) and
``lead_brake_at_s`` (s after the start it starts braking; :mod:`abts.world.lead`).
On a network abts did not generate a case also names its site (:mod:`abts.world.sites`):
``junction, ego_from, ego_to`` and, for the intersection, ``foe_from, foe_to``; distances
then run along the approach, across upstream edges.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from abts.world import lead, pedestrian, targets
from abts.world.scenario import MAX_FRICTION, Scenario
from abts.world.sites import SITE_COLUMNS, SiteError, site_columns

STATIC_COLUMNS = ("ego_speed", "obstacle_distance")
#: What a case may set about its scene besides its physics (Euro NCAP 2026's night blocks, targets that are no car,
#: impact locations): episodes.csv has their columns when a run's cases set them, and a cases CSV may.
SCENE_KEYS = ("night", "target", "target_offset_m")
#: Keys a case may carry besides its site and physical columns.
OPTIONAL_KEYS = ("case", "net", "friction", *SCENE_KEYS)
INTERSECTION_COLUMNS = ("ego_speed", "foe_speed", "ego_distance", "foe_distance")
LEAD_COLUMNS = ("ego_speed", "lead_speed", "lead_gap", "lead_decel", "lead_brake_at_s")
#: 1 g: a car ahead braking harder is a typo, not a car.
MAX_LEAD_DECEL_MPS2 = 9.81
PEDESTRIAN_COLUMNS = ("ego_speed", "ego_distance", "pedestrian_speed", "pedestrian_side", "impact_offset", "occluded")
#: Pedestrian keys that are not numbers, and the optional one (a case without it is not occluded).
_WORDS, OPTIONAL_COLUMNS = ("pedestrian_side", "occluded"), ("occluded",)
_TRUE, _FALSE = ("true", "1", "yes"), ("false", "0", "no", "")
#: 216 km/h: faster than any case of this task; above it is a typo, not a scenario
#: (the generated vTypes let SUMO insert cars up to twice the road's 33.33 m/s).
MAX_SPEED_MPS = 60.0
#: The intersection's optional key: the crossing car's constant acceleration (m/s²; absent or empty: none).
FOE_ACCEL_KEY = "foe_accel"
#: 1 g either way: a harder push or stop is a typo, not a car.
MAX_FOE_ACCEL_MPS2 = 9.81
#: The pedestrian's optional key: it stands (at the kerb, or behind the parked car) until the ego's time to the
#: walking line falls to this many seconds, then steps out (:func:`abts.world.pedestrian.stepped_m`); absent: it walks
#: from the start.
STEP_OUT_KEY = "step_out_ttc_s"
#: A sprinter's top speed: a faster pedestrian is a typo (Euro NCAP's run across the road is 8 km/h, 2.2 m/s).
MAX_PEDESTRIAN_SPEED_MPS = 10.0


class CaseError(ValueError):
    """An explicit case is wrong; the message names the key (and row) at fault."""


@dataclass(frozen=True)
class Case:
    ego_speed: float
    obstacle_distance: float | None = None
    foe_speed: float | None = None
    ego_distance: float | None = None
    foe_distance: float | None = None
    case: str | None = None
    junction: str | None = None
    ego_from: str | None = None
    ego_to: str | None = None
    foe_from: str | None = None
    foe_to: str | None = None
    net: str | None = None
    """With several networks (:class:`abts.envs.network_choice.NetworkChoice`): the network file the case plays on."""
    friction: float | None = None
    """The road's friction coefficient μ (None: the scenario's, when it is fixed)."""
    night: bool | None = None
    """The case plays at night: the sensor's range is its ``night_range_m`` (None or False: by day)."""
    target: str | None = None
    """The static obstacle or the car ahead is a motorcycle, a bicycle or a person, the intersection's crossing road
    user a motorcycle or a bicycle (:mod:`abts.world.targets`); None: a car."""
    target_offset_m: float | None = None
    """The target's centre stands this far off the ego's lane centre (m, + to the ego's left; None or 0: on it)."""
    pedestrian_speed: float | None = None
    pedestrian_side: str | None = None
    impact_offset: float | None = None
    occluded: bool | None = None
    foe_accel: float | None = None
    """The intersection: the crossing car's constant acceleration from the start (m/s²); None or 0: it keeps its speed."""
    step_out_ttc_s: float | None = None
    """The pedestrian: it stands still until the ego's time to the walking line (distance over its current speed) falls
    to this value (s), then steps out; None: it walks from the start (:data:`STEP_OUT_KEY`)."""
    lead_speed: float | None = None
    """The lead vehicle: the car ahead's speed at the start (m/s)."""
    lead_gap: float | None = None
    """The lead vehicle: the ego's front bumper to the car ahead's rear bumper at the start (m)."""
    lead_decel: float | None = None
    """The lead vehicle: the car ahead's deceleration once it brakes, down to a stop (m/s², ≥ 0)."""
    lead_brake_at_s: float | None = None
    """The lead vehicle: when the car ahead starts braking (s after the start)."""

    def values(self) -> dict:
        """The columns that are set (site, then physical), by their case keys."""
        values = {k: v for k, v in asdict(self).items() if v is not None and k not in ("case", "net")}
        return {**{k: values.pop(k) for k in SITE_COLUMNS if k in values}, **values}

    def site_values(self) -> dict:
        """The site this case names (empty on abts's own networks, where each copy has its one site)."""
        return {k: getattr(self, k) for k in SITE_COLUMNS if getattr(self, k) is not None}


def scene_keys_set(cases) -> tuple[str, ...]:
    """The :data:`SCENE_KEYS` that some of ``cases`` set, in their order."""
    return tuple(key for key in SCENE_KEYS if any(getattr(case, key) is not None for case in cases))


def optional_columns(scenario: Scenario) -> tuple[str, ...]:
    """Case keys of this kind that a case or a cases CSV may carry besides :func:`columns_for` and the site."""
    if scenario.kind == "pedestrian":
        return (STEP_OUT_KEY,)
    return (FOE_ACCEL_KEY,) if scenario.kind == "intersection" else ()


def foe_top_speed_mps(scenario: Scenario, foe_speed: float) -> float:
    """The fastest a crossing car with ``foe_accel`` drives: the road's speed limit, or its initial speed if faster."""
    return max(scenario.road.speed_limit_mps, foe_speed)


def foe_speed_after(scenario: Scenario, case: Case, speed_mps: float) -> float:
    """The crossing car's speed one step after ``speed_mps`` under the case's ``foe_accel``: it stops at 0 and is capped
    at :func:`foe_top_speed_mps` (SUMO then moves it by that speed × step, as it moves the ego)."""
    step = scenario.episode.step_s
    return min(foe_top_speed_mps(scenario, case.foe_speed), max(0.0, speed_mps + case.foe_accel * step))


def columns_for(scenario: Scenario) -> tuple[str, ...]:
    if scenario.kind == "pedestrian":
        return PEDESTRIAN_COLUMNS
    if scenario.follows_lead:
        return LEAD_COLUMNS
    return STATIC_COLUMNS if scenario.is_static else INTERSECTION_COLUMNS


def _word(key: str, raw, where: str):
    """A pedestrian case's side (``near``/``far``) or occlusion (true/false) from a CSV cell or a Python value."""
    text = str(raw).strip().lower() if not isinstance(raw, bool) else str(raw).lower()
    if key == "pedestrian_side":
        if text not in pedestrian.SIDES:
            raise CaseError(f"{where}: pedestrian_side={raw!r} is not one of {list(pedestrian.SIDES)}")
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise CaseError(f"{where}: occluded={raw!r} is not true or false")


def case_from_mapping(scenario: Scenario, mapping: dict, where: str = "case") -> Case:
    """Validate an explicit case (``env.reset(options={"case": ...})`` or a CSV row).

    The site keys are optional here; the network decides whether it needs them
    (:meth:`abts.world.network.Network.site_index`) and whether the distances fit the site.
    """
    columns = columns_for(scenario)
    sites = site_columns(scenario.kind)
    for key in mapping:
        if key not in columns and key not in sites and key not in OPTIONAL_KEYS and key not in optional_columns(scenario):
            raise CaseError(f"{where}: unknown key '{key}' for {scenario.kind} (expected {[*sites, *columns]})")
    values = {}
    for key in columns:
        if key not in mapping and key not in OPTIONAL_COLUMNS:
            raise CaseError(f"{where}: missing key '{key}'")
        raw = mapping.get(key)
        if key in _WORDS:
            values[key] = _word(key, raw if raw is not None else "", where)
            continue
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise CaseError(f"{where}: {key}={raw!r} is not a number") from None
        if not math.isfinite(value):
            raise CaseError(f"{where}: {key}={raw!r} is not finite")
        values[key] = value
    named = {key: str(mapping[key]) for key in sites if mapping.get(key) not in (None, "")}
    if named and len(named) != len(sites):
        missing = [key for key in sites if key not in named]
        raise CaseError(f"{where}: names a site but lacks {missing} (a site is {list(sites)})")
    step_out = case_step_out(scenario, mapping.get(STEP_OUT_KEY), where)
    if step_out is not None:
        values[STEP_OUT_KEY] = step_out
    _check_physical(scenario, values, where, road=not named)
    name = mapping.get("case")
    net = mapping.get("net")
    target = case_target(scenario, mapping.get("target"), where)
    return Case(
        **values,
        case=None if name in (None, "") else str(name),
        **named,
        net=None if net in (None, "") else str(net),
        friction=case_friction(scenario, mapping.get("friction"), where),
        foe_accel=case_foe_accel(mapping.get(FOE_ACCEL_KEY), where),
        night=case_night(mapping.get("night"), where),
        target=target,
        target_offset_m=case_target_offset(scenario, mapping.get("target_offset_m"), target, where),
    )


def case_night(given, where: str = "case") -> bool | None:
    """A case's ``night``: True when it plays at night, None by day (absent, empty or false)."""
    if given in (None, ""):
        return None
    text = str(given).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return None
    raise CaseError(f"{where}: night={given!r} is not true or false")


def case_target(scenario: Scenario, given, where: str = "case") -> str | None:
    """A case's ``target``: a motorcycle, a bicycle or a person, on the kinds that have one (None: a car)."""
    if given in (None, ""):
        return None
    text = str(given).strip().lower()
    if text not in (targets.CAR, *targets.TARGETS):
        raise CaseError(f"{where}: target={given!r} is not one of {[targets.CAR, *targets.TARGETS]}")
    allowed = targets.of_kind(scenario.kind)
    if not allowed:
        kinds = [kind for kind in (*targets.KINDS, "intersection") if targets.of_kind(kind)]
        raise CaseError(f"{where}: target={given!r}: only a {', '.join(kinds[:-1])} or {kinds[-1]} case has a target")
    if text != targets.CAR and text not in allowed:
        raise CaseError(f"{where}: target={given!r}: the {scenario.kind} kind's targets are {[targets.CAR, *allowed]}")
    return None if text == targets.CAR else text


def _number(given, key: str, where: str) -> float | None:
    """An optional numeric case key's value: None when absent or empty, else its float (or a one-line error)."""
    if given in (None, ""):
        return None
    try:
        return float(given)
    except (TypeError, ValueError):
        raise CaseError(f"{where}: {key}={given!r} is not a number") from None


def case_target_offset(scenario: Scenario, given, target: str | None, where: str = "case") -> float | None:
    """A case's ``target_offset_m`` (m, on the kinds with a stopped or leading target): None when absent or empty (and
    for 0); the target must still overlap the ego's front."""
    offset = _number(given, "target_offset_m", where)
    if offset is None:
        return None
    if scenario.kind not in targets.KINDS:
        kinds = " or ".join(targets.KINDS)
        raise CaseError(f"{where}: target_offset_m={given!r}: only a {kinds} case's target stands off the lane")
    limit = targets.max_offset_m(scenario, target)
    if not abs(offset) < limit:
        raise CaseError(
            f"{where}: target_offset_m={given!r}: the target ({target or targets.CAR}) must overlap the ego's front, "
            f"|offset| < {limit:g} m"
        )
    return offset or None


def case_step_out(scenario: Scenario, given, where: str = "case") -> float | None:
    """A pedestrian case's ``step_out_ttc_s`` (s): None when absent or empty (it walks from the start)."""
    value = _number(given, STEP_OUT_KEY, where) if scenario.kind == "pedestrian" else None
    if value is None:
        return None
    if not 0.0 < value <= scenario.episode.time_limit_s:
        raise CaseError(f"{where}: {STEP_OUT_KEY}={given!r} s is outside (0, {scenario.episode.time_limit_s:g}]")
    return value


def case_foe_accel(given, where: str = "case") -> float | None:
    """An intersection case's ``foe_accel`` (m/s²): None when absent or empty (the crossing car keeps its speed)."""
    value = _number(given, FOE_ACCEL_KEY, where)
    if value is None:
        return None
    if not abs(value) <= MAX_FOE_ACCEL_MPS2:
        raise CaseError(f"{where}: {FOE_ACCEL_KEY}={given!r} m/s² is outside [-{MAX_FOE_ACCEL_MPS2}, {MAX_FOE_ACCEL_MPS2}]")
    return value


def case_friction(scenario: Scenario, given, where: str = "case") -> float:
    """A case's road friction μ: the one given, else the scenario's (which must then be fixed)."""
    low, high = scenario.cases.friction
    if given in (None, ""):
        if low != high:
            raise CaseError(f"{where}: missing key 'friction' ({scenario.name} samples it from [{low}, {high}])")
        return low
    try:
        value = float(given)
    except (TypeError, ValueError):
        raise CaseError(f"{where}: friction={given!r} is not a number") from None
    if not 0.0 < value <= MAX_FRICTION:
        raise CaseError(f"{where}: friction={given!r} is outside (0, {MAX_FRICTION}]")
    return value


def _check_physical(scenario: Scenario, values: dict, where: str, road: bool = True) -> None:
    """Speeds and distances a car can start with; ``road``: on abts's own road (a site checks its own run-up)."""
    for key in ("ego_speed", "foe_speed", "lead_speed"):
        if key in values and not 0.0 <= values[key] <= MAX_SPEED_MPS:
            raise CaseError(f"{where}: {key}={values[key]} m/s is outside [0, {MAX_SPEED_MPS}]")
    room = scenario.road.approach_length_m - scenario.vehicle.length_m if road else math.inf
    for key in ("obstacle_distance", "ego_distance", "foe_distance"):
        if key in values and not 0.0 <= values[key] <= room:
            raise CaseError(f"{where}: {key}={values[key]} m is outside the road [0, {room}] m")
    if scenario.kind == "pedestrian":
        _check_pedestrian(scenario, values, where)
    if scenario.follows_lead:
        _check_lead(scenario, values, where, room)
    if "obstacle_distance" in values and values["obstacle_distance"] <= scenario.episode.safety_distance_m:
        raise CaseError(
            f"{where}: obstacle_distance={values['obstacle_distance']} m starts inside the safety distance "
            f"({scenario.episode.safety_distance_m} m)"
        )


def _check_lead(scenario: Scenario, values: dict, where: str, room: float) -> None:
    """The car ahead: outside the safety distance and on the road, a deceleration a car has, a time from the start."""
    gap = values["lead_gap"]
    if not scenario.episode.safety_distance_m < gap <= room:
        raise CaseError(
            f"{where}: lead_gap={gap} m is outside ({scenario.episode.safety_distance_m}, {room}] m "
            "(the safety distance, the road behind the car ahead)"
        )
    if not 0.0 <= values["lead_decel"] <= MAX_LEAD_DECEL_MPS2:
        raise CaseError(f"{where}: lead_decel={values['lead_decel']} m/s² is outside [0, {MAX_LEAD_DECEL_MPS2}]")
    if not values["lead_brake_at_s"] >= 0.0:
        raise CaseError(f"{where}: lead_brake_at_s={values['lead_brake_at_s']} s is before the start (< 0)")


def _check_pedestrian(scenario: Scenario, values: dict, where: str) -> None:
    speed = values["pedestrian_speed"]
    if not 0.0 < speed <= MAX_PEDESTRIAN_SPEED_MPS:
        raise CaseError(f"{where}: pedestrian_speed={speed} m/s is outside (0, {MAX_PEDESTRIAN_SPEED_MPS}]")
    if not 0.0 <= values["impact_offset"] <= 1.0:
        raise CaseError(f"{where}: impact_offset={values['impact_offset']} is outside [0, 1] (a share of the car's width)")
    if values["occluded"] and values["pedestrian_side"] != "near":
        raise CaseError(f"{where}: occluded=true needs pedestrian_side=near (the parked car stands at the near kerb)")
    problem = pedestrian.start_problem(scenario, Case(**values))
    if problem:
        raise CaseError(f"{where}: {problem}")


def case_ttc_s(scenario: Scenario, case: Case) -> tuple[float, ...]:
    """Times to reach the obstacle or the stop line at the initial speeds (the TTC window's test)."""

    def reach(distance, speed):
        return distance / speed if speed > 0 else math.inf

    if scenario.is_static:
        return (reach(case.obstacle_distance, case.ego_speed),)
    if scenario.kind == "pedestrian":
        return (pedestrian.time_to_line_s(case),)
    if scenario.follows_lead:  # at the ego's constant speed, the car ahead driving its case
        safety = scenario.episode.safety_distance_m
        return (lead.time_to_breach_s(case.ego_speed, case.lead_gap, *lead_profile(case), safety),)
    return (reach(case.ego_distance, case.ego_speed), reach(case.foe_distance, case.foe_speed))


def lead_profile(case: Case) -> tuple[float, float, float]:
    """The car ahead's (speed, deceleration, braking time) of a lead-vehicle case (:mod:`abts.world.lead`)."""
    return case.lead_speed, case.lead_decel, case.lead_brake_at_s


def stop_distances(scenario: Scenario, case: Case, site=None) -> tuple[float, float | None]:
    """Each car's front bumper to the stop line at the end of its approach (m); the foe's is None in scenario 1
    and for the pedestrian (whose walking line lies ``site.target_m`` along the ego's path).

    A stopped car waits with its front bumper at the stop line, so the ego's distance to the
    line is the gap to it plus its length.
    """
    if scenario.kind == "intersection":
        return case.ego_distance, case.foe_distance
    if scenario.kind == "pedestrian":  # the walking line lies past the stop line (the crossing is on the junction)
        return case.ego_distance - (site.target_m - site.ego.stop_m), None
    if scenario.follows_lead:  # the car ahead starts with its front bumper on the path's stop line
        return case.lead_gap + scenario.vehicle.length_m, None
    extra = scenario.vehicle.length_m if scenario.kind == "static_obstacle" else 0.0
    return case.obstacle_distance + extra, None


def check_fits(scenario: Scenario, site, case: Case, where: str = "case") -> None:
    """Raise :class:`CaseError` if a car (or the pedestrian) of ``case`` cannot start where it says at ``site``."""
    if scenario.kind == "pedestrian":
        problem = pedestrian.start_problem(scenario, case)
        if problem:
            raise CaseError(f"{where}: {problem}")
    ego_m, foe_m = stop_distances(scenario, case, site)
    for name, path, distance in (("ego", site.ego, ego_m), ("foe", site.foe, foe_m)):
        if path is None or distance is None:
            continue
        try:
            path.depart(distance)
        except SiteError as err:
            key = "obstacle_distance" if scenario.is_static else "lead_gap" if scenario.follows_lead else f"{name}_distance"
            if scenario.kind == "pedestrian":
                raise CaseError(
                    f"{where}: ego_distance={case.ego_distance}: beyond the road's "
                    f"{site.target_m:.1f} m before the walking line"
                ) from None
            raise CaseError(f"{where}: {key}: {err}") from None
