"""``abts-sites``: where on a SUMO network abts can play its scenario.

    abts-sites --net city.net.xml                         # every intersection site, a table
    abts-sites --net city.net.xml --junction J1 --csv sites.csv
    abts-sites --net city.net.xml --scenario scenarios/stop_sign.toml
    abts-sites --net city.net.xml --sumocfg look/         # a .sumocfg with one case's two cars, for sumo-gui

A site is a junction with the ego's approach (``ego_from`` → ``ego_to``) and, for the
intersection, a conflicting one for the foe (:mod:`abts.world.sites`).  Columns: the site's
keys (the case keys that name it), the junction's type and traffic light, each car's
distance from its stop line to where the two paths meet (``*_conflict_m``), the run-up
before the stop line and the exit after it along each car's path, the safety box's length
along it (``*_box_m``: where the body overlaps the junction widened by the safety
distance), the conflict zone's stretch along each path (``*_zone_m``: from where to where,
counted from the stop line, the body lengthened by the safety distance overlaps the other
car's corridor; :mod:`abts.world.conflict`; all in m), and ``usable``: ``yes``, or why the scenario cannot play there.  On
abts's own networks it lists each scenario copy's one site.

A network without a site for the scenario gets one line saying why (exit status 0).  Bad
input, a malformed or truncated network file among it, is one line ``abts-sites: error: ...``
and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import time
import xml.sax
import zlib
from pathlib import Path

from lxml import etree

from abts.data import network_file
from abts.envs.cases import sample_case
from abts.world.case import Case, stop_distances
from abts.world.generate import GUI_WINDOW_SIZE, REAL_TIME_DELAY_MS, representative_case, scene_types
from abts.world.network import FOREIGN_SPEED_FACTOR, NetworkError, read_network, recorded_origin, scenario_path_for
from abts.world.scenario import ScenarioError, load_scenario
from abts.world.sites import SiteError, needs_of, network_sites, site_columns, usable, why_no_sites

COLUMNS = (
    "junction",
    "ego_from",
    "ego_to",
    "foe_from",
    "foe_to",
    "junction_type",
    "traffic_light",
    "ego_conflict_m",
    "foe_conflict_m",
    "ego_run_up_m",
    "foe_run_up_m",
    "ego_exit_m",
    "foe_exit_m",
    "ego_box_m",
    "foe_box_m",
    "ego_zone_m",
    "foe_zone_m",
    "usable",
)


class InputError(ValueError):
    """Bad command-line input; the message is the whole error line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise InputError(message)


def get_options(argv=None) -> argparse.Namespace:
    p = _Parser(prog="abts-sites", description="List where on a SUMO network abts's scenario can play.")
    p.add_argument("--net", required=True, help="a SUMO network (.net.xml or .net.xml.gz)")
    p.add_argument("--scenario", help="scenario file (default: the network's own, else scenarios/intersection.toml)")
    p.add_argument("--junction", action="append", metavar="ID", help="only this junction (repeatable)")
    p.add_argument("--csv", type=Path, metavar="FILE", help="also write the table as CSV to FILE")
    p.add_argument("--usable", action="store_true", help="list only the sites the scenario can play at")
    p.add_argument(
        "--sumocfg",
        type=Path,
        metavar="DIR",
        help="write DIR/<net>.sumocfg: the network with one case's "
        "two cars (the first usable site listed), to open in sumo-gui",
    )
    return p.parse_args(argv)


def _number(value: float) -> str:
    return f"{value:.1f}"


def site_rows(sites, needs) -> list[dict]:
    rows = []
    for site in sites:
        ego, foe = site.ego, site.foe
        row = {
            "junction": site.junction,
            "ego_from": site.ego_from,
            "ego_to": site.ego_to,
            "foe_from": site.foe_from or "",
            "foe_to": site.foe_to or "",
            "junction_type": site.junction_type,
            "traffic_light": site.tls or "",
            "ego_conflict_m": _number(ego.conflict_m - ego.stop_m) if foe else "",
            "foe_conflict_m": _number(foe.conflict_m - foe.stop_m) if foe else "",
            "ego_run_up_m": _number(ego.run_up_m),
            "foe_run_up_m": _number(foe.run_up_m) if foe else "",
            "ego_exit_m": _number(ego.exit_m),
            "foe_exit_m": _number(foe.exit_m) if foe else "",
            "ego_box_m": _number(ego.box_m[1] - ego.box_m[0]) if foe else "",
            "foe_box_m": _number(foe.box_m[1] - foe.box_m[0]) if foe else "",
            "ego_zone_m": _stretch(ego) if foe else "",
            "foe_zone_m": _stretch(foe) if foe else "",
            "usable": usable(site, needs) or "yes",
        }
        rows.append(row)
    return rows


