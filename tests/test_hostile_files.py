"""No ``.pt`` file abts reads can run code: every entry point refuses a crafted file in one line, before any work.

The crafted file's pickle calls ``os.system("touch MARKER")`` when it is unpickled; each test checks that the
marker was never made, that the error is one line naming the file, and that nothing was written.  Files abts
wrote before reads became weights-only (``tests/data/run_abts-train-2``, a 3-episode run) still load.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, net_path

from abts import policy as public_policy
from abts import safe_pt
from abts.control.policy import FORMAT, PolicyError
from abts.evaluate.cli import main as evaluate
from abts.results import cli as results_cli
from abts.training.train import main as train

OLD_RUN = ROOT / "tests" / "data" / "run_abts-train-2"
NET = str(net_path("intersection"))


class Hostile:
    """Unpickles as a call of ``os.system`` (what a shared file could carry)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def write_kind(path, kind: str, marker) -> str:
    """A file abts must refuse: a pickled call, a foreign dict, a list, or a truncated archive."""
    if kind == "pickled call":
        torch.save({"format": FORMAT, "actor_state": Hostile(marker)}, path)
    elif kind == "foreign dict":
        torch.save({"weights": torch.zeros(3)}, path)
    elif kind == "list":
        torch.save([torch.zeros(3)], path)
    elif kind == "truncated":
        path.write_bytes((OLD_RUN / "evals" / "ep00003.pt").read_bytes()[:700])
    return str(path)


@pytest.fixture
def hostile(tmp_path):
    """(path of a file whose loading would touch the marker, the marker)."""
    marker = tmp_path / "ran"
    return write_kind(tmp_path / "evil.pt", "pickled call", marker), marker


def one_error_line(capsys, prog: str) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{prog}: error: "), err
    assert "Traceback" not in err
    return err


KINDS = {
    "pickled call": "refused, it would run code on loading (it names posix.system)",
    "foreign dict": "not an abts policy (format None",
    "list": "not an abts policy file (it holds a list, not a dict)",
    "truncated": "truncated or corrupt, or not a torch archive",
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("shield", ["", "+shield"])
def test_abts_eval_refuses_the_file_in_one_line_and_writes_nothing(tmp_path, capsys, kind, shield):
    marker, out = tmp_path / "ran", tmp_path / "out"
    path = write_kind(tmp_path / "evil.pt", kind, marker)
    code = evaluate(["--policy", "idm", "--policy", path + shield, "--net", NET, "--episodes", "2", "--out", str(out)])
    err = one_error_line(capsys, "abts-eval")
    assert code == 2 and not marker.exists()
    assert path in err and KINDS[kind] in err
    assert not (out / "episodes.csv").exists() and not (out / "summary.json").exists()


@pytest.mark.parametrize("kind", KINDS)
def test_abts_policy_load_raises_one_line(tmp_path, kind):
    marker = tmp_path / "ran"
    path = write_kind(tmp_path / "evil.pt", kind, marker)
    for shield in (False, True):
        with pytest.raises(PolicyError) as raised:
            public_policy.load(path, shield=shield)
        assert "\n" not in str(raised.value) and path in str(raised.value) and KINDS[kind] in str(raised.value)
    assert not marker.exists()


def test_abts_train_resume_refuses_a_hostile_checkpoint(tmp_path, capsys, hostile):
    path, marker = hostile
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(path, run / "last.pt")
    before = sorted(p.name for p in run.iterdir())
    assert train(["--resume", str(run)]) == 2
    err = one_error_line(capsys, "abts-train")
    assert str(run / "last.pt") in err and "it would run code on loading" in err
    assert not marker.exists() and sorted(p.name for p in run.iterdir()) == before


def test_abts_train_init_from_refuses_a_hostile_checkpoint(tmp_path, capsys, hostile):
    path, marker = hostile
    out = tmp_path / "fine"
    small = ["--net", NET, "--preset", "paper", "--hidden", "16,16", "--buffer-size", "500", "--episodes", "2"]
    assert train([*small, "--init-from", path, "--out", str(out)]) == 2
    err = one_error_line(capsys, "abts-train")
    assert f"--init-from {path}: refused" in err
    assert not marker.exists() and not out.exists()


def hostile_run(work, marker, name: str, last: dict | None = None) -> None:
    """``work/runs/intersection__td3__s1``: a run folder whose ``name`` is the hostile file (``last``: a harmless
    last.pt holding this dict)."""
    run = work / "runs" / "intersection__td3__s1"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"episodes": 5, "preset": "td3", "best_by": "success"}))
    if last is not None:
        torch.save(last, run / "last.pt")
    write_kind(run / name, "pickled call", marker)


