"""Initial conditions of one episode: explicit, validated, sampled or read from CSV.

Column names are the case keys users rely on (docs/design.md) and carry SI units: ``ego_speed`` (m/s),
``obstacle_distance`` (m, scenario 1), ``foe_speed`` (m/s), ``ego_distance`` and
``foe_distance`` (m, front bumper to the stop line; scenario 2), and an optional
``case`` that names the row.
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from abts.scenario import Scenario

STATIC_COLUMNS = ("ego_speed", "obstacle_distance")
INTERSECTION_COLUMNS = ("ego_speed", "foe_speed", "ego_distance", "foe_distance")
#: 216 km/h: faster than any case of this task; above it is a typo, not a scenario
#: (the generated vTypes let SUMO insert cars up to twice the road's 33.33 m/s).
MAX_SPEED_MPS = 60.0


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

    def values(self) -> dict:
        """The physical columns that are set, by their case keys."""
        return {k: v for k, v in asdict(self).items() if v is not None and k != "case"}


def columns_for(scenario: Scenario) -> tuple[str, ...]:
    return STATIC_COLUMNS if scenario.is_static else INTERSECTION_COLUMNS


def case_from_mapping(scenario: Scenario, mapping: dict, where: str = "case") -> Case:
    """Validate an explicit case (``env.reset(options={"case": ...})`` or a CSV row)."""
    columns = columns_for(scenario)
    for key in mapping:
        if key not in columns and key != "case":
            raise CaseError(f"{where}: unknown key '{key}' for {scenario.kind} (expected {list(columns)})")
    values = {}
    for key in columns:
        if key not in mapping:
            raise CaseError(f"{where}: missing key '{key}'")
        raw = mapping[key]
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise CaseError(f"{where}: {key}={raw!r} is not a number") from None
        if not math.isfinite(value):
            raise CaseError(f"{where}: {key}={raw!r} is not finite")
        values[key] = value
    _check_physical(scenario, values, where)
    name = mapping.get("case")
    return Case(**values, case=None if name in (None, "") else str(name))


def _check_physical(scenario: Scenario, values: dict, where: str) -> None:
    for key in ("ego_speed", "foe_speed"):
        if key in values and not 0.0 <= values[key] <= MAX_SPEED_MPS:
            raise CaseError(f"{where}: {key}={values[key]} m/s is outside [0, {MAX_SPEED_MPS}]")
    room = scenario.road.approach_length_m - scenario.vehicle.length_m
    for key in ("obstacle_distance", "ego_distance", "foe_distance"):
        if key in values and not 0.0 <= values[key] <= room:
            raise CaseError(f"{where}: {key}={values[key]} m is outside the road [0, {room}] m")
    if "obstacle_distance" in values and values["obstacle_distance"] <= scenario.episode.safety_distance_m:
        raise CaseError(
            f"{where}: obstacle_distance={values['obstacle_distance']} m starts inside the safety distance "
            f"({scenario.episode.safety_distance_m} m)"
        )


def case_ttc_s(scenario: Scenario, case: Case) -> tuple[float, ...]:
    """Times to reach the obstacle or the stop line at the initial speeds (the TTC window's test)."""

    def reach(distance, speed):
        return distance / speed if speed > 0 else math.inf

    if scenario.is_static:
        return (reach(case.obstacle_distance, case.ego_speed),)
    return (reach(case.ego_distance, case.ego_speed), reach(case.foe_distance, case.foe_speed))


def sample_case(scenario: Scenario, rng: np.random.Generator, max_tries: int = 100_000,
                ego_speed: tuple[float, float] | None = None) -> Case:
    """Draw uniformly from the scenario's ranges, keeping only cases inside the TTC window.

    Rejection sampling keeps the ranges' uniform shape inside the window; the
    scenario loader has already checked that the window admits some case.
    ``ego_speed`` narrows the ego's speed range (a part of the scenario's).
    """
    ranges = scenario.cases
    spec = {"ego_speed": ego_speed or ranges.ego_speed}
    if scenario.is_static:
        spec["obstacle_distance"] = ranges.obstacle_distance
    else:
        spec |= {"foe_speed": ranges.foe_speed, "ego_distance": ranges.ego_distance, "foe_distance": ranges.foe_distance}
    lo, hi = ranges.ttc_s
    for _ in range(max_tries):
        case = Case(**{k: float(rng.uniform(a, b)) if b > a else float(a) for k, (a, b) in spec.items()})
        if all(lo <= t <= hi for t in case_ttc_s(scenario, case)):
            return case
    raise CaseError(f"{scenario.name}: no case inside the TTC window {ranges.ttc_s} after {max_tries} draws")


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


def sample_training_case(scenario: Scenario, rng: np.random.Generator, fast_share: float = 0.0) -> Case:
    """A training case: with probability ``fast_share`` the ego's speed is drawn from the top quarter of its range.

    Fast cases are where a policy must brake hardest from the first step, and where the
    shipped policies brake harder than needed or collide; drawing more of them is
    ordinary oversampling of the hard part of the distribution.  Evaluation always
    uses :func:`sample_case`.  ``fast_share`` 0 draws exactly what :func:`sample_case`
    draws (same generator calls), so runs without the option are unchanged.
    """
    if fast_share <= 0.0 or rng.uniform() >= fast_share:
        return sample_case(scenario, rng)
    return sample_case(scenario, rng, ego_speed=fast_speeds_mps(scenario))


def sample_cases(scenario: Scenario, count: int, seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    width = len(str(max(count - 1, 0)))
    return [
        Case(**{**asdict(sample_case(scenario, rng)), "case": f"s{seed}_{i:0{width}d}"}) for i in range(count)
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
        for column in header:
            if column not in columns_for(scenario) and column != "case":
                raise CaseError(f"{path}: unknown column '{column}' for {scenario.kind} (expected {list(columns_for(scenario))})")
        for column in columns_for(scenario):
            if column not in header:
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
