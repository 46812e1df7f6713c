"""Per-episode metrics from a step trace, and per-policy summaries over episodes."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from abts.control.geometry import box_view
from abts.world.case import Case, columns_for, optional_columns
from abts.world.scenario import Scenario
from abts.world.sites import site_columns


@dataclass
class Trace:
    """One episode, one entry per recorded state: the reset state (t = 0) and after every step."""

    time_s: list = field(default_factory=list)
    ego_speed: list = field(default_factory=list)
    acceleration_mps2: list = field(default_factory=list)
    """Acceleration applied over the step that led to this state (0 at reset)."""
    throttle: list = field(default_factory=list)
    brake: list = field(default_factory=list)
    gap_m: list = field(default_factory=list)
    ttc_s: list = field(default_factory=list)
    reward: list = field(default_factory=list)
    ego_rear_to_clear_m: list = field(default_factory=list)
    """Scenario 2: distance until the ego's rear leaves the safety box (≤ 0: cleared)."""
    foe_speed: list = field(default_factory=list)
    """The foe's speed where ``info`` has it (the lead vehicle's car ahead: the relative impact speed), else NaN."""

    def record(self, info: dict, reward: float, view) -> None:
        world = info.get("world")
        if world is not None:  # a sensor that is not ideal (abts.world.sensor): the metrics judge the true geometry
            info = info | world
            view = None if view is None else box_view(info)
        self.time_s.append(info["time_s"])
        self.ego_speed.append(info["ego_speed"])
        self.acceleration_mps2.append(info["acceleration_mps2"])
        self.throttle.append(info["throttle"])
        self.brake.append(info["brake"])
        self.gap_m.append(info["gap_m"])
        self.ttc_s.append(info["ttc_s"])
        self.reward.append(reward)
        self.ego_rear_to_clear_m.append(math.nan if view is None else view.ego_far_m)
        self.foe_speed.append(info.get("foe_speed", math.nan))

    def columns(self) -> dict:
        return {name: list(values) for name, values in vars(self).items()}


METRIC_COLUMNS = (
    "return",
    "min_gap_m",
    "final_gap_m",
    "peak_decel_mps2",
    "jerk_rms_mps3",
    "peak_jerk_mps3",
    "min_ttc_s",
    "time_to_clear_s",
    "steps",
    "final_speed_mps",
    "impact_speed_mps",
    "shield_rate",
)
"""``impact_speed_mps``: the ego's speed on the step its collision is judged (the safety distance or box breached,
or SUMO's contact); empty without a collision.  ``shield_rate``: the share of the episode's steps a safety filter
overrode (``P+shield``); empty for a policy without one.  The lead vehicle adds :data:`LEAD_METRIC_COLUMNS`."""
LEAD_METRIC_COLUMNS = ("impact_relative_speed_mps",)
"""The lead vehicle's: the ego's speed less the car ahead's on the step its collision is judged (a rear-end impact's
severity, which Euro NCAP's CCRm and CCRb score); empty without a collision."""


def jerk_mps3(acceleration_mps2, step_s: float) -> np.ndarray:
    """Jerk per step from the accelerations of an episode's states, the reset state's 0 first.

    The ego cruises at constant speed before the episode, so the first command's change counts as jerk.
    """
    return np.diff(np.asarray(acceleration_mps2, dtype=float)) / step_s


def jerk_rms_mps3(acceleration_mps2, step_s: float) -> float:
    jerk = jerk_mps3(acceleration_mps2, step_s)
    return float(np.sqrt(np.mean(jerk**2))) if jerk.size else 0.0


def peak_decel_mps2(acceleration_mps2) -> float:
    return float(max(0.0, -np.min(acceleration_mps2)))


def episode_metrics(scenario: Scenario, trace: Trace, outcome: str) -> dict:
    """``outcome`` plus :data:`METRIC_COLUMNS`; ``None`` where a metric does not apply."""
    step = scenario.episode.step_s
    accel = np.asarray(trace.acceleration_mps2)
    jerk = jerk_mps3(accel, step)
    gaps = np.asarray(trace.gap_m)
    cleared = [t for t, far in zip(trace.time_s, trace.ego_rear_to_clear_m) if far <= 0.0]
    return {
        "outcome": outcome,
        "return": float(sum(trace.reward)),  # step by step, as the trainer's metrics.csv adds it up
        "min_gap_m": float(gaps.min()),
        "final_gap_m": float(gaps[-1]) if scenario.on_gap else None,
        "peak_decel_mps2": peak_decel_mps2(accel),
        "jerk_rms_mps3": jerk_rms_mps3(accel, step),
        "peak_jerk_mps3": float(np.abs(jerk).max()) if jerk.size else 0.0,
        "min_ttc_s": float(np.min(trace.ttc_s)),
        "time_to_clear_s": (cleared[0] if cleared else None) if not scenario.on_gap else None,
        "steps": len(trace.time_s) - 1,
        "final_speed_mps": float(trace.ego_speed[-1]),
        "impact_speed_mps": float(trace.ego_speed[-1]) if outcome == "collision" else None,
    } | (_lead_metrics(trace, outcome) if scenario.follows_lead else {})


