"""The results pipeline writes the project's policies/ and docs/ only when told to (--publish).

Every test runs on a small synthetic work folder and points the publish targets at
temporary folders, so the checkout's own files are never at risk.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from conftest import ROOT as PROJECT

from abts import safe_pt
from abts.control import policy
from abts.results import cli, shipping
from abts.results.folders import ROOT

SCENARIO, PRESET, SEED = "static_obstacle", "td3", 1
LABEL = f"{PRESET}-s{SEED}.{SCENARIO}"
COMMITTED = (PROJECT / "policies" / f"{SCENARIO}.pt").read_bytes()


def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def finished_run(run: Path, episodes: int = 3) -> None:
    """A run folder as abts-train leaves a finished one, as far as the pipeline reads it."""
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"episodes": episodes, "preset": PRESET}))
    torch.save({"episodes_done": episodes}, run / "last.pt")
    shipped = safe_pt.load("policy", data=COMMITTED)
    torch.save({"best": {"episode": episodes}, "policy": shipped}, run / "best.pt")
    write_csv(
        run / "metrics.csv", [{"episode": e, "return": 10.0 * e, "wall_clock_s": 0.5 * e} for e in range(1, episodes + 1)]
    )
    write_csv(run / "eval.csv", [{"episode": episodes, "success_rate": 1.0, "collision_rate": 0.0, "mean_return": 55.0}])


def stats(**more) -> dict:
    return {
        "avoidable_collision_rate": 0.0,
        "collision_rate": 0.0,
        "early_stop_rate": 0.0,
        "high_speed_rate": 0.0,
        "success_rate": 1.0,
        "jerk_rms": 4.0,
        "max_decel_p95": 7.0,
        "max_decel_median": 5.0,
        "final_gap_median": 8.0,
        "cleared_rate": None,
        "time_to_clear_median": None,
        "mean_return": 60.0,
        **more,
    }


def evaluation(folder: Path, policies: dict) -> None:
    """An abts-eval output folder: its summary and episodes."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"cases": 2, "avoidable_cases": 2, "policies": policies}))
    write_csv(
        folder / "episodes.csv",
        [
            {"case": case, "policy": name, "outcome": "safe", "time_to_clear_s": ""}
            for case in ("c1", "c2")
            for name in policies
        ],
    )


@pytest.fixture
def project(tmp_path) -> Path:
    """A stand-in for the checkout's publish targets, with files a stray write would change."""
    root = tmp_path / "project"
    (root / "policies").mkdir(parents=True)
    (root / "docs").mkdir()
    (root / "policies" / f"{SCENARIO}.pt").write_bytes(COMMITTED)
    (root / "docs" / "results.md").write_text("committed report\n")
    return root


@pytest.fixture
def work(tmp_path) -> Path:
    work = tmp_path / "results"
    finished_run(work / "runs" / f"{SCENARIO}__{PRESET}__s{SEED}")
    evaluation(
        work / "eval" / SCENARIO / "test",
        {SCENARIO: stats(), LABEL: stats(), "ttc-aeb": stats(jerk_rms=6.6, max_decel_p95=6.8)},
    )
    (work / "eval" / SCENARIO / "validation").mkdir(parents=True)
    validation = {"policies": {LABEL: stats(), f"{LABEL}+shield": stats()}}
    (work / "eval" / SCENARIO / "validation" / "summary.json").write_text(json.dumps(validation))
    return work


def options(work: Path, project: Path, *more: str):
    return cli.get_options(
        [
            "--scenarios",
            SCENARIO,
            "--presets",
            PRESET,
            "--seeds",
            str(SEED),
            "--work-dir",
            str(work),
            "--policies-dir",
            str(project / "policies"),
            "--docs",
            str(project / "docs"),
            *more,
        ]
    )


def snapshot(folder: Path) -> dict:
    return {path.relative_to(folder): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.fixture
def validated(monkeypatch):
    """The ship stage without abts-eval: every candidate scores the same on validation."""
    monkeypatch.setattr(shipping, "validation", lambda options, scenario, files: dict.fromkeys(files, (stats(), 0)))


def test_publish_targets_default_to_the_checkouts_folders():
    folders = cli.get_options([]).folders
    assert (folders.policies.resolve(), folders.docs, folders.work) == (
        (ROOT / "policies").resolve(),
        ROOT / "docs",
        ROOT / "results",
    )
    assert not folders.publish and ROOT == PROJECT


def test_report_without_publish_writes_only_under_the_work_folder(work, project):
    before = snapshot(project)
    assert cli.main(options(work, project, "--stage", "report")) == 0
    assert snapshot(project) == before
    text = (work / "report" / "results.md").read_text()
    assert text.startswith("# Results\n") and f"| {PRESET} seed {SEED} | 3 | 20.0 | 2 | 100%, 55.0 |" in text
    assert (work / "report" / f"learning_{SCENARIO}.png").stat().st_size > 0


def test_report_with_publish_copies_the_report_and_its_figures_into_docs(work, project):
    assert cli.main(options(work, project, "--stage", "report", "--publish")) == 0
    assert (project / "docs" / "results.md").read_bytes() == (work / "report" / "results.md").read_bytes()
    assert (project / "docs" / f"learning_{SCENARIO}.png").exists()
    assert (project / "policies" / f"{SCENARIO}.pt").read_bytes() == COMMITTED  # the report ships nothing


def test_ship_without_publish_keeps_the_shipped_policy_in_the_work_folder(work, project, validated):
    before = snapshot(project)
    assert cli.main(options(work, project, "--stage", "ship")) == 0
    assert snapshot(project) == before
    shipped = policy.load(work / "shipped" / f"{SCENARIO}.pt")
    assert shipped.config["shipped_label"] == LABEL and shipped.config["shipped_from"] == f"{SCENARIO}__{PRESET}__s{SEED}"


def test_ship_with_publish_writes_the_same_policy_into_policies(work, project, validated):
    assert cli.main(options(work, project, "--stage", "ship", "--publish")) == 0
    published = project / "policies" / f"{SCENARIO}.pt"
    assert published.read_bytes() == (work / "shipped" / f"{SCENARIO}.pt").read_bytes()
    assert (project / "docs" / "results.md").read_text() == "committed report\n"  # shipping writes no report


def test_the_report_bolds_the_run_the_ship_stage_chose(work, project, validated):
    assert cli.main(options(work, project, "--stage", "ship")) == 0
    assert cli.main(options(work, project, "--stage", "report")) == 0
    report = (work / "report" / "results.md").read_text()
    assert f"| **{LABEL}** | 0.0% | 0.0% | 100.0% | 4.00 |" in report
    assert f"| **{LABEL}+shield** | 0.0% | 0.0% | 100.0% | 4.00 |" in report


def test_a_work_folder_without_finished_runs_is_a_one_line_error(tmp_path, project, capsys):
    assert cli.main(options(tmp_path / "empty", project, "--stage", "report")) == 2
    err = capsys.readouterr().err
    assert err.startswith("tools/results.py: error: nothing to report") and err.count("\n") == 1
    assert not (project / "docs" / "learning_static_obstacle.png").exists()
