#!/usr/bin/env python3
"""Throughput of abts-eval: cases per second with and without FCD, for 1 and 2 workers.

    .venv/bin/python tools/bench_eval.py --episodes 1000 --net sumo_nets/static_obstacle.net.xml

Each figure is one full ``abts-eval`` run (process start, oracle episodes, writing
every output) on the same sampled cases; a case is the requested policy's episode
plus the oracle's three constant-policy episodes.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def get_options(args=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--net", default=str(ROOT / "sumo_nets" / "static_obstacle.net.xml"))
    p.add_argument("--policy", action="append", help="policies to evaluate (default: ttc-aeb)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    return p.parse_args(args)


def main(options) -> int:
    from abts.evaluate.cli import main as abts_eval

    policies = options.policy or ["ttc-aeb"]
    print(f"{options.episodes} cases, policies {policies} + oracle, {Path(options.net).name}")
    print(f"{'workers':>7} {'fcd':>5} {'seconds':>8} {'cases/s':>8}")
    for workers in options.workers:
        for fcd in (False, True):
            with tempfile.TemporaryDirectory() as out:
                argv = [arg for p in policies for arg in ("--policy", p)]
                argv += [
                    "--net",
                    options.net,
                    "--episodes",
                    str(options.episodes),
                    "--seed",
                    "0",
                    "--workers",
                    str(workers),
                    "--plots",
                    "0",
                    "--out",
                    out,
                ] + (["--fcd"] if fcd else [])
                started = time.perf_counter()
                with contextlib.redirect_stdout(io.StringIO()):
                    code = abts_eval(argv)
                wall = time.perf_counter() - started
                if code:
                    return code
                inner = json.loads((Path(out) / "summary.json").read_text())["elapsed_s"]
            print(
                f"{workers:>7} {'yes' if fcd else 'no':>5} {wall:>8.1f} {options.episodes / wall:>8.0f}"
                f"   (episodes only: {inner:.1f} s)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(get_options()))
