"""The quality bar a shipped policy must clear, and the rule that picks the policy to ship.

Both read the per-policy summaries ``abts-eval`` writes (``summary.json``'s
``"policies"``; rates in [0, 1], jerk in m/s³, decelerations in m/s², gaps in m, times
in s).  The results report prints the bar's checks and the tests assert on them, so the
criteria live here once and nowhere else.

The bar compares the shipped policy with ``ttc-aeb`` on the same cases: a learned
controller earns its place only if it is safe where safety is possible (behind the safety
filter always, alone at least as often as the rule-based brake it would replace), smoother
and no harsher than it, and no slower.
"""

from __future__ import annotations

from typing import NamedTuple

from abts.world.scenario import STATIC_KINDS

#: The rule-based controller the learned policy must beat on comfort and match on clearing time.
REFERENCE = "ttc-aeb"
#: The suffix of the shipped policy behind the safety filter (``abts-eval --policy P+shield``).
SHIELDED = "+shield"
#: Highest share of a seed's avoidable cases it may collide on, alone.
SEED_COLLISION_MAX = 0.005
#: Highest share of episodes that may end in an early stop (stopped far before the obstacle).
EARLY_STOP_MAX = 0.01
#: Highest share of the safely drivable cases that may cross above the crossing's speed limit.
HIGH_SPEED_MAX = 0.01
#: How far above ``ttc-aeb``'s p95 peak deceleration the policy's may lie (m/s²); at or below it is the stretch goal.
P95_DECEL_SLACK_MPS2 = 0.5
#: How much later than ``ttc-aeb`` the median car may clear the crossing (s).
CLEAR_SLACK_S = 0.3
#: Where the median car stops before the obstacle or stop line (scenario 1), m: from the safety distance to this.
FINAL_GAP_MAX_M = 15.0

#: The shipping rule in words, as the report and the shipped policy file record it.
SELECTION = "fewest collisions on avoidable cases, then success rate, then RMS jerk"


class Check(NamedTuple):
    """One criterion of the bar: what it asks, whether the policy meets it, and the figures that show it."""

    name: str
    passed: bool
    value: str


def percent(share: float) -> str:
    """A threshold as prose writes it: 0.01 → ``1 %``."""
    return f"{share * 100:g} %"


def selection_key(stats: dict) -> tuple[float, float, float]:
    """Sort key of a candidate's validation summary under :data:`SELECTION`: larger is better.

    The fewest avoidable collisions first (the bar's first point, and the worst outcome),
    then the safest (success rate: no collision, early stop or high speed), then the
    smoothest (RMS jerk).  The return is no tie-break: presets with comfort terms are paid
    on another scale.
    """
    # None: no case was avoidable, so none of the collisions counts against the run
    return -(stats["avoidable_collision_rate"] or 0.0), stats["success_rate"], -stats["jerk_rms"]


def choose(scores: dict):
    """The candidate to ship: the best of ``{candidate: validation summary}`` by :func:`selection_key`.

    Among equals the first one wins (``max`` is stable), so the order of the candidates decides ties.
    """
    return max(scores, key=lambda candidate: selection_key(scores[candidate]))


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _rate(value: float | None) -> str:
    return "–" if value is None else f"{value:.1%}"


