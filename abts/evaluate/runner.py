"""Playing episodes: one (case, policy) on an :class:`abts.envs.env.AbtsEnv`, batches of cases, worker processes, Ray.

libsumo holds one simulation per process and is not thread-safe, so parallel work
runs in separate processes (``spawn``), each building its own environment once and
keeping it for every batch it is given.  Work is handed out in batches of cases
to amortise process start and environment set-up.  A worker that dies breaks the
pool: the pool is rebuilt and every batch without a result is run again, so no
case is lost or counted twice.  Results are keyed by case index, so they do not
depend on the number of workers.

With ``--ray`` each batch is a Ray task (retried up to three times if its worker
dies).  On a cluster every node needs abts installed and the network, scenario
and policy files, and the output folder (for FCD), at the same absolute paths.

With ``--gui`` (:func:`run_in_window`) the window shows only the requested policies: they play
in sumo-gui in a process of its own, while this process plays the oracle's and the drivability
plans' episodes headless.  The window's process ends with ``os._exit`` once it has sent its
results: under sumo-gui ``libsumo.close`` can wait for ever (:mod:`abts.world.stepper`).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import re
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from abts.control import baselines, wrappers
from abts.control.geometry import box_view
from abts.envs.observation import RICHEST
from abts.evaluate.metrics import ERROR, Row, Trace, episode_metrics, episode_row
from abts.world.case import Case
from abts.world.generate import REAL_TIME_DELAY_MS

MAX_POOL_RESTARTS = 5
BATCH_MAX_CASES = 64
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_name(text: str, fallback: str = "case") -> str:
    """``text`` with runs of characters unsafe in file names replaced by ``_`` (for FCD files and labels)."""
    return _UNSAFE.sub("_", text).strip("_") or fallback


class EvalError(RuntimeError):
    """Evaluation could not finish (e.g. workers keep dying); the message says why."""


@dataclass(frozen=True)
class EvalSpec:
    """Everything a worker needs, as plain picklable values."""

    net: str
    scenario: str | None
    policies: tuple[tuple[str, str], ...]
    """(label, source): source is a built-in name or a policy file path."""
    fcd_dir: str | None = None
    trace_cases: frozenset = frozenset()
    """Cases whose full step traces come back (for plots); the others return metrics only."""
    sumo_seed: int = 0
    gui: bool = False
    """Play the requested policies live in sumo-gui (:func:`run_in_window`; no FCD)."""
    gui_delay_ms: float = REAL_TIME_DELAY_MS
    """sumo-gui's --delay: wall-clock ms per simulated second (1000: real time)."""
    junctions: tuple[str, ...] = ()
    """On a network abts did not make: only these junctions' sites (empty: all)."""
    zone: str | None = None
    """The intersection's collision judged on ``box`` or ``conflict`` (None: the scenario file's)."""
    sensor: str | None = None
    """The sensor and brake preset every case plays with (:mod:`abts.world.sensor`; None: the scenario file's)."""
    collision_at: str | None = None
    """Where a collision is judged, ``safety_distance`` or ``contact`` (None: the scenario file's)."""


def make_policy(source: str, scenario):
    base, wrapper = wrappers.split_filter(source)
    if wrapper is not None:
        return wrappers.behind_filter(make_policy(base, scenario), wrapper, scenario)
    if source in baselines.BUILTINS:
        return baselines.make_builtin(source, scenario)
    import torch  # only when a learned policy is evaluated

    from abts.control.policy import load

    # One observation at a time: torch's intra-op threads only spin against the other workers
    # (docs/experiments.md).
    torch.set_num_threads(1)
    return wrappers.learned(load(source, scenario), scenario)


