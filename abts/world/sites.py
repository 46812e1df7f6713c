"""Sites: where on a SUMO network an episode can happen, read from the network's own junction logic.

A **site** is a junction approach for the ego and, for the intersection kind, a second
approach whose connection conflicts with the ego's (``node.areFoes`` over the junction's
``<request>`` bits, the relation libsumo's ``lane.getInternalFoes`` reports).  Merges
(both connections into the same outgoing edge) are left out; straight crossings and
turns across oncoming traffic are in.  A junction SUMO writes no ``<request>`` for (an
``unregulated`` one: nobody yields, and libsumo reports no internal foes there either)
has its conflicts read from its connections' own shapes: two connections conflict when
their centre lines through the junction come closer than a car's width, so two such
cars could touch (:func:`_conflicting_pairs`; docs/experiments.md compares the rule with
the ``<request>`` bits of every junction that has them).  For the stop-sign kind the
ego's stop line is the end of its approach lane; for the static-obstacle kind a stopped
car waits there, its front bumper at the stop line.

Each car follows a :class:`CarPath`: a run-up of upstream edges, the approach, the junction's
internal lanes, and an exit of downstream edges, lane by lane, in **route coordinates**
(m along the path from the start of its first edge, internal lanes included: the
coordinate SUMO's odometer advances).  A car's coordinate at run time is its depart
position plus ``vehicle.getDistance``, so the safety box needs no geometry per step:
it is precomputed as the coordinates between which the car's body (a rectangle behind
its front bumper, along the path's heading) overlaps the junction's outline widened by
the safety distance (and, for "on the crossing", the outline itself).

Deriving the sites of a large network takes seconds (sumolib, geometry); the result
is cached as JSON keyed by the network's bytes and every parameter it depends on
(:func:`network_sites`).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from abts.world import targets
from abts.world.conflict import conflict_stretches
from abts.world.geometry import Polyline, bodies, distance_to_polygon, first_and_last, segment_distance

#: Passenger cars only: sidewalks, rails and bus lanes are no approach for the ego.
VCLASS = "passenger"
#: How far upstream and downstream paths are searched beyond what the scenario needs (m): listing shows more room.
SEARCH_EXTRA_M = 40.0
_SAMPLE_STEP_M = 0.5
"""Grid of front positions the safety box is first searched on; a body is 5 m long, so none slips through."""
_CACHE_VERSION = "sites-2"


class SiteError(ValueError):
    """A site, edge or junction is unknown or unfit; the message names it."""


@dataclass(frozen=True)
class CarPath:
    """One car's way through a site, in route coordinates (m from the start of ``edges[0]``)."""

    edges: tuple[str, ...]
    lanes: tuple[int, ...]
    """Lane index on each edge."""
    edge_start_m: tuple[float, ...]
    """Route coordinate of each edge's start (the internal lanes before it counted)."""
    edge_length_m: tuple[float, ...]
    stop_m: float
    """The stop line: the end of the approach lane."""
    approach: int
    """Index in ``edges`` of the approach edge (the stop line is at its end)."""
    box_m: tuple[float, float] = (math.nan, math.nan)
    """Front-bumper coordinates from which the body overlaps the safety box, and after which it has left it."""
    crossing_m: tuple[float, float] = (math.nan, math.nan)
    """The same for the junction's own outline (no safety distance)."""
    conflict_m: float = math.nan
    """Where this path first meets the other car's (intersection kind), from the start of ``edges[0]``."""
    zone_m: tuple[float, float] = (math.nan, math.nan)
    """The conflict zone's stretch (intersection kind): front coordinates from which the body, lengthened by the
    safety distance at both ends, overlaps the other car's corridor, and after which it has left it
    (:mod:`abts.world.conflict`); (nan, nan) where the two paths never come that close."""
    contact_m: tuple[float, float] = (math.nan, math.nan)
    """The same for the body itself, not lengthened: while both cars are in their contact stretches, they touch
    (the judge of ``[episode] collision_at = "contact"``, derived only for a scenario judged so); (nan, nan) where the
    paths never meet, or for a scenario judged within the safety distance."""

    @property
    def run_up_m(self) -> float:
        """Distance from the start of the path to the stop line: the largest approach distance it holds."""
        return self.stop_m

    @property
    def exit_m(self) -> float:
        """Distance from the stop line to the end of the path."""
        return self.edge_start_m[-1] + self.edge_length_m[-1] - self.stop_m

    def depart(self, distance_m: float) -> tuple[int, float]:
        """(edge index, lane position) of a front bumper ``distance_m`` before the stop line.

        Raises :class:`SiteError` when that point lies inside an upstream junction (no car
        can be inserted there) or before the run-up.
        """
        s = self.stop_m - distance_m
        if s < 0:
            raise SiteError(
                f"{distance_m:g} m is beyond the run-up of {self.run_up_m:.1f} m before the stop line "
                f"of '{self.edges[self.approach]}'"
            )
        for index in range(self.approach, -1, -1):
            start, length = self.edge_start_m[index], self.edge_length_m[index]
            if start <= s <= start + length:
                return index, s - start
            if s > start + length:
                gap = (self.stop_m - start - length, self.stop_m - self.edge_start_m[index + 1])
                raise SiteError(
                    f"{distance_m:g} m before the stop line of '{self.edges[self.approach]}' lies inside the "
                    f"junction between '{self.edges[index]}' and '{self.edges[index + 1]}' "
                    f"({gap[1]:.2f}–{gap[0]:.2f} m); no car can start there"
                )
        raise SiteError(f"{distance_m:g} m: no edge holds it")  # unreachable: s ≥ 0 lies on some edge or gap

    def placeable(self, distance_m: float) -> bool:
        try:
            self.depart(distance_m)
        except SiteError:
            return False
        return True