def quality_bar(
    scenario: str, summary: dict, rows: list[dict], safety_distance_m: float = 5.0, seeds: list[str] = ()
) -> list[Check]:
    """The bar's checks of the shipped policy against :data:`REFERENCE` on the same cases.

    ``summary`` is an ``abts-eval`` summary in which the shipped policy is labelled by its scenario's name
    (abts-eval labels a policy file by its name, ``policies/<scenario>.pt``) and the same policy behind the
    safety filter ``<scenario>+shield``; ``rows`` are that evaluation's episodes (``episodes.csv``), from
    which the clearing times are paired case by case.  ``seeds``: the labels of every seed's policy of the
    shipped configuration, each of which must collide on at most :data:`SEED_COLLISION_MAX` of the avoidable
    cases alone.  A policy the evaluation does not hold fails the checks that need it.
    """
    policies = summary["policies"]
    # Scenario 1: a stop before the obstacle, judged by its final gap; no crossing, so no speed rule.
    stops = scenario in STATIC_KINDS or policies[scenario].get("final_gap_median") is not None
    me, reference, shielded = policies[scenario], policies[REFERENCE], policies.get(scenario + SHIELDED)
    mine, theirs = me["avoidable_collision_rate"] or 0.0, reference["avoidable_collision_rate"] or 0.0
    checks = [
        Check(
            "with the safety filter, no collision on an avoidable case",
            shielded is not None and not shielded["avoidable_collision_rate"],
            "not evaluated" if shielded is None else _rate(shielded["avoidable_collision_rate"]),
        ),
        Check(
            f"alone, collisions on avoidable cases no more than {REFERENCE}'s", mine <= theirs, f"{mine:.1%} vs {theirs:.1%}"
        ),
    ]
    if seeds:
        rates = [policies[label]["avoidable_collision_rate"] or 0.0 for label in seeds if label in policies]
        shown = (
            ", ".join(f"{rate:.1%}" for rate in rates) + f" ({len(rates)} of {len(seeds)} seeds)"
            if rates
            else (f"not evaluated (no policy of the {len(seeds)} seeds in this evaluation)")
        )
        checks.append(
            Check(
                f"every seed alone ≤ {percent(SEED_COLLISION_MAX)} collisions on avoidable cases",
                len(rates) == len(seeds) and max(rates) <= SEED_COLLISION_MAX,
                shown,
            )
        )
    checks += [
        Check(
            f"early stops ≤ {percent(EARLY_STOP_MAX)}", me["early_stop_rate"] <= EARLY_STOP_MAX, f"{me['early_stop_rate']:.1%}"
        ),
        *([] if stops else _high_speed_checks(me)),
        Check(
            f"RMS jerk below {REFERENCE}'s",
            me["jerk_rms"] < reference["jerk_rms"],
            f"{me['jerk_rms']:.2f} vs {reference['jerk_rms']:.2f}",
        ),
        Check(
            f"median peak deceleration below {REFERENCE}'s",
            me["max_decel_median"] < reference["max_decel_median"],
            f"{me['max_decel_median']:.2f} vs {reference['max_decel_median']:.2f}",
        ),
        Check(
            f"p95 peak deceleration at most {P95_DECEL_SLACK_MPS2:g} m/s² above {REFERENCE}'s",
            me["max_decel_p95"] <= reference["max_decel_p95"] + P95_DECEL_SLACK_MPS2 + 1e-9,
            f"{me['max_decel_p95']:.2f} vs {reference['max_decel_p95']:.2f}",
        ),
        Check(
            f"(stretch) p95 peak deceleration no harsher than {REFERENCE}'s",
            me["max_decel_p95"] <= reference["max_decel_p95"] + 1e-9,
            f"{me['max_decel_p95']:.2f} vs {reference['max_decel_p95']:.2f}",
        ),
    ]
    if stops:
        return checks + [_final_gap_check(me.get("final_gap_median"), safety_distance_m)]
    return checks + [_clearing_check(scenario, rows)]


def _high_speed_checks(me: dict) -> list[Check]:
    """High speed counts on the cases some plan drives safely (none where the crossing has no speed rule)."""
    if not me.get("drivable_cases") or me.get("high_speed_rate_drivable") is None:
        return []
    return [
        Check(
            f"high speed ≤ {percent(HIGH_SPEED_MAX)} of the safely drivable cases",
            me["high_speed_rate_drivable"] <= HIGH_SPEED_MAX,
            f"{me['high_speed_rate_drivable']:.1%} of {me['drivable_cases']}",
        )
    ]


def _clearing_check(scenario: str, rows: list[dict]) -> Check:
    from abts.evaluate.metrics import paired_time_to_clear

    paired = paired_time_to_clear(rows, scenario, REFERENCE)
    mine, theirs = paired[scenario], paired[REFERENCE]
    # Compared on the cases both cleared: a policy that clears fewer cases has no time for the others.
    return Check(
        f"median time to clear at most {CLEAR_SLACK_S:g} s behind {REFERENCE}'s, on the cases both cleared",
        mine is not None and theirs is not None and mine <= theirs + CLEAR_SLACK_S + 1e-9,
        f"{_number(mine)} vs {_number(theirs)} s on {paired['cases']} cases",
    )


def _final_gap_check(gap_m: float | None, safety_distance_m: float) -> Check:
    return Check(
        f"median final gap in [{safety_distance_m:g}, {FINAL_GAP_MAX_M:g}] m",
        gap_m is not None and safety_distance_m <= gap_m <= FINAL_GAP_MAX_M,
        f"{_number(gap_m)} m",
    )
