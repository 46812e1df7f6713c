"""SUMO's programs as abts runs them (netconvert, sumo, sumo-gui from the wheel) and the files beside a network.

:mod:`abts.world.generate` builds networks with :func:`run_netconvert`; the stepper, abts-eval's ``--gui``,
abts-view and the network family start :func:`sumo_binary` programs.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def sibling(net: str | Path, suffix: str) -> Path:
    """A file generated beside a network: ``sibling("x/a.net.xml", ".view.xml")`` is ``x/a.view.xml``."""
    net = Path(net)
    stem = net.name[: -len(".net.xml")] if net.name.endswith(".net.xml") else net.stem
    return net.with_name(stem + suffix)


def sumo_binary(name: str) -> str:
    """A SUMO program (netconvert, sumo, sumo-gui) from the eclipse-sumo wheel (or $SUMO_HOME), not whatever is on PATH."""
    try:
        import sumo

        home = sumo.SUMO_HOME
    except ImportError:
        home = os.environ.get("SUMO_HOME", "")
    candidate = Path(home) / "bin" / name
    return str(candidate) if candidate.exists() else name


def netconvert_binary() -> str:
    return sumo_binary("netconvert")


def run_netconvert(nod: Path, edg: Path, net: Path, con: Path | None = None) -> None:
    cmd = [
        netconvert_binary(),
        "--node-files",
        nod.name,
        "--edge-files",
        edg.name,
        "--output-file",
        net.name,
        "--offset.disable-normalization",
        "--no-turnarounds",
        "--junctions.corner-detail",
        "0",
        "--default.junctions.radius",
        "0",
        "--no-warnings",
    ]
    if con is not None:
        cmd += ["--connection-files", con.name]
    result = subprocess.run(cmd, cwd=net.parent, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"netconvert failed for {net}: {result.stderr.strip() or result.stdout.strip()}")
