#!/usr/bin/env python3
"""Regenerate the SUMO networks of abts from its scenario files.

    python tools/make_nets.py                       # every scenarios/*.toml into sumo_nets/
    python tools/make_nets.py --scenario scenarios/intersection.toml --copies 8 --out-dir /tmp/nets
    python tools/make_nets.py --check               # exit 1 if sumo_nets/ differs from a fresh build

For each scenario it writes plain-XML nodes and edges (and, for the intersection,
connections) with lxml, runs SUMO's netconvert, and writes ``<name>.net.xml``,
``<name>.rou.xml`` (the vehicle types and routes abts's stepper uses), and
``<name>.sumocfg`` with the two files only it loads: ``<name>.scene.rou.xml``, the
cars of a representative case driven by SUMO's own model, and ``<name>.view.xml``,
sumo-gui's view of them.  ``sumo-gui -c sumo_nets/<name>.sumocfg`` opens on the
scenario and plays one episode's length in real time.
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from pathlib import Path

from abts.data import DATA_DIR
from abts.world.generate import generate
from abts.world.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent


def get_options(args=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", action="append", type=Path, help="scenario file (repeatable; default: scenarios/*.toml)")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "sumo_nets", help="where to write (default: sumo_nets/)")
    parser.add_argument("--copies", type=int, default=1, help="scenario copies side by side in one network (default 1)")
    parser.add_argument("--check", action="store_true", help="build in a scratch folder and compare with --out-dir")
    options = parser.parse_args(args)
    if options.copies < 1:
        parser.error(f"--copies must be ≥ 1, got {options.copies}")
    options.scenario = options.scenario or sorted((ROOT / "scenarios").glob("*.toml"))
    return options


def _source_name(path: Path) -> str:
    """The scenario's path as the network records it: inside the package's data (``scenarios/x.toml``, which
    the network's reader finds beside its own folder), else relative to the checkout, else absolute."""
    path = path.resolve()
    for base in (DATA_DIR, ROOT):
        if path.is_relative_to(base):
            return str(path.relative_to(base))
    return str(path)


def build(options, out_dir: Path) -> list[Path]:
    written = []
    for path in options.scenario:
        scenario = load_scenario(path)
        stem = scenario.name if options.copies == 1 else f"{scenario.name}_x{options.copies}"
        written += generate(scenario, out_dir, _source_name(path), stem=stem, copies=options.copies).values()
    return written


def main(options) -> int:
    try:
        if not options.check:
            for path in build(options, options.out_dir):
                print(f"wrote {path}")
            return 0
        with tempfile.TemporaryDirectory() as scratch:
            stale = [
                p.name
                for p in build(options, Path(scratch))
                if not (options.out_dir / p.name).exists() or not filecmp.cmp(p, options.out_dir / p.name, shallow=False)
            ]
        if stale:
            print(
                f"Error: {options.out_dir} differs from a fresh build: {', '.join(stale)}; run tools/make_nets.py",
                file=sys.stderr,
            )
            return 1
        print(f"{options.out_dir} matches a fresh build")
        return 0
    except (ScenarioError, RuntimeError, OSError) as err:
        print(f"Error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(get_options()))
