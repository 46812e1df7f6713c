"""abts-eval end to end on the real simulation: outputs, FCD, workers, a dying worker, bad input."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import sumolib
from conftest import ROOT, SCENARIOS, net_path

from abts.evaluate.cli import main
from abts.evaluate.metrics import episode_columns
from abts.world.scenario import load_scenario

STATIC_NET = str(net_path("static_obstacle"))
CROSS_NET = str(net_path("intersection"))


def read_csv(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def run_ok(argv, capsys=None):
    code = main(argv)
    assert code == 0
    if capsys is not None:
        return capsys.readouterr()


def save_policy(path, scenario_name: str):
    from abts.agent.actor_critic import Actor
    from abts.control.policy import Policy, describe_scenario, save

    scenario = load_scenario(SCENARIOS / f"{scenario_name}.toml")
    policy = Policy(Actor(np.ones(40)), scenario=describe_scenario(scenario), config={})
    save(policy, path)
    return path


def test_outputs_and_fcd_match_episodes(tmp_path, capsys):
    out = tmp_path / "out"
    checkpoint = save_policy(tmp_path / "learned.pt", "static_obstacle")
    printed = run_ok(
        [
            "--policy",
            "hold-speed",
            "--policy",
            "ttc-aeb",
            "--policy",
            "full-brake",
            "--policy",
            str(checkpoint),
            "--net",
            STATIC_NET,
            "--episodes",
            "6",
            "--seed",
            "4",
            "--workers",
            "1",
            "--fcd",
            "--out",
            str(out),
        ],
        capsys,
    ).out
    scenario = load_scenario(SCENARIOS / "static_obstacle.toml")
    rows = read_csv(out / "episodes.csv")
    assert list(rows[0]) == episode_columns(scenario)
    assert len(rows) == 6 * 4
    assert [r["policy"] for r in rows[:4]] == ["hold-speed", "ttc-aeb", "full-brake", "learned"]
    assert {r["outcome"] for r in rows if r["policy"] == "hold-speed"} == {"collision"}
    assert {r["outcome"] for r in rows if r["policy"] == "ttc-aeb"} == {"safe"}
    assert all(r["avoidable"] == "True" for r in rows)  # full braking never hits in scenario 1's range

    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "episodes",
        "collision_rate",
        "avoidable_collision_rate",
        "early_stop_rate",
        "high_speed_rate",
        "success_rate",
        "jerk_rms",
        "max_decel_p95",
        "max_decel_median",
        "final_gap_median",
        "cleared_rate",
        "time_to_clear_median",
    ):
        assert key in summary["policies"]["ttc-aeb"]
    assert summary["policies"]["hold-speed"]["collision_rate"] == 1.0
    assert summary["policies"]["ttc-aeb"]["avoidable_collision_rate"] == 0.0
    assert summary["policies"]["ttc-aeb"]["cleared_rate"] is None  # scenario 1 has no intersection to clear
    assert set(summary["versions"]) >= {"abts", "sumo", "torch", "numpy", "gymnasium"}
    assert summary["seeds"] == {"cases": 4, "sumo": 0}
    compare = (out / "compare.md").read_text()
    assert "| metric | hold-speed | ttc-aeb | full-brake | learned |" in compare and compare.strip() in printed
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert "outcome_map.png" in pngs and sum(p.startswith("trajectory_") for p in pngs) == 3
    assert all((out / p).stat().st_size > 5000 for p in pngs)
    assert not list(out.rglob(".*.tmp"))

    traces = {}
    for t in read_csv(out / "trajectories.csv"):
        traces.setdefault((t["case"], t["policy"]), []).append(float(t["ego_speed"]))
    assert len(traces) == 3 * 4
    for row in rows:
        path = out / "fcd" / f"{row['case']}__{row['policy']}.fcd.xml"
        speeds, accels = [], []
        for step in sumolib.xml.parse(str(path), "timestep"):
            ego = [v for v in (step.vehicle or []) if v.id.startswith("ego")]
            speeds.append(float(ego[0].speed))
            accels.append(float(ego[0].acceleration))
        assert len(speeds) == int(row["steps"]) + 1
        assert speeds[0] == pytest.approx(float(row["ego_speed"]), abs=0.006)
        assert speeds[-1] == pytest.approx(float(row["final_speed_mps"]), abs=0.006)
        assert max(0.0, -min(accels)) == pytest.approx(float(row["peak_decel_mps2"]), abs=0.006)
        if (row["case"], row["policy"]) in traces:
            assert np.allclose(speeds, traces[row["case"], row["policy"]], atol=0.006)


def cross_run(tmp_path, name, workers, extra=(), monkeypatch=None):
    out = tmp_path / name
    run_ok(
        [
            "--policy",
            "idm",
            "--policy",
            "ttc-aeb",
            "--policy",
            "hold-speed",
            "--net",
            CROSS_NET,
            "--episodes",
            "12",
            "--seed",
            "5",
            "--workers",
            str(workers),
            "--plots",
            "0",
            "--out",
            str(out),
            *extra,
        ]
    )
    return (out / "episodes.csv").read_text()


def test_worker_count_does_not_change_results(tmp_path):
    one = cross_run(tmp_path, "w1", 1)
    two = cross_run(tmp_path, "w2", 2)
    assert one == two
    rows = read_csv(tmp_path / "w1" / "episodes.csv")
    assert [r["case"] for r in rows[::3]] == [f"s5_{i:02d}" for i in range(12)]
    assert any(r["time_to_clear_s"] for r in rows) and all(r["final_gap_m"] == "" for r in rows)


DIE_ON_CASE = '''"""Start-up hook of this test's worker processes: the first to reach case {case!r} dies at once."""
import os

