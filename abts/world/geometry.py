"""Plane geometry the sites and the conflict zone share: car bodies along a path, and distances between segments.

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
