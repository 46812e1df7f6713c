"""Small SUMO networks abts did not generate, built by netconvert at test time from tests/nets/.

    from foreign_nets import NAMES, build
    net = build("skew60", tmp_path)      # tmp_path / "skew60.net.xml"

``skew60``, ``tls4`` and ``rbl`` come from plain-XML nodes and edges, ``osm_small`` from a
hand-written OpenStreetMap file (netconvert projects it to UTM), ``skew60_gz`` is
``skew60`` written gzipped.  tests/nets/README.md says what each one tests.  Builds are
deterministic: netconvert runs on copies of the sources in a scratch folder (it records
its file options in the output, so they are bare names), its time stamp is dropped, and
the gzip header carries no time.
"""

from __future__ import annotations

import gzip
import os
import shutil
import tempfile
from pathlib import Path

from abts.world.family import drop_stamp, run_netconvert

SOURCES = Path(__file__).resolve().parent / "nets"
COMMON = ["--no-turnarounds", "true"]
OSM_OPTIONS = [
    "--geometry.remove",
    "true",
    "--roundabouts.guess",
    "true",
    "--junctions.join",
    "true",
    "--tls.guess-signals",
    "true",
    "--remove-edges.isolated",
    "true",
    "--keep-edges.by-vclass",
    "passenger",
]


def _plain(stem: str) -> tuple[list[str], list[str]]:
    files = [f"{stem}.nod.xml", f"{stem}.edg.xml"]
    return files, ["--node-files", files[0], "--edge-files", files[1]]


_RECIPES = {
    "skew60": lambda: _plain("skew60"),
    "tls4": lambda: _plain("tls4"),
    "rbl": lambda: _plain("rbl"),
    "osm_small": lambda: (["small.osm"], ["--osm-files", "small.osm", *OSM_OPTIONS]),
    "skew60_gz": lambda: _plain("skew60"),
}
NAMES = tuple(_RECIPES)
"""Every network :func:`build` makes."""
MAIN_JUNCTION = {"skew60": "C", "tls4": "C", "rbl": "C", "skew60_gz": "C", "osm_small": "3"}
"""The junction each network is about (osm_small: the signalised crossing, OSM node 3; the T-junction is node 5)."""


def file_name(name: str) -> str:
    return f"{name}.net.xml.gz" if name.endswith("_gz") else f"{name}.net.xml"


def build(name: str, out_dir: Path) -> Path:
    """Build network ``name`` (one of :data:`NAMES`) into ``out_dir``; return the path of its network file."""
    if name not in _RECIPES:
        raise KeyError(f"no test network '{name}' (expected one of {', '.join(NAMES)})")
    sources, options = _RECIPES[name]()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / file_name(name)
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=f".{name}-") as scratch:
        tmp = Path(scratch)
        for source in sources:
            shutil.copyfile(SOURCES / source, tmp / source)
        net = tmp / target.name
        run_netconvert([*options, "--output-file", net.name, *COMMON], tmp)
        if name.endswith("_gz"):
            with gzip.open(net, "rt", encoding="utf-8") as stream:
                text = drop_stamp(stream.read())
            # mtime=0 and no file name in the header: the same bytes on every build.
            net.write_bytes(gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0))
        else:
            net.write_text(drop_stamp(net.read_text(encoding="utf-8")), encoding="utf-8")
        os.replace(net, target)
    return target


def build_all(out_dir: Path) -> dict[str, Path]:
    return {name: build(name, out_dir) for name in NAMES}


if __name__ == "__main__":  # python tests/foreign_nets.py OUT_DIR: build them all to look at
    import sys

    for path in build_all(Path(sys.argv[1] if len(sys.argv) > 1 else ".")).values():
        print(f"wrote {path}")
