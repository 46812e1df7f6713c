"""Evaluate policies on networks that ship with SUMO (the eclipse-sumo wheel's ``tools/game/``), named short.

    python tools/sumo_networks.py --list
    python tools/sumo_networks.py --policy pretrained --policy ttc-aeb --policy idm --episodes 200 --out out/sumo_networks
    python tools/sumo_networks.py --net cross --policy runs/family/best.pt --episodes 50 --out out/cross
    python tools/sumo_networks.py --survey                # every network the wheel ships: its sites, or why none
    python tools/sumo_networks.py --net all --policy pretrained+shield --policy ttc-aeb --policy idm --episodes 100

Each network gets ``abts-eval`` with the given options into ``OUT/<name>/``; then one table
of every network's figures is printed (and written to ``OUT/summary.md``).  ``--net all``: every
network the wheel ships that has a usable site for the scenario, named by its path in the
wheel's SUMO folder (``game/grid6/grid6``), the three short names where they apply.  The paths
depend on where the wheel is installed, which is why this names the networks, not files.

``--survey`` reads every ``.net.xml`` / ``.net.xml.gz`` under the wheel's SUMO folder as
``abts-sites`` does (the same functions) and prints one table: its junctions, its sites
for the scenario (and how many are usable, at how many junctions), the one line
``abts-sites`` gives when there are none or the file cannot be read, and the time to read
it: derived into a fresh cache, then read again from that cache.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from lxml import etree

from abts import atomic
from abts.envs.sites_cli import foreign_sites
from abts.envs.sumo_wheel import SHORT_NAMES, every_network, network_path, networks_with_sites, sumo_home
from abts.evaluate import cli as eval_cli
from abts.world.network import DEFAULT_FOREIGN_SCENARIO, NetworkError
from abts.world.scenario import ZONES, load_scenario
from abts.world.sites import needs_of, read_net_bytes, usable, why_no_sites

NETWORKS = SHORT_NAMES
DEFAULT = ("cross", "A10KW")
ALL = "all"
COLUMNS = (
    ("avoidable_collision_rate", "collisions (avoidable)"),
    ("early_stop_rate", "early stop"),
    ("high_speed_rate", "high speed"),
    ("success_rate", "safe"),
)


def get_options(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="Evaluate policies on networks that ship with SUMO.")
    p.add_argument("--list", action="store_true", help="print the networks' names and paths, and stop")
    p.add_argument(
        "--survey",
        action="store_true",
        help="read every network the wheel ships as abts-sites does and print one table of their sites, and stop",
    )
    p.add_argument(
        "--net",
        action="append",
        choices=[*sorted(NETWORKS), ALL],
        help=f"a network (repeatable; default: {', '.join(DEFAULT)}); {ALL}: every one with usable sites",
    )
    p.add_argument("--policy", action="append", metavar="P", help="as abts-eval's --policy (repeatable; default pretrained)")
    p.add_argument("--scenario", help="scenario file (default: scenarios/intersection.toml)")
    p.add_argument("--zone", choices=ZONES, help="as abts-eval's --zone (default: the scenario file's)")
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


def _junctions(path: Path) -> int:
    """The network's junctions, internal ones (inside a junction, for its left turns) not counted."""
    events = etree.iterparse(io.BytesIO(read_net_bytes(path)), tag="junction", huge_tree=True)
    return sum(1 for _, element in events if element.get("type") != "internal")


@contextmanager
def _fresh_cache():
    """A private, empty site cache for the survey's timings (``$ABTS_CACHE`` restored after)."""
    before = os.environ.get("ABTS_CACHE")
    with tempfile.TemporaryDirectory(prefix="abts-survey-") as folder:
        os.environ["ABTS_CACHE"] = folder
        try:
            yield
        finally:
            if before is None:
                os.environ.pop("ABTS_CACHE", None)
            else:
                os.environ["ABTS_CACHE"] = before


def survey_row(path: Path, needs) -> dict:
    """One network as ``abts-sites`` reads it: sites (usable, at junctions), why none, and the seconds to read."""
    row = {"junctions": "–", "sites": "–", "usable": "–", "at": "–", "read_s": "–", "cached_s": "–", "why": ""}
    started = time.perf_counter()
    try:
        sites = foreign_sites(path, needs)
    except NetworkError as err:
        row["why"] = f"error: {err}".replace(f"{path}: ", "", 1)
        return row
    row["read_s"] = f"{time.perf_counter() - started:.2f}"
    started = time.perf_counter()
    foreign_sites(path, needs)
    row["cached_s"] = f"{time.perf_counter() - started:.3f}"
    good = [s for s in sites if not usable(s, needs)]
    row.update(junctions=_junctions(path), sites=len(sites), usable=len(good), at=len({s.junction for s in good}))
    if not sites:
        row["why"] = why_no_sites(path, needs)
    return row


def survey(paths, scenario: str | None = None) -> str:
    """The survey's table (Markdown) over ``paths``, for ``scenario`` (default: scenarios/intersection.toml)."""
    loaded = load_scenario(Path(scenario) if scenario else DEFAULT_FOREIGN_SCENARIO)
    needs = needs_of(loaded)
    home = sumo_home()
    lines = [
        f"| network (in the wheel's SUMO folder) | junctions | {loaded.name} sites | usable | at junctions "
        "| read (s) | cached (s) | why none |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    with _fresh_cache():
        for path in paths:
            shown = path.relative_to(home) if path.is_relative_to(home) else path
            r = survey_row(path, needs)
            lines.append(
                f"| {shown} | {r['junctions']} | {r['sites']} | {r['usable']} | {r['at']} | {r['read_s']} "
                f"| {r['cached_s']} | {r['why']} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    options = get_options(argv)
    names = options.net or list(DEFAULT)
    if ALL in names:
        names = networks_with_sites(options.scenario)
    if options.survey:
        print(survey(every_network(), options.scenario), end="")
        return 0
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
        argv += ["--zone", options.zone] if options.zone else []
        status = eval_cli.main(argv)
        if status != 0:
            return status
    text = table(out, names)
    atomic.write_text(out / "summary.md", text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
