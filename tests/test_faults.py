"""The fault campaign: what abts promises when SUMO raises inside a case or the disk fills mid-write.

The other faults of the campaign are tested beside the code they exercise: a worker killed mid-evaluation
(``test_eval_cli.py::test_dead_worker_is_replaced_and_its_case_rerun``), SIGINT and SIGTERM during training
(``test_train.py::test_a_stop_signal_saves_and_the_resumed_run_equals_one_never_stopped``), SIGKILL during training
(``test_train.py``'s kill tests); the soak (20 000 cases, resident memory over time) is ``tools/soak.py``.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import re
from pathlib import Path

import pytest
from conftest import net_path

from abts import atomic, safe_pt
from abts.evaluate.cli import main as evaluate
from abts.training.train import main as train

NET = str(net_path("intersection"))

RAISE_ON_CASE = '''"""Start-up hook of this test's worker processes: case {case!r} makes SUMO raise inside {method}."""
import libsumo

from abts.evaluate import runner

_original = runner.Worker.{method}


def {method}(self, case, *args):
    if case.case == {case!r}:
        # SUMO's own error: it knows no such vehicle (FatalTraCIError instead if the worker's first case is this one,
        # before its simulation has loaded a network)
        libsumo.vehicle.getSpeed("no-such-vehicle")
    return _original(self, case, *args)


runner.Worker.{method} = {method}
'''


def read_rows(out: Path) -> list[dict]:
    with open(out / "episodes.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def campaign(out: Path, workers: int, seed: int = 5) -> int:
    argv = ["--policy", "idm", "--policy", "ttc-aeb+shield", "--net", NET, "--episodes", "12", "--seed", str(seed)]
    return evaluate([*argv, "--workers", str(workers), "--plots", "0", "--fcd", "--out", str(out)])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["classify", "play_policies"])
def test_sumo_raising_in_one_case_is_an_error_row_and_the_rest_complete(tmp_path, monkeypatch, capsys, method):
    """Promise: the case that raised is reported as error rows (and in summary.json), every other case's rows are
    those of a run without the fault, the outputs are written, and the exit status is 1 with one line."""
    assert campaign(tmp_path / "ref", 1) == 0
    reference = read_rows(tmp_path / "ref")
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(RAISE_ON_CASE.format(case="s5_06", method=method))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")])))
    capsys.readouterr()
    assert campaign(tmp_path / "faulty", 2) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("abts-eval: error: the simulation raised on 1 of 12 cases"), err
    sumo_error = re.compile(r"TraCIException: .*no-such-vehicle|FatalTraCIError: A network was not yet constructed")
    assert "case s5_06" in err and sumo_error.search(err), err
    got = read_rows(tmp_path / "faulty")
    assert len(got) == len(reference)  # no row lost or repeated
    for want, row in zip(reference, got):
        if row["case"] == "s5_06":
            assert row["outcome"] == "error" and row["min_gap_m"] == "" and row["policy"] == want["policy"]
        else:
            assert row == want
    summary = json.loads((tmp_path / "faulty" / "summary.json").read_text())
    assert [e["case"] for e in summary["errors"]] == ["s5_06"] and sumo_error.match(summary["errors"][0]["error"])
    assert all(p["errors"] == 1 and p["episodes"] == 11 for p in summary["policies"].values())
    fcd = {p.name for p in (tmp_path / "faulty" / "fcd").iterdir()}
    assert not any(name.startswith(".") for name in fcd)  # no half recording left behind
    assert fcd == {p.name for p in (tmp_path / "ref" / "fcd").iterdir() if not p.name.startswith("s5_06")}


class _DiskFills:
    """A file on a disk that fills during the write: half the first chunk lands, then ENOSPC (no file name, as
    ``write`` gives it)."""

    def __init__(self, handle):
        self.handle = handle

    def write(self, data) -> int:
        self.handle.write(bytes(data)[: max(1, len(data) // 2)])
        self.handle.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def writelines(self, lines) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        self.handle.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.handle.close()


@pytest.fixture
def full_disk(monkeypatch):
    """``(name, after)``: abts's atomic writes of a file called ``name`` fail half-way, after ``after`` that do not."""

    def arm(name: str, after: int = 0) -> None:
        seen = [0]

        def opener(path, mode="r", *args, **kwargs):
            handle = open(path, mode, *args, **kwargs)
            if Path(path).name == f".{name}.tmp":
                seen[0] += 1
                if seen[0] > after:
                    return _DiskFills(handle)
            return handle

        monkeypatch.setattr(atomic, "open", opener, raising=False)

    return arm


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*.tmp"))


@pytest.mark.parametrize("name", ["episodes.csv", "summary.json", "compare.md"])
def test_abts_eval_on_a_full_disk_keeps_each_output_whole(tmp_path, capsys, full_disk, name):
    out = tmp_path / "out"
    assert campaign(out, 1, seed=1) == 0
    before = (out / name).read_bytes()
    full_disk(name)
    capsys.readouterr()
    assert campaign(out, 1, seed=2) == 1
    err = capsys.readouterr().err
    assert err == f"abts-eval: error: {out / name}: No space left on device\n"
    assert (out / name).read_bytes() == before and leftovers(out) == []


SMALL = ["--net", NET, "--preset", "paper", "--hidden", "16,16", "--buffer-size", "500", "--seed", "3"]
SMALL += ["--episodes", "9", "--eval-every", "3", "--eval-cases", "2", "--checkpoint-every", "3"]


@pytest.mark.parametrize(("name", "after", "kept"), [("last.pt", 2, 3), ("best.pt", 0, None)])
def test_abts_train_on_a_full_disk_keeps_its_last_checkpoint_and_resumes(tmp_path, capsys, full_disk, name, after, kept):
    """Promise: the checkpoint being written stays as it was (whole, or absent if never written), the error is one
    line, and ``--resume`` then finishes the run.  last.pt is written at the start and every 3 episodes: its third
    write (episode 6) fails and the one of episode 3 stays; best.pt's first write (episode 3) fails."""
    run = tmp_path / "run"
    full_disk(name, after)
    assert train([*SMALL, "--out", str(run)]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert err == [
        f"abts-train: error: {run / name}: cannot write (No space left on device); the run folder keeps its "
        f"last complete checkpoint: free space, then abts-train --resume {run}"
    ]
    assert leftovers(run) == []
    if kept is None:
        assert not (run / name).exists()
    else:
        assert safe_pt.load(run / name, "checkpoint")["episodes_done"] == kept  # whole: it loads
    full_disk("nothing")  # space freed
    assert train(["--resume", str(run)]) == 0
    assert safe_pt.load(run / "last.pt", "checkpoint")["episodes_done"] == 9
    assert safe_pt.load(run / "best.pt", "checkpoint")["best"]["episode"] > 0
