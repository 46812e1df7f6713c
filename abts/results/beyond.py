"""Stage 5, beyond: what the shipped controller does beyond the paper's scenarios, and the report's sections on it.

Five evaluations of the shipped policies behind the safety filter (what abts ships) beside the rule-based
controllers, under ``<work>/eval/beyond/``:

* ``ncap``: Euro NCAP's car-to-car tests (CCRs, CCRm, CCRb, CCCscp, CCFtap), each on its network, scored in
  points (:mod:`abts.evaluate.ncap`); ``hold-speed`` shows what no braking earns;
* ``drive/<network>``: whole drives through SUMO traffic (``abts-drive``, :mod:`abts.evaluate.drive`) on the SUMO
  wheel's networks of :data:`DRIVE_NETS`, ``DRIVE_TRIPS`` trips each;
* ``ncap2026/<sensor>``: Euro NCAP 2026's Frontal Collisions (``--protocol euro-ncap-2026``), scored by Euro NCAP's
  calculator (:mod:`abts.evaluate.workbook2026`), with each sensor of :data:`NCAP_2026_SENSORS`;
* ``moving_foe``: abts's intersection and SUMO's cross with crossing cars that brake or speed up
  (``scenarios/moving_foe/intersection.toml``), behind the filter of today (``+shield``) and the one of before,
  which assumes the foe keeps its speed (``+shield-const``);
* ``sumo_networks``: every network the SUMO wheel ships with a usable intersection site
  (:func:`abts.envs.sumo_wheel.networks_with_sites`), ``--network-episodes`` cases each.

They play ``pretrained``, the published ``policies/<scenario>.pt`` (a test spans several networks, each its kind's
policy): after a ship stage without ``--publish`` the stage says so, since it then plays the policies of before.
The report (:func:`sections`) shows each from its evaluation, or carries the published one over.
"""

from __future__ import annotations

import json
from pathlib import Path

from abts.envs.protocols import ALL_PROTOCOLS, PROTOCOLS
from abts.envs.sumo_wheel import network_path, networks_with_sites
from abts.evaluate.ncap import score_table
from abts.results.folders import ROOT
from abts.results.shipping import run_drive, run_eval

#: The car-to-car protocols, in Euro NCAP's order.
CAR_TO_CAR = tuple(name for name in ALL_PROTOCOLS if name not in PROTOCOLS)
NCAP_POLICIES = ("pretrained+shield", "ttc-aeb", "idm", "hold-speed")
FILTER_POLICIES = ("pretrained+shield", "pretrained+shield-const", "idm+shield", "idm+shield-const", "ttc-aeb", "idm")
NETWORK_POLICIES = ("pretrained+shield", "ttc-aeb", "idm")
MOVING_FOE = ROOT / "scenarios" / "moving_foe" / "intersection.toml"
FILTER_NETS = {"intersection": ROOT / "sumo_nets" / "intersection.net.xml", "cross": None}
#: The sensors the 2026 tests play with: the production one (the protocol's default) and the ideal one of before.
NCAP_2026_SENSORS = ("production", "ideal")
HEADINGS = {
    "ncap": "Euro NCAP's car-to-car tests",
    "ncap2026": "Euro NCAP 2026 Frontal Collisions",
    "drive": "Whole drives in SUMO traffic",
    "moving_foe": "The filter for a foe that brakes or speeds up",
    "sumo_networks": "Every SUMO network with a site",
}


def folder(options, name: str) -> Path:
    return options.folders.work / "eval" / "beyond" / name


