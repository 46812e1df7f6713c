"""The training grid as Ray tasks (``tools/results.py --ray [ADDRESS]``): one task per unfinished run.

Each task decides on the worker, from the run folder itself, what is left to do, exactly as a local
grid does (:func:`abts.results.runs.train_command`): a finished run is skipped, a killed one resumes
from its last checkpoint.  So a task that Ray retries after its worker died (``max_retries``) resumes
where the checkpoint left off, and one whose worker died after the run finished does nothing: no run
is lost or trained twice, and every run's rows are those of a local run (resume is exact).

Two guards keep that true while a task runs:

* the trainer is a child of the worker that dies with it (``PR_SET_PDEATHSIG``), so no orphaned
  trainer keeps writing the folder a retry resumes;
* the task holds an exclusive lock on ``<run folder>.lock`` while it trains, so a second task on the
  same run (a retry racing a worker that is not yet dead, a second grid on the same work folder)
  waits for the first and then finds the run finished.

On a cluster every node needs the project at the same path with its environment (``make install``)
and the work folder on a shared file system; Ray places one task per CPU.
"""

from __future__ import annotations

import ctypes
import fcntl
import signal
import subprocess
import sys
import time

from abts.results.folders import ROOT
from abts.results.runs import RunError, grid, train_command

MAX_RETRIES = 3  # a worker death is retried this often; a trainer that fails (non-zero exit) is not


# Looked up here, not in the forked child, where a multi-threaded worker must not load libraries.
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None
_PR_SET_PDEATHSIG, _SIGKILL = 1, int(signal.SIGKILL)


def _die_with_parent() -> None:  # in the child, before exec: Linux kills it when the worker dies
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, _SIGKILL)


def train_run(options, scenario: str, preset: str, seed: int) -> str:
    """Bring one run of the grid to its end on this node: 'skipped' (it was finished) or 'trained'."""
    out = options.folders.run(scenario, preset, seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.with_suffix(".lock").open("a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the worker ends, however it ends
        command = train_command(options, options.folders, scenario, preset, seed)
        if command is None:
            return "skipped"
        with out.with_suffix(".log").open("a") as log:
            process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, preexec_fn=_die_with_parent)
        if process.wait() != 0:
            raise RunError(f"training {out.name} failed (exit {process.returncode}); see {out.with_suffix('.log')}")
        return "trained"


def train(options) -> None:
    """Stage 1 on Ray: every run of the grid as a task (``options.ray``: the cluster's address, '' for a local Ray)."""
    import ray

    address = options.ray or None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address, log_to_driver=False, include_dashboard=False, **({} if address else {"num_cpus": options.jobs})
        )
    try:
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(train_run)
        refs = {task.remote(options, *run): run for run in grid(options)}
        try:
            _collect(options, refs)
        except BaseException:  # a failed run or Ctrl-C: the other tasks stop too (their runs resume later)
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


def _collect(options, refs: dict) -> None:
    """Wait for the tasks, naming each run as it ends; a failed or lost run raises :class:`RunError`."""
    import ray

    start, waiting = time.time(), list(refs)
    while waiting:
        ready, waiting = ray.wait(waiting, num_returns=1)
        name = options.folders.run(*refs[ready[0]]).name
        try:
            outcome = ray.get(ready[0])
        except ray.exceptions.RayTaskError as err:  # the trainer failed: the run's own error
            raise RunError(str(err.cause) if isinstance(err.cause, RunError) else f"{name}: {err}") from None
        except ray.exceptions.RayError as err:  # its worker died MAX_RETRIES + 1 times
            raise RunError(
                f"{name}: lost after {MAX_RETRIES} retries ({type(err).__name__}); run the grid again to resume it"
            ) from None
        print(f"train: {name} {outcome} ({time.time() - start:.0f} s)", flush=True)
