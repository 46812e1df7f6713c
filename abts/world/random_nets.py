"""A reproducible family of SUMO's own random networks (``netgenerate``) for training the intersection controller.

The generated single-junction family (:mod:`abts.world.family`) varies one crossing at a time;
these networks vary geometry without end: ``netgenerate --rand`` grows a small road network
(about 8–20 junctions, edges 100–240 m) whose crossing angles, degrees and edge lengths come
from its random number generator, and ``--rand.grid``, ``--grid`` and ``--spider`` add
right-angled and radial layouts.  Each member (:data:`MEMBERS`, named like ``r03_rand_typed``)
is netgenerate run with a stated ``--seed`` and options that set, per member:

* lanes per direction: ``--default.lanenumber`` (1–3), drawn per edge from [1, L] with
  ``--random-lanenumber``;
* junction control: ``--default.junctions.type`` (``priority``, ``right_before_left``,
  ``traffic_light``, ``allway_stop``), traffic lights guessed from the incoming speeds
  (``--tls.guess``), priorities drawn per edge (``--random-priority``);
* speed limits: ``--default.speed``, or edge types drawn per edge (``--random-type``) from
  :data:`EDGE_TYPES`: a local street (1 lane, 30 km/h), a collector (2 lanes, 50 km/h) and an
  arterial (2 lanes, 60 km/h, the highest priority), so one network mixes speeds, lane counts
  and priority junctions.

Every member runs with ``--no-turnarounds`` (turnarounds are no site).  Output is deterministic:
netgenerate's time stamp is dropped, and every network starts with a comment naming this
generator, the seed and the options.  A network over :data:`GZIP_OVER_BYTES` is written gzipped
(``.net.xml.gz``, no time or name in the gzip header), else plain.
"""

from __future__ import annotations

import gzip
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from abts.world.family import drop_stamp, run_sumo_tool, with_header

GENERATOR = "abts.world.random_nets (tools/make_random_nets.py)"
GZIP_OVER_BYTES = 300_000
"""Networks larger than this (bytes, plain XML) are written as ``.net.xml.gz``."""
TYPES_FILE = "random_nets.typ.xml"
EDGE_TYPES = (
    ("local", 1, 1, 8.33),
    ("collector", 2, 2, 13.89),
    ("arterial", 3, 2, 16.67),
)
"""(id, priority, lanes, speed m/s) of the edge types ``--random-type`` draws from."""
COMMON = "no-turnarounds=true"
"""Options every member runs with."""
RAND = "rand=true rand.min-distance=100 rand.max-distance=240"
"""A random network's edge lengths (m): room for the cars' starts up to 80 m before a stop line."""


def options(words: str) -> tuple[tuple[str, str], ...]:
    """netgenerate options from ``key=value`` words (``default.speed=13.89`` is ``--default.speed 13.89``)."""
    return tuple(tuple(word.split("=", 1)) for word in words.split())


@dataclass(frozen=True)
class Member:
    name: str
    seed: int
    words: str
    """netgenerate's options beyond :data:`COMMON`, ``--seed`` and the output file, as ``key=value`` words."""

    @property
    def typed(self) -> bool:
        return "random-type=true" in self.words.split()

    def command(self, output: str) -> list[str]:
        types = f" type-files={TYPES_FILE}" if self.typed else ""
        pairs = options(f"{self.words}{types} {COMMON} seed={self.seed} output-file={output}")
        return [word for key, value in pairs for word in (f"--{key}", value)]

    def record(self) -> str:
        """The member's name, seed and options as ``key=value`` words (an XML comment holds no double hyphen)."""
        types = " types=" + ",".join(f"{i}:{p}:{n}:{s:g}" for i, p, n, s in EDGE_TYPES) if self.typed else ""
        return f"name={self.name} seed={self.seed} netgenerate {self.words} {COMMON}{types}"