def _stretch(path) -> str:
    """The conflict zone's stretch as ``start..end`` from the stop line (m; negative: before it)."""
    start, end = path.zone_m
    return f"{_number(start - path.stop_m)}..{_number(end - path.stop_m)}"


def _table(rows, columns) -> str:
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in columns}
    lines = ["  ".join(c.ljust(widths[c]) for c in columns)]
    lines += ["  ".join(str(r[c]).ljust(widths[c]) for c in columns) for r in rows]
    return "\n".join(line.rstrip() for line in lines)


def write_csv(path: Path, rows, columns) -> None:
    """Write to a temporary file beside ``path``, then rename: an old file stays whole on failure."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(buffer.getvalue(), encoding="utf-8")
    os.replace(tmp, path)


def _look_case(scenario, site) -> Case:
    """The representative case at ``site`` if its cars fit there, else one sampled at the site (seed 0)."""
    import numpy as np

    case = Case(**representative_case(scenario), **dict(zip(site_columns(scenario.kind), site.key)))
    ego_m, foe_m = stop_distances(scenario, case)
    if site.ego.placeable(ego_m) and (foe_m is None or site.foe.placeable(foe_m)):
        return case
    return sample_case(scenario, np.random.default_rng(0), sites=[site])


def write_sumocfg(folder: Path, net: Path, scenario, site) -> Path:
    """``<net>.sumocfg`` with the scene's routes (and the ego's green light): the case driven by SUMO's own model.

    As in the ``.sumocfg`` files beside abts's own networks, the foe ignores the ego's right of way (and runs its
    red light); the ego keeps its speed and yields to nothing.  abts's stepper never loads these files.
    """
    case = _look_case(scenario, site)
    folder.mkdir(parents=True, exist_ok=True)
    stem = net.name.split(".")[0]
    routes = etree.Element("routes")
    routes.append(
        etree.Comment(
            " " + site.label() + ": " + ", ".join(f"{k}={v:g}" for k, v in case.values().items() if isinstance(v, float)) + " "
        )
    )
    for vtype in scene_types(scenario, case.values(), red_light=True, speed_factor=FOREIGN_SPEED_FACTOR):
        etree.SubElement(routes, "vType", **vtype)
    ego_m, foe_m = stop_distances(scenario, case)
    cars = [("ego.0", "ego_scene", site.ego, ego_m, case.ego_speed)]
    if site.foe is not None:
        cars.insert(0, ("foe.0", "foe_scene", site.foe, foe_m, case.foe_speed))
    if scenario.kind == "static_obstacle":
        cars.insert(0, ("obstacle.0", "obstacle_scene", site.ego, 0.0, 0.0))
    for vehicle_id, type_id, path, to_stop_m, speed in cars:
        index, pos = path.depart(to_stop_m)
        vehicle = etree.SubElement(
            routes,
            "vehicle",
            id=vehicle_id,
            type=type_id,
            depart="0",
            departLane=str(path.lanes[index]),
            departPos=f"{pos:.2f}",
            departSpeed=f"{speed:.2f}",
            insertionChecks="none",
        )
        etree.SubElement(vehicle, "route", edges=" ".join(path.edges[index:]))
        if vehicle_id == "obstacle.0":
            etree.SubElement(
                vehicle, "stop", lane=f"{path.edges[index]}_{path.lanes[index]}", endPos=f"{pos:.2f}", duration="3600"
            )
    scene = folder / f"{stem}.scene.rou.xml"
    _write(routes, scene)
    inputs = [("net-file", str(net.resolve())), ("route-files", scene.name)]
    if site.tls:
        inputs.append(("additional-files", _write_light(folder, stem, net, site).name))
    config = etree.Element("configuration")
    inp = etree.SubElement(config, "input")
    for key, value in inputs:
        etree.SubElement(inp, key, value=value)
    time = etree.SubElement(config, "time")
    etree.SubElement(time, "step-length", value=f"{scenario.episode.step_s}")
    etree.SubElement(time, "end", value=f"{scenario.episode.time_limit_s}")
    proc = etree.SubElement(config, "processing")
    for key, value in (
        ("collision.action", "warn"),
        ("collision.check-junctions", "true"),
        ("collision.mingap-factor", "0"),
        ("time-to-teleport", "-1"),
    ):
        etree.SubElement(proc, key, value=value)
    gui = etree.SubElement(config, "gui_only")
    etree.SubElement(gui, "window-size", value=GUI_WINDOW_SIZE)
    etree.SubElement(gui, "delay", value=f"{REAL_TIME_DELAY_MS:g}")
    target = folder / f"{stem}.sumocfg"
    _write(config, target)
    return target


def _write_light(folder: Path, stem: str, net: Path, site) -> Path:
    """A one-phase program for the site's traffic light: green for the ego's link, red for every other."""
    import sumolib

    tls = sumolib.net.readNet(str(net), withPrograms=True).getTLS(site.tls)
    links = max([link for _, _, link in tls.getConnections()] + [site.ego_link, site.foe_link]) + 1
    state = ["r"] * links
    state[site.ego_link] = "G"
    root = etree.Element("additional")
    logic = etree.SubElement(root, "tlLogic", id=site.tls, programID="abts_look", type="static", offset="0")
    etree.SubElement(logic, "phase", duration="3600", state="".join(state))
    path = folder / f"{stem}.light.add.xml"
    _write(root, path)
    return path


def _write(root, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    etree.ElementTree(root).write(str(tmp), pretty_print=True, xml_declaration=True, encoding="UTF-8")
    os.replace(tmp, path)


#: What a malformed or truncated network file raises while it is read: lxml's or SAX's parse errors, a gzip stream
#: that ends early or is damaged.
_MALFORMED = (etree.LxmlError, xml.sax.SAXException, EOFError, zlib.error)


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def foreign_sites(net: Path, needs) -> list:
    """The sites of a network abts did not make (:func:`abts.world.sites.network_sites`); a file that cannot be read
    raises :class:`NetworkError` naming it, in one line."""
    try:
        return network_sites(net, needs)
    except _MALFORMED as err:
        what = "damaged gzip file" if isinstance(err, (EOFError, zlib.error)) else "malformed network XML"
        raise NetworkError(f"{net}: {what} ({_one_line(err)})") from None
    except (OSError, ValueError, KeyError) as err:
        raise NetworkError(f"{net}: cannot read its junctions ({type(err).__name__}: {_one_line(err)})") from None


def _why_none(net: Path, needs, candidates) -> str:
    """The one clause ``abts-sites`` prints when it has no site to list: why the network has none, or (``--usable``)
    why none of its ``candidates`` is usable."""
    if not candidates:
        return why_no_sites(net, needs)
    reasons = sorted(usable(s, needs) for s in candidates)
    return f"none of its {len(candidates)} sites is usable (e.g. {reasons[0]})"


def run(options) -> int:
    net = network_file(options.net)
    scenario_path = Path(options.scenario) if options.scenario else scenario_path_for(net)
    scenario = load_scenario(scenario_path)
    if scenario.kind == "pedestrian":
        raise InputError(
            f"{scenario.name}: the pedestrian scenario has one site, abts's own street "
            "(sumo_nets/pedestrian.net.xml; sumo-gui -c sumo_nets/pedestrian.sumocfg shows it)"
        )
    needs = needs_of(scenario)
    started = time.perf_counter()
    if recorded_origin(net) is not None:  # abts's own network: one site per scenario copy
        sites = list(read_network(net, scenario).sites)
    else:
        sites = foreign_sites(net, needs)
    if options.junction:
        missing = [j for j in options.junction if j not in {s.junction for s in sites}]
        if missing:
            raise InputError(f"--junction {missing[0]}: {net} has no {scenario.kind} site there")
        sites = [s for s in sites if s.junction in set(options.junction)]
    elapsed_s = time.perf_counter() - started
    candidates = sites
    if options.usable:
        sites = [s for s in sites if not usable(s, needs)]
    columns = COLUMNS if scenario.kind == "intersection" else tuple(c for c in COLUMNS if not c.startswith("foe_"))
    rows = site_rows(sites, needs)
    good = [s for s in sites if not usable(s, needs)]
    if rows:
        print(_table(rows, columns))
        print(
            f"{len(good)} of {len(sites)} sites usable for {scenario.name} at {len({s.junction for s in good})} "
            f"junctions (read in {elapsed_s:.2f} s: derived once, then from the cache)"
        )
    else:  # one line: why there is none
        usable_word = "usable " if candidates else ""
        print(f"{net}: no {usable_word}{scenario.kind} site: {_why_none(net, needs, candidates)}")
    if options.csv:
        write_csv(options.csv, rows, columns)
    if options.sumocfg:
        if not good:
            raise InputError(f"--sumocfg: {net} has no usable site to show")
        print(f"wrote {write_sumocfg(options.sumocfg, net, scenario, good[0])}  (sumo-gui -c it)")
    return 0


def main(argv=None) -> int:
    try:
        return run(get_options(argv))
    except (InputError, NetworkError, ScenarioError, SiteError) as err:
        print(f"abts-sites: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
