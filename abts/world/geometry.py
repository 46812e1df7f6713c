"""Plane geometry the sites and the conflict zone share: centre lines, car bodies, segment and polygon distances.

Every function works on NumPy arrays that broadcast, so a whole grid of body positions is tested at once.
"""

from __future__ import annotations

import math

import numpy as np


def cross(ax, ay, bx, by):
    """The z component of the cross product (ax, ay) × (bx, by)."""
    return ax * by - ay * bx


def point_segment_distance(px, py, ax, ay, bx, by):
    """Distance from the point (px, py) to the segment from (ax, ay) to (bx, by)."""
    dx, dy = bx - ax, by - ay
    length2 = np.maximum(dx * dx + dy * dy, 1e-18)
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0)
    return np.hypot(px - (ax + t * dx), py - (ay + t * dy))


def segment_distance(ax, ay, bx, by, px, py, qx, qy, touching: bool = False):
    """Distance between the segments a–b and p–q: 0 where they cross (``touching``: where they touch too),
    else the least of the four endpoint-to-segment distances."""
    d1 = cross(bx - ax, by - ay, px - ax, py - ay)
    d2 = cross(bx - ax, by - ay, qx - ax, qy - ay)
    d3 = cross(qx - px, qy - py, ax - px, ay - py)
    d4 = cross(qx - px, qy - py, bx - px, by - py)
    crossing = ((d1 * d2) <= 0) & ((d3 * d4) <= 0) if touching else ((d1 * d2) < 0) & ((d3 * d4) < 0)
    gap = np.minimum.reduce(
        [
            point_segment_distance(ax, ay, px, py, qx, qy),
            point_segment_distance(bx, by, px, py, qx, qy),
            point_segment_distance(px, py, ax, ay, bx, by),
            point_segment_distance(qx, qy, ax, ay, bx, by),
        ]
    )
    return np.where(crossing, 0.0, gap)


def bodies(line, s, length_m: float, width_m: float) -> np.ndarray:
    """Corners (N, 4, 2) of car bodies whose front bumper is at route coordinates ``s`` of ``line`` (anything with
    ``at(s) -> (x, y, heading)``), each a rectangle behind the bumper along the path's heading there."""
    x, y, h = line.at(s)
    c, sn = np.cos(h), np.sin(h)
    nx, ny = -sn * width_m / 2, c * width_m / 2
    rx, ry = x - length_m * c, y - length_m * sn
    return np.stack(
        [
            np.stack([x + nx, y + ny], -1),
            np.stack([x - nx, y - ny], -1),
            np.stack([rx - nx, ry - ny], -1),
            np.stack([rx + nx, ry + ny], -1),
        ],
        axis=1,
    )


def first_and_last(touches, lo: float, hi: float, step: float) -> tuple[float, float]:
    """The first and last coordinate in [lo, hi] where ``touches`` (an array of coordinates → bools) holds, or
    (nan, nan): first on a grid of ``step``, each boundary then refined by three rounds of 40 steps (~1e-5 m)."""
    grid = np.arange(lo, hi + step, step)
    hits = np.flatnonzero(touches(grid))
    if not len(hits):
        return math.nan, math.nan

    def refine(outside, inside):
        for _ in range(3):
            points = np.linspace(outside, inside, 41)
            hit = np.flatnonzero(touches(points))[0]  # inside is a hit, so there is one
            outside, inside = points[max(hit - 1, 0)], points[hit]
        return inside

    first, last = hits[0], hits[-1]
    start = grid[first] if first == 0 else refine(grid[first - 1], grid[first])
    end = grid[last] if last == len(grid) - 1 else refine(grid[last + 1], grid[last])
    return float(start), float(end)


def cumulative_length(points) -> np.ndarray:
    p = np.asarray(points, float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


class Polyline:
    """A path's centre line as a function of route coordinate: (x, y, heading) of the front bumper."""

    def __init__(self, pieces):
        """``pieces``: (route start, lane length, shape points) per lane, in order."""
        xs, ys, ss = [], [], []
        for start, length, shape in pieces:
            arc = cumulative_length(shape)
            scale = length / arc[-1] if arc[-1] > 0 else 0.0  # SUMO maps lane positions onto the shape linearly
            pts = np.asarray(shape, float)
            xs.append(pts[:, 0]), ys.append(pts[:, 1]), ss.append(start + arc * scale)
        self.s, self.x, self.y = (np.concatenate(v) for v in (ss, xs, ys))
        keep = np.concatenate([[True], np.diff(self.s) > 1e-9])
        self.s, self.x, self.y = self.s[keep], self.x[keep], self.y[keep]
        self.heading = np.arctan2(np.diff(self.y), np.diff(self.x))

    def at(self, s):
        s = np.atleast_1d(np.asarray(s, float))
        segment = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.heading) - 1)
        return np.interp(s, self.s, self.x), np.interp(s, self.s, self.y), self.heading[segment]


def inside_polygon(px, py, poly):
    """Point-in-polygon (even-odd rule) for arrays of points against one polygon."""
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    px, py = np.asarray(px)[..., None], np.asarray(py)[..., None]
    crosses = (y1 > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
    return (np.count_nonzero(crosses & (px < x_at), axis=-1) % 2).astype(bool)


def distance_to_polygon(rects: np.ndarray, poly) -> np.ndarray:
    """Distance from each rectangle to the polygon (0 where they overlap)."""
    poly = np.asarray(poly, float)
    corners_in = inside_polygon(rects[..., 0], rects[..., 1], poly).any(axis=1)
    # A polygon vertex inside a (convex) rectangle: on the inner side of all four edges.
    a, b = rects, np.roll(rects, -1, axis=1)
    ex, ey = (b - a)[..., 0][:, :, None], (b - a)[..., 1][:, :, None]
    side = cross(ex, ey, poly[None, None, :, 0] - a[..., 0][:, :, None], poly[None, None, :, 1] - a[..., 1][:, :, None])
    vertex_in = ((side >= 0).all(axis=1) | (side <= 0).all(axis=1)).any(axis=1)
    # Segment pairs: rectangle edges (N, 4) × polygon edges (M).
    p, q = poly, np.roll(poly, -1, axis=0)
    ax, ay, bx, by = (v[:, :, None] for v in (a[..., 0], a[..., 1], b[..., 0], b[..., 1]))
    px, py, qx, qy = (v[None, None, :] for v in (p[:, 0], p[:, 1], q[:, 0], q[:, 1]))
    gap = segment_distance(ax, ay, bx, by, px, py, qx, qy).min(axis=(1, 2))
    return np.where(corners_in | vertex_in, 0.0, gap)