def beyond(options) -> None:
    """Stage 5: the five evaluations (each skipped when its folder holds a finished one)."""
    folders = options.folders
    unpublished = [
        path.stem
        for path in sorted(folders.shipped.glob("*.pt"))
        if not (folders.policies / path.name).exists() or (folders.policies / path.name).read_bytes() != path.read_bytes()
    ]
    if unpublished:
        names = ", ".join(unpublished)
        print(f"beyond: plays the published policies; {names} shipped in {folders.shipped} differ (--publish)")
    ncap = folder(options, "ncap")
    if not (ncap / "summary.json").exists():
        protocols = [arg for name in CAR_TO_CAR for arg in ("--protocol", name)]
        run_eval(NCAP_POLICIES, ncap, [*protocols, "--plots", "0"])
    for net in DRIVE_NETS:
        out = folder(options, "drive") / net
        if not (out / "summary.json").exists():
            run_drive(DRIVE_POLICIES, out, [*drive_args(net)])
    for sensor in NCAP_2026_SENSORS:
        out = folder(options, "ncap2026") / sensor
        if not (out / "summary.json").exists():
            run_eval(NCAP_POLICIES, out, [*NCAP_2026_ARGS, "--sensor", sensor])
    for name, net in FILTER_NETS.items():
        out = folder(options, "moving_foe") / name
        if not (out / "summary.json").exists():
            where = ["--net", str(net or network_path(name)), "--scenario", str(MOVING_FOE)]
            cases = ["--episodes", str(options.eval_episodes), "--seed", str(options.eval_seed), "--plots", "0"]
            run_eval(FILTER_POLICIES, out, [*where, *cases])
    for name in networks_with_sites():
        out = folder(options, "sumo_networks") / name
        if not (out / "summary.json").exists():
            cases = ["--episodes", str(options.network_episodes), "--seed", str(options.eval_seed), "--plots", "0"]
            run_eval(NETWORK_POLICIES, out, ["--net", str(network_path(name)), *cases])


def _percent(value) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


def ncap_lines(options) -> list[str]:
    path = folder(options, "ncap") / "summary.json"
    if not path.exists():
        return []
    scores = json.loads(path.read_text())["ncap"]["policies"]
    policies = [p for p in NCAP_POLICIES if p in scores]
    intro = (
        "Each test point's impact speed in Euro NCAP's colour bands (docs/experiments.md names the protocol "
        "versions and the stand-ins); one point per protocol; 100 % overlap only."
    )
    return [intro, "", score_table(scores, policies).rstrip("\n"), ""]


#: The whole drives: two SUMO networks with routes of a kilometre (cross has none), the trips and their seed.
DRIVE_NETS, DRIVE_TRIPS, DRIVE_SEED = ("A10KW", "DRT"), 20, 1
DRIVE_POLICIES = ("pretrained+shield", "sumo", "idm+shield", "ttc-aeb")


def drive_args(net: str) -> list[str]:
    """abts-drive's arguments for one network (besides the policies and --out)."""
    return ["--net", net, "--trips", str(DRIVE_TRIPS), "--seed", str(DRIVE_SEED)]


def drive_lines(options) -> list[str]:
    found = [(net, folder(options, "drive") / net) for net in DRIVE_NETS]
    found = [(net, path) for net, path in found if (path / "compare.md").exists()]
    if not found:
        return []
    policy_args = " ".join(f"--policy {p}" for p in DRIVE_POLICIES)
    lines = [
        "Routes of at least 1 km through SUMO's own traffic (randomTrips; a share ignores right of way; pedestrians "
        "where the network has crossings); each step the policy of the situation that matters most drives "
        "(docs/design.md). The driving score is the CARLA Leaderboard's: route completion × infraction penalty.",
        "",
    ]
    for net, path in found:
        body = (path / "compare.md").read_text(encoding="utf-8").split("\n", 1)[1].strip("\n")
        command = f"abts-drive {' '.join(drive_args(net))} {policy_args} --out out/drive_{net}"
        lines += [f"{net} (`{command}`):", "", body, ""]
    return lines


#: abts-eval's arguments for the 2026 tests (besides the policies, the sensor and --out).
NCAP_2026_ARGS = ("--protocol", "euro-ncap-2026", "--plots", "0")