def play(env, case: Case, policy, fcd_path: str | None = None, trace=None) -> tuple[str, Trace]:
    """Run one episode to its end; returns the outcome and the trace (reset state included).

    ``trace``: any object with ``record(info, reward, view)`` (default: a new :class:`Trace`).
    """
    obs, info = env.reset(options={"case": case, "fcd": fcd_path})
    policy.reset(case, info)
    view = box_view(info)
    trace = Trace() if trace is None else trace
    trace.record(info, 0.0, view)
    action = np.zeros(1)
    while True:
        action[0] = policy.act(obs, info, view)
        obs, reward, terminated, truncated, info = env.step(action)
        view = box_view(info)
        trace.record(info, reward, view)
        if terminated or truncated:
            return info["outcome"], trace


def fcd_name(case: str, label: str) -> str:
    """``<case>__<policy>.fcd.xml``, with characters unsafe in file names replaced by ``_``."""
    return f"{safe_name(case)}__{label}.fcd.xml"


class _LastInfo:
    """A trace that keeps only the last step's ``info`` (the oracle's and the drivability plans' episodes)."""

    info: dict | None = None

    def record(self, info: dict, reward: float, view) -> None:
        self.info = info


def case_rows(spec: EvalSpec, case: Case, classes: tuple[bool, bool], metrics: dict) -> list[dict]:
    """episodes.csv's rows of one case: one per requested policy, in order; ``classes``: (avoidable, drivable)."""
    return [episode_row(case, label, *classes, metrics[label]) for label, _ in spec.policies]


def error_rows(spec: EvalSpec, case: Case, err: Exception) -> list[dict]:
    """episodes.csv's rows of a case that raised: outcome :data:`abts.evaluate.metrics.ERROR`, no metrics, and the
    one-line message under ``error`` (summary.json's ``errors``)."""
    first = (str(err).strip().splitlines() or [""])[0]
    message = f"{type(err).__name__}: {first[:200]}".rstrip(": ")
    return [
        {**case.values(), "case": case.case, "policy": label, "outcome": ERROR, "avoidable": None, "drivable": None}
        | {"error": message}
        for label, _ in spec.policies
    ]


