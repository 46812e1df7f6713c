#!/usr/bin/env python3
"""Regenerate the family of SUMO random networks (netgenerate, a stated seed each) of abts.world.random_nets.

    python tools/make_random_nets.py                     # every member into sumo_nets/random/, then its table
    python tools/make_random_nets.py --out /tmp/random   # somewhere else
    python tools/make_random_nets.py --check             # exit 1 if sumo_nets/random/ differs from a fresh build
    python tools/make_random_nets.py --table             # only the table of the networks in --out

Each network, ``rNN_<layout>_<what>.net.xml`` (``.net.xml.gz`` when large), is one netgenerate
run (see abts/world/random_nets.py for the options).  After writing, one line per member:
its junctions (without dead ends), its intersection sites (usable / all) for the scenario
scenarios/family/intersection.toml (whose 20–80 m starts fit these networks too), the crossing
angles of its usable sites, and its lane counts, junction types and speed limits.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path

from abts.world.random_nets import differences, generate, network_files
from abts.world.scenario import load_scenario
from abts.world.sites import needs_of, network_sites, usable

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "family" / "intersection.toml"


def get_options(args=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=ROOT / "sumo_nets" / "random", help="where to write (default: sumo_nets/random/)"
    )
    parser.add_argument("--check", action="store_true", help="build in a scratch folder and compare with --out")
    parser.add_argument("--table", action="store_true", help="only print the table of the networks in --out")
    parser.add_argument("--scenario", type=Path, default=SCENARIO, help="the scenario the sites are counted for")
    return parser.parse_args(args)


def _heading_deg(lane) -> float:
    (x0, y0), (x1, y1) = [point[:2] for point in lane.getShape()[-2:]]
    return math.degrees(math.atan2(y1 - y0, x1 - x0))


def crossing_angle_deg(net, site) -> float:
    """Between the ego's and the foe's heading at their stop lines (0: the same way, 180: head-on)."""
    ego = net.getEdge(site.ego_from).getLane(site.ego.lanes[site.ego.approach])
    foe = net.getEdge(site.foe_from).getLane(site.foe.lanes[site.foe.approach])
    return abs((_heading_deg(ego) - _heading_deg(foe) + 180.0) % 360.0 - 180.0)


def describe(path: Path, needs) -> dict:
    """One network's figures: junctions, sites, angles, lane counts, junction types, speed limits."""
    import sumolib

    net = sumolib.net.readNet(str(path), withInternal=True)
    nodes = [n for n in net.getNodes() if n.getType() not in ("internal", "dead_end")]
    edges = net.getEdges(withInternal=False)
    sites = network_sites(path, needs)
    good = [s for s in sites if not usable(s, needs)]
    angles = [crossing_angle_deg(net, s) for s in good]
    return {
        "name": path.name.split(".")[0],
        "bytes": path.stat().st_size,
        "junctions": len(nodes),
        "sites": len(sites),
        "usable": len(good),
        "site_junctions": len({s.junction for s in good}),
        "angles": (min(angles), max(angles)) if angles else None,
        "lanes": sorted({e.getLaneNumber() for e in edges}),
        "types": Counter(n.getType() for n in nodes),
        "speeds_kmh": sorted({round(e.getSpeed() * 3.6) for e in edges}),
    }


_SHORT = {"priority": "pri", "right_before_left": "rbl", "traffic_light": "tls", "allway_stop": "stop", "unregulated": "unreg"}


def table(rows: list[dict]) -> str:
    lines = [
        "| member | KB | junctions | usable sites (at junctions) / all | angles (°) | lanes | junction types "
        "| speeds (km/h) |",
        "|---|---:|---:|---:|---:|---|---|---|",
    ]
    for r in rows:
        angles = "–" if r["angles"] is None else f"{r['angles'][0]:.0f}–{r['angles'][1]:.0f}"
        types = " ".join(f"{_SHORT.get(t, t)} {n}" for t, n in sorted(r["types"].items()))
        lines.append(
            f"| {r['name']} | {r['bytes'] / 1000:.0f} | {r['junctions']} | {r['usable']} ({r['site_junctions']}) / "
            f"{r['sites']} | {angles} | {','.join(map(str, r['lanes']))} | {types} | "
            f"{','.join(map(str, r['speeds_kmh']))} |"
        )
    return "\n".join(lines)


def main(options) -> int:
    try:
        if options.check:
            stale = differences(options.out)
            if stale:
                print(
                    f"Error: {options.out} differs from a fresh build: {', '.join(stale)}; run tools/make_random_nets.py",
                    file=sys.stderr,
                )
                return 1
            print(f"{options.out} matches a fresh build")
            return 0
        if not options.table:
            for path in generate(options.out):
                print(f"wrote {path}")
        needs = needs_of(load_scenario(options.scenario))
        print(table([describe(path, needs) for path in network_files(options.out)]))
        return 0
    except (RuntimeError, OSError, ValueError) as err:
        print(f"Error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(get_options()))