def _lead_metrics(trace: Trace, outcome: str) -> dict:
    """:data:`LEAD_METRIC_COLUMNS` of a lead-vehicle episode."""
    relative = float(trace.ego_speed[-1] - trace.foe_speed[-1]) if outcome == "collision" else None
    return {"impact_relative_speed_mps": relative}


def episode_columns(scenario: Scenario, sites: bool = False, scene: tuple[str, ...] = ()) -> list[str]:
    """episodes.csv's header: the case's columns (its case keys; ``sites``: the site's first; ``scene``: the
    :data:`abts.world.case.SCENE_KEYS` the run's cases set), then the results.

    With the site columns every row holds its whole case, so a cases CSV of those columns replays it.  The scene
    keys are columns only in a run that sets them, so every other run's header stays as it was.
    """
    named = list(site_columns(scenario.kind)) if sites else []
    physical = [*columns_for(scenario), "friction", *optional_columns(scenario), *scene]  # foe_accel: empty if none
    lead = LEAD_METRIC_COLUMNS if scenario.follows_lead else ()
    return [*named, *physical, "case", "policy", "outcome", "avoidable", "drivable", *METRIC_COLUMNS, *lead]


class Row(Mapping):
    """An episodes.csv row as abts-eval holds it until it writes the outputs: its values in one tuple, its keys
    shared with every row of the same columns.  A dict row costs about 1.4 kB; this one about 0.6 kB, which is
    what a 20 000-case campaign's memory grows by (tools/soak.py)."""

    __slots__ = ("_index", "_values")
    _INDEXES: dict[tuple, dict] = {}

    def __init__(self, row: dict):
        keys = tuple(row)
        self._index = Row._INDEXES.setdefault(keys, {key: i for i, key in enumerate(keys)})
        self._values = tuple(row.values())

    def __getitem__(self, key):
        return self._values[self._index[key]]

    def __iter__(self):
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Row({dict(self)!r})"


ERROR = "error"
"""The outcome of a case whose simulation raised (:func:`abts.evaluate.runner.error_rows`): no metrics, no rate."""


def episode_row(case: Case, policy: str, avoidable: bool, drivable: bool, metrics: dict) -> dict:
    """``avoidable``: a constant escape of the oracle avoids the collision; ``drivable``: some plan drives the case
    safely (no collision, early stop or high speed; :meth:`abts.evaluate.runner.Worker.classify`)."""
    return {**case.values(), "case": case.case, "policy": policy, "avoidable": avoidable, "drivable": drivable, **metrics}


def _median(values):
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(values)) if values else None


def _mean(values):
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(values)) if values else None


def summarise(rows: list[dict], policies: list[str], static: bool) -> dict:
    """Per policy: rates over its episodes and distributions of the comfort metrics.

    Scenario 2's ``time_to_clear_median`` is over the episodes in which the ego cleared the
    intersection (``cleared_rate`` of them): an episode that ends first (collision, high
    speed, the time limit) has no time to clear.  So two policies' medians can be over
    different cases; compare them on the cases both cleared (``paired_time_to_clear``).

    A case whose simulation raised (outcome ``error``) is counted under ``errors`` and left out of every rate.
    """
    summary = {}
    for policy in policies:
        failed = sum(r["policy"] == policy and r["outcome"] == ERROR for r in rows)
        mine = [r for r in rows if r["policy"] == policy and r["outcome"] != ERROR]
        n = len(mine)
        avoidable = [r for r in mine if r["avoidable"]]
        drivable = [r for r in mine if r.get("drivable")]
        shielded = [r for r in mine if r.get("shield_rate") is not None]

        def rate(outcome, among=mine):
            return sum(r["outcome"] == outcome for r in among) / len(among) if among else None

        summary[policy] = {
            "episodes": n,
            "errors": failed,
            "collision_rate": rate("collision"),
            "avoidable_cases": len(avoidable),
            "avoidable_collision_rate": rate("collision", avoidable),
            "unavoidable_collisions": sum(r["outcome"] == "collision" and not r["avoidable"] for r in mine),
            "early_stop_rate": rate("early_stop"),
            "high_speed_rate": rate("high_speed"),
            "drivable_cases": len(drivable),
            "high_speed_rate_drivable": rate("high_speed", drivable),
            "success_rate": rate("safe"),
            "mean_return": float(np.mean([r["return"] for r in mine])) if mine else None,
            "jerk_rms": float(np.mean([r["jerk_rms_mps3"] for r in mine])) if mine else None,
            "max_decel_p95": float(np.percentile([r["peak_decel_mps2"] for r in mine], 95)) if mine else None,
            "max_decel_median": _median([r["peak_decel_mps2"] for r in mine]),
            "final_gap_median": _median([r["final_gap_m"] for r in mine]),
            "cleared_rate": None if static or not mine else sum(r["time_to_clear_s"] is not None for r in mine) / n,
            "time_to_clear_median": _median([r["time_to_clear_s"] for r in mine]),
            "impact_speed_mean_mps": _mean([r.get("impact_speed_mps") for r in mine]),
            # overridden steps over all steps (episodes weighted by their length)
            "shield_rate": (
                sum(r["shield_rate"] * r["steps"] for r in shielded) / max(sum(r["steps"] for r in shielded), 1)
                if shielded
                else None
            ),
        }
    return summary


