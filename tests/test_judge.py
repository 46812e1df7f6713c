"""tools/judge.py: the shipped controller's bar read from abts-eval output folders, one verdict per check."""

from __future__ import annotations

import csv
import json

from tools import judge

COLUMNS = ("case", "policy", "outcome", "avoidable", "drivable", "jerk_rms_mps3")


def evaluation(folder, rows, scenario="intersection", alone_collisions=0.0):
    folder.mkdir(parents=True)
    policies = {p: {"avoidable_collision_rate": 0.0, "early_stop_rate": 0.0} for p in dict.fromkeys(r[1] for r in rows)}
    policies["mine"]["avoidable_collision_rate"] = alone_collisions
    (folder / "summary.json").write_text(json.dumps({"scenario": scenario, "policies": policies}))
    with (folder / "episodes.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        writer.writerows(rows)


def rows(mine_jerk):
    return [
        ("c1", "mine", "safe", "True", "True", "5.0"),
        ("c1", "mine+shield", "safe", "True", "True", str(mine_jerk)),
        ("c1", "idm+shield", "safe", "True", "True", "6.0"),
        ("c1", "ttc-aeb", "safe", "True", "True", "7.0"),
    ]


def test_a_policy_that_meets_every_point_passes_and_one_harsher_than_a_rule_fails(tmp_path, capsys):
    evaluation(tmp_path / "a" / "int", rows(5.5))
    assert judge.main(judge.get_options([str(tmp_path / "a")])) == 0
    out = capsys.readouterr().out
    assert "PASS — with the safety filter, RMS jerk at most idm+shield's on the cases both end safe: 5.50 vs 6.00" in out
    assert "PASS — alone, ≤ 1 % collisions on avoidable cases: 0.0%" in out
    evaluation(tmp_path / "b" / "int", rows(6.5), alone_collisions=0.02)
    assert judge.main(judge.get_options([str(tmp_path / "b")])) == 1
    out = capsys.readouterr().out
    assert "FAIL — with the safety filter, RMS jerk at most idm+shield's on the cases both end safe: 6.50 vs 6.00" in out
    assert "FAIL — alone, ≤ 1 % collisions on avoidable cases: 2.0%" in out


def test_away_from_a_junction_the_policy_alone_is_not_judged(tmp_path, capsys):
    evaluation(tmp_path / "p", rows(5.5), scenario="pedestrian", alone_collisions=0.02)
    assert judge.main(judge.get_options([str(tmp_path / "p")])) == 0
    assert "alone" not in capsys.readouterr().out


def test_a_folder_without_evaluations_is_one_line_and_exit_2(tmp_path, capsys):
    assert judge.main(judge.get_options([str(tmp_path)])) == 2
    err = capsys.readouterr().err
    assert err == "tools/judge.py: error: no episodes.csv under the folders\n"