@dataclass(frozen=True)
class Site:
    """Where one episode happens: the ego's approach and, for the intersection kind, the foe's."""

    junction: str
    junction_type: str
    ego_from: str
    ego_to: str
    ego: CarPath
    foe_from: str | None = None
    foe_to: str | None = None
    foe: CarPath | None = None
    tls: str | None = None
    """The junction's traffic light, if any: at run time the ego gets green and the foe red."""
    ego_link: int = -1
    """The ego's connection's index in the traffic light's state string (-1: none)."""
    foe_link: int = -1
    target_m: float = math.nan
    """The static kinds: route coordinate of the obstacle, the stop line or the stopped car's rear bumper."""
    target_xy: tuple[float, float] = (math.nan, math.nan)
    """... and where it is (SUMO coordinates, m)."""
    footprint: frozenset = field(default=frozenset(), compare=False)
    """Edges, junctions and traffic lights both cars may use: copies whose footprints are disjoint cannot meet."""
    walk: object = None
    """The pedestrian kind: the street's footpaths and walking line (:class:`abts.world.pedestrian.WalkSite`)."""

    @property
    def key(self) -> tuple:
        return (self.junction, self.ego_from, self.ego_to, self.foe_from, self.foe_to)

    def label(self) -> str:
        ego = f"{self.ego_from}→{self.ego_to}"
        return f"{self.junction}: {ego}" + (f" × {self.foe_from}→{self.foe_to}" if self.foe_from else "")


SITE_COLUMNS = ("junction", "ego_from", "ego_to", "foe_from", "foe_to")
"""Case keys that name a site (the static kinds use the first three)."""


def site_columns(kind: str) -> tuple[str, ...]:
    return SITE_COLUMNS if kind == "intersection" else SITE_COLUMNS[:3]


# -- geometry --------------------------------------------------------------------------------