class Worker:
    """One process's environment and policies; plays whole cases (requested policies, the oracle, and the
    plans that show a case drivable)."""

    def __init__(self, spec: EvalSpec):
        self.spec = spec
        self.env = self._new_env()
        self.scenario = self.env.scenario
        self.policies = {label: make_policy(source, self.scenario) for label, source in spec.policies}
        self.oracle = {name: baselines.make_builtin(name, self.scenario) for name in baselines.ORACLE}
        self.plans = self._plans()
        self._replays: dict[tuple[str, str], tuple[str, Trace]] = {}  # (case, label): a requested rule's episode
        self._pending: tuple[Path, Path] | None = None  # FCD written to tmp, complete after the next reload

    def _new_env(self):
        from abts.envs.env import AbtsEnv

        spec = self.spec
        return AbtsEnv(
            net=spec.net,
            scenario=spec.scenario,
            sumo_seed=spec.sumo_seed,
            gui=spec.gui,
            gui_delay_ms=spec.gui_delay_ms,
            junctions=list(spec.junctions) or None,
            zone=spec.zone,
            sensor=spec.sensor,
            collision_at=spec.collision_at,
            observation=RICHEST,  # each learned policy takes its own layout's features of it
        )

    def _restart_after(self, case: Case, err: Exception) -> list[dict]:
        """The error rows of a case that raised (:func:`error_rows`), after a new simulation replaces the one it
        left in an unknown state.  Closing the old one completes the previous case's FCD; this case's is dropped."""
        try:
            self.env.close()
        except Exception:  # the simulation that raised may not close cleanly either; the new one replaces it
            pass
        self._finish_fcd()
        for label, _ in self.spec.policies if self.spec.fcd_dir else ():
            Path(self.spec.fcd_dir, f".{fcd_name(case.case, label)}.{os.getpid()}.tmp").unlink(missing_ok=True)
        self.env = self._new_env()
        return error_rows(self.spec, case, err)

    def _finish_fcd(self) -> None:
        if self._pending is not None:
            tmp, final = self._pending
            os.replace(tmp, final)
            self._pending = None

    def _oracle_outcome(self, case: Case, name: str) -> str:
        """The constant escape ``name``'s outcome.  An episode that ends at high speed ends before a collision that
        may follow: the forward model (:mod:`abts.control.shield`) plays the escape on, and a collision then counts."""
        from abts.control.shield import escape_collides

        last = _LastInfo()
        outcome = play(self.env, case, self.oracle[name], trace=last)[0]
        if outcome == "high_speed" and escape_collides(self.scenario, last.info, name):
            return "collision"
        return outcome

    def _plans(self) -> list[tuple[str | None, object]]:
        """:func:`abts.control.baselines.drivable_plans` as (label, plan): a plan that is also a requested rule
        (``ttc-aeb``, ``idm`` without a filter) is that policy, labelled and first, so its episode is played once."""
        requested = {source: label for label, source in self.spec.policies if source in baselines.PLAN_RULES}
        plans = baselines.drivable_plans(self.scenario)
        names = [*baselines.PLAN_RULES, *[None] * (len(plans) - len(baselines.PLAN_RULES))]
        labelled = [
            (requested[name], self.policies[requested[name]]) if name in requested else (None, plan)
            for name, plan in zip(names, plans)
        ]
        return sorted(labelled, key=lambda entry: entry[0] is None)  # the requested rules first (stable)

    def _play_plan(self, case: Case, index: int) -> str:
        """Plan ``index``'s outcome on the case; a requested rule's whole episode is kept for :meth:`play_policies`."""
        label, plan = self.plans[index]
        if label is None:
            return play(self.env, case, plan, trace=_LastInfo())[0]
        self._replays[case.case, label] = played = play(self.env, case, plan)
        return played[0]

    def classify(self, case: Case) -> tuple[bool, bool]:
        """(avoidable, drivable), from episodes that are not recorded.

        *Avoidable*: one of the oracle's constant escapes avoids the collision.  *Drivable*: some plan drives
        the case safely (outcome ``safe``: no collision, early stop or high speed); one of the oracle's, else
        one of :func:`abts.control.baselines.drivable_plans`.

        Each episode is a function of its case alone, so the search plays as few as answer the question: the
        escapes until one avoids the collision (the case is then avoidable), then the requested rules (played
        anyway, and kept for :meth:`play_policies`), the escapes left, and the other plans, the one that last
        succeeded first, each until one is safe.  The answer is the exhaustive search's.
        """
        escapes, avoidable = list(baselines.ORACLE), False
        while escapes and not avoidable:
            outcome = self._oracle_outcome(case, escapes.pop(0))
            if outcome == "safe":
                return True, True
            avoidable = outcome != "collision"
        if not avoidable:
            return False, False
        free = sum(label is not None for label, _ in self.plans)  # the requested rules, first in self.plans
        if any(self._play_plan(case, k) == "safe" for k in range(free)):
            return True, True
        if any(self._oracle_outcome(case, name) == "safe" for name in escapes):
            return True, True
        for k in range(free, len(self.plans)):
            if self._play_plan(case, k) == "safe":
                self.plans.insert(free, self.plans.pop(k))
                return True, True
        return True, False

    def run_case(self, index: int, case: Case, classes: tuple[bool, bool]):
        """The requested policies on one case; ``classes``: its (avoidable, drivable)."""
        metrics, traces = self.play_policies(case)
        return index, case_rows(self.spec, case, classes, metrics), traces

    def play_policies(self, case: Case) -> tuple[dict, dict | None]:
        """The requested policies on one case: {label: metrics}, and {label: trace columns} for a traced case."""
        metrics, traces = {}, {}
        for label, _source in self.spec.policies:
            fcd = None
            if self.spec.fcd_dir:
                final = Path(self.spec.fcd_dir) / fcd_name(case.case, label)
                fcd = final.with_name(f".{final.name}.{os.getpid()}.tmp")
            policy = self.policies[label]
            replay = None if fcd is not None else self._replays.pop((case.case, label), None)
            if replay is not None:  # the drivability search played this rule on this case already
                outcome, trace = replay
            else:
                outcome, trace = play(self.env, case, policy, None if fcd is None else str(fcd))
                self._finish_fcd()  # this reset completed the previous recording
            if fcd is not None:
                self._pending = (fcd, final)
            metrics[label] = episode_metrics(self.scenario, trace, outcome) | {
                "shield_rate": getattr(policy, "shield_rate", None)
            }
            if case.case in self.spec.trace_cases:
                traces[label] = trace.columns()
        return metrics, traces or None

    def run_batch(self, items):
        """[(index, rows, traces)] of ``items`` [(index, case)].  A case whose simulation raises gets error rows
        (outcome ``error``) and a new simulation; the batch's other cases complete."""
        # The oracle's episodes of the whole batch come first, so the recorded episodes follow one
        # another: each recording's reload then also closes the previous file (one reload per episode).
        classes, failed = {}, {}
        for index, case in items:
            try:
                classes[index] = self.classify(case)
            except Exception as err:  # SUMO or a policy raised in this case: report it, play the others
                failed[index] = self._restart_after(case, err)
        results = []
        try:
            for index, case in items:
                if index not in failed:
                    try:
                        results.append(self.run_case(index, case, classes[index]))
                        continue
                    except Exception as err:
                        failed[index] = self._restart_after(case, err)
                results.append((index, failed[index], None))
            return results
        finally:
            self._replays.clear()  # a case that raised leaves its rules' episodes behind
            if self._pending is not None:
                self.env.flush_fcd()
                self._finish_fcd()

    def close(self) -> None:
        self.env.close()


