"""tools/results.py: how the shipped run is chosen and what the report says about seeds and feasibility."""

from __future__ import annotations

import sys
from types import SimpleNamespace

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import results  # noqa: E402


def stats(safe, jerk, collisions=0.0, **more):
    return {"success_rate": safe, "jerk_rms": jerk, "avoidable_collision_rate": collisions, **more}


def shipped(runs):
    return max(runs, key=lambda name: results.selection_key(runs[name]))


def test_the_safest_run_is_shipped_and_jerk_breaks_ties():
    assert shipped({"a": stats(0.95, 5.0), "b": stats(0.98, 9.0), "c": stats(0.98, 7.0)}) == "c"


def test_fewer_avoidable_collisions_outrank_a_higher_success_rate():
    # b is safe more often, but a never crashes where a crash was avoidable: speeding past is the lesser failure
    assert shipped({"a": stats(0.94, 6.0, collisions=0.005), "b": stats(0.95, 6.8, collisions=0.01)}) == "a"
    # no avoidable case among the validation cases: abts-eval reports None, which counts as no avoidable collision
    assert shipped({"a": stats(0.90, 6.0, collisions=None), "b": stats(0.95, 6.8, collisions=0.01)}) == "a"


def test_spread_gives_each_presets_range_over_its_seeds():
    row = dict.fromkeys((key for key, _, _ in results.METRICS), 0.0)
    summary = {"policies": {
        "paper-s1.intersection": {**row, "success_rate": 0.90, "jerk_rms": 17.0},
        "paper-s2.intersection": {**row, "success_rate": 0.92, "jerk_rms": 11.0},
        "td3-s1.intersection": {**row, "success_rate": 0.93, "jerk_rms": 7.5},
        "ttc-aeb": {**row, "success_rate": 0.76},
    }}
    options = SimpleNamespace(presets=["paper", "td3", "tuned"], seeds=[1, 2, 3])
    lines = results.spread(options, "intersection", summary)
    assert len(lines) == 4  # header, rule, paper, td3 (tuned has no runs)
    assert lines[2].startswith("| paper (2) |") and "90.0% – 92.0%" in lines[2] and "11.00 – 17.00" in lines[2]
    assert lines[3].startswith("| td3 (1) |") and "93.0%" in lines[3] and "–  93" not in lines[3]


def test_share_counts_outcomes_within_one_feasibility_class():
    classes = {"c1": "safe", "c2": "safe", "c3": "only unsafely"}
    rows = [{"case": "c1", "outcome": "collision"}, {"case": "c2", "outcome": "safe"}, {"case": "c3", "outcome": "high_speed"}]
    assert results.share(rows, classes, "collision", "safe") == 0.5
    assert results.share(rows, classes, "high_speed", "only unsafely") == 1.0
    assert results.share(rows, classes, "collision", "unavoidable") != results.share(rows, classes, "collision", "unavoidable")


def test_time_to_clear_is_compared_on_the_cases_both_policies_cleared():
    from abts.evaluate.metrics import paired_time_to_clear

    rows = [{"case": "c1", "policy": "intersection", "time_to_clear_s": "6.0"},
            {"case": "c1", "policy": "ttc-aeb", "time_to_clear_s": "5.0"},
            # ttc-aeb never cleared c2 (it sped, or the time ran out): c2 says nothing about who is quicker
            {"case": "c2", "policy": "intersection", "time_to_clear_s": "7.0"},
            {"case": "c2", "policy": "ttc-aeb", "time_to_clear_s": ""},
            {"case": "c3", "policy": "intersection", "time_to_clear_s": "4.0"},
            {"case": "c3", "policy": "ttc-aeb", "time_to_clear_s": "4.5"},
            {"case": "c3", "policy": "idm", "time_to_clear_s": "1.0"}]
    assert paired_time_to_clear(rows, "intersection", "ttc-aeb") == {"cases": 2, "intersection": 5.0, "ttc-aeb": 4.75}
    summary = {"policies": {name: {"avoidable_collision_rate": 0.0, "early_stop_rate": 0.0, "high_speed_rate": 0.0,
                                   "jerk_rms": 1.0, "max_decel_p95": 1.0} for name in ("intersection", "ttc-aeb")}}
    checks = {name: (ok, value) for name, ok, value in results.quality_bar("intersection", summary, rows)}
    assert checks["median time to clear no worse than ttc-aeb's, on the cases both cleared"] == (
        False, "5.00 vs 4.75 s on 2 cases")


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
    assert results.run_candidates(run, 1) == [(200, run / "best.pt")]
    assert results.run_candidates(run, 2) == [(200, run / "evals" / "ep00200.pt"), (300, run / "evals" / "ep00300.pt")]
    assert [e for e, _ in results.run_candidates(run, 5)] == [200, 300, 100]
    by_collisions = fake_run(tmp_path / "b", EVALS, best_by="collisions")
    assert [e for e, _ in results.run_candidates(by_collisions, 2)] == [300, 200]


def test_a_run_without_kept_evaluations_offers_best_pt_alone(tmp_path):
    run = fake_run(tmp_path / "old", EVALS, keep_evals=False)
    assert results.run_candidates(run, 3) == [(200, run / "best.pt")]
    (run / "evals" / "ep00300.pt").write_bytes(b"")  # only the kept ones count
    assert results.run_candidates(run, 3) == [(300, run / "evals" / "ep00300.pt")]


def test_ship_candidates_must_be_positive(capsys):
    import pytest

    with pytest.raises(SystemExit):
        results.get_options(["--ship-candidates", "0"])
    assert "--ship-candidates must be at least 1, got 0" in capsys.readouterr().err
