"""The training grid: which runs there are, how far each got, and ``abts-train`` for the rest.

A run is one scenario × preset × seed in ``<work>/runs/<scenario>__<preset>__s<seed>``.
A finished run is skipped, a killed one resumed from its last checkpoint, a new one
started with its preset named on the command line (the trainer's default preset may
change; a grid must not change with it).
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from abts.results.folders import ROOT, Folders, bin_path, net


class RunError(RuntimeError):
    """A run folder that contradicts the grid, or a training run that failed; the message is one line."""


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def checkpoint_entry(path: Path, *keys: str):
    """``checkpoint[keys[0]][keys[1]]…`` of a run's checkpoint, read without running code; a file that is refused
    or lacks the entry is a one-line :class:`RunError`."""
    from abts.safe_pt import UnsafeFileError, load

    try:
        value = load(path, "checkpoint")
    except UnsafeFileError as err:
        raise RunError(str(err)) from None
    except FileNotFoundError:
        raise RunError(f"{path}: no such checkpoint") from None
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            raise RunError(f"{path}: not an abts-train checkpoint (it has no {'/'.join(keys)})")
        value = value[key]
    return value


def run_state(path: Path) -> str:
    """'done', 'partial' (resume it) or 'new'.

    Done means the final checkpoint holds every episode: metrics rows are written before the
    final evaluation and checkpoints, so a kill in between must still resume.
    """
    if not (path / "last.pt").exists() or not (path / "config.json").exists():
        return "new"
    wanted = json.loads((path / "config.json").read_text())["episodes"]
    done = checkpoint_entry(path / "last.pt", "episodes_done")
    return "done" if done >= wanted else "partial"


def grid(options):
    """(scenario, preset, seed) of every run the options ask for, in the order they are trained and reported."""
    for scenario in options.scenarios:
        for preset in options.presets:
            for seed in options.seeds:
                yield scenario, preset, seed


def check_preset(run: Path, preset: str) -> None:
    """Refuse a run folder whose run is of another preset than its name says (it would be reported as this one)."""
    recorded = json.loads((run / "config.json").read_text()).get("preset", preset)
    if recorded != preset:
        raise RunError(f"{run}: holds a run of preset {recorded}, not {preset}; move it away or remove it")


def train_command(options, folders: Folders, scenario: str, preset: str, seed: int) -> list[str] | None:
    """The abts-train command that brings one run to its end, or None if it is finished."""
    out = folders.run(scenario, preset, seed)
    state = run_state(out)
    if state != "new":
        check_preset(out, preset)
    if state == "done":
        return None
    if state == "partial":
        return [bin_path("abts-train"), "--resume", str(out)]
    command = [bin_path("abts-train"), "--net", str(net(scenario)), "--preset", preset, "--seed", str(seed), "--out", str(out)]
    return command + (["--episodes", str(options.episodes)] if options.episodes else [])


def train(options) -> None:
    """Stage 1: train every unfinished run of the grid, ``--jobs`` at a time."""
    folders = options.folders
    pending = [
        (folders.run(*run), command) for run in grid(options) if (command := train_command(options, folders, *run)) is not None
    ]
    folders.runs.mkdir(parents=True, exist_ok=True)
    run_all(pending, options.jobs)


def run_all(pending: list[tuple[Path, list[str]]], jobs: int) -> None:
    """Run the commands ``jobs`` at a time, each logging to ``<run folder>.log``; stop them all if one fails."""
    running: list[tuple[Path, subprocess.Popen, float]] = []
    # A plain SIGTERM would end this process without the clean-up below and leave the runs training.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        while pending or running:
            while pending and len(running) < jobs:
                out, command = pending.pop(0)
                with out.with_suffix(".log").open("a") as log:  # the child keeps its own copy of the handle
                    process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
                print(f"train: {' '.join(command[1:])}", flush=True)
                running.append((out, process, time.time()))
            time.sleep(2)
            for item in list(running):
                out, process, start = item
                if process.poll() is None:
                    continue
                running.remove(item)
                if process.returncode != 0:
                    raise RunError(f"training {out.name} failed (exit {process.returncode}); see {out.with_suffix('.log')}")
                print(f"train: {out.name} done in {time.time() - start:.0f} s", flush=True)
    finally:  # on failure or Ctrl-C the other runs stop too (they resume from their checkpoints)
        for _, process, _ in running:
            process.terminate()


def finished_runs(options, scenario: str, presets=None, quiet: bool = False):
    """(preset, seed, run folder) of every finished run; the others are named and left out."""
    for preset in presets or options.presets:
        for seed in options.seeds:
            run = options.folders.run(scenario, preset, seed)
            if run_state(run) != "done":
                if not quiet:
                    print(f"{run.name} is not a finished run; left out")
                continue
            yield preset, seed, run


def best_eval(run: Path) -> tuple[float, float]:
    """(success rate, mean return) of a run's best training-time evaluation."""
    rows = read_csv(run / "eval.csv")
    return max(((float(r["success_rate"]), float(r["mean_return"])) for r in rows), default=(-1.0, -float("inf")))


@dataclass(frozen=True)
class Learning:
    """What a finished run's logs say about its training: the report's learning table and curves."""

    preset: str
    seed: int
    returns: np.ndarray
    wall_clock_s: float
    best_eval: tuple[float, float]

    @property
    def last_100_mean(self) -> float:
        return float(self.returns[-100:].mean())


def learning(preset: str, seed: int, run: Path) -> Learning:
    rows = read_csv(run / "metrics.csv")
    return Learning(
        preset, seed, np.array([float(r["return"]) for r in rows]), float(rows[-1]["wall_clock_s"]), best_eval(run)
    )
