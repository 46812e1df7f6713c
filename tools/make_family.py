#!/usr/bin/env python3
"""Regenerate the family of single-junction networks (crossing angle × lanes × control) of abts.world.family.

    python tools/make_family.py                     # every family network into sumo_nets/family/
    python tools/make_family.py --out /tmp/family   # somewhere else
    python tools/make_family.py --check             # exit 1 if sumo_nets/family/ differs from a fresh build

Each network, ``x<angle>_l<lanes>_<tls|pri>.net.xml``, crosses the ego's two-way road
with another at the angle in its name (see abts/world/family.py for the layout and the edge
ids); the scenario scenarios/family/intersection.toml fits its approach lengths.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from abts.world.family import differences, generate

ROOT = Path(__file__).resolve().parent.parent


def get_options(args=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=ROOT / "sumo_nets" / "family", help="where to write (default: sumo_nets/family/)"
    )
    parser.add_argument("--check", action="store_true", help="build in a scratch folder and compare with --out")
    return parser.parse_args(args)


def main(options) -> int:
    try:
        if not options.check:
            for path in generate(options.out):
                print(f"wrote {path}")
            return 0
        stale = differences(options.out)
        if stale:
            print(
                f"Error: {options.out} differs from a fresh build: {', '.join(stale)}; run tools/make_family.py",
                file=sys.stderr,
            )
            return 1
        print(f"{options.out} matches a fresh build")
        return 0
    except (RuntimeError, OSError) as err:
        print(f"Error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(get_options()))
