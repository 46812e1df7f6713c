"""``abts-view``: replay an FCD file that abts wrote, in sumo-gui, for a look.

    abts-view eval/fcd/s0_3__pretrained.fcd.xml
    abts-view run.fcd.xml --net sumo_nets/intersection.net.xml --delay 500 -- --window-size 1200,800

SUMO cannot load FCD as vehicles directly; its fcd-replay device can
(``--device.fcd-replay.files``): each recorded car is inserted and moved along its
recorded positions, step by step.  abts-view runs sumo-gui from the eclipse-sumo wheel
with that device on the episode's network, the vehicle types of the route file beside
it (the FCD names them) and the network's view settings, and ends at the file's last
time step.  Arguments after ``--`` go to sumo-gui unchanged.

A file with persons (the pedestrian scenario's) is replayed without the device: sumo-gui
1.28 crashes when the device moves a person (a replayed person "jumps",
eclipse-sumo/sumo#17506), so abts runs sumo-gui through libsumo and moves every car and
person to its recorded place each step (:func:`abts.world.stepper.replay`).

The network defaults to the one the file records in its header (abts-eval's files do).
Bad input is one line ``abts-view: error: ...`` on stderr and exit status 2; sumo-gui
failing is exit status 1.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from abts.world.generate import GUI_WINDOW_SIZE, REAL_TIME_DELAY_MS
from abts.world.sumo_programs import sibling, sumo_binary

_RECORDED_NET = re.compile(r'<net-file value="([^"]+)"')
_RECORDED_ROUTES = re.compile(r'<route-files value="([^"]+)"')


class InputError(ValueError):
    """Bad command-line input; the message is the whole error line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not argparse's usage block
        raise InputError(message)


@dataclass(frozen=True)
class Recording:
    """What an FCD file holds: its time steps (s), and the vehicle types and lanes its cars used."""

    times_s: tuple[float, ...]
    vehicle_types: frozenset
    """The vTypes of its cars and persons."""
    lanes: frozenset
    recorded_net: str | None
    persons: bool = False
    """Whether it records persons (the pedestrian scenario's)."""


def get_options(argv=None) -> argparse.Namespace:
    argv = list(sys.argv[1:] if argv is None else argv)
    sumo_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = _Parser(
        prog="abts-view",
        description="Replay an FCD file abts wrote (abts-eval --fcd) in sumo-gui.",
        epilog="Arguments after -- go to sumo-gui unchanged, e.g. -- --window-size 1200,800.",
    )
    p.add_argument("fcd", metavar="FCD_FILE", help="an FCD file, e.g. OUT/fcd/<case>__<policy>.fcd.xml")
    p.add_argument("--net", help="the network it was recorded on (default: the one its header names)")
    p.add_argument(
        "--delay",
        type=float,
        metavar="MS",
        default=REAL_TIME_DELAY_MS,
        help="sumo-gui's --delay: wall-clock ms per simulated second (default 1000: real time)",
    )
    p.add_argument("--quit-on-end", action="store_true", help="close sumo-gui at the file's last time step")
    options = p.parse_args(argv)
    if options.delay < 0:
        raise InputError(f"--delay must be ≥ 0 ms, got {options.delay:g}")
    options.sumo_args = sumo_args
    return options


def read_recording(path: Path) -> Recording:
    """The file's time steps, vehicle types and lanes; :class:`InputError` if it is not FCD output."""
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    times, types, lanes, root_tag, persons = [], set(), set(), None, False
    try:
        for event, element in etree.iterparse(str(path), events=("start", "end")):
            if root_tag is None:
                root_tag = element.tag
                if root_tag != "fcd-export":
                    raise InputError(f"{path}: not an FCD file (root element <{root_tag}>, expected <fcd-export>)")
            if event == "end" and element.tag == "timestep":
                times.append(_time_s(element, path))
                for vehicle in element.iterfind("vehicle"):
                    types.add(vehicle.get("type"))
                    lanes.add(vehicle.get("lane"))
                for person in element.iterfind("person"):
                    types.add(person.get("type"))
                    persons = True
                element.clear()
    except etree.XMLSyntaxError as err:
        raise InputError(f"{path}: not an FCD file (malformed XML: {err})") from None
    if not types:
        raise InputError(f"{path}: an FCD file without vehicles; nothing to replay")
    return Recording(tuple(times), frozenset(types - {None}), frozenset(lanes - {None}), _recorded_net(path), persons)


def movers(path: Path):
    """Each time step's cars and persons (:class:`abts.world.stepper.Mover`), in order, read as they are needed."""
    from abts.world.stepper import Mover

    for _, step in etree.iterparse(str(path), tag="timestep"):
        found = []
        for element in step:
            kind = element.tag
            if kind not in ("vehicle", "person"):
                continue
            edge = element.get("edge") if kind == "person" else element.get("lane").rsplit("_", 1)[0]
            found.append(
                Mover(
                    kind,
                    element.get("id"),
                    element.get("type"),
                    edge,
                    float(element.get("pos")),
                    float(element.get("x")),
                    float(element.get("y")),
                    float(element.get("angle")),
                )
            )
        step.clear()
        yield found


def _time_s(timestep, path: Path) -> float:
    try:
        return float(timestep.get("time"))
    except (TypeError, ValueError):
        raise InputError(f"{path}: not an FCD file (a timestep without a valid time)") from None


def _recorded_net(path: Path) -> str | None:
    """The network named in the header SUMO writes before the data (its configuration, as a comment)."""
    with path.open("rb") as handle:
        head = handle.read(8192).decode("utf-8", errors="replace")
    match = _RECORDED_NET.search(head)
    return match.group(1) if match else None


