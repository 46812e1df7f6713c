"""Cases for the environments: sampled inside the time-to-collision window, or read from a CSV of case keys.

The keys and their checks are :mod:`abts.world.case`'s.
"""

from __future__ import annotations

import csv
from dataclasses import asdict
from pathlib import Path

import numpy as np

from abts.world import pedestrian
from abts.world.case import (
    OPTIONAL_COLUMNS,
    OPTIONAL_KEYS,
    Case,
    CaseError,
    case_from_mapping,
    case_ttc_s,
    columns_for,
    optional_columns,
    stop_distances,
)
from abts.world.scenario import Scenario
from abts.world.sites import site_columns


def _fits(scenario: Scenario, site, case: Case) -> bool:
    ego_m, foe_m = stop_distances(scenario, case, site)
    return site.ego.placeable(ego_m) and (foe_m is None or site.foe.placeable(foe_m))


def sample_case(
    scenario: Scenario,
    rng: np.random.Generator,
    max_tries: int = 100_000,
    ego_speed: tuple[float, float] | None = None,
    sites=None,
) -> Case:
    """Draw uniformly from the scenario's ranges, keeping only cases inside the TTC window.

    Rejection sampling keeps the ranges' uniform shape inside the window; the
    scenario loader has already checked that the window admits some case.
    ``ego_speed`` narrows the ego's speed range (a part of the scenario's).
    ``sites`` (a network abts did not make): draw one of these sites first, uniformly, and keep
    only cases whose cars can start on its approaches; the case names its site.
    At the intersection a share ``foe_accel_share`` of the cases (none by default) gives the crossing car a
    ``foe_accel`` drawn from the ``foe_accel`` range; the TTC window is judged at the initial speeds as before.
    """
    ranges = scenario.cases
    spec = {"ego_speed": ego_speed or ranges.ego_speed}
    if scenario.is_static:
        spec["obstacle_distance"] = ranges.obstacle_distance
    elif scenario.follows_lead:
        spec |= {key: getattr(ranges, key) for key in ("lead_speed", "lead_gap", "lead_decel", "lead_brake_at_s")}
    elif scenario.kind == "pedestrian":
        spec |= {
            "ego_distance": ranges.ego_distance,
            "pedestrian_speed": ranges.pedestrian_speed,
            "impact_offset": ranges.impact_offset,
        }
    else:
        spec |= {"foe_speed": ranges.foe_speed, "ego_distance": ranges.ego_distance, "foe_distance": ranges.foe_distance}
    spec["friction"] = ranges.friction  # last, and fixed by default: the draws before it stay as they were
    site = sites[int(rng.integers(len(sites)))] if sites else None
    named = {} if site is None else dict(zip(site_columns(scenario.kind), site.key))
    lo, hi = ranges.ttc_s
    kerb = _kerb_start(scenario, rng)  # once per case, so rejection below keeps the stated share
    for _ in range(max_tries):
        case = Case(
            **{k: float(rng.uniform(a, b)) if b > a else float(a) for k, (a, b) in spec.items()},
            **named,
            **_pedestrian_draw(scenario, rng, kerb),
            **_foe_accel_draw(scenario, rng),
        )
        if (
            all(lo <= t <= hi for t in case_ttc_s(scenario, case))
            and (site is None or _fits(scenario, site, case))
            and (scenario.kind != "pedestrian" or pedestrian.start_problem(scenario, case) is None)
        ):
            return case
    where = scenario.name if site is None else f"{scenario.name} at {site.label()}"
    raise CaseError(f"{where}: no case inside the TTC window {ranges.ttc_s} after {max_tries} draws")


def _pedestrian_draw(scenario: Scenario, rng: np.random.Generator, kerb: bool = False) -> dict:
    """The pedestrian's side and occlusion, drawn with the scenario's shares (nothing for the other kinds); ``kerb``:
    also its ``step_out_ttc_s`` (:func:`_kerb_start`)."""
    if scenario.kind != "pedestrian":
        return {}
    near = bool(rng.uniform() < scenario.cases.near_side_share)
    occluded = bool(rng.uniform() < scenario.cases.occluded_share) and near
    drawn = {"pedestrian_side": "near" if near else "far", "occluded": occluded}
    if kerb:
        low, high = scenario.cases.step_out_ttc_s
        drawn["step_out_ttc_s"] = float(rng.uniform(low, high)) if high > low else float(low)
    return drawn


def _kerb_start(scenario: Scenario, rng: np.random.Generator) -> bool:
    """Whether a sampled pedestrian case is a kerb start (it stands, then steps out at ``step_out_ttc_s``), with the
    scenario's ``step_out_share``; no draw at all when the share is 0 (a file without the key samples as before).

    Decided once per case, before rejection, so the share of kerb starts among the sampled cases is the stated one;
    rejection then keeps the draws whose pedestrian can stand where the case puts it
    (:func:`abts.world.pedestrian.step_out_problem`): short step-out times need a fast pedestrian hit near its side.
    """
    share = scenario.cases.step_out_share
    return bool(scenario.kind == "pedestrian" and share and rng.uniform() < share)


def _foe_accel_draw(scenario: Scenario, rng: np.random.Generator) -> dict:
    """The crossing car's ``foe_accel`` for a share of the cases; nothing, and no draw at all, when the share is 0
    (so a scenario file without the key samples exactly the cases it always did)."""
    share = scenario.cases.foe_accel_share
    if not share or rng.uniform() >= share:
        return {}
    low, high = scenario.cases.foe_accel
    return {"foe_accel": float(rng.uniform(low, high)) if high > low else float(low)}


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
            raise CaseError(
                f"fast_case_share={share}: {scenario.name} has no case with the ego at {lo:.2f}–{hi:.2f} m/s"
                f" inside its TTC window {list(scenario.cases.ttc_s)} s"
            ) from None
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
        known = [*site_columns(scenario.kind), *columns_for(scenario), *optional_columns(scenario), *OPTIONAL_KEYS]
        for column in header:
            if column not in known:
                raise CaseError(f"{path}: unknown column '{column}' for {scenario.kind} (expected {known})")
        for column in columns_for(scenario):
            if column not in header and column not in OPTIONAL_COLUMNS:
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
