"""The results pipeline: how the shipped run is chosen and what the report says about seeds and feasibility."""

from __future__ import annotations

from types import SimpleNamespace

from abts.results import bar, cli, report, shipping


def stats(safe, jerk, collisions=0.0, **more):
    return {"success_rate": safe, "jerk_rms": jerk, "avoidable_collision_rate": collisions, **more}


def shipped(runs):
    """The shipped candidate of ``{candidate: summary behind the filter}`` (no bar point met), or of (summary, points)."""
    return bar.choose({name: run if isinstance(run, tuple) else (run, 0) for name, run in runs.items()})


def test_the_safest_run_behind_the_filter_is_shipped_and_jerk_breaks_ties():
    assert shipped({"a": stats(0.95, 5.0), "b": stats(0.98, 9.0), "c": stats(0.98, 7.0)}) == "c"


def test_fewer_avoidable_collisions_outrank_a_higher_success_rate():
    # b is safe more often, but a never crashes where a crash was avoidable: speeding past is the lesser failure
    assert shipped({"a": stats(0.94, 6.0, collisions=0.005), "b": stats(0.95, 6.8, collisions=0.01)}) == "a"
    # no avoidable case among the validation cases: abts-eval reports None, which counts as no avoidable collision
    assert shipped({"a": stats(0.90, 6.0, collisions=None), "b": stats(0.95, 6.8, collisions=0.01)}) == "a"


def test_more_points_of_the_bar_outrank_success_but_not_collisions():
    assert shipped({"a": (stats(0.90, 6.0), 5), "b": (stats(0.95, 5.0), 4)}) == "a"
    assert shipped({"a": (stats(0.90, 6.0, collisions=0.001), 6), "b": (stats(0.85, 5.0), 1)}) == "b"


def test_spread_gives_each_presets_range_over_its_seeds():
    row = dict.fromkeys((key for key, _, _ in report.METRICS), 0.0)
    summary = {
        "policies": {
            "paper-s1.intersection": {**row, "success_rate": 0.90, "jerk_rms": 17.0},
            "paper-s2.intersection": {**row, "success_rate": 0.92, "jerk_rms": 11.0},
            "td3-s1.intersection": {**row, "success_rate": 0.93, "jerk_rms": 7.5},
            "ttc-aeb": {**row, "success_rate": 0.76},
        }
    }
    options = SimpleNamespace(presets=["paper", "td3", "tuned"], seeds=[1, 2, 3])
    lines = report.spread(options, "intersection", summary)
    assert len(lines) == 4  # header, rule, paper, td3 (tuned has no runs)
    assert lines[2].startswith("| paper (2) |") and "90.0% – 92.0%" in lines[2] and "11.00 – 17.00" in lines[2]
    assert lines[3].startswith("| td3 (1) |") and "93.0%" in lines[3] and "–  93" not in lines[3]


def test_time_to_clear_is_compared_on_the_cases_both_policies_cleared():
    from abts.evaluate.metrics import paired_time_to_clear

    rows = [
        episode("c1", "intersection", time_to_clear_s="6.0"),
        episode("c1", "ttc-aeb", time_to_clear_s="5.0"),
        # ttc-aeb never cleared c2 (it sped, or the time ran out): c2 says nothing about who is quicker
        episode("c2", "intersection", time_to_clear_s="7.0"),
        episode("c2", "ttc-aeb", time_to_clear_s=""),
        episode("c3", "intersection", time_to_clear_s="4.0"),
        episode("c3", "ttc-aeb", time_to_clear_s="4.5"),
        episode("c3", "idm", time_to_clear_s="1.0"),
    ]
    assert paired_time_to_clear(rows, "intersection", "ttc-aeb") == {"cases": 2, "intersection": 5.0, "ttc-aeb": 4.75}
    summary = {"policies": {name: policy_stats() for name in ("intersection", "intersection+shield", "ttc-aeb")}}
    checks = {name: (ok, value) for name, ok, value in bar.quality_bar("intersection", summary, rows)}
    assert checks["alone, median time to clear at most 0.3 s behind ttc-aeb's, on the cases both cleared"] == (
        True,
        "5.00 vs 4.75 s on 2 cases",
    )
    rows[0]["time_to_clear_s"] = "7.0"
    checks = {name: ok for name, ok, _ in bar.quality_bar("intersection", summary, rows)}
    assert not checks["alone, median time to clear at most 0.3 s behind ttc-aeb's, on the cases both cleared"]