def ncap2026_lines(options) -> list[str]:
    from abts.evaluate.workbook2026 import score_table

    found = [(s, folder(options, "ncap2026") / s / "summary.json") for s in NCAP_2026_SENSORS]
    found = [(s, json.loads(path.read_text())["ncap2026"]) for s, path in found if path.exists()]
    if not found:
        return []
    policy_args = " ".join(f"--policy {p}" for p in NCAP_POLICIES)
    lines = [
        "Every 2026 Frontal Collisions test point abts can play, on abts's networks, scored by Euro NCAP's own "
        "calculator from a workbook filled with the simulated runs (docs/design.md; the tests abts cannot play score 0 "
        "and are listed in docs/experiments.md). A collision is judged where the bodies touch (`--collision-at "
        "contact`, the protocol's default), its impact speed the one there. No robustness layer is claimed.",
        "",
    ]
    for sensor, points in found:
        policies = [p for p in NCAP_POLICIES if p in points["policies"]]
        command = f"abts-eval {' '.join(NCAP_2026_ARGS)} --sensor {sensor} {policy_args} --out out/ncap2026"
        lines += [f"With the `{sensor}` sensor (`{command}`):", "", score_table(points, policies).rstrip("\n"), ""]
    return lines


FIGURES = (
    ("avoidable_collision_rate", "coll. on avoidable"),
    ("early_stop_rate", "early stop"),
    ("high_speed_rate_drivable", "high speed (drivable)"),
    ("jerk_rms", "RMS jerk"),
    ("max_decel_p95", "p95 peak decel"),
    ("shield_rate", "overridden"),
)


def _cell(key: str, value) -> str:
    if value is None:
        return "–"
    return f"{value:.2f}" if key.startswith(("jerk", "max_decel")) else _percent(value)


def _rows(label: str, summary: dict) -> list[str]:
    rows = []
    for policy, s in summary["policies"].items():
        cells = [_cell(key, s.get(key)) for key, _ in FIGURES]
        rows.append(f"| {label} | {policy} | " + " | ".join(cells) + " |")
        label = ""
    return rows


def _table(first: str, folders: list[tuple[str, Path]]) -> list[str]:
    lines = [f"| {first} | policy | " + " | ".join(name for _, name in FIGURES) + " |", "|---|---|" + "---:|" * len(FIGURES)]
    for label, path in folders:
        summary = json.loads((path / "summary.json").read_text())
        lines += _rows(f"{label} ({summary['cases']}, {summary['avoidable_cases']} avoidable)", summary)
    return lines


def moving_foe_lines(options) -> list[str]:
    found = [(name, folder(options, "moving_foe") / name) for name in FILTER_NETS]
    found = [(name, path) for name, path in found if (path / "summary.json").exists()]
    if not found:
        return []
    intro = (
        "30 % of the crossing cars brake at up to 3 or speed up at up to 2 m/s² from the start "
        "(`scenarios/moving_foe/intersection.toml`); `+shield` certifies its escapes for every such future, "
        "`+shield-const` is the filter of before (the foe keeps its speed). Avoidable: by the oracle, for the same foe."
    )
    return [intro, "", *_table("network (cases)", found), ""]


def sumo_network_lines(options) -> list[str]:
    root = folder(options, "sumo_networks")
    found = sorted((str(p.parent.relative_to(root)), p.parent) for p in root.rglob("summary.json"))
    if not found:
        return []
    intro = "Every network the SUMO wheel ships with a usable intersection site; the foe ignores right of way."
    return [intro, "", *_table("network (cases)", found), ""]


def sections(options, published: dict[str, list[str]]) -> list[str]:
    """The report's five sections: each from its evaluation, else as the published report had it."""
    lines = []
    makers = (
        ("ncap", ncap_lines),
        ("ncap2026", ncap2026_lines),
        ("drive", drive_lines),
        ("moving_foe", moving_foe_lines),
        ("sumo_networks", sumo_network_lines),
    )
    for key, make in makers:
        body = make(options)
        if body:
            lines += [f"## {HEADINGS[key]}", "", *body]
        elif HEADINGS[key] in published:
            lines += published[HEADINGS[key]]
    return lines
