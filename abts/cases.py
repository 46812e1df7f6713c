"""Initial conditions of one episode: explicit, validated, sampled or read from CSV.

Column names are the case keys users rely on (docs/design.md) and carry SI units: ``ego_speed`` (m/s),
``obstacle_distance`` (m, scenario 1), ``foe_speed`` (m/s), ``ego_distance`` and
``foe_distance`` (m, front bumper to the stop line; scenario 2), an optional ``case``
that names the row, and an optional ``friction`` (the road's μ; default the scenario's).
The pedestrian kind's keys are ``ego_speed``, ``ego_distance`` (m, front bumper to the
pedestrian's walking line), ``pedestrian_speed`` (m/s), ``pedestrian_side`` (``near``: from
the kerb on the ego's right, or ``far``), ``impact_offset`` (0–1, :mod:`abts.pedestrian`) and
``occluded`` (true/false, optional: a parked car hides a near-side pedestrian).
On a network abts did not generate a case also names its site (:mod:`abts.sites`):
``junction, ego_from, ego_to`` and, for the intersection, ``foe_from, foe_to``; distances
then run along the approach, across upstream edges.
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from abts import pedestrian
from abts.scenario import MAX_FRICTION, Scenario
from abts.sites import SITE_COLUMNS, SiteError, site_columns

STATIC_COLUMNS = ("ego_speed", "obstacle_distance")
#: Keys a case may carry besides its site and physical columns.
OPTIONAL_KEYS = ("case", "net", "friction")
INTERSECTION_COLUMNS = ("ego_speed", "foe_speed", "ego_distance", "foe_distance")
PEDESTRIAN_COLUMNS = ("ego_speed", "ego_distance", "pedestrian_speed", "pedestrian_side", "impact_offset", "occluded")
#: Pedestrian keys that are not numbers, and the optional one (a case without it is not occluded).
_WORDS, _OPTIONAL_COLUMNS = ("pedestrian_side", "occluded"), ("occluded",)
_TRUE, _FALSE = ("true", "1", "yes"), ("false", "0", "no", "")
#: 216 km/h: faster than any case of this task; above it is a typo, not a scenario
#: (the generated vTypes let SUMO insert cars up to twice the road's 33.33 m/s).
MAX_SPEED_MPS = 60.0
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
    """With several networks (:class:`abts.env.NetworkChoice`): the network file the case plays on."""
    friction: float | None = None
    """The road's friction coefficient μ (None: the scenario's, when it is fixed)."""
    pedestrian_speed: float | None = None
    pedestrian_side: str | None = None
    impact_offset: float | None = None
    occluded: bool | None = None

    def values(self) -> dict:
        """The columns that are set (site, then physical), by their case keys."""
        values = {k: v for k, v in asdict(self).items() if v is not None and k not in ("case", "net")}
        return {**{k: values.pop(k) for k in SITE_COLUMNS if k in values}, **values}

    def site_values(self) -> dict:
        """The site this case names (empty on abts's own networks, where each copy has its one site)."""
        return {k: getattr(self, k) for k in SITE_COLUMNS if getattr(self, k) is not None}


def columns_for(scenario: Scenario) -> tuple[str, ...]:
    if scenario.kind == "pedestrian":
        return PEDESTRIAN_COLUMNS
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
    (:meth:`abts.network.Network.site_index`) and whether the distances fit the site.
    """
    columns = columns_for(scenario)
    sites = site_columns(scenario.kind)
    for key in mapping:
        if key not in columns and key not in sites and key not in OPTIONAL_KEYS:
            raise CaseError(f"{where}: unknown key '{key}' for {scenario.kind} (expected {[*sites, *columns]})")
    values = {}
    for key in columns:
        if key not in mapping and key not in _OPTIONAL_COLUMNS:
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
    _check_physical(scenario, values, where, road=not named)
    name = mapping.get("case")
    net = mapping.get("net")
    return Case(**values, case=None if name in (None, "") else str(name), **named, net=None if net in (None, "") else str(net),
                friction=case_friction(scenario, mapping.get("friction"), where))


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
    for key in ("ego_speed", "foe_speed"):
        if key in values and not 0.0 <= values[key] <= MAX_SPEED_MPS:
            raise CaseError(f"{where}: {key}={values[key]} m/s is outside [0, {MAX_SPEED_MPS}]")
    room = scenario.road.approach_length_m - scenario.vehicle.length_m if road else math.inf
    for key in ("obstacle_distance", "ego_distance", "foe_distance"):
        if key in values and not 0.0 <= values[key] <= room:
            raise CaseError(f"{where}: {key}={values[key]} m is outside the road [0, {room}] m")
    if scenario.kind == "pedestrian":
        _check_pedestrian(scenario, values, where)
    if "obstacle_distance" in values and values["obstacle_distance"] <= scenario.episode.safety_distance_m:
        raise CaseError(
            f"{where}: obstacle_distance={values['obstacle_distance']} m starts inside the safety distance "
            f"({scenario.episode.safety_distance_m} m)"
        )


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
    return (reach(case.ego_distance, case.ego_speed), reach(case.foe_distance, case.foe_speed))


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
            key = "obstacle_distance" if scenario.is_static else f"{name}_distance"
            if scenario.kind == "pedestrian":
                raise CaseError(f"{where}: ego_distance={case.ego_distance}: beyond the road's "
                                f"{site.target_m:.1f} m before the walking line") from None
            raise CaseError(f"{where}: {key}: {err}") from None


def _fits(scenario: Scenario, site, case: Case) -> bool:
    ego_m, foe_m = stop_distances(scenario, case, site)
    return site.ego.placeable(ego_m) and (foe_m is None or site.foe.placeable(foe_m))


def sample_case(scenario: Scenario, rng: np.random.Generator, max_tries: int = 100_000,
                ego_speed: tuple[float, float] | None = None, sites=None) -> Case:
    """Draw uniformly from the scenario's ranges, keeping only cases inside the TTC window.

    Rejection sampling keeps the ranges' uniform shape inside the window; the
    scenario loader has already checked that the window admits some case.
    ``ego_speed`` narrows the ego's speed range (a part of the scenario's).
    ``sites`` (a network abts did not make): draw one of these sites first, uniformly, and keep
    only cases whose cars can start on its approaches; the case names its site.
    """
    ranges = scenario.cases
    spec = {"ego_speed": ego_speed or ranges.ego_speed}
    if scenario.is_static:
        spec["obstacle_distance"] = ranges.obstacle_distance
    elif scenario.kind == "pedestrian":
        spec |= {"ego_distance": ranges.ego_distance, "pedestrian_speed": ranges.pedestrian_speed,
                 "impact_offset": ranges.impact_offset}
    else:
        spec |= {"foe_speed": ranges.foe_speed, "ego_distance": ranges.ego_distance, "foe_distance": ranges.foe_distance}
    spec["friction"] = ranges.friction  # last, and fixed by default: the draws before it stay as they were
    site = sites[int(rng.integers(len(sites)))] if sites else None
    named = {} if site is None else dict(zip(site_columns(scenario.kind), site.key))
    lo, hi = ranges.ttc_s
    for _ in range(max_tries):
        case = Case(**{k: float(rng.uniform(a, b)) if b > a else float(a) for k, (a, b) in spec.items()}, **named,
                    **_pedestrian_draw(scenario, rng))
        if (all(lo <= t <= hi for t in case_ttc_s(scenario, case)) and (site is None or _fits(scenario, site, case))
                and (scenario.kind != "pedestrian" or pedestrian.start_problem(scenario, case) is None)):
            return case
    where = scenario.name if site is None else f"{scenario.name} at {site.label()}"
    raise CaseError(f"{where}: no case inside the TTC window {ranges.ttc_s} after {max_tries} draws")


def _pedestrian_draw(scenario: Scenario, rng: np.random.Generator) -> dict:
    """The pedestrian's side and occlusion, drawn with the scenario's shares (nothing for the other kinds)."""
    if scenario.kind != "pedestrian":
        return {}
    near = bool(rng.uniform() < scenario.cases.near_side_share)
    occluded = bool(rng.uniform() < scenario.cases.occluded_share) and near
    return {"pedestrian_side": "near" if near else "far", "occluded": occluded}


#: The top share of the ego-speed range that TrainConfig.fast_case_share draws from.
FAST_SPEED_SHARE = 0.25


def fast_speeds_mps(scenario: Scenario) -> tuple[float, float]:
    lo, hi = scenario.cases.ego_speed
    return hi - FAST_SPEED_SHARE * (hi - lo), hi


def check_fast_share(scenario: Scenario, share: float) -> float:
    """``share`` if it is a share and, when above 0, the scenario has fast cases inside its TTC window."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"fast_case_share must lie in [0, 1], got {share!r}")
    if share > 0.0:
        try:
            sample_case(scenario, np.random.default_rng(0), ego_speed=fast_speeds_mps(scenario))
        except CaseError:
            lo, hi = fast_speeds_mps(scenario)
            raise CaseError(f"fast_case_share={share}: {scenario.name} has no case with the ego at {lo:.2f}–{hi:.2f} m/s"
                            f" inside its TTC window {list(scenario.cases.ttc_s)} s") from None
    return share


