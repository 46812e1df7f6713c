"""The quality bar a shipped policy must clear, and the rule that picks the policy to ship.

Both read the per-policy summaries ``abts-eval`` writes (``summary.json``'s
``"policies"``; rates in [0, 1], jerk in m/s³, decelerations in m/s², gaps in m, times
in s).  The results report prints the bar's checks and the tests assert on them, so the
criteria live here once and nowhere else.

What ships is the policy behind its safety filter, so the bar judges that first, against two
rules on the same cases (``idm`` behind the same filter, and ``ttc-aeb``):
no collision where one was avoidable, early stops on at most 1 %, safe on at least as many
of the drivable cases as the better rule, and no more jerk than either on the cases both end
safe; alone, at most 1 % collisions on the avoidable cases of a junction.  Then it compares
the policy alone with ``ttc-aeb``, the rule-based brake it would replace: as safe, smoother
and no harsher, and no slower.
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

#: The rules the shipped policy behind its filter must match on safety and beat on smoothness.
RULES = ("idm+shield", "ttc-aeb")
#: Highest share of a junction's avoidable cases the policy alone may collide on.
ALONE_COLLISION_MAX = 0.01

#: The shipping rule in words, as the report and the shipped policy file record it.
SELECTION = (
    "behind the filter the fewest collisions on avoidable cases, then the most points of the shipped controller's"
    " bar met beside idm+shield and ttc-aeb, then success rate behind the filter, then its RMS jerk"
)


class Check(NamedTuple):
    """One criterion of the bar: what it asks, whether the policy meets it, and the figures that show it."""

    name: str
    passed: bool
    value: str


def percent(share: float) -> str:
    """A threshold as prose writes it: 0.01 → ``1 %``."""
    return f"{share * 100:g} %"


def selection_key(shielded: dict, passed: int) -> tuple[float, ...]:
    """Sort key of a candidate under :data:`SELECTION`: larger is better.

    ``shielded``: its validation summary behind the filter; ``passed``: how many of :func:`filter_bar`'s points it
    meets on the same cases.  What ships is the policy behind its filter, so its avoidable collisions come first
    (the worst outcome), then the bar's points (early stops, safety and smoothness against the rules, the policy
    alone at a junction), then the safest (success rate: no collision, early stop or high speed), then the
    smoothest.  The return is no tie-break: presets with comfort terms are paid on another scale.
    """
    # None: no case was avoidable, so none of the collisions counts against the run
    return -(shielded["avoidable_collision_rate"] or 0.0), passed, shielded["success_rate"], -shielded["jerk_rms"]


def choose(scores: dict):
    """The candidate to ship: the best of ``{candidate: (summary behind the filter, points passed)}`` by
    :func:`selection_key`.

    Among equals the first one wins (``max`` is stable), so the order of the candidates decides ties.
    """
    return max(scores, key=lambda candidate: selection_key(*scores[candidate]))


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _rate(value: float | None) -> str:
    return "–" if value is None else f"{value:.1%}"


NO_COLLISION = "with the safety filter, no collision on an avoidable case"


def filter_bar(label: str, summary: dict, rows: list[dict], junction: bool) -> list[Check]:
    """The shipped product's checks: ``label`` behind its filter against :data:`RULES` on the same cases, from the
    evaluation's summary and its episodes; ``junction`` adds the policy alone's collision bound."""
    policies, shielded = summary["policies"], label + SHIELDED
    me = policies.get(shielded)
    if me is None:
        return [Check(NO_COLLISION, False, "not evaluated")]
    checks = [
        Check(
            NO_COLLISION,
            not me["avoidable_collision_rate"],
            _rate(me["avoidable_collision_rate"]),
        ),
        Check(
            f"with the safety filter, early stops ≤ {percent(EARLY_STOP_MAX)}",
            me["early_stop_rate"] <= EARLY_STOP_MAX,
            _rate(me["early_stop_rate"]),
        ),
    ]
    rules = [rule for rule in RULES if rule in policies]
    missing = ", ".join(rule for rule in RULES if rule not in policies)
    checks.append(_safe_share_check(shielded, rules, rows, missing))
    for rule in RULES:
        checks.append(_paired_jerk_check(shielded, rule, rows) if rule in policies else _not_evaluated_jerk(rule))
    if junction:
        alone = policies[label]["avoidable_collision_rate"] or 0.0
        checks.append(
            Check(
                f"alone, ≤ {percent(ALONE_COLLISION_MAX)} collisions on avoidable cases",
                alone <= ALONE_COLLISION_MAX,
                f"{alone:.1%}",
            )
        )
    return checks


def _safe_share_check(shielded: str, rules: list[str], rows: list[dict], missing: str) -> Check:
    from abts.evaluate.metrics import safe_share_drivable

    name = "with the safety filter, safe on a share of the drivable cases at least the better rule's"
    mine = safe_share_drivable(rows, shielded)
    theirs = {rule: safe_share_drivable(rows, rule) for rule in rules}
    if missing or mine is None or None in theirs.values():
        return Check(name, False, f"not evaluated ({missing or 'no drivable case'})")
    best = max(theirs, key=theirs.get)
    return Check(name, mine >= theirs[best], f"{mine:.1%} vs {theirs[best]:.1%} ({best})")


def _paired_jerk_check(shielded: str, rule: str, rows: list[dict]) -> Check:
    from abts.evaluate.metrics import paired_jerk

    paired = paired_jerk(rows, shielded, rule)
    mine, theirs = paired[shielded], paired[rule]
    return Check(
        f"with the safety filter, RMS jerk at most {rule}'s on the cases both end safe",
        mine is not None and theirs is not None and mine <= theirs,
        f"{_number(mine)} vs {_number(theirs)} on {paired['cases']} cases",
    )


def _not_evaluated_jerk(rule: str) -> Check:
    return Check(f"with the safety filter, RMS jerk at most {rule}'s on the cases both end safe", False, "not evaluated")


def quality_bar(
    scenario: str, summary: dict, rows: list[dict], safety_distance_m: float = 5.0, seeds: list[str] = ()
) -> list[Check]:
    """The bar's checks of the shipped policy: :func:`filter_bar`'s, then the policy alone against :data:`REFERENCE`.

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
    me, reference = policies[scenario], policies[REFERENCE]
    mine, theirs = me["avoidable_collision_rate"] or 0.0, reference["avoidable_collision_rate"] or 0.0
    checks = [
        *filter_bar(scenario, summary, rows, junction=scenario == "intersection"),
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
                f"alone, every seed ≤ {percent(SEED_COLLISION_MAX)} collisions on avoidable cases",
                len(rates) == len(seeds) and max(rates) <= SEED_COLLISION_MAX,
                shown,
            )
        )
    checks += [
        Check(
            f"alone, early stops ≤ {percent(EARLY_STOP_MAX)}",
            me["early_stop_rate"] <= EARLY_STOP_MAX,
            f"{me['early_stop_rate']:.1%}",
        ),
        *([] if stops else _high_speed_checks(me)),
        Check(
            f"alone, RMS jerk below {REFERENCE}'s",
            me["jerk_rms"] < reference["jerk_rms"],
            f"{me['jerk_rms']:.2f} vs {reference['jerk_rms']:.2f}",
        ),
        Check(
            f"alone, median peak deceleration below {REFERENCE}'s",
            me["max_decel_median"] < reference["max_decel_median"],
            f"{me['max_decel_median']:.2f} vs {reference['max_decel_median']:.2f}",
        ),
        Check(
            f"alone, p95 peak deceleration at most {P95_DECEL_SLACK_MPS2:g} m/s² above {REFERENCE}'s",
            me["max_decel_p95"] <= reference["max_decel_p95"] + P95_DECEL_SLACK_MPS2 + 1e-9,
            f"{me['max_decel_p95']:.2f} vs {reference['max_decel_p95']:.2f}",
        ),
        Check(
            f"alone (stretch), p95 peak deceleration no harsher than {REFERENCE}'s",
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
            f"alone, high speed ≤ {percent(HIGH_SPEED_MAX)} of the safely drivable cases",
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
        f"alone, median time to clear at most {CLEAR_SLACK_S:g} s behind {REFERENCE}'s, on the cases both cleared",
        mine is not None and theirs is not None and mine <= theirs + CLEAR_SLACK_S + 1e-9,
        f"{_number(mine)} vs {_number(theirs)} s on {paired['cases']} cases",
    )


def _final_gap_check(gap_m: float | None, safety_distance_m: float) -> Check:
    return Check(
        f"alone, median final gap in [{safety_distance_m:g}, {FINAL_GAP_MAX_M:g}] m",
        gap_m is not None and safety_distance_m <= gap_m <= FINAL_GAP_MAX_M,
        f"{_number(gap_m)} m",
    )