_WORKER: Worker | None = None


def run_batch(spec: EvalSpec, items):
    """Entry point of a worker task: play ``items`` [(index, case)], reusing this process's environment."""
    global _WORKER
    if _WORKER is None or _WORKER.spec != spec:
        if _WORKER is not None:
            _WORKER.close()
        _WORKER = Worker(spec)
    return _WORKER.run_batch(items)


def close_local_worker() -> None:
    global _WORKER
    if _WORKER is not None:
        _WORKER.close()
        _WORKER = None


def compact(batch: list) -> list:
    """A batch's results with its rows held as :class:`abts.evaluate.metrics.Row` (a long campaign holds every row
    until it writes episodes.csv)."""
    return [(index, [Row(row) for row in rows], traces) for index, rows, traces in batch]


def batches(cases: list[Case], workers: int) -> list[list[tuple[int, Case]]]:
    """Consecutive chunks, about four per worker (load balance) but at most BATCH_MAX_CASES cases each."""
    size = max(1, min(BATCH_MAX_CASES, math.ceil(len(cases) / (4 * max(workers, 1)))))
    indexed = list(enumerate(cases))
    return [indexed[i : i + size] for i in range(0, len(indexed), size)]


def run_all(spec: EvalSpec, cases: list[Case], workers: int, use_ray: bool = False, progress=None):
    """Every case's result, in case order: a list of (index, rows, traces)."""
    if spec.gui:
        return run_in_window(spec, cases, progress)
    chunks = dict(enumerate(batches(cases, workers)))
    if use_ray:
        done = _run_ray(spec, chunks, workers, progress)
    elif workers == 1:
        done = {}
        try:
            for bid, items in chunks.items():
                done[bid] = compact(run_batch(spec, items))
                if progress:
                    progress(len(items))
        finally:
            close_local_worker()
    else:
        done = _run_pool(spec, chunks, workers, progress)
    results = [result for bid in sorted(done) for result in done[bid]]
    assert [r[0] for r in results] == list(range(len(cases))), "lost or repeated cases"
    return results


