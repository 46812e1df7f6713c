"""A generated family of single-junction SUMO networks: crossing angles, lane counts, controls.

abts's own networks (:mod:`abts.world.generate`) cross two one-way, one-lane roads at right
angles.  For geometry variety in training, this module writes a family of
networks around one junction ``center`` at the origin, where two two-way roads
cross (SUMO coordinates, x east, y north, not normalised):

* the ego's road runs south to north: ``ego_in`` (from ``ego_start``, south) into
  ``center``, ``ego_out`` on to ``ego_end`` (north), and the other direction
  ``ego_opp_in`` (from the north) and ``ego_opp_out`` (to the south);
* the crossing road meets it at ``angle_deg``, the angle between the ego's approach
  heading and the crossing car's: the crossing car drives ``foe_in`` → ``foe_out``
  with heading 90° − angle_deg (east at 90°; from the south-west, nearly along the
  ego, at 45°; from the north-west, nearly head-on, at 135°), and ``foe_opp_in`` /
  ``foe_opp_out`` the other way;
* ``lanes`` lanes per direction on both roads, 13.89 m/s;
* ``center`` is a ``traffic_light`` (``tls``) or a ``priority`` junction (``pri``)
  where the ego's road is the major one (priority 2, the crossing road 1).

Every approach starts :data:`APPROACH_NODE_M` from the centre (its lanes reach the
stop line after ≥ 110 m, room for cases 20–80 m out); in about half the networks it
is split at a plain ``priority`` node ``<arm>_split`` into ``<arm>_up`` and an
approach edge ``<arm>_in`` of 25–50 m, so run-ups span two edges (the ego's route is
then ``ego_up ego_in ego_out``).  Every exit runs :data:`EXIT_NODE_M` straight from
the centre (≥ 450 m of lane after the junction).  The family is a balanced subset of
angle × lanes × control (:data:`MEMBERS`, named like ``x075_l2_tls``): every angle
twice, once per control; every lane count with both controls.

Output is deterministic (netconvert's time stamp is dropped) and every network
starts with a comment naming its generator and its parameters.  netconvert runs
with its defaults (junction corner detail, radius) apart from ``--no-turnarounds``
and ``--offset.disable-normalization``.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from abts.world.sumo_programs import sumo_binary

GENERATOR = "abts.world.family (tools/make_family.py)"
ANGLES_DEG = (45, 60, 75, 90, 105, 120, 135)
LANE_COUNTS = (1, 2, 3)
SPEED_MPS = 13.89
LANE_WIDTH_M = 3.2
"""netconvert's default lane width (the edges give none); used to place split nodes."""
APPROACH_NODE_M = 170.0
"""Centre to the start of every approach."""
EXIT_NODE_M = 500.0
"""Centre to the end of every exit."""
SPLIT_APPROACH_M = (30.0, 35.0, 40.0, 45.0)
"""Approach-edge lengths (split node to stop line) the split members take in turn."""
EGO_PRIORITY, FOE_PRIORITY = 2, 1
ARMS = ("ego", "ego_opp", "foe", "foe_opp")


@dataclass(frozen=True)
class Member:
    angle_deg: int
    """Between the ego's approach heading and the crossing car's."""
    lanes: int
    """Per direction, on both roads."""
    tls: bool
    """``traffic_light`` junction, else ``priority`` with the ego's road major."""
    approach_m: float | None = None
    """Split approaches: the approach edge's intended length (split node to stop line); None: one edge."""

    @property
    def name(self) -> str:
        return f"x{self.angle_deg:03d}_l{self.lanes}_{'tls' if self.tls else 'pri'}"

    @property
    def junction_type(self) -> str:
        return "traffic_light" if self.tls else "priority"

    def routes(self) -> dict[str, list[str]]:
        """The ego's and the crossing car's routes (edge ids)."""
        up = self.approach_m is not None
        return {"ego_route": ["ego_up"] * up + ["ego_in", "ego_out"], "foe_route": ["foe_up"] * up + ["foe_in", "foe_out"]}

    def record(self) -> str:
        approach = "none" if self.approach_m is None else f"{self.approach_m:g}"
        return (
            f"name={self.name} angle_deg={self.angle_deg} lanes={self.lanes} junction={self.junction_type} "
            f"split_approach_m={approach} approach_node_m={APPROACH_NODE_M:g} exit_node_m={EXIT_NODE_M:g} "
            f"speed_mps={SPEED_MPS:g}"
        )


