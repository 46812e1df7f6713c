"""Regenerate abts's results: train, ship the policies, evaluate, write the report.

    python tools/results.py --publish                        # everything, into policies/ and docs/ (`make results`)
    python tools/results.py --stage report                   # rewrite the report from existing runs, in results/report/
    python tools/results.py --scenarios intersection --seeds 1 --episodes 300 --work-dir /tmp/r

Stages, each skipping work that is already complete (a killed run resumes):

1. train: abts-train for every scenario × preset × seed, --jobs at a time (with --ray, as
   Ray tasks on a cluster or a local Ray; a task whose worker dies is retried and resumes);
2. ship: per scenario, the finished runs' candidates (best.pt, or with --ship-candidates K
   their K best training-time evaluations) are evaluated on validation cases, never the
   test cases; the one with the fewest avoidable collisions, then the safest, then the
   smoothest is shipped;
3. evaluate: abts-eval of the shipped and every seed's policy and the baselines on
   held-out cases and on a grid over the paper's whole speed range (the pedestrian:
   Euro NCAP's crossing tests), plus one intersection episode for the paper's Figure 4;
4. friction: the shipped policy and the baselines on the same held-out cases at μ 0.7,
   0.5 and 0.3 (wet to icy; the shipped policy of a scenario not trained in this work
   folder is the published one);
5. beyond: the shipped policies behind the filter and the baselines on Euro NCAP's car-to-car
   tests (points), at junctions with crossing cars that brake or speed up (the filter of today
   against the one of before), and on every SUMO network with a site (--network-episodes each);
6. report: results.md and its figures, from the run and evaluation folders.  A scenario
   with no run in this work folder keeps its section of the published report (--docs),
   so one scenario can be retrained and republished alone.

Everything is written under the work folder (--work-dir).  The project's own files,
policies/<scenario>.pt and docs/results.md with its figures, are written only with
--publish.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import time
from pathlib import Path

from abts.results.folders import ROOT, Folders
from abts.world.scenario import KINDS

PROG = "tools/results.py"
#: The scenarios the pipeline trains and reports: one per kind.
SCENARIOS = KINDS
STAGES = ("train", "ship", "evaluate", "friction", "beyond", "report")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not argparse's usage block
        self.exit(2, f"{self.prog}: error: {message}\n")


def positive(flag: str, value: int, least: int = 1) -> None:
    if value < least:
        raise ValueError(f"{flag} must be at least {least}, got {value}")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        epilog="\n\n".join(__doc__.split("\n\n")[1:]),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--stage", choices=(*STAGES, "all"), default="all", help="the stage to run (default: all, in order)")
    p.add_argument(
        "--publish",
        action="store_true",
        help="also write the shipped policies into --policies-dir (policies/) and the report and its"
        " figures into --docs (docs/), overwriting the committed ones; without it nothing outside"
        " --work-dir is written",
    )
    grid = p.add_argument_group("the training grid")
    grid.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    grid.add_argument(
        "--presets",
        nargs="+",
        default=["paper", "tuned", "td3"],
        help="presets to train, each named to abts-train (default: paper tuned td3)",
    )
    grid.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    grid.add_argument("--episodes", type=int, help="training episodes (default: the preset's, 2000)")
    grid.add_argument("--jobs", type=int, default=2, help="training runs at once (default 2: one per core here)")
    grid.add_argument(
        "--ray",
        nargs="?",
        const="",
        metavar="ADDRESS",
        help="train the grid as Ray tasks: on the cluster at ADDRESS (host:port, or 'auto'), or without"
        " it on a local Ray of --jobs CPUs; every node needs this project at the same path and"
        " the work folder on a shared file system",
    )
    ship = p.add_argument_group("shipping")
    ship.add_argument(
        "--ship-preset",
        default=None,
        help="ship only this preset's runs (default: any preset; the best on the validation cases wins)",
    )
    # 1000, not the trainer's 200: on 200 cases a run's collision rate is 0, 1 or 2 of them, too few to tell 0.5 %
    # from 2 % (two intersection runs that both scored 0.5 % there, td3 with --reward-progress 0.2, collided on
    # 0.8 % and 2.4 % of the 500 test cases).
    ship.add_argument(
        "--validation-episodes",
        type=int,
        default=1000,
        help="cases on which the shipped run is chosen (default 1000; the first 200 are the trainer's evaluation cases)",
    )
    ship.add_argument(
        "--ship-candidates",
        type=int,
        default=1,
        metavar="K",
        help="candidates per run for the ship stage: its K best training-time evaluations (1: best.pt"
        " alone; more read the policies abts-train keeps in the run's evals/)",
    )
    ship.add_argument(
        "--validation-seed",
        type=int,
        default=12_345,
        help="their seed: the trainer's evaluation seed, never the test cases' (default 12345)",
    )
    test = p.add_argument_group("evaluation")
    test.add_argument("--eval-episodes", type=int, default=1000, help="held-out test cases (default 1000)")
    test.add_argument(
        "--network-episodes", type=int, default=100, help="cases on each SUMO network of the beyond stage (default 100)"
    )
    test.add_argument(
        "--eval-seed", type=int, default=2026, help="seed of the held-out test cases (no training run uses it; default 2026)"
    )
    where = p.add_argument_group("folders")
    where.add_argument(
        "--work-dir",
        type=Path,
        default=ROOT / "results",
        help="runs, evaluations, shipped policies and the report (default: results/)",
    )
    where.add_argument(
        "--policies-dir",
        type=Path,
        default=ROOT / "policies",
        help="where --publish writes the shipped policies (default: policies/)",
    )
    where.add_argument(
        "--docs", type=Path, default=ROOT / "docs", help="where --publish writes results.md and its figures (default: docs/)"
    )
    return p


def check(options) -> None:
    """Refuse values that would fail only hours later, after training."""
    from abts.training.config import PRESETS

    for flag, value in (
        ("--jobs", options.jobs),
        ("--ship-candidates", options.ship_candidates),
        ("--validation-episodes", options.validation_episodes),
        ("--eval-episodes", options.eval_episodes),
        ("--network-episodes", options.network_episodes),
    ):
        positive(flag, value)
    if options.episodes is not None:
        positive("--episodes", options.episodes)
    if options.ray is not None and importlib.util.find_spec("ray") is None:
        raise ValueError("--ray needs Ray: pip install 'abts[ray]'")
    unknown = [preset for preset in options.presets if preset not in PRESETS]
    if unknown:
        raise ValueError(f"--presets: {', '.join(unknown)} is not a preset of abts-train ({', '.join(sorted(PRESETS))})")
    if options.ship_preset is not None and options.ship_preset not in options.presets:
        raise ValueError(f"--ship-preset {options.ship_preset} is not among --presets {options.presets}")
    for flag, values in (("--presets", options.presets), ("--seeds", options.seeds), ("--scenarios", options.scenarios)):
        if len(set(values)) != len(values):
            raise ValueError(f"{flag} names one twice: {' '.join(map(str, values))}")


def get_options(args=None) -> argparse.Namespace:
    """Parse and check the command line; a bad value is one line on stderr and exit status 2."""
    parser = _parser()
    options = parser.parse_args(args)
    try:
        check(options)
    except ValueError as err:
        parser.error(str(err))
    options.folders = Folders(
        work=options.work_dir.resolve(),
        policies=options.policies_dir.resolve(),
        docs=options.docs.resolve(),
        publish=options.publish,
    )
    return options


def stage_functions(options) -> dict:
    from abts.results.beyond import beyond
    from abts.results.evaluation import evaluate, friction
    from abts.results.report import report
    from abts.results.shipping import ship

    if options.ray is not None:
        from abts.results.cluster import train
    else:
        from abts.results.runs import train
    return {"train": train, "ship": ship, "evaluate": evaluate, "friction": friction, "beyond": beyond, "report": report}


def main(options) -> int:
    """Run the stages the options ask for; an error is one line on stderr and exit status 2."""
    from abts.results.runs import RunError

    stages = STAGES if options.stage == "all" else (options.stage,)
    functions = stage_functions(options)
    start = time.time()
    try:
        for stage in stages:
            functions[stage](options)
    except subprocess.CalledProcessError as err:
        return fail(f"{' '.join(map(str, err.cmd[:4]))} … failed with exit {err.returncode}")
    except (FileNotFoundError, ValueError, RunError) as err:
        return fail(str(err))
    print(f"results: {', '.join(stages)} in {time.time() - start:.0f} s")
    return 0


def fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(get_options()))