def _overlap_interval(
    line: Polyline, poly, margin_m: float, length_m: float, width_m: float, lo: float, hi: float
) -> tuple[float, float]:
    """Front coordinates (first, last) at which the body is within ``margin_m`` of the polygon, to ~1e-5 m."""

    def touches(s):
        return (
            distance_to_polygon(bodies(line, s, length_m, width_m), poly) < margin_m + 1e-12
            if margin_m > 0
            else distance_to_polygon(bodies(line, s, length_m, width_m), poly) <= 0.0
        )

    return first_and_last(touches, lo, hi, _SAMPLE_STEP_M)


# -- paths over the network ------------------------------------------------------------------


def _is_normal(edge) -> bool:
    return edge.getFunction() == ""


def _via_lanes(net, connection) -> list:
    """The internal lanes a connection drives through, in order (a turn may pass an internal junction)."""
    lanes, via = [], connection.getViaLaneID()
    while via:
        lane = net.getLane(via)
        lanes.append(lane)
        onward = lane.getOutgoing()
        via = onward[0].getViaLaneID() if onward else ""
    return lanes


def _prefer(connections):
    """Straight first, then the rest by id: a deterministic, natural continuation."""
    rank = {"s": 0, "R": 1, "L": 1, "r": 2, "l": 2, "t": 9}
    return sorted(connections, key=lambda c: (rank.get(c.getDirection(), 3), c.getTo().getID(), c.getToLane().getIndex()))


def _onward(connection, used: set) -> bool:
    """A connection a path may take: no turnaround, no edge or junction it has already been through."""
    upstream, downstream = connection.getFrom(), connection.getTo()
    return (
        _is_normal(upstream)
        and _is_normal(downstream)
        and connection.getDirection() != "t"
        and connection.getFromLane().allows(VCLASS)
        and connection.getToLane().allows(VCLASS)
        and not {upstream.getID(), downstream.getID(), upstream.getToNode().getID()} & used
    )


def _upstream(lane, need_m: float, used: set) -> list:
    """Connections leading into ``lane`` from upstream, in driving order, covering ``need_m`` if the network allows."""
    chain, total = [], 0.0
    while total < need_m:
        incoming = [c for c in lane.getIncomingConnections() if _onward(c, used - {lane.getEdge().getID()})]
        if not incoming:
            break
        # Of the lanes that lead here, one whose only link onto this edge leads to this lane (SUMO follows it here).
        incoming = [
            c for c in _prefer(incoming) if sum(1 for o in c.getFromLane().getOutgoing() if o.getTo() == lane.getEdge()) == 1
        ] or _prefer(incoming)
        connection = incoming[0]
        chain.insert(0, connection)
        used |= {connection.getFrom().getID(), connection.getFrom().getToNode().getID()}
        lane = connection.getFromLane()
        total += lane.getLength()
    return chain


def _downstream(lane, need_m: float, used: set, budget: int = 400) -> list:
    """Connections onward from ``lane``, in driving order, covering ``need_m`` if the network allows.

    Depth first, straight ahead first, backing out of dead ends (``budget`` expansions at most); without a
    way long enough, the longest found.
    """
    best: list = []
    best_m = -1.0
    expansions = 0

    def walk(lane, chain, total, used):
        nonlocal best, best_m, expansions
        if total > best_m:
            best, best_m = list(chain), total
        if total >= need_m or expansions >= budget:
            return total >= need_m
        for connection in _prefer([c for c in lane.getOutgoing() if _onward(c, used - {lane.getEdge().getID()})]):
            expansions += 1
            nxt = connection.getToLane()
            step = {connection.getTo().getID(), lane.getEdge().getToNode().getID()}
            chain.append(connection)
            if walk(nxt, chain, total + nxt.getLength(), used | step):
                return True
            chain.pop()
        return False

    walk(lane, [], 0.0, set(used))
    return best