def episode(case, policy, outcome="safe", jerk="2.0", drivable="True", **more) -> dict:
    """One row of episodes.csv as the report reads it (strings)."""
    return {"case": case, "policy": policy, "outcome": outcome, "jerk_rms_mps3": jerk, "drivable": drivable, **more}


def test_the_filter_bar_pairs_jerk_on_cases_both_end_safe_and_compares_safety_with_the_better_rule():
    rows = [
        episode("c1", "intersection+shield", jerk="5.0"),
        episode("c1", "idm+shield", jerk="6.0"),
        episode("c1", "ttc-aeb", outcome="high_speed", jerk="1.0"),  # drove through: its low jerk is not compared
        episode("c2", "intersection+shield", jerk="3.0"),
        episode("c2", "idm+shield", outcome="early_stop", jerk="9.0"),
        episode("c2", "ttc-aeb", jerk="4.0"),
        episode("c3", "intersection+shield", outcome="collision", drivable="False"),  # no plan was safe: not counted
        episode("c3", "idm+shield", outcome="collision", drivable="False"),
        episode("c3", "ttc-aeb", outcome="collision", drivable="False"),
    ]
    names = ("intersection", "intersection+shield", "idm+shield", "ttc-aeb")
    summary = {"policies": {name: policy_stats() for name in names}}
    checks = {name: (ok, value) for name, ok, value in bar.filter_bar("intersection", summary, rows, junction=True)}
    assert checks["with the safety filter, RMS jerk at most idm+shield's on the cases both end safe"] == (
        True,
        "5.00 vs 6.00 on 1 cases",
    )
    assert checks["with the safety filter, RMS jerk at most ttc-aeb's on the cases both end safe"] == (
        True,
        "3.00 vs 4.00 on 1 cases",
    )
    safe_share = "with the safety filter, safe on a share of the drivable cases at least the better rule's"
    assert checks[safe_share] == (True, "100.0% vs 50.0% (idm+shield)")
    assert checks["alone, ≤ 1 % collisions on avoidable cases"] == (True, "0.0%")
    rows[3] = episode("c2", "intersection+shield", jerk="4.5")
    rows[0] = episode("c1", "intersection+shield", outcome="early_stop")
    checks = {name: (ok, value) for name, ok, value in bar.filter_bar("intersection", summary, rows, junction=False)}
    assert checks[safe_share] == (True, "50.0% vs 50.0% (idm+shield)")
    assert checks["with the safety filter, RMS jerk at most ttc-aeb's on the cases both end safe"][0] is False
    assert checks["with the safety filter, RMS jerk at most idm+shield's on the cases both end safe"] == (
        False,
        "– vs – on 0 cases",
    )
    assert "alone, ≤ 1 % collisions on avoidable cases" not in checks


def test_the_filter_bar_without_the_rules_fails_the_points_that_need_them():
    summary = {"policies": {name: policy_stats() for name in ("intersection", "intersection+shield", "ttc-aeb")}}
    checks = {name: (ok, value) for name, ok, value in bar.filter_bar("intersection", summary, [], junction=True)}
    assert checks["with the safety filter, RMS jerk at most idm+shield's on the cases both end safe"] == (
        False,
        "not evaluated",
    )
    safe_share = "with the safety filter, safe on a share of the drivable cases at least the better rule's"
    assert checks[safe_share] == (False, "not evaluated (idm+shield)")


