#!/usr/bin/env python3
"""The "every junction" bar: learned policies alone against ``ttc-aeb`` and ``idm`` where they never trained.

    python tools/every_junction.py --policy runs/exp/every_s1/best.pt --episodes 1000 --seed 2027 --out out/every
    python tools/every_junction.py --policy runs/a/best.pt --policy runs/b/best.pt --held-out-episodes 300 --workers 2

Plays, with ``abts-eval`` (each learned policy, ``ttc-aeb`` and ``idm`` on the same cases):

* **held out**: SUMO's cross and A10KW, and every member of ``sumo_nets/family/`` and ``sumo_nets/random/`` that the
  first policy did not train on (its file records its networks) — the intersection on junctions it never saw;
* **own**: abts's own static obstacle, stop sign, intersection and pedestrian scenarios, and the pedestrian
  cases with a parked car (the occluded rows of the pedestrian run).

Then it checks each learned policy against the bar (one row per network and policy):

* held out: collisions on avoidable cases at most both ``ttc-aeb``'s and ``idm``'s, early stops ≤ 1 %, RMS jerk
  below both;
* own: avoidable collisions at most the shipped specialists' (static 0 %, intersection 0.7 %, pedestrian 0.2 %),
  and on the hidden-pedestrian cases no more than ``ttc-aeb``'s.

It prints one table and writes it to ``OUT/bar.md`` (and ``OUT/bar.json``).  An evaluation already in
``OUT/<network>/`` with the same command is reused (``--fresh`` plays it again).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from abts import atomic
from abts.control.policy import PolicyError, load
from abts.data import NETS_DIR
from abts.envs.sumo_wheel import network_path
from abts.evaluate import cli as eval_cli
from abts.world.network import scenario_path_for
from abts.world.scenario import load_scenario

BASELINES = ("ttc-aeb", "idm")
EARLY_STOP_MAX = 0.01
#: The shipped specialists' avoidable collisions on abts's own scenarios (docs/results.md), the bar's ceiling there.
SPECIALISTS = {"static_obstacle": 0.0, "stop_sign": 0.0, "intersection": 0.007, "pedestrian": 0.002}
OWN = ("static_obstacle", "stop_sign", "intersection", "pedestrian")


def get_options(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", action="append", required=True, help="a learned policy file (repeatable)")
    p.add_argument("--episodes", type=int, default=1000, help="cases on cross, A10KW and the own scenarios (default 1000)")
    p.add_argument(
        "--held-out-episodes", type=int, default=None, help="cases on each held-out family member (default --episodes)"
    )
    p.add_argument("--seed", type=int, default=2027, help="seed of the cases (default 2027)")
    p.add_argument("--workers", type=int, default=1, help="abts-eval's worker processes")
    p.add_argument("--only", action="append", help="play only these networks (names as in the table)")
    p.add_argument("--fresh", action="store_true", help="play again even where OUT/<network>/ holds the same evaluation")
    p.add_argument("--out", default="out/every_junction", help="output folder (default out/every_junction)")
    return p.parse_args(argv)


def trained_nets(policy: str) -> set[str]:
    """The networks a policy file says it trained on, as ``<folder>/<file>`` (``random/r00_rand_l1_pri.net.xml``):
    a checkout, an installed package and a copy of the folder name a member alike."""
    nets = load(policy).config.get("net") or []
    return {_member(Path(net)) for net in ([nets] if isinstance(nets, str) else nets)}


def _member(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


def plays(policy: str, net: Path) -> bool:
    """Whether the policy drives the scenario this network records (a specialist drives only its own kind)."""
    try:
        load(policy, load_scenario(scenario_path_for(net)))
    except PolicyError:
        return False
    return True


def networks(policies: list[str]) -> list[tuple[str, Path, str]]:
    """(name, network file, group) to play: held out first, then the own scenarios every policy drives."""
    seen = trained_nets(policies[0])
    found = [("cross", network_path("cross"), "held out"), ("A10KW", network_path("A10KW"), "held out")]
    for family in ("family", "random"):
        for path in sorted((NETS_DIR / family).glob("*.net.xml*")):
            if _member(path) not in seen:
                found.append((f"{family}/{path.name.split('.')[0]}", path, "held out"))
    own = [NETS_DIR / f"{name}.net.xml" for name in OWN]
    found += [(name, net, "own") for name, net in zip(OWN, own) if all(plays(policy, net) for policy in policies)]
    return found


def evaluate(name: str, net: Path, episodes: int, options) -> dict:
    out = Path(options.out) / name
    argv = ["--net", str(net), "--episodes", str(episodes), "--seed", str(options.seed), "--workers", str(options.workers)]
    argv += [w for policy in [*options.policy, *BASELINES] for w in ("--policy", policy)]
    argv += ["--plots", "0", "--out", str(out)]
    summary = out / "summary.json"
    if not options.fresh and summary.is_file() and json.loads(summary.read_text()).get("command", [])[-len(argv) :] == argv:
        return json.loads(summary.read_text())
    if eval_cli.main(argv) != 0:
        raise SystemExit(f"every_junction: abts-eval failed on {name}")
    return json.loads(summary.read_text())


def hidden_rates(out: Path, labels) -> dict[str, tuple[float, int]]:
    """Per policy: avoidable collisions on the pedestrian run's occluded cases, and how many avoidable there are."""
    rows = [r for r in csv.DictReader((out / "episodes.csv").open()) if r.get("occluded") in ("True", "true", "1")]
    rates = {}
    for label in labels:
        mine = [r for r in rows if r["policy"] == label and r["avoidable"] == "True"]
        hit = sum(r["outcome"] == "collision" for r in mine)
        rates[label] = (hit / len(mine) if mine else 0.0, len(mine))
    return rates