COMPARE_ROWS = (
    ("episodes", "episodes", "{:d}"),
    ("errors", "cases the simulation raised on (left out of every rate)", "{:d}"),
    ("collision_rate", "collision rate", "{:.1%}"),
    ("avoidable_collision_rate", "collision rate on avoidable cases", "{:.1%}"),
    ("unavoidable_collisions", "collisions on unavoidable cases", "{:d}"),
    ("early_stop_rate", "early-stop rate", "{:.1%}"),
    ("high_speed_rate", "high-speed rate", "{:.1%}"),
    ("high_speed_rate_drivable", "high-speed rate on drivable cases", "{:.1%}"),
    ("success_rate", "success rate (safe)", "{:.1%}"),
    ("mean_return", "mean return", "{:.2f}"),
    ("jerk_rms", "RMS jerk, mean (m/s³)", "{:.2f}"),
    ("max_decel_p95", "peak deceleration, p95 (m/s²)", "{:.2f}"),
    ("max_decel_median", "peak deceleration, median (m/s²)", "{:.2f}"),
    ("final_gap_median", "final gap, median (m)", "{:.2f}"),
    ("cleared_rate", "cleared the intersection", "{:.1%}"),
    ("time_to_clear_median", "time to clear, median over cleared (s)", "{:.2f}"),
    ("impact_speed_mean_mps", "impact speed, mean over collisions (m/s)", "{:.2f}"),
    ("shield_rate", "steps the safety filter overrode", "{:.2%}"),
)


def paired_time_to_clear(rows: list[dict], policy: str, reference: str) -> dict:
    """Median time to clear of ``policy`` and ``reference`` on the cases both cleared (scenario 2)."""
    cleared = {}
    for r in rows:
        if r["policy"] in (policy, reference) and r["time_to_clear_s"] not in (None, ""):
            cleared.setdefault(r["case"], {})[r["policy"]] = float(r["time_to_clear_s"])
    both = [times for times in cleared.values() if len(times) == 2]
    return {"cases": len(both), policy: _median([t[policy] for t in both]), reference: _median([t[reference] for t in both])}


def _truth(value) -> bool:
    """A flag as the runner holds it (bool) or as episodes.csv spells it ("True")."""
    return value is True or value == "True"


def safe_share_drivable(rows: list[dict], policy: str) -> float | None:
    """The share of the safely drivable cases on which ``policy`` ends safe (None: no drivable case)."""
    mine = [r for r in rows if r["policy"] == policy and r["outcome"] != ERROR and _truth(r.get("drivable"))]
    return sum(r["outcome"] == "safe" for r in mine) / len(mine) if mine else None


def paired_jerk(rows: list[dict], policy: str, reference: str) -> dict:
    """Mean RMS jerk (m/s³) of ``policy`` and ``reference`` on the cases where both end safe.

    A rule that drives through at speed does nothing and so has little jerk: unpaired means would favour it.
    """
    safe = {}
    for r in rows:
        if r["policy"] in (policy, reference) and r["outcome"] == "safe":
            safe.setdefault(r["case"], {})[r["policy"]] = float(r["jerk_rms_mps3"])
    both = [jerks for jerks in safe.values() if len(jerks) == 2]
    return {"cases": len(both), policy: _mean([j[policy] for j in both]), reference: _mean([j[reference] for j in both])}


SHOWN_IF_ANY = {"errors"}
"""compare.md's rows shown only where some policy has a non-zero value."""


def compare_table(summary: dict, policies: list[str]) -> str:
    """Markdown: one column per policy, one row per summary metric that applies to the scenario."""
    lines = ["| metric | " + " | ".join(policies) + " |", "|---|" + "---:|" * len(policies)]
    for key, label, fmt in COMPARE_ROWS:
        if all(summary[policy].get(key) in (None, 0) for policy in policies) and key in SHOWN_IF_ANY:
            continue  # no errors: no row
        if all(summary[policy].get(key) is None for policy in policies):
            continue  # e.g. the final gap at the intersection, clearing the intersection in scenario 1
        cells = []
        for policy in policies:
            value = summary[policy].get(key)
            cells.append("–" if value is None else fmt.format(value))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