def _build_path(net, connection, run_up_m: float, exit_m: float):
    """The lane path through ``connection`` with up to ``run_up_m`` before and ``exit_m`` after the junction.

    Returns (CarPath without box values, polyline, junction ids on the way).
    """
    approach_lane, out_lane = connection.getFromLane(), connection.getToLane()
    junction = approach_lane.getEdge().getToNode().getID()
    used = {approach_lane.getEdge().getID(), out_lane.getEdge().getID(), junction}
    before = _upstream(approach_lane, run_up_m, used)
    after = _downstream(out_lane, exit_m, used)
    joins = [*before, connection, *after]
    lanes = [joins[0].getFromLane(), *[c.getToLane() for c in joins]]
    edges, indices, starts, lengths, pieces, junctions = [], [], [], [], [], set()
    s = 0.0
    for k, lane in enumerate(lanes):
        edges.append(lane.getEdge().getID()), indices.append(lane.getIndex())
        starts.append(s), lengths.append(lane.getLength())
        pieces.append((s, lane.getLength(), lane.getShape()))
        s += lane.getLength()
        if k < len(joins):
            junctions.add(lane.getEdge().getToNode().getID())
            for via in _via_lanes(net, joins[k]):
                pieces.append((s, via.getLength(), via.getShape()))
                s += via.getLength()
    approach = len(before)
    path = CarPath(tuple(edges), tuple(indices), tuple(starts), tuple(lengths), starts[approach] + lengths[approach], approach)
    return path, Polyline(pieces), junctions


def _outline(net, node, connections) -> list:
    """The junction's outline; for a junction without one, the box around its connections' internal lanes."""
    shape = [tuple(p[:2]) for p in node.getShape()]
    if len(shape) >= 3:
        return shape
    pts = [p for c in connections for lane in _via_lanes(net, c) for p in lane.getShape()] or [node.getCoord()]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    pad = 1.6  # about half a lane
    return [
        (min(xs) - pad, min(ys) - pad),
        (max(xs) + pad, min(ys) - pad),
        (max(xs) + pad, max(ys) + pad),
        (min(xs) - pad, max(ys) + pad),
    ]


def _with_geometry(path: CarPath, line: Polyline, outline, margin_m: float, length_m: float, width_m: float) -> CarPath:
    lo = max(path.stop_m - margin_m - 10.0, 0.0)  # a junction's outline starts at its stop lines
    hi = min(path.edge_start_m[path.approach + 1] + length_m + margin_m + 10.0, path.edge_start_m[-1] + path.edge_length_m[-1])
    box = _overlap_interval(line, outline, margin_m, length_m, width_m, lo, hi)
    crossing = _overlap_interval(line, outline, 0.0, length_m, width_m, lo, hi)
    return CarPath(**{**asdict(path), "box_m": box, "crossing_m": crossing})


def _conflict(line_a: Polyline, path_a: CarPath, line_b: Polyline, path_b: CarPath) -> tuple[float, float]:
    """Route coordinates on each path where their centre lines first come closest inside the junction."""

    def inner(line, path):
        lo, hi = path.stop_m, path.edge_start_m[path.approach + 1]
        s = np.linspace(lo, hi, max(int((hi - lo) / 0.1), 2))
        x, y, _ = line.at(s)
        return s, x, y

    sa, xa, ya = inner(line_a, path_a)
    sb, xb, yb = inner(line_b, path_b)
    d = np.hypot(xa[:, None] - xb[None, :], ya[:, None] - yb[None, :])
    close = np.argwhere(d <= d.min() + 0.05)
    i, j = close[np.argmin(sa[close[:, 0]])]
    return float(sa[i]), float(sb[j])


# -- site derivation -------------------------------------------------------------------------