def label_of(summary: dict, policy: str) -> str:
    """The key of ``policy`` in summary.json's ``policies`` (abts-eval names each as given)."""
    for label, figures in summary["policies"].items():
        if figures.get("source") == policy or label == policy:
            return label
    raise KeyError(policy)


def checks(group: str, name: str, figures: dict, base: dict) -> tuple[bool, str]:
    """Whether one policy meets the bar on one network, and the numbers that say so."""
    coll = figures["avoidable_collision_rate"]
    if group == "held out":
        ceiling = min(b["avoidable_collision_rate"] for b in base.values())
        jerk = min(b["jerk_rms"] for b in base.values())
        ok = coll <= ceiling and figures["early_stop_rate"] <= EARLY_STOP_MAX and figures["jerk_rms"] < jerk
        return ok, f"coll ≤ {100 * ceiling:.1f} %, early ≤ 1 %, jerk < {jerk:.2f}"
    ceiling = SPECIALISTS[name]
    return coll <= ceiling, f"coll ≤ {100 * ceiling:.1f} %"


def main(argv=None) -> int:
    options = get_options(argv)
    out = Path(options.out)
    rows, table = (
        [],
        [
            "| network | group | policy | avoidable collisions | early stop | high speed | RMS jerk | bar | meets |",
            "|---|---|---|---:|---:|---:|---:|---|---|",
        ],
    )
    for name, net, group in networks(options.policy):
        if options.only and name not in options.only:
            continue
        episodes = options.episodes if group == "own" or name in ("cross", "A10KW") else options.held_out_episodes
        summary = evaluate(name, net, episodes or options.episodes, options)
        base = {b: summary["policies"][label_of(summary, b)] for b in BASELINES}
        for policy in [*options.policy, *BASELINES]:
            label = label_of(summary, policy)
            figures = summary["policies"][label]
            ok, bar = checks(group, name, figures, base) if policy in options.policy else (None, "")
            row = {"network": name, "group": group, "policy": label, "cases": summary["cases"], "meets": ok, "bar": bar}
            row |= {k: figures[k] for k in ("avoidable_collision_rate", "early_stop_rate", "high_speed_rate", "jerk_rms")}
            rows.append(row)
            table.append(
                f"| {name} ({summary['cases']}) | {group} | {label} | {100 * row['avoidable_collision_rate']:.1f} % "
                f"| {100 * row['early_stop_rate']:.1f} % | {100 * row['high_speed_rate']:.1f} % | {row['jerk_rms']:.2f} "
                f"| {bar} | {'' if ok is None else 'yes' if ok else 'no'} |"
            )
        if name == "pedestrian":
            labels = [label_of(summary, p) for p in [*options.policy, *BASELINES]]
            hidden = hidden_rates(out / name, labels)
            reference = hidden[label_of(summary, "ttc-aeb")][0]
            for label in labels:
                rate, count = hidden[label]
                ok = rate <= reference if label not in BASELINES else None
                rows.append({"network": "pedestrian, hidden", "group": "own", "policy": label, "cases": count, "meets": ok})
                rows[-1]["avoidable_collision_rate"] = rate
                bar = "" if ok is None else f"coll ≤ ttc-aeb's {100 * reference:.1f} %"
                table.append(
                    f"| pedestrian, hidden ({count} avoidable) | own | {label} | {100 * rate:.1f} % | | | "
                    f"| {bar} | {'' if ok is None else 'yes' if ok else 'no'} |"
                )
    text = "\n".join(table) + "\n"
    atomic.write_text(out / "bar.md", text)
    atomic.write_text(out / "bar.json", json.dumps(rows, indent=2) + "\n")
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