def policy_stats(**changes) -> dict:
    """One policy's summary as abts-eval writes it, with the figures a check reads."""
    return {
        "avoidable_collision_rate": 0.0,
        "early_stop_rate": 0.0,
        "high_speed_rate": 0.0,
        "drivable_cases": 90,
        "high_speed_rate_drivable": 0.0,
        "jerk_rms": 2.0,
        "max_decel_median": 4.0,
        "max_decel_p95": 7.0,
        "final_gap_median": None,
        **changes,
    }


def bar_checks(scenario, **changes) -> dict:
    summary = {
        "policies": {
            scenario: policy_stats(**changes.get("me", {})),
            f"{scenario}+shield": policy_stats(**changes.get("shielded", {})),
            "ttc-aeb": policy_stats(
                jerk_rms=3.0,
                avoidable_collision_rate=0.01,
                max_decel_median=4.5,
                max_decel_p95=6.8,
                **changes.get("reference", {}),
            ),
        }
    }
    for label, rate in changes.get("seeds", {}).items():
        summary["policies"][label] = policy_stats(avoidable_collision_rate=rate)
    return {
        name: (ok, value) for name, ok, value in bar.quality_bar(scenario, summary, [], 5.0, list(changes.get("seeds", {})))
    }


def test_the_revised_bar_asks_for_no_collision_behind_the_filter_and_no_more_than_ttc_aeb_alone():
    checks = bar_checks(
        "static_obstacle",
        me={"avoidable_collision_rate": 0.01, "final_gap_median": 8.0},
        shielded={"avoidable_collision_rate": 0.002},
    )
    assert checks["with the safety filter, no collision on an avoidable case"] == (False, "0.2%")
    assert checks["alone, collisions on avoidable cases no more than ttc-aeb's"] == (True, "1.0% vs 1.0%")
    checks = bar_checks("static_obstacle", me={"avoidable_collision_rate": 0.011, "final_gap_median": 8.0})
    assert checks["with the safety filter, no collision on an avoidable case"][0]
    assert not checks["alone, collisions on avoidable cases no more than ttc-aeb's"][0]


def test_the_revised_bar_checks_every_seed_and_reports_them_all():
    checks = bar_checks(
        "intersection", seeds={"td3-s1.intersection": 0.0, "td3-s2.intersection": 0.005, "td3-s3.intersection": 0.006}
    )
    assert checks["alone, every seed ≤ 0.5 % collisions on avoidable cases"] == (False, "0.0%, 0.5%, 0.6% (3 of 3 seeds)")
    checks = bar_checks("intersection", seeds={"td3-s1.intersection": 0.0, "td3-s2.intersection": 0.005})
    assert checks["alone, every seed ≤ 0.5 % collisions on avoidable cases"][0]


def test_the_revised_bar_counts_high_speed_on_the_drivable_cases_and_its_comfort_points():
    checks = bar_checks("intersection", me={"high_speed_rate": 0.05, "high_speed_rate_drivable": 0.01, "max_decel_p95": 7.3})
    assert checks["alone, high speed ≤ 1 % of the safely drivable cases"] == (True, "1.0% of 90")
    assert checks["alone, p95 peak deceleration at most 0.5 m/s² above ttc-aeb's"] == (True, "7.30 vs 6.80")
    assert checks["alone (stretch), p95 peak deceleration no harsher than ttc-aeb's"] == (False, "7.30 vs 6.80")
    assert checks["alone, median peak deceleration below ttc-aeb's"] == (True, "4.00 vs 4.50")
    assert checks["alone, RMS jerk below ttc-aeb's"] == (True, "2.00 vs 3.00")
    checks = bar_checks("intersection", me={"high_speed_rate_drivable": 0.011, "max_decel_p95": 7.31})
    assert not checks["alone, high speed ≤ 1 % of the safely drivable cases"][0]
    assert not checks["alone, p95 peak deceleration at most 0.5 m/s² above ttc-aeb's"][0]