def _members() -> tuple[Member, ...]:
    """Each angle twice (priority, then traffic light); lanes cycle so every lane count meets both controls.

    Angle i takes lanes (i + j) % 3 + 1 for control j (0 priority, 1 traffic light), and splits its
    approaches when i + j is even: 14 networks, 7 split, lanes 1/2/3 five, five and four times.
    """
    members, split = [], 0
    for i, angle in enumerate(ANGLES_DEG):
        for j, tls in enumerate((False, True)):
            approach = None
            if (i + j) % 2 == 0:
                approach, split = SPLIT_APPROACH_M[split % len(SPLIT_APPROACH_M)], split + 1
            members.append(Member(angle, LANE_COUNTS[(i + j) % 3], tls, approach))
    return tuple(members)


MEMBERS = _members()
NAMES = tuple(m.name for m in MEMBERS)


def member(name: str) -> Member:
    """The member called ``name`` (``x075_l2_tls``, with or without ``.net.xml``)."""
    stem = name.removesuffix(".net.xml")
    for m in MEMBERS:
        if m.name == stem:
            return m
    raise KeyError(f"no family network '{stem}' (expected one of {', '.join(NAMES)})")


def _unit(heading_deg: float) -> tuple[float, float]:
    return math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))


def stop_line_m(m: Member) -> float:
    """About how far from the centre netconvert puts every stop line (the junction is a rhombus).

    The far corner of the crossing, h·(1 + |cos θ|)/sin θ with h the half width of the
    two-way road, plus netconvert's default junction radius (4 m); within a few metres.
    """
    h = m.lanes * LANE_WIDTH_M
    theta = math.radians(m.angle_deg)
    return h * (1 + abs(math.cos(theta))) / math.sin(theta) + 4.0


def layout(m: Member):
    """(nodes, edges): nodes as (id, x, y, type or None), edges as (id, from, to, priority)."""
    headings = {"ego": 90.0, "foe": 90.0 - m.angle_deg}
    headings["ego_opp"], headings["foe_opp"] = headings["ego"] + 180.0, headings["foe"] + 180.0
    priority = {"ego": EGO_PRIORITY, "ego_opp": EGO_PRIORITY, "foe": FOE_PRIORITY, "foe_opp": FOE_PRIORITY}
    nodes = [("center", 0.0, 0.0, m.junction_type)]
    edges = []
    for arm in ARMS:
        ux, uy = _unit(headings[arm])  # the direction a car on this arm drives
        nodes.append((f"{arm}_start", -APPROACH_NODE_M * ux, -APPROACH_NODE_M * uy, None))
        nodes.append((f"{arm}_end", EXIT_NODE_M * ux, EXIT_NODE_M * uy, None))
        if m.approach_m is None:
            edges.append((f"{arm}_in", f"{arm}_start", "center", priority[arm]))
        else:
            split_m = m.approach_m + stop_line_m(m)
            nodes.append((f"{arm}_split", -split_m * ux, -split_m * uy, "priority"))
            edges.append((f"{arm}_up", f"{arm}_start", f"{arm}_split", priority[arm]))
            edges.append((f"{arm}_in", f"{arm}_split", "center", priority[arm]))
        edges.append((f"{arm}_out", "center", f"{arm}_end", priority[arm]))
    return nodes, edges


def _xml(root, path: Path, comment: str) -> None:
    root.addprevious(etree.Comment(comment))
    etree.ElementTree(root).write(str(path), pretty_print=True, xml_declaration=True, encoding="UTF-8")