from abts.evaluate import runner

_classify = runner.Worker.classify


def classify(self, case):
    if case.case == {case!r} and not os.path.exists({marker!r}):
        with open({marker!r}, "w") as handle:
            handle.write(str(os.getpid()))
        os._exit(3)
    return _classify(self, case)


runner.Worker.classify = classify
'''


@pytest.fixture
def worker_dies_on_case(tmp_path, monkeypatch):
    """``(case) -> marker``: worker processes started afterwards run a sitecustomize (on their PYTHONPATH only) with
    which the first of them to reach ``case`` writes ``marker`` and exits at once."""

    def arm(case: str):
        hook, marker = tmp_path / "die_hook", tmp_path / "died"
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(DIE_ON_CASE.format(case=case, marker=str(marker)))
        monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")])))
        return marker

    return arm


def test_dead_worker_is_replaced_and_its_case_rerun(tmp_path, worker_dies_on_case, capsys):
    reference = cross_run(tmp_path, "ref", 1)
    marker = worker_dies_on_case("s5_07")
    recovered = cross_run(tmp_path, "dead", 2)
    assert marker.exists()  # a worker really died on that case
    assert "worker process died" in capsys.readouterr().err
    assert recovered == reference  # nothing lost, nothing counted twice


def _cases_file(tmp_path, text):
    path = tmp_path / "cases.csv"
    path.write_text(text)
    return str(path)


BAD_INPUTS = {
    "unknown column": (
        lambda t: ["--cases", _cases_file(t, "ego_speed,obstacle_distance,speed_kmh\n20,60,72\n")],
        "unknown column 'speed_kmh'",
    ),
    "missing column": (lambda t: ["--cases", _cases_file(t, "case,ego_speed\na,20\n")], "missing column 'obstacle_distance'"),
    "out of range": (
        lambda t: ["--cases", _cases_file(t, "ego_speed,obstacle_distance\n20,60\n95,60\n")],
        "row 3: ego_speed=95.0",
    ),
    "not a number": (
        lambda t: ["--cases", _cases_file(t, "ego_speed,obstacle_distance\nfast,60\n")],
        "row 2: ego_speed='fast'",
    ),
    "cases and episodes": (
        lambda t: ["--cases", _cases_file(t, "ego_speed,obstacle_distance\n20,60\n"), "--episodes", "3"],
        "either --cases or --episodes",
    ),
    "other scenario's checkpoint": (
        lambda t: ["--policy", str(save_policy(t / "cross.pt", "intersection"))],
        "trained for intersection",
    ),
    "unknown built-in": (lambda t: ["--policy", "brake-hard"], "--policy brake-hard: unknown built-in policy"),
    "missing checkpoint": (lambda t: ["--policy", str(t / "nope.pt")], "policy file not found"),
    "unwritable output": (lambda t: ["--out", str(_cases_file(t, "x") + "/sub")], "cannot write to the output folder"),
    "bad network": (lambda t: ["--net", str(t / "missing.net.xml")], "network file not found"),
    "zero workers": (lambda t: ["--workers", "0"], "--workers must be ≥ 1"),
    "unknown flag": (lambda t: ["--speed", "3"], "unrecognized arguments: --speed 3"),
    "no FCD cases": (lambda t: ["--fcd-cases", "0"], "--fcd-cases must be ≥ 1, got 0"),
    "GUI delay without the GUI": (lambda t: ["--gui-delay", "100"], "--gui-delay needs --gui"),
    "negative GUI delay": (lambda t: ["--gui", "--gui-delay", "-1"], "--gui-delay must be ≥ 0 ms"),
    "GUI and FCD": (lambda t: ["--gui", "--fcd-cases", "1"], "--gui records no FCD"),
    "GUI on Ray": (lambda t: ["--gui", "--ray"], "--gui plays in this process"),
}


@pytest.mark.parametrize("problem", BAD_INPUTS)
def test_bad_input_is_one_line_before_any_work(tmp_path, capsys, problem):
    extra, expected = BAD_INPUTS[problem]
    argv = ["--policy", "hold-speed", "--net", STATIC_NET, "--workers", "1", "--out", str(tmp_path / "out")]
    extra = extra(tmp_path)
    for flag in ("--policy", "--net", "--out"):
        if flag in extra:  # the case's own value replaces the default one
            i = argv.index(flag)
            del argv[i : i + 2]
    code = main(argv + extra)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("abts-eval: error: "), err
    assert expected in err
    assert not (tmp_path / "out" / "episodes.csv").exists()


def test_pretrained_without_a_shipped_policy_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("abts.data.POLICIES_DIR", tmp_path / "policies")  # an install whose policies/ holds none
    code = main(["--policy", "pretrained", "--net", str(net_path("stop_sign")), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "no shipped policy for stop_sign" in err and "policies/stop_sign.pt" in err


def test_pretrained_is_the_default_policy(tmp_path):
    code = main(
        [
            "--net",
            str(net_path("stop_sign")),
            "--cases",
            _cases_file(tmp_path, "ego_speed,obstacle_distance\n20,60\n"),
            "--workers",
            "1",
            "--plots",
            "0",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 0
    assert list(json.loads((tmp_path / "out" / "summary.json").read_text())["policies"]) == ["pretrained"]


def test_console_script_error_has_no_traceback(tmp_path):
    cases = _cases_file(tmp_path, "ego_speed,foe_speed\n20,20\n")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "abts.evaluate.cli",
            "--policy",
            "idm",
            "--net",
            CROSS_NET,
            "--cases",
            cases,
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"abts-eval: error: {cases}: missing column 'ego_distance'"]


def test_fcd_cases_records_only_the_first_cases(tmp_path):
    common = [
        "--policy",
        "ttc-aeb",
        "--policy",
        "idm",
        "--net",
        STATIC_NET,
        "--episodes",
        "5",
        "--seed",
        "2",
        "--workers",
        "2",
        "--plots",
        "0",
    ]
    run_ok([*common, "--fcd-cases", "2", "--out", str(tmp_path / "some")])
    run_ok([*common, "--out", str(tmp_path / "none")])
    written = sorted(p.name for p in (tmp_path / "some" / "fcd").iterdir())
    assert written == [f"s2_{i}__{label}.fcd.xml" for i in range(2) for label in ("idm", "ttc-aeb")]
    assert (tmp_path / "some" / "episodes.csv").read_text() == (tmp_path / "none" / "episodes.csv").read_text()
    assert json.loads((tmp_path / "some" / "summary.json").read_text())["fcd"] is True  # --fcd-cases implies --fcd


@pytest.mark.parametrize(
    "extra, expected",
    [
        ([], "--gui: sumo-gui needs a display and DISPLAY is not set"),
        (["--episodes", "11"], "--gui shows at most 10 cases, got 11"),
        (["--cases", "eleven"], "--gui shows at most 10 cases, got 11"),
    ],
)
def test_gui_limits_are_one_line_errors(tmp_path, capsys, monkeypatch, extra, expected):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)  # the case count is checked first
    if "eleven" in extra:
        extra = ["--cases", _cases_file(tmp_path, "ego_speed,obstacle_distance\n" + "20,60\n" * 11)]
    code = main(["--policy", "hold-speed", "--net", STATIC_NET, "--gui", *extra, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and expected in err, err
    assert not (tmp_path / "out" / "episodes.csv").exists()


def test_policy_files_of_one_name_are_labelled_by_their_run(tmp_path):
    import shutil

    from abts.evaluate.cli import InputError, resolve_policies
    from abts.world.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "intersection.toml")
    for run in ("run_a", "run_b"):
        (tmp_path / run / "evals").mkdir(parents=True)
        shutil.copy(ROOT / "policies" / "intersection.pt", tmp_path / run / "best.pt")
        shutil.copy(ROOT / "policies" / "intersection.pt", tmp_path / run / "evals" / "ep01600.pt")
    names = [
        str(tmp_path / "run_a" / "best.pt"),
        str(tmp_path / "run_b" / "best.pt"),
        str(tmp_path / "run_a" / "evals" / "ep01600.pt"),
        str(tmp_path / "run_b" / "evals" / "ep01600.pt"),
        "ttc-aeb",
    ]
    assert [label for label, _ in resolve_policies(names, scenario)] == [
        "run_a_best",
        "run_b_best",
        "run_a_ep01600",
        "run_b_ep01600",
        "ttc-aeb",
    ]
    with pytest.raises(InputError, match="given twice"):
        resolve_policies([names[0], names[0]], scenario)


def test_impact_speed_is_the_collision_steps_speed(tmp_path):
    out = tmp_path / "eval"
    run_ok(
        [
            "--net",
            str(net_path("static_obstacle")),
            "--policy",
            "full-throttle",
            "--policy",
            "full-brake",
            "--episodes",
            "6",
            "--workers",
            "1",
            "--plots",
            "0",
            "--out",
            str(out),
        ]
    )
    rows = read_csv(out / "episodes.csv")
    for row in rows:
        if row["outcome"] == "collision":
            assert float(row["impact_speed_mps"]) == pytest.approx(float(row["final_speed_mps"]))
        else:
            assert row["impact_speed_mps"] == ""
    crashes = [float(r["impact_speed_mps"]) for r in rows if r["policy"] == "full-throttle"]
    assert len(crashes) == 6  # full throttle into a stopped car: every case
    summary = json.loads((out / "summary.json").read_text())["policies"]
    assert summary["full-throttle"]["impact_speed_mean_mps"] == pytest.approx(sum(crashes) / 6)
    assert summary["full-brake"]["impact_speed_mean_mps"] is None or summary["full-brake"]["collision_rate"] > 0