def test_the_revised_bar_of_scenario_1_keeps_the_stop_between_the_safety_distance_and_15_m():
    assert bar_checks("stop_sign", me={"final_gap_median": 5.0})["alone, median final gap in [5, 15] m"][0]
    assert not bar_checks("stop_sign", me={"final_gap_median": 4.9})["alone, median final gap in [5, 15] m"][0]
    assert not bar_checks("stop_sign", me={"final_gap_median": None})["alone, median final gap in [5, 15] m"][0]
    checks = bar_checks("stop_sign", me={"final_gap_median": 15.0, "early_stop_rate": 0.012})
    assert not checks["alone, early stops ≤ 1 %"][0] and checks["alone, median final gap in [5, 15] m"][0]


def test_a_bar_without_the_shielded_evaluation_fails_its_first_point():
    summary = {"policies": {"stop_sign": policy_stats(final_gap_median=8.0), "ttc-aeb": policy_stats()}}
    checks = {name: (ok, value) for name, ok, value in bar.quality_bar("stop_sign", summary, [])}
    assert checks["with the safety filter, no collision on an avoidable case"] == (False, "not evaluated")


def fake_run(folder, evals, best_by=None, keep_evals=True):
    """A run folder as abts-train leaves it, as far as the ship stage reads it."""
    import json

    import torch

    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"episodes": 300, **({"best_by": best_by} if best_by else {})}))
    rows = ["episode,success_rate,collision_rate,mean_return"]
    rows += [f"{episode},{safe},{collisions},{ret}" for episode, safe, collisions, ret in evals]
    (folder / "eval.csv").write_text("\n".join(rows) + "\n")
    best = max(evals, key=lambda e: (e[1], e[3]))  # the default rule; the first such among ties
    torch.save({"best": {"episode": best[0]}}, folder / "best.pt")
    (folder / "evals").mkdir()
    if keep_evals:
        for episode, *_ in evals:
            (folder / "evals" / f"ep{episode:05d}.pt").write_bytes(b"")
    return folder


EVALS = [(100, 0.90, 0.02, 10.0), (200, 0.95, 0.01, 12.0), (300, 0.95, 0.00, 11.0)]


def test_candidates_are_a_runs_best_evaluations_by_its_own_rule(tmp_path):
    run = fake_run(tmp_path / "a", EVALS)
    assert shipping.run_candidates(run, 1) == [(200, run / "best.pt")]
    assert shipping.run_candidates(run, 2) == [(200, run / "evals" / "ep00200.pt"), (300, run / "evals" / "ep00300.pt")]
    assert [e for e, _ in shipping.run_candidates(run, 5)] == [200, 300, 100]
    by_collisions = fake_run(tmp_path / "b", EVALS, best_by="collisions")
    assert [e for e, _ in shipping.run_candidates(by_collisions, 2)] == [300, 200]


def test_a_run_without_kept_evaluations_offers_best_pt_alone(tmp_path):
    run = fake_run(tmp_path / "old", EVALS, keep_evals=False)
    assert shipping.run_candidates(run, 3) == [(200, run / "best.pt")]
    (run / "evals" / "ep00300.pt").write_bytes(b"")  # only the kept ones count
    assert shipping.run_candidates(run, 3) == [(300, run / "evals" / "ep00300.pt")]


def test_ship_candidates_must_be_positive(capsys):
    import pytest

    with pytest.raises(SystemExit):
        cli.get_options(["--ship-candidates", "0"])
    assert "--ship-candidates must be at least 1, got 0" in capsys.readouterr().err


def summary_json(path, policies, avoidable=10):
    import json

    path.mkdir(parents=True, exist_ok=True)
    (path / "summary.json").write_text(json.dumps({"cases": 10, "avoidable_cases": avoidable, "policies": policies}))