def write_plain(m: Member, out_dir: Path) -> tuple[Path, Path]:
    header = f" generated by {GENERATOR}: {m.record()}; do not edit "
    nodes_root, edges_root = etree.Element("nodes"), etree.Element("edges")
    nodes, edges = layout(m)
    for node_id, x, y, node_type in nodes:
        node = etree.SubElement(nodes_root, "node", id=node_id, x=f"{x:.2f}", y=f"{y:.2f}")
        if node_type:
            node.set("type", node_type)
    for edge_id, src, dst, priority in edges:
        etree.SubElement(
            edges_root,
            "edge",
            id=edge_id,
            attrib={"from": src, "to": dst},
            priority=str(priority),
            numLanes=str(m.lanes),
            speed=f"{SPEED_MPS:.2f}",
        )
    nod, edg = out_dir / f"{m.name}.nod.xml", out_dir / f"{m.name}.edg.xml"
    _xml(nodes_root, nod, header)
    _xml(edges_root, edg, header)
    return nod, edg


def run_sumo_tool(tool: str, args: list[str], cwd: Path) -> None:
    """A SUMO network tool of the wheel (``netconvert``, ``netgenerate``) with ``args`` in ``cwd`` (name files
    relative to it: the tools record their options in the output), SUMO_HOME at the wheel it comes from (its
    type maps and schemas)."""
    binary = sumo_binary(tool)
    env = dict(os.environ)
    home = Path(binary).parent.parent
    if (home / "data").is_dir():
        env["SUMO_HOME"] = str(home)
    result = subprocess.run([binary, *args], cwd=cwd, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        raise RuntimeError(f"{tool} {' '.join(args)} failed: {result.stderr.strip() or result.stdout.strip()}")


def run_netconvert(args: list[str], cwd: Path) -> None:
    """netconvert ``args`` in ``cwd`` (:func:`run_sumo_tool`)."""
    run_sumo_tool("netconvert", args, cwd)


STAMP = re.compile(r"<!-- generated on \S+ by Eclipse SUMO (\w+)")


def drop_stamp(text: str) -> str:
    """A SUMO tool's output without its time stamp, so builds are byte-for-byte reproducible."""
    return STAMP.sub(r"<!-- generated by Eclipse SUMO \1", text, count=1)


def with_header(text: str, comment: str) -> str:
    """``text`` (an XML document) with ``<!--comment-->`` right after its XML declaration."""
    declaration_end = text.index("?>") + 2 if text.startswith("<?xml") else 0
    return text[:declaration_end] + f"\n<!--{comment}-->\n" + text[declaration_end:].lstrip("\n")


def build(m: Member, out_dir: Path) -> Path:
    """Write ``<name>.net.xml`` into ``out_dir`` (plain XML and netconvert in a scratch folder there)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=f".{m.name}-") as scratch:
        tmp = Path(scratch)
        nod, edg = write_plain(m, tmp)
        net = tmp / f"{m.name}.net.xml"
        run_netconvert(
            [
                "--node-files",
                nod.name,
                "--edge-files",
                edg.name,
                "--output-file",
                net.name,
                "--no-turnarounds",
                "true",
                "--offset.disable-normalization",
                "true",
            ],
            tmp,
        )
        text = drop_stamp(net.read_text(encoding="utf-8"))
        net.write_text(with_header(text, f" generated by {GENERATOR}: {m.record()}; do not edit "), encoding="utf-8")
        target = out_dir / net.name
        os.replace(net, target)
    return target


def generate(out_dir: str | Path, names: list[str] | tuple[str, ...] | None = None) -> list[Path]:
    """Write the family's networks (or those named) into ``out_dir``; return their paths."""
    out_dir = Path(out_dir)
    chosen = MEMBERS if names is None else tuple(member(name) for name in names)
    return [build(m, out_dir) for m in chosen]


def differences(out_dir: str | Path) -> list[str]:
    """File names in which ``out_dir`` differs from a fresh build (missing, changed, or not the family's)."""
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory() as scratch:
        fresh = {p.name: p.read_bytes() for p in generate(Path(scratch))}
        present = {p.name for p in out_dir.glob("*.net.xml")} if out_dir.is_dir() else set()
        stale = [name for name, data in fresh.items() if name not in present or (out_dir / name).read_bytes() != data]
    return sorted(stale + sorted(present - set(fresh)))