@dataclass(frozen=True)
class Needs:
    """What a scenario asks of a site's paths (m)."""

    kind: str
    run_up_m: float
    """Front bumper to stop line at the farthest case distance, plus a car length."""
    exit_m: float
    """How far past the stop line paths are searched: what a car at the top case speed drives in an episode."""
    safety_distance_m: float
    length_m: float
    width_m: float
    ego_to_stop_m: tuple[float, float] = (0.0, 0.0)
    """The range of the ego's front bumper to its stop line (m) the scenario's cases start at."""
    foe_to_stop_m: tuple[float, float] | None = None
    foe_size_m: tuple[float, float] | None = None
    """The crossing road user's (length, width) when it is no car of the ego's size (:mod:`abts.world.targets`)."""
    contact: bool = False
    """The scenario judges collisions at contact: derive each path's contact stretch too (:attr:`CarPath.contact_m`)."""

    @property
    def foe_size(self) -> tuple[float, float]:
        """The crossing road user's (length, width) (m): a car like the ego's unless ``foe_size_m`` says otherwise."""
        return self.foe_size_m or (self.length_m, self.width_m)


def needs_of(scenario, target: str | None = None) -> Needs:
    """What ``scenario``'s cases ask of a site; ``target``: the intersection's crossing road user when it is a
    motorcycle or a bicycle (:data:`abts.world.targets.CROSSING`), whose size shapes the conflict zone."""
    c, e, v = scenario.cases, scenario.episode, scenario.vehicle
    distance = c.obstacle_distance[1] if scenario.is_static else max(c.ego_distance[1], c.foe_distance[1])
    top_speed = c.ego_speed[1] if scenario.is_static else max(c.ego_speed[1], c.foe_speed[1])
    # A car holding the top case speed from the nearest start stays on its path for the whole episode (an ego
    # that speeds up beyond it ends its episode at the path's end: :mod:`abts.world.stepper`).
    nearest = c.obstacle_distance[0] if scenario.is_static else min(c.ego_distance[0], c.foe_distance[0])
    exit_m = 0.0 if scenario.kind == "static_obstacle" else max(top_speed * e.time_limit_s - nearest, 0.0)
    if scenario.is_static:  # a stopped car waits with its front bumper on the stop line
        extra = v.length_m if scenario.kind == "static_obstacle" else 0.0
        ego_range, foe_range = tuple(d + extra for d in c.obstacle_distance), None
    else:
        ego_range, foe_range = c.ego_distance, c.foe_distance
    foe_size = None if target is None else (targets.length_m(scenario, target), targets.width_m(scenario, target))
    return Needs(
        scenario.kind,
        distance + v.length_m,
        exit_m,
        e.safety_distance_m,
        v.length_m,
        v.width_m,
        ego_range,
        foe_range,
        foe_size,
        e.collision_at == "contact",
    )


def _passenger_connections(node):
    return [
        c
        for c in node.getConnections()
        if _is_normal(c.getFrom())
        and _is_normal(c.getTo())
        and c.getFromLane().allows(VCLASS)
        and c.getToLane().allows(VCLASS)
        and c.getDirection() != "t"
    ]


def _centre_line(net, connection) -> np.ndarray:
    """A connection's centre line through the junction: its internal lanes, else (a network built without internal
    links) the straight gap from the end of its approach lane to the start of its outgoing lane."""
    points = [p[:2] for lane in _via_lanes(net, connection) for p in lane.getShape()]
    if len(points) < 2:
        points = [connection.getFromLane().getShape()[-1][:2], connection.getToLane().getShape()[0][:2]]
    return np.asarray(points, float)