def test_the_friction_table_reads_every_surface_of_every_scenario(tmp_path):
    from abts.results.folders import Folders

    options = SimpleNamespace(folders=Folders(tmp_path, tmp_path / "p", tmp_path / "d"), eval_episodes=10, eval_seed=7)
    row = {
        "avoidable_collision_rate": 0.2,
        "collision_rate": 0.3,
        "impact_speed_mean_mps": 11.25,
        "early_stop_rate": 0.0,
        "max_decel_median": 8.1,
    }
    summary_json(
        options.folders.evaluation("static_obstacle", "friction_0.3"),
        {"static_obstacle": row, "ttc-aeb": {**row, "avoidable_collision_rate": None, "impact_speed_mean_mps": None}},
        avoidable=0,
    )
    lines = report.friction_section(options, cli.SCENARIOS)
    assert lines[0] == "## Road friction" and "10 held-out test cases (seed 7)" in " ".join(lines)
    assert "| static_obstacle | 0.3 | static_obstacle | 0 | 20.0% | 30.0% | 11.2 | 0.0% | 8.10 |" in lines
    assert "| static_obstacle | 0.3 | ttc-aeb | 0 | – | 30.0% | – | 0.0% | 8.10 |" in lines
    assert (
        report.friction_section(
            SimpleNamespace(folders=Folders(tmp_path / "none", tmp_path, tmp_path), eval_episodes=1, eval_seed=1),
            cli.SCENARIOS,
        )
        == []
    )


def test_a_scenario_without_runs_keeps_its_published_section(tmp_path):
    published = tmp_path / "results.md"
    published.write_text(
        "# Results\n\nintro\n\n## static_obstacle\n\nold static\n\n## intersection\n\nold inter\n"
        "\n## One intersection episode (the paper's Figure 4)\n\nvalley\n\n## What the paper reports\n\nx\n"
    )
    sections = report.published_sections(published)
    assert list(sections) == ["static_obstacle", "intersection", report.VALLEY_HEADING, "What the paper reports"]
    assert sections["intersection"] == ["## intersection", "", "old inter", ""]
    assert report.published_sections(tmp_path / "missing.md") == {}


def test_the_pedestrian_bar_asks_for_progress_and_no_final_gap():
    rows = [episode("c1", "pedestrian", time_to_clear_s="6.0"), episode("c1", "ttc-aeb", time_to_clear_s="6.5")]
    summary = {"policies": {name: policy_stats() for name in ("pedestrian", "pedestrian+shield", "ttc-aeb")}}
    names = [check.name for check in bar.quality_bar("pedestrian", summary, rows)]
    assert not any("final gap" in name for name in names)
    assert "alone, median time to clear at most 0.3 s behind ttc-aeb's, on the cases both cleared" in names


def test_the_beyond_sections_come_from_their_evaluations_or_the_published_report(tmp_path):
    import json

    from abts.results import beyond
    from abts.results.folders import Folders

    options = SimpleNamespace(folders=Folders(work=tmp_path, policies=tmp_path / "p", docs=tmp_path / "d"))
    figures = {"avoidable_collision_rate": 0.0, "early_stop_rate": 0.01, "high_speed_rate_drivable": 0.2}
    figures |= {"jerk_rms": 5.0, "max_decel_p95": 8.2, "shield_rate": None}
    summary = {"cases": 10, "avoidable_cases": 9, "policies": {"pretrained+shield": figures, "ttc-aeb": figures}}
    for where in ("moving_foe/cross", "sumo_networks/game/grid6/grid6"):
        out = beyond.folder(options, where)
        out.mkdir(parents=True)
        (out / "summary.json").write_text(json.dumps(summary))
    published = {beyond.HEADINGS["ncap"]: ["## " + beyond.HEADINGS["ncap"], "", "as published", ""]}
    text = "\n".join(beyond.sections(options, published))
    assert "as published" in text  # no ncap evaluation here: the published section stays
    assert "| cross (10, 9 avoidable) | pretrained+shield | 0.0 % | 1.0 % | 20.0 % | 5.00 | 8.20 | – |" in text
    assert "| game/grid6/grid6 (10, 9 avoidable) |" in text
