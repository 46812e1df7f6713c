#!/usr/bin/env python3
"""Speed of an abts-eval campaign: the drivability search of before and of now, side by side in one run.

    python tools/bench_eval.py                        # 300 cases of abts's intersection, idm and ttc-aeb
    python tools/bench_eval.py --cases 1500 --repeats 3 --json out/bench_eval.json

Each worker of abts-eval classes every case (avoidable, drivable) from episodes it does not
record, then plays the requested policies.  *Before*, every case played all three of the
oracle's escapes and then the plans until one drove it safely, always in the same order, and
the requested rules played again.  *Now* (:meth:`abts.evaluate.runner.Worker.classify`) the
search stops at the first safe escape, tries the plan that last succeeded first, and a
requested rule that the search played is replayed from its episode.  Both play the same cases
in one process, interleaved ``--repeats`` times (the best of each is kept: a noisy machine
only slows a run down); the rows must be equal, case for case.  Beside them, a bare libsumo
loop of as many steps as the new search played (``tools/bench.py``'s ``_bare_loop``) bounds what
any SUMO environment could reach.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def get_options(args=None):
    parser = argparse.ArgumentParser(prog="tools/bench_eval.py", description=__doc__.splitlines()[0])
    parser.add_argument("--net", default=str(ROOT / "sumo_nets" / "intersection.net.xml"))
    parser.add_argument("--policy", action="append", help="requested policies (default: idm, ttc-aeb)")
    parser.add_argument("--cases", type=int, default=300, help="sampled cases (default 300)")
    parser.add_argument("--seed", type=int, default=3, help="their seed (default 3, the campaign's)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    options = parser.parse_args(args)
    options.policy = options.policy or ["idm", "ttc-aeb"]
    return options


def exhaustive_worker():
    """:class:`abts.evaluate.runner.Worker` with the search of before: every escape, then the plans in their order."""
    from abts.control import baselines
    from abts.evaluate import runner

    class Exhaustive(runner.Worker):
        def classify(self, case):
            outcomes = [self._oracle_outcome(case, name) for name in baselines.ORACLE]
            avoidable = any(outcome != "collision" for outcome in outcomes)
            plans = baselines.drivable_plans(self.scenario)
            drivable = avoidable and (
                "safe" in outcomes
                or any(runner.play(self.env, case, plan, trace=runner._LastInfo())[0] == "safe" for plan in plans)
            )
            return avoidable, drivable

    return Exhaustive


class StepCount:
    """Counts an environment's steps (wraps its ``step``)."""

    def __init__(self, env):
        self.steps, self._step = 0, env.step
        env.step = self

    def __call__(self, action):
        self.steps += 1
        return self._step(action)


def timed(worker_class, spec, items) -> tuple[float, int, list]:
    """(seconds, environment steps, rows) of one worker playing ``items``, its start-up left out."""
    worker = worker_class(spec)
    counter = StepCount(worker.env)
    try:
        start = time.perf_counter()
        results = worker.run_batch(items)
        return time.perf_counter() - start, counter.steps, [rows for _, rows, _ in results]
    finally:
        worker.close()


def main(options) -> int:
    from abts.envs.cases import sample_cases
    from abts.evaluate import runner

    sys.path.insert(0, str(ROOT))  # tools/ as a package, as tools/bench.py's subprocesses import it
    from tools.bench import _in_subprocess

    spec = runner.EvalSpec(net=options.net, scenario=None, policies=tuple((p, p) for p in options.policy))
    probe = runner.Worker(spec)
    cases = sample_cases(probe.scenario, options.cases, options.seed)
    probe.close()
    items = list(enumerate(cases))
    best = {"before": (float("inf"), 0), "now": (float("inf"), 0)}
    rows = {}
    for _ in range(options.repeats):
        for name, worker_class in (("before", exhaustive_worker()), ("now", runner.Worker)):
            seconds, steps, rows[name] = timed(worker_class, spec, items)
            best[name] = min(best[name], (seconds, steps))
    if rows["before"] != rows["now"]:
        print("tools/bench_eval.py: error: the two searches wrote different rows", file=sys.stderr)
        return 1
    bare_steps_per_s = _in_subprocess("_bare_loop", options.net, best["now"][1])  # a fresh libsumo
    figures = {
        "cases": options.cases,
        "policies": options.policy,
        "before_cases_per_s": options.cases / best["before"][0],
        "now_cases_per_s": options.cases / best["now"][0],
        "before_steps_per_case": best["before"][1] / options.cases,
        "now_steps_per_case": best["now"][1] / options.cases,
        "now_env_steps_per_s": best["now"][1] / best["now"][0],
        "bare_libsumo_steps_per_s": bare_steps_per_s,
    }
    figures["speedup"] = figures["now_cases_per_s"] / figures["before_cases_per_s"]
    figures["now_vs_bare_libsumo"] = figures["now_env_steps_per_s"] / bare_steps_per_s
    for key, value in figures.items():
        print(f"{key:26s} {value:.3f}" if isinstance(value, float) else f"{key:26s} {value}")
    if options.json:
        from abts import atomic

        atomic.write_text(options.json, json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(get_options()))