def run_in_window(spec: EvalSpec, cases: list[Case], progress=None):
    """Every case's result, in case order, the requested policies played in sumo-gui.

    The window plays in a process of its own (:func:`_play_in_window`), so that it shows only those
    policies and this process can classify the cases headless meanwhile (:meth:`Worker.classify`, the
    same episodes as without the GUI); each case's rows join the two.
    """
    from dataclasses import replace

    context = multiprocessing.get_context("spawn")
    receiver, sender = context.Pipe(duplex=False)
    window = context.Process(target=_play_in_window, args=(spec, cases, sender), name="abts-eval sumo-gui", daemon=True)
    window.start()
    sender.close()  # the window's process holds the only sending end: its exit ends the pipe
    try:
        classifier = Worker(replace(spec, gui=False, policies=()))
        try:
            classes = [classifier.classify(case) for case in cases]
        finally:
            classifier.close()
        results = []
        for index, case in enumerate(cases):
            try:
                kind, value = receiver.recv()
            except EOFError:
                window.join(5)
                raise EvalError(
                    f"sumo-gui's process ended (exit status {window.exitcode}) before case {case.case} was played; "
                    "was its window closed?"
                ) from None
            if kind == "error":
                raise value
            metrics, traces = value
            results.append((index, case_rows(spec, case, classes[index], metrics), traces))
            if progress:
                progress(1)
        window.join()
        return results
    finally:
        receiver.close()
        if window.is_alive():
            window.kill()
            window.join()


def _play_in_window(spec: EvalSpec, cases: list[Case], sender) -> None:
    """The window's process: the requested policies on each case in sumo-gui, each case's (metrics, traces) sent when
    it has played (or the error that stopped it); then the process ends at once, the window with it, without
    ``libsumo.close``, which can wait for ever under sumo-gui."""
    import pickle

    status = 0
    try:
        worker = Worker(spec)
        for case in cases:
            sender.send(("case", worker.play_policies(case)))
    except BaseException as err:  # whatever it is, the other process reports it
        status = 1
        try:
            pickle.dumps(err)
        except Exception:  # libsumo's exceptions do not pickle
            err = RuntimeError(f"{type(err).__name__}: {err}")
        try:
            sender.send(("error", err))
        except OSError:
            pass  # the other process is gone (interrupted)
    finally:
        sender.close()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


def _run_pool(spec, chunks, workers, progress):
    context = multiprocessing.get_context("spawn")
    pending, done, restarts = dict(chunks), {}, 0
    while pending:
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=context) as pool:
            futures = {pool.submit(run_batch, spec, items): bid for bid, items in pending.items()}
            try:
                for future in as_completed(futures):
                    bid = futures.pop(future)  # the future holds its result as long as it is referenced
                    done[bid] = compact(future.result())
                    del pending[bid]
                    if progress:
                        progress(len(chunks[bid]))
            except BrokenProcessPool:
                restarts += 1
                # Batches that finished before the pool broke keep their results; the rest run again.
                for future, bid in futures.items():
                    if bid in pending and future.done() and not future.cancelled() and future.exception() is None:
                        done[bid] = compact(future.result())
                        del pending[bid]
                if restarts > MAX_POOL_RESTARTS:
                    raise EvalError(f"worker processes died {restarts} times; {len(pending)} batch(es) unfinished") from None
                print(
                    f"abts-eval: warning: a worker process died; re-running {len(pending)} unfinished batch(es)",
                    file=sys.stderr,
                )
    return done


def _run_ray(spec, chunks, workers, progress):
    import ray

    started = not ray.is_initialized()
    if started:
        address = os.environ.get("RAY_ADDRESS")
        options = {} if address else {"num_cpus": workers}
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False, include_dashboard=False, **options)
    try:
        task = ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)(run_batch)
        refs = {task.remote(spec, items): bid for bid, items in chunks.items()}
        done, waiting = {}, list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                bid = refs[ref]
                done[bid] = compact(ray.get(ref))
                if progress:
                    progress(len(chunks[bid]))
        return done
    finally:
        if started:
            ray.shutdown()