def _polyline_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Least distance between two polylines (m); 0 where they cross."""
    ax, ay, bx, by = (v[:, None] for v in (a[:-1, 0], a[:-1, 1], a[1:, 0], a[1:, 1]))
    px, py, qx, qy = (v[None, :] for v in (b[:-1, 0], b[:-1, 1], b[1:, 0], b[1:, 1]))
    return float(segment_distance(ax, ay, bx, by, px, py, qx, qy).min())


def _junction_foes(node, link_a: int, link_b: int) -> bool | None:
    """The junction's own answer, from its ``<request>`` rows; None for a link without one.

    SUMO writes no ``<request>`` for an ``unregulated`` junction (netconvert builds no right-of-way logic there),
    and sumolib's ``areFoes`` then raises KeyError.
    """
    try:
        return node.areFoes(link_a, link_b)
    except KeyError:
        return None


def _conflicting_pairs(net, node, connections, width_m: float):
    """(ego connection, foe connection) pairs from different approaches that conflict, merges left out.

    The junction's ``<request>`` bits say which conflict; where it has none, two connections conflict when their
    centre lines come closer than ``width_m`` (a car's width): two cars driving them could touch.  On the junctions
    that do have ``<request>`` rows this geometric rule gives their answer for 99 % of such pairs
    (docs/experiments.md).
    """
    index = {id(c): node.getLinkIndex(c) for c in connections}
    lines = {}

    def line(connection):
        if id(connection) not in lines:
            lines[id(connection)] = _centre_line(net, connection)
        return lines[id(connection)]

    pairs = {}
    for a in connections:
        for b in connections:
            if a.getFrom() == b.getFrom() or a.getTo() == b.getTo() or index[id(a)] < 0 or index[id(b)] < 0:
                continue
            foes = _junction_foes(node, index[id(a)], index[id(b)])
            if foes is None:
                foes = _polyline_gap(line(a), line(b)) < width_m
            if not foes:
                continue
            key = (a.getFrom().getID(), a.getTo().getID(), b.getFrom().getID(), b.getTo().getID())
            pairs.setdefault(key, (a, b))  # the lowest lanes of each approach (connections come in lane order)
    return pairs


def derive_sites(net_path: str | Path, needs: Needs, junctions=None, fixed=None) -> list[Site]:
    """Every site of the network for ``needs.kind`` (or only at ``junctions``), in a stable order.

    ``fixed``: [(junction, ego_from, ego_to, foe_from, foe_to)] to build exactly these (abts's own networks).
    """
    import sumolib  # imported here: reading a cached site list needs no sumolib

    net = sumolib.net.readNet(str(net_path), withInternal=True)
    sites = []
    wanted = None if junctions is None else set(junctions)
    for node in sorted(net.getNodes(), key=lambda n: n.getID()):
        if node.getType() in ("internal", "dead_end") or (wanted is not None and node.getID() not in wanted):
            continue
        connections = _passenger_connections(node)
        if fixed is not None:
            chosen = _fixed_at(node, connections, fixed, needs.kind)
        elif needs.kind == "intersection":
            chosen = list(_conflicting_pairs(net, node, connections, needs.width_m).values())
        else:
            chosen = _approaches(connections)
        memo = {}
        for pair in chosen:
            site = _site(net, node, connections, pair, needs, memo)
            if site is not None:
                sites.append(site)
    return sites


def why_no_sites(net_path: str | Path, needs: Needs) -> str:
    """Why :func:`derive_sites` finds no site on a network, in one clause: the first of its steps nothing passes.

    The network is read again (only asked when there is no site, so the site cache keeps its format).
    """
    import sumolib

    net = sumolib.net.readNet(str(net_path), withInternal=True)
    nodes = [n for n in net.getNodes() if n.getType() not in ("internal", "dead_end")]
    if not nodes:
        return "it has no junction but dead ends" if net.getNodes() else "it has no junction"
    driven = [(n, cs) for n in nodes if (cs := _passenger_connections(n))]
    if not driven:
        return f"passenger cars may drive through none of its {len(nodes)} junctions"
    if needs.kind != "intersection":  # each approach passenger cars drive is a site of the static kinds
        return f"its {len(driven)} junctions passenger cars drive through give no {needs.kind} site"
    crossings = [(n, cs) for n, cs in driven if len({c.getFrom().getID() for c in cs}) >= 2]
    if not crossings:
        return f"none of the {len(driven)} junctions passenger cars drive through has two approaches"
    pairs = sum(len(_conflicting_pairs(net, n, cs, needs.width_m)) for n, cs in crossings)
    if not pairs:
        return (
            f"at none of its {len(crossings)} junctions with two or more approaches does a path conflict with one "
            "from another approach (merges and forks only)"
        )
    return f"none of its {pairs} pairs of conflicting paths reaches the junction's outline"


def _approaches(connections):
    """One connection per approach edge for the static kinds (its natural continuation)."""
    by_from = {}
    for c in _prefer(connections):
        by_from.setdefault(c.getFrom().getID(), c)
    return [(c, None) for _, c in sorted(by_from.items())]


def _fixed_at(node, connections, fixed, kind):
    chosen = []
    for junction, ego_from, ego_to, foe_from, foe_to in fixed:
        if junction != node.getID():
            continue
        find = lambda f, t: next((c for c in connections if c.getFrom().getID() == f and c.getTo().getID() == t), None)  # noqa: E731
        chosen.append((find(ego_from, ego_to), find(foe_from, foe_to) if kind == "intersection" else None))
    return chosen


def _site(net, node, connections, pair, needs: Needs, memo: dict) -> Site | None:
    ego_conn, foe_conn = pair
    if ego_conn is None or (needs.kind == "intersection" and foe_conn is None):
        return None
    ego_size = (needs.length_m, needs.width_m)
    ego, ego_line, ego_nodes = _path_for(net, node, connections, ego_conn, needs, memo, ego_size)
    footprint = set(ego.edges) | ego_nodes | {node.getID()}
    tls = (node.getType().startswith("traffic_light") and ego_conn.getTLSID()) or None
    values = dict(
        junction=node.getID(),
        junction_type=node.getType(),
        ego_from=ego_conn.getFrom().getID(),
        ego_to=ego_conn.getTo().getID(),
        tls=tls,
        ego_link=ego_conn.getTLLinkIndex() if tls else -1,
    )
    if needs.kind != "intersection":
        # The stop line; a stopped car waits at it, its front bumper on the line.
        target = ego.stop_m - (needs.length_m if needs.kind == "static_obstacle" else 0.0)
        x, y, _ = ego_line.at(target)
        return Site(**values, ego=ego, target_m=target, target_xy=(float(x[0]), float(y[0])), footprint=frozenset(footprint))
    foe, foe_line, foe_nodes = _path_for(net, node, connections, foe_conn, needs, memo, needs.foe_size)
    if math.isnan(ego.box_m[0]) or math.isnan(foe.box_m[0]):
        return None  # a path that never touches the junction's outline: no safety box to judge
    ego_conflict, foe_conflict = _conflict(ego_line, ego, foe_line, foe)
    ego_zone, foe_zone = conflict_stretches(ego_line, ego, foe_line, foe, ego_size, needs.foe_size, needs.safety_distance_m)
    ego_contact = foe_contact = (math.nan, math.nan)
    if needs.contact:  # only a scenario judged at contact reads them (they cost about half the zone's search again)
        ego_contact, foe_contact = conflict_stretches(ego_line, ego, foe_line, foe, ego_size, needs.foe_size, 0.0)
    ego = CarPath(**{**asdict(ego), "conflict_m": ego_conflict, "zone_m": ego_zone, "contact_m": ego_contact})
    foe = CarPath(**{**asdict(foe), "conflict_m": foe_conflict, "zone_m": foe_zone, "contact_m": foe_contact})
    footprint |= set(foe.edges) | foe_nodes | ({tls} if tls else set())
    return Site(
        **values,
        ego=ego,
        foe_from=foe_conn.getFrom().getID(),
        foe_to=foe_conn.getTo().getID(),
        foe=foe,
        foe_link=foe_conn.getTLLinkIndex() if tls else -1,
        footprint=frozenset(footprint),
    )


def _path_for(net, node, connections, connection, needs: Needs, memo: dict, size: tuple[float, float]):
    """A connection's path with its safety-box coordinates for a road user of ``size`` (length, width; m), built
    once per connection and size."""
    key = (id(connection), size)
    if key not in memo:
        path, line, nodes = _build_path(net, connection, needs.run_up_m + SEARCH_EXTRA_M, needs.exit_m)
        if needs.kind == "intersection":
            outline = _outline(net, node, connections)
            path = _with_geometry(path, line, outline, needs.safety_distance_m, *size)
        memo[key] = (path, line, nodes)
    return memo[key]


# -- cache -----------------------------------------------------------------------------------


def cache_dir() -> Path:
    base = os.environ.get("ABTS_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"), "abts")
    return Path(base)


def read_net_bytes(path: Path) -> bytes:
    data = path.read_bytes()
    return gzip.decompress(data) if data[:2] == b"\x1f\x8b" else data


def _to_json(site: Site) -> dict:
    values = asdict(site)
    values["footprint"] = sorted(site.footprint)
    return values


def _from_json(values: dict) -> Site:
    def path(p):
        return None if p is None else CarPath(**{k: tuple(v) if isinstance(v, list) else v for k, v in p.items()})

    return Site(
        **{
            **values,
            "ego": path(values["ego"]),
            "foe": path(values["foe"]),
            "target_xy": tuple(values["target_xy"]),
            "footprint": frozenset(values["footprint"]),
        }
    )


def network_sites(net_path: str | Path, needs: Needs, fixed=None) -> list[Site]:
    """Every site of a network, derived once and then read from the cache (``$ABTS_CACHE`` or ``~/.cache/abts``)."""
    net_path = Path(net_path)
    code = Path(__file__).read_bytes()
    key = hashlib.sha256(read_net_bytes(net_path) + code + repr((asdict(needs), fixed, _CACHE_VERSION)).encode()).hexdigest()[
        :20
    ]
    cached = cache_dir() / "sites" / f"{key}.json"
    if cached.is_file():
        try:
            return [_from_json(v) for v in json.loads(cached.read_text())]
        except (ValueError, KeyError, TypeError):
            pass  # a damaged cache entry is derived again
    sites = derive_sites(net_path, needs, fixed=fixed)
    cached.parent.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps([_to_json(s) for s in sites]))
    os.replace(tmp, cached)
    return sites


#: A path must go on this far past the far side of the safety box (m): a car reaching its path's end has long
#: left the junction (the ego's episode ends there, the foe stops: :mod:`abts.world.stepper`).
EXIT_BEYOND_BOX_M = 20.0


def usable(site: Site, needs: Needs) -> str:
    """'' if a site has the run-up and exit the scenario needs, else why not."""
    for name, path in (("ego", site.ego), ("foe", site.foe)):
        if path is None:
            continue
        if path.run_up_m + 1e-9 < needs.run_up_m:
            return f"{name} run-up {path.run_up_m:.1f} m < {needs.run_up_m:.1f} m"
        if site.foe is not None and math.isnan(path.zone_m[0]):
            return "the two paths never come within a car's width of each other: no conflict zone"
        if site.foe is not None and needs.contact and math.isnan(path.contact_m[0]):
            return "the two bodies never touch, only their lengthened ones: no contact stretch to judge a collision at"
        need = 0.0 if math.isnan(path.box_m[1]) else path.box_m[1] - path.stop_m + EXIT_BEYOND_BOX_M
        if path.exit_m + 1e-9 < need:
            return f"{name} exit {path.exit_m:.1f} m < {need:.1f} m"
        low, high = needs.ego_to_stop_m if name == "ego" else needs.foe_to_stop_m
        starts = np.linspace(low, high, 41) if high > low else [low]
        if not any(path.placeable(float(d)) for d in starts):
            return f"{name} start {low:g}–{high:g} m lies inside an upstream junction"
    return ""


def disjoint_sites(sites: list[Site], count: int) -> list[int]:
    """Indices of up to ``count`` sites whose footprints do not touch (greedy, in order)."""
    chosen, taken = [], set()
    for index, site in enumerate(sites):
        if not (site.footprint & taken):
            chosen.append(index)
            taken |= site.footprint
            if len(chosen) == count:
                break
    return chosen