@pytest.mark.parametrize(("stage", "name", "last"), [("train", "last.pt", None), ("ship", "best.pt", {"episodes_done": 5})])
def test_the_results_pipeline_refuses_a_hostile_run_file(tmp_path, capsys, stage, name, last):
    marker, work = tmp_path / "ran", tmp_path / "work"
    hostile_run(work, marker, name, last)
    argv = ["--work-dir", str(work), "--stage", stage, "--scenarios", "intersection", "--presets", "td3", "--seeds", "1"]
    argv += ["--policies-dir", str(tmp_path / "policies"), "--docs", str(tmp_path / "docs")]
    code = results_cli.main(results_cli.get_options(argv))
    err = one_error_line(capsys, results_cli.PROG)
    assert code == 2 and not marker.exists()
    assert f"intersection__td3__s1/{name}: refused, it would run code on loading" in err
    assert not (tmp_path / "policies").exists()


def test_the_console_script_refuses_without_a_traceback(tmp_path, hostile):
    path, marker = hostile
    done = subprocess.run(
        [sys.executable, "-m", "abts.evaluate.cli", "--policy", path, "--net", NET, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 2 and not marker.exists()
    assert done.stderr.count("\n") == 1 and "refused, it would run code on loading" in done.stderr, done.stderr


def test_safe_load_refuses_an_object_array_of_calls(tmp_path):
    """A NumPy object array unpickles its elements through the same restricted unpickler."""
    import numpy as np

    marker = tmp_path / "ran"
    array = np.empty(1, dtype=object)
    array[0] = Hostile(marker)
    torch.save({"replay": array}, tmp_path / "array.pt")
    with pytest.raises(safe_pt.UnsafeFileError, match="refused"):
        safe_pt.load(tmp_path / "array.pt", "checkpoint")
    assert not marker.exists()


# -- files abts wrote before: they still load ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["intersection", "static_obstacle", "stop_sign", "pedestrian", "lead_vehicle", "unified"])
def test_every_shipped_policy_loads(name):
    """The shipped files span the earlier policy formats (the paper's 4 features per step, the richer layouts)."""
    loaded = public_policy.load(ROOT / "policies" / f"{name}.pt")
    assert loaded.scenario["name"]


def test_an_earlier_run_folder_still_loads(tmp_path):
    """A run of ``abts-train-2`` written before the change: its checkpoints (replay buffer, noise and optimiser
    state included), its best.pt and its evaluation snapshot."""
    for name in ("last.pt", "best.pt"):
        state = safe_pt.load(OLD_RUN / name, "checkpoint")
        assert state["format"] == "abts-train-2" and state["episodes_done"] == 3
        assert {"actor", "critic", "actor_optimizer"} <= set(state["agent"]) and {"replay", "noise", "rng"} <= set(state)
    snapshot = OLD_RUN / "evals" / "ep00003.pt"
    out = tmp_path / "out"
    argv = ["--policy", str(snapshot), "--policy", f"{snapshot}+shield", "--net", NET, "--episodes", "2", "--workers", "1"]
    assert evaluate([*argv, "--plots", "0", "--out", str(out)]) == 0
    assert set(json.loads((out / "summary.json").read_text())["policies"]) == {"ep00003", "ep00003+shield"}


def test_an_earlier_checkpoint_initialises_a_run(tmp_path):
    small = ["--net", NET, "--preset", "paper", "--hidden", "16,16", "--buffer-size", "500", "--episodes", "2"]
    small += ["--eval-every", "2", "--eval-cases", "2", "--seed", "1"]
    assert train([*small, "--init-from", str(OLD_RUN / "last.pt"), "--out", str(tmp_path / "fine")]) == 0
    assert json.loads((tmp_path / "fine" / "config.json").read_text())["init_from"]


def test_an_earlier_run_resumes(tmp_path):
    run = tmp_path / "old"
    shutil.copytree(OLD_RUN, run)
    assert train(["--resume", str(run), "--episodes", "5"]) == 0
    assert safe_pt.load(run / "last.pt", "checkpoint")["episodes_done"] == 5
    assert len((run / "metrics.csv").read_text().splitlines()) == 1 + 5