MEMBERS = (
    Member("r00_rand_l1_pri", 101, f"{RAND} rand.iterations=16 default.lanenumber=1 default.speed=13.89 "
           "default.junctions.type=priority"),
    Member("r01_rand_l2_tls", 102, f"{RAND} rand.iterations=16 default.lanenumber=2 random-lanenumber=true "
           "default.speed=16.67 tls.guess=true"),
    Member("r02_rand_l1_rbl", 103, f"{RAND} rand.iterations=16 default.lanenumber=1 default.speed=8.33 "
           "default.junctions.type=right_before_left"),
    Member("r03_rand_typed", 104, f"{RAND} rand.iterations=20 random-type=true"),
    Member("r04_rand_l2_tls", 105, f"{RAND} rand.iterations=18 default.lanenumber=2 default.speed=13.89 "
           "default.junctions.type=traffic_light"),
    Member("r05_rand_l3_pri", 106, f"{RAND} rand.iterations=18 default.lanenumber=3 random-lanenumber=true "
           "default.speed=19.44 random-priority=true default.priority=3"),
    Member("r06_rand_acute", 107, f"{RAND} rand.iterations=14 rand.min-angle=20 default.lanenumber=2 default.speed=13.89 "
           "default.junctions.type=priority"),
    Member("r07_randgrid_rbl", 108, f"{RAND} rand.iterations=14 rand.grid=true default.lanenumber=1 default.speed=11.11 "
           "default.junctions.type=right_before_left"),
    Member("r08_spider_typed", 109, "spider=true spider.arm-number=5 spider.circle-number=2 spider.space-radius=120 "
           "random-type=true tls.guess=true"),
    Member("r09_grid_l2_tls", 110, "grid=true grid.x-number=3 grid.y-number=3 grid.length=130 grid.attach-length=100 "
           "default.lanenumber=2 random-lanenumber=true default.speed=13.89 default.junctions.type=traffic_light"),
    Member("r10_rand_typed_tls", 111, f"{RAND} rand.iterations=18 random-type=true tls.guess=true"),
    Member("r11_rand_l1_stop", 112, f"{RAND} rand.iterations=18 default.lanenumber=1 default.speed=11.11 "
           "default.junctions.type=allway_stop"),
)  # fmt: skip
NAMES = tuple(m.name for m in MEMBERS)


def member(name: str) -> Member:
    """The member called ``name`` (``r03_rand_typed``, with or without ``.net.xml`` or ``.net.xml.gz``)."""
    stem = name.removesuffix(".gz").removesuffix(".net.xml")
    for m in MEMBERS:
        if m.name == stem:
            return m
    raise KeyError(f"no random network '{stem}' (expected one of {', '.join(NAMES)})")


def _types_xml() -> str:
    rows = "".join(f'    <type id="{i}" priority="{p}" numLanes="{n}" speed="{s:.2f}"/>\n' for i, p, n, s in EDGE_TYPES)
    return f"<types>\n{rows}</types>\n"


def file_name(m: Member, size: int) -> str:
    return f"{m.name}.net.xml" + (".gz" if size > GZIP_OVER_BYTES else "")


def build(m: Member, out_dir: Path) -> Path:
    """Write the member's network into ``out_dir`` (netgenerate in a scratch folder there); return its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=f".{m.name}-") as scratch:
        tmp = Path(scratch)
        if m.typed:
            (tmp / TYPES_FILE).write_text(_types_xml(), encoding="utf-8")
        net = tmp / f"{m.name}.net.xml"
        run_sumo_tool("netgenerate", m.command(net.name), tmp)
        text = with_header(
            drop_stamp(net.read_text(encoding="utf-8")), f" generated by {GENERATOR}: {m.record()}; do not edit "
        )
        data = text.encode("utf-8")
        name = file_name(m, len(data))
        if name.endswith(".gz"):
            data = gzip.compress(data, compresslevel=9, mtime=0)
        staged = tmp / name
        staged.write_bytes(data)
        target = out_dir / name
        os.replace(staged, target)
    for stale in (out_dir / f"{m.name}.net.xml", out_dir / f"{m.name}.net.xml.gz"):
        if stale != target and stale.exists():
            stale.unlink()  # the other form of the same member, from a build before
    return target


def generate(out_dir: str | Path, names: list[str] | tuple[str, ...] | None = None) -> list[Path]:
    """Write the family's networks (or those named) into ``out_dir``; return their paths."""
    out_dir = Path(out_dir)
    chosen = MEMBERS if names is None else tuple(member(name) for name in names)
    return [build(m, out_dir) for m in chosen]


def network_files(folder: Path) -> list[Path]:
    """The networks in ``folder``, plain and gzipped, by name."""
    return sorted([*folder.glob("*.net.xml"), *folder.glob("*.net.xml.gz")]) if folder.is_dir() else []


def differences(out_dir: str | Path) -> list[str]:
    """File names in which ``out_dir`` differs from a fresh build (missing, changed, or not the family's)."""
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory() as scratch:
        fresh = {p.name: p.read_bytes() for p in generate(Path(scratch))}
    present = {p.name for p in network_files(out_dir)}
    stale = [name for name, data in fresh.items() if name not in present or (out_dir / name).read_bytes() != data]
    return sorted(stale) + sorted(present - set(fresh))