# -- many cases on one environment (the trainer's evaluation) ------------------------------------------


def play_cases(env, cases: list[Case], policy, shield: bool = False) -> list[tuple[str, Trace]]:
    """Greedy episodes of a learned ``policy`` (a batched callable, :class:`abts.control.policy.Policy`) on ``cases``.

    ``env``: an :class:`abts.envs.env.AbtsEnv` or a :class:`abts.envs.network_choice.NetworkChoice`, or an
    :class:`abts.envs.vector.AbtsVectorEnv` whose K copies play K cases at a time.  ``shield``: the policy plays
    behind the safety filter (``P+shield``; one environment copy only).  Returns (outcome, trace) per case, in
    order; the environment's case generators are left as they were.
    """
    from gymnasium.vector import VectorEnv

    if isinstance(env, VectorEnv):
        if shield:
            raise ValueError("play_cases: behind the filter the cases play one copy at a time (not a vector env)")
        if getattr(policy, "residual", None) is not None:
            raise ValueError("play_cases: a residual policy plays its rule one copy at a time (not a vector env)")
        return _play_copies(env, cases, policy)
    controllers = {}

    def controller(case: Case):
        scenario = env.scenario_of(case) if hasattr(env, "scenario_of") else env.scenario
        if scenario.name not in controllers:  # one per scenario (a mixture plays several): its filter, its rule
            inner = wrappers.learned(policy, scenario)
            controllers[scenario.name] = wrappers.Shielded(inner, scenario) if shield else inner
        return controllers[scenario.name]

    # Over several networks (abts.envs.network_choice.NetworkChoice), a network at a time: switching reloads SUMO.
    order = sorted(range(len(cases)), key=lambda i: str(cases[i].net or ""))
    played = {i: play(env, cases[i], controller(cases[i])) for i in order}
    return [played[i] for i in range(len(cases))]


def _copy_info(info: dict, i: int) -> dict:
    """Copy ``i``'s entries of a vector environment's batched ``info``."""
    return {
        key: (
            {k: v[i] for k, v in value.items()}
            if isinstance(value, dict)
            else value[i]
            if isinstance(value, np.ndarray)
            else value
        )
        for key, value in info.items()
    }


def _play_copies(venv, cases: list[Case], policy) -> list[tuple[str, Trace]]:
    """The cases in chunks of K copies; copies past the last case repeat it (not returned).

    Copies that finish before the chunk's slowest are autoreset by the vector environment,
    which samples from its case generators: their states are put back afterwards.
    """
    k, results = venv.num_envs, []
    saved = [rng.bit_generator.state for rng in venv.case_rngs]
    try:
        for start in range(0, len(cases), k):
            chunk = cases[start : start + k]
            obs, info = venv.reset(options={"cases": chunk + [chunk[-1]] * (k - len(chunk))})
            traces = [Trace() for _ in range(k)]
            for i, trace in enumerate(traces):
                one = _copy_info(info, i)
                trace.record(one, 0.0, box_view(one))
            outcomes: list[str | None] = [None] * k
            while any(outcome is None for outcome in outcomes[: len(chunk)]):
                obs, reward, terminated, truncated, info = venv.step(policy(policy.inputs(obs, info["friction"])))
                for i in (i for i in range(k) if outcomes[i] is None):
                    one = _copy_info(info, i)
                    traces[i].record(one, float(reward[i]), box_view(one))
                    if terminated[i] or truncated[i]:
                        outcomes[i] = str(one["outcome"])
            results += list(zip(outcomes, traces))[: len(chunk)]
    finally:
        for rng, state in zip(venv.case_rngs, saved):
            rng.bit_generator.state = state
    return results