def _recorded_routes(path: Path) -> Path | None:
    """The route file named in an FCD file's header (its vehicle types)."""
    with path.open("rb") as handle:
        match = _RECORDED_ROUTES.search(handle.read(8192).decode("utf-8", errors="replace"))
    return Path(match.group(1).split(",")[0]) if match else None


def _ids(path: Path, elements: str, kind: str) -> set[str]:
    """The ``id`` of every ``elements`` (an XPath below the root) in an XML file."""
    try:
        return {element.get("id") for element in etree.parse(str(path)).getroot().iterfind(elements)}
    except etree.XMLSyntaxError as err:
        raise InputError(f"{path}: malformed {kind} XML ({err})") from None


def check_network(options, recording: Recording) -> tuple[Path, Path]:
    """(network, route file with the vehicle types) for the replay, checked against the recording."""
    if options.net is None and recording.recorded_net is None:
        raise InputError(f"{options.fcd}: its header names no network; pass --net")
    net = Path(options.net or recording.recorded_net)
    if not net.is_file():
        named_by = "" if options.net else f" (named by {options.fcd}); pass --net"
        raise InputError(f"{net}: network file not found{named_by}")
    missing = sorted(recording.lanes - _ids(net, "edge/lane", "network"))
    if missing:
        raise InputError(f"{net} has no lane {missing[0]!r} that {options.fcd} uses: not the network it was recorded on")
    recorded = _recorded_routes(Path(options.fcd))
    # The route file the recording names (its cars' vTypes; on a network abts did not make, abts's cached
    # one), else the one beside an abts network.
    routes = recorded if recorded is not None and recorded.is_file() else sibling(net, ".rou.xml")
    if not routes.is_file():
        raise InputError(f"{net}: its route file {routes.name} (the vehicle types) is missing beside it")
    unknown = sorted(recording.vehicle_types - _ids(routes, "vType", "route"))
    if unknown:
        raise InputError(f"{routes} lacks vehicle type {unknown[0]!r} that {options.fcd} uses")
    return net, routes


def display_problem(program: str) -> str | None:
    """Why sumo-gui could not open a window here (Linux/X11), or None.

    Checked beforehand because sumo-gui's toolkit ends the whole process when it cannot
    open the display, so no error of ours could follow.
    """
    if not sys.platform.startswith("linux"):
        return None
    display = os.environ.get("DISPLAY", "")
    if not display:
        return f"sumo-gui needs a display and DISPLAY is not set (without one: xvfb-run -a {program} ...)"
    local = re.fullmatch(r":(\d+)(\.\d+)?", display)
    if local and not Path(f"/tmp/.X11-unix/X{local.group(1)}").exists():
        return f"sumo-gui needs a display and no X server runs on DISPLAY={display} (without one: xvfb-run -a {program} ...)"
    return None


def check_display() -> None:
    problem = display_problem("abts-view")
    if problem:
        raise InputError(problem)


def gui_command(options, recording: Recording, net: Path, routes: Path) -> list[str]:
    """sumo-gui replaying the file: with SUMO's replay device, or (persons in it) moved by
    :func:`abts.world.stepper.replay`."""
    times = recording.times_s
    step_s = times[1] - times[0] if len(times) > 1 else 0.1
    view = sibling(net, ".view.xml")
    if recording.persons:  # abts steps and ends it: sumo-gui's own end would leave libsumo waiting
        replay = []
    else:  # --end stops before the step at its own time: one step past the last, so the last is drawn.
        replay = [
            "--device.fcd-replay.files",
            str(Path(options.fcd).resolve()),
            "--end",
            f"{times[-1] + step_s:.6g}",
            *(["--quit-on-end"] if options.quit_on_end else []),
        ]
    command = [
        sumo_binary("sumo-gui"),
        "-n",
        str(net),
        "--additional-files",
        str(routes),  # vTypes before the replay starts
        *replay,
        "--step-length",
        f"{step_s:.6g}",
        "--begin",
        f"{times[0]:.6g}",
        "--collision.action",
        "warn",
        "--collision.check-junctions",
        "true",
        "--collision.mingap-factor",
        "0",
        "--time-to-teleport",
        "-1",
        "--no-step-log",
        "true",
        "--no-warnings",
        "true",
        "--window-size",
        GUI_WINDOW_SIZE,
        "--start",
        "--delay",
        f"{options.delay:g}",
    ]
    command += ["--gui-settings-file", str(view)] if view.is_file() else []
    return command + options.sumo_args


def run(argv) -> int:
    options = get_options(argv)
    recording = read_recording(Path(options.fcd))
    net, routes = check_network(options, recording)
    check_display()
    binary = Path(sumo_binary("sumo-gui"))
    environment = dict(os.environ)
    if binary.is_absolute():  # the wheel's: tell it where its data is, or it warns that SUMO_HOME is not set
        environment["SUMO_HOME"] = str(binary.parent.parent)
    command = gui_command(options, recording, net, routes)
    if recording.persons:
        from abts.world.stepper import replay

        os.environ.update(environment)
        replay(command, movers(Path(options.fcd)), hold=not options.quit_on_end)
        return 0
    done = subprocess.run(command, env=environment, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        errors = [line for line in done.stderr.splitlines() if line.startswith("Error")] or done.stderr.splitlines()[-1:]
        print(
            f"abts-view: error: sumo-gui failed: {errors[0] if errors else f'exit status {done.returncode}'}", file=sys.stderr
        )
        return 1
    return 0


def main(argv=None) -> int:
    try:
        return run(sys.argv[1:] if argv is None else list(argv))
    except InputError as err:
        print(f"abts-view: error: {err}", file=sys.stderr)
        return 2
    except FileNotFoundError as err:  # sumo-gui itself
        print(f"abts-view: error: {err.filename}: not found (sumo-gui comes with the eclipse-sumo package)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("abts-view: error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
