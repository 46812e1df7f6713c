"""tools/results.py --ray on a local Ray: a tiny grid trains as a local one does, survives a dead worker, skips
what is finished (real abts-train runs; skipped without the abts[ray] extra)."""

from __future__ import annotations

import csv
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from abts import safe_pt
from abts.results import cli, cluster, runs

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow

EPISODES = "30"
WALL_CLOCK = ("wall_clock_s", "env_steps_per_s")  # the only columns a resumed run may differ in


def options(work, *more):
    return cli.get_options(
        [
            "--stage",
            "train",
            "--scenarios",
            "intersection",
            "--presets",
            "paper",
            "--seeds",
            "1",
            "2",
            "--episodes",
            EPISODES,
            "--work-dir",
            str(work),
            *more,
        ]
    )


def rows(run):
    with (run / "metrics.csv").open(newline="") as handle:
        return [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in csv.DictReader(handle)]


def episodes_done(run) -> int:
    try:
        return safe_pt.load(run / "last.pt")["episodes_done"]
    except FileNotFoundError:  # not written yet
        return 0


def kill_worker_of(run, after_episodes: int, killed: list) -> None:
    """Once ``run`` has checkpointed ``after_episodes``, SIGKILL the Ray worker whose trainer child trains it."""
    deadline = time.time() + 120
    while time.time() < deadline and episodes_done(run) < after_episodes:
        time.sleep(0.2)
    for trainer in trainers_of(run):
        worker = int(Path(f"/proc/{trainer}/stat").read_text().rsplit(")", 1)[1].split()[1])  # its parent
        os.kill(worker, signal.SIGKILL)
        killed.append(worker)


def trainers_of(run) -> list[int]:
    """Process ids whose command line trains into ``run`` (read from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            words = (entry / "cmdline").read_bytes().split(b"\0") if entry.name.isdigit() else []
        except OSError:  # ended meanwhile
            continue
        if b"--out" in words and str(run).encode() in words:
            found.append(int(entry.name))
    return found


def test_a_grid_on_ray_is_a_local_grid_and_survives_a_dead_worker(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    local, distributed = options(tmp_path / "local"), options(tmp_path / "ray", "--ray")
    assert distributed.ray == "" and local.ray is None
    runs.train(local)

    victim = distributed.folders.run("intersection", "paper", 2)
    killed: list = []
    killer = threading.Thread(target=kill_worker_of, args=(victim, 10, killed))
    killer.start()
    cluster.train(distributed)
    killer.join()
    assert killed, "the trainer of seed 2 was never seen running"
    for seed in (1, 2):
        here, there = (o.folders.run("intersection", "paper", seed) for o in (local, distributed))
        assert episodes_done(there) == int(EPISODES)
        assert [int(r["episode"]) for r in rows(there)] == list(range(1, int(EPISODES) + 1))  # none lost or twice
        assert rows(there) == rows(here)  # the resumed run is the run that was never stopped
    assert "resuming" in victim.with_suffix(".log").read_text()  # the retry resumed, not restarted

    before = {
        seed: distributed.folders.run("intersection", "paper", seed).joinpath("last.pt").stat().st_mtime_ns for seed in (1, 2)
    }
    cluster.train(distributed)  # everything finished: every task skips
    for seed, mtime in before.items():
        assert distributed.folders.run("intersection", "paper", seed).joinpath("last.pt").stat().st_mtime_ns == mtime
    assert not ray.is_initialized()


def test_ray_without_ray_installed_is_one_line(tmp_path, monkeypatch, capsys):
    import importlib.util

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real_find_spec(name, *a))
    with pytest.raises(SystemExit) as exit_info:
        options(tmp_path, "--ray")
    assert exit_info.value.code == 2
    assert "--ray needs Ray" in capsys.readouterr().err