def sample_training_case(scenario: Scenario, rng: np.random.Generator, fast_share: float = 0.0, sites=None) -> Case:
    """A training case: with probability ``fast_share`` the ego's speed is drawn from the top quarter of its range.

    Fast cases are where a policy must brake hardest from the first step, and where the
    shipped policies brake harder than needed or collide; drawing more of them is
    ordinary oversampling of the hard part of the distribution.  Evaluation always
    uses :func:`sample_case`.  ``fast_share`` 0 draws exactly what :func:`sample_case`
    draws (same generator calls), so runs without the option are unchanged.
    """
    if fast_share <= 0.0 or rng.uniform() >= fast_share:
        return sample_case(scenario, rng, sites=sites)
    return sample_case(scenario, rng, ego_speed=fast_speeds_mps(scenario), sites=sites)


def sample_cases(scenario: Scenario, count: int, seed: int, sites=None) -> list[Case]:
    """``count`` named cases from one seed; ``sites``: draw each case's site from these (see :func:`sample_case`)."""
    rng = np.random.default_rng(seed)
    width = len(str(max(count - 1, 0)))
    return [
        Case(**{**asdict(sample_case(scenario, rng, sites=sites)), "case": f"s{seed}_{i:0{width}d}"}) for i in range(count)
    ]


