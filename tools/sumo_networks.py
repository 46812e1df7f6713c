"""Evaluate policies on networks that ship with SUMO (the eclipse-sumo wheel's ``tools/game/``), named short.

    python tools/sumo_networks.py --list
    python tools/sumo_networks.py --policy pretrained --policy ttc-aeb --policy idm --episodes 200 --out out/sumo_networks
    python tools/sumo_networks.py --net cross --policy runs/family/best.pt --episodes 50 --out out/cross

Each network gets ``abts-eval`` with the given options into ``OUT/<name>/``; then one table
of every network's figures is printed (and written to ``OUT/summary.md``).  The paths
depend on where the wheel is installed, which is why this names the networks, not files.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from abts import atomic
from abts.evaluate import cli as eval_cli

#: Short name → the network's path inside the wheel's SUMO folder.
NETWORKS = {
    "cross": "tools/game/cross/cross.net.xml",  # 9 junctions, one 4-way traffic light
    "A10KW": "tools/game/A10KW/osm.net.xml",  # an OSM import: 232 junctions, 92 right-before-left
    "DRT": "tools/game/DRT/osm.net.xml",  # a 5 MB OSM import of a town
}
DEFAULT = ("cross", "A10KW")
COLUMNS = (
    ("avoidable_collision_rate", "collisions (avoidable)"),
    ("early_stop_rate", "early stop"),
    ("high_speed_rate", "high speed"),
    ("success_rate", "safe"),
)


def sumo_home() -> Path:
    import sumo

    return Path(sumo.SUMO_HOME)


def network_path(name: str) -> Path:
    return sumo_home() / NETWORKS[name]


def get_options(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="Evaluate policies on networks that ship with SUMO.")
    p.add_argument("--list", action="store_true", help="print the networks' names and paths, and stop")
    p.add_argument(
        "--net", action="append", choices=sorted(NETWORKS), help=f"a network (repeatable; default: {', '.join(DEFAULT)})"
    )
    p.add_argument("--policy", action="append", metavar="P", help="as abts-eval's --policy (repeatable; default pretrained)")
    p.add_argument("--scenario", help="scenario file (default: scenarios/intersection.toml)")
    p.add_argument("--episodes", type=int, default=200, help="cases per network (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cases (default 0)")
    p.add_argument("--workers", type=int, default=1, help="abts-eval's worker processes (default 1)")
    p.add_argument("--out", default="out/sumo_networks", help="output folder (default out/sumo_networks)")
    return p.parse_args(argv)


def _percent(value) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


def table(out: Path, names) -> str:
    lines = ["| network | policy | " + " | ".join(label for _, label in COLUMNS) + " |", "|---|---|" + "---:|" * len(COLUMNS)]
    for name in names:
        summary = json.loads((out / name / "summary.json").read_text())
        for policy, figures in summary["policies"].items():
            lines.append(
                f"| {name} ({summary['cases']} cases) | {policy} | "
                + " | ".join(_percent(figures.get(key)) for key, _ in COLUMNS)
                + " |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    options = get_options(argv)
    names = options.net or list(DEFAULT)
    if options.list:
        for name in sorted(NETWORKS):
            print(f"{name:6s} {network_path(name)}")
        return 0
    out = Path(options.out)
    for name in names:
        argv = [
            "--net",
            str(network_path(name)),
            "--episodes",
            str(options.episodes),
            "--seed",
            str(options.seed),
            "--workers",
            str(options.workers),
            "--out",
            str(out / name),
        ]
        argv += [word for policy in options.policy or ["pretrained"] for word in ("--policy", policy)]
        argv += ["--scenario", options.scenario] if options.scenario else []
        status = eval_cli.main(argv)
        if status != 0:
            return status
    text = table(out, names)
    atomic.write_text(out / "summary.md", text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
