#!/usr/bin/env python3
"""Judge learned policies behind their filter against the rules, from abts-eval output folders.

    python tools/judge.py out/eval_intersection out/sumo_networks

For every ``episodes.csv`` under the folders given, and every learned policy ``P`` in it that
also played as ``P+shield`` beside ``idm+shield`` and ``ttc-aeb``, one line of the shipped
controller's bar (:func:`abts.results.bar.filter_bar`): behind the filter no collision on an
avoidable case, early stops at most 1 %, a safe share of the drivable cases at least the better
rule's, RMS jerk at most each rule's on the cases both end safe; at a junction, alone at most
1 % collisions on avoidable cases.  Exit status 1 if any check fails, 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from abts.control.baselines import BUILTINS
from abts.results.bar import SHIELDED, filter_bar


def get_options(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="tools/judge.py", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "folders", nargs="+", type=Path, metavar="OUT", help="abts-eval output folders (searched for episodes.csv)"
    )
    return parser.parse_args(argv)


def learned(summary: dict) -> list[str]:
    """The evaluation's learned policies that also played behind the filter."""
    policies = summary["policies"]
    return [p for p in policies if p not in BUILTINS and not p.endswith(SHIELDED) and p + SHIELDED in policies]


def judge(folder: Path) -> list[tuple[str, list]]:
    """[(policy, checks)] of one abts-eval output folder."""
    summary = json.loads((folder / "summary.json").read_text())
    with (folder / "episodes.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    junction = summary.get("kind", summary.get("scenario")) == "intersection"  # summaries before "kind": the name
    return [(label, filter_bar(label, summary, rows, junction)) for label in learned(summary)]


def main(options) -> int:
    folders = sorted({path.parent for out in options.folders for path in out.rglob("episodes.csv")})
    missing = [folder for folder in folders if not (folder / "summary.json").exists()]
    if not folders or missing:
        what = f"{missing[0]} has episodes.csv but no summary.json" if missing else "no episodes.csv under the folders"
        print(f"tools/judge.py: error: {what}", file=sys.stderr)
        return 2
    failed = False
    for folder in folders:
        for label, checks in judge(folder):
            failed |= not all(check.passed for check in checks)
            print(f"{folder}: {label}")
            for check in checks:
                print(f"  {'PASS' if check.passed else 'FAIL'} — {check.name}: {check.value}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(get_options()))