def read_cases_csv(scenario: Scenario, path: str | Path) -> list[Case]:
    """Read a cases CSV; errors name the file, row and column."""
    path = Path(path)
    try:
        handle = path.open(newline="", encoding="utf-8")
    except OSError as err:
        raise CaseError(f"{path}: cannot read cases file ({err.strerror})") from None
    with handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None:
            raise CaseError(f"{path}: empty cases file (expected a header with {list(columns_for(scenario))})")
        header = [name.strip() for name in reader.fieldnames]
        known = [*site_columns(scenario.kind), *columns_for(scenario), "net", "friction"]
        for column in header:
            if column not in known and column != "case":
                raise CaseError(f"{path}: unknown column '{column}' for {scenario.kind} (expected {known})")
        for column in columns_for(scenario):
            if column not in header and column not in _OPTIONAL_COLUMNS:
                raise CaseError(f"{path}: missing column '{column}'")
        cases = []
        for row_number, row in enumerate(reader, start=2):
            if None in row:
                raise CaseError(f"{path}: row {row_number}: {len(header) + len(row[None])} cells for {len(header)} columns")
            row = {k.strip(): (v or "").strip() for k, v in row.items()}
            case = case_from_mapping(scenario, row, where=f"{path}: row {row_number}")
            cases.append(case if case.case else Case(**{**asdict(case), "case": f"row{row_number}"}))
    if not cases:
        raise CaseError(f"{path}: no cases below the header")
    names = [c.case for c in cases]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise CaseError(f"{path}: case names repeat: {duplicated[:5]}")
    return cases
