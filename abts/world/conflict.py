"""The conflict zone of two paths: along each car's path, the stretch where the car can meet the other one.

The paper's safety box is the junction's area widened by the safety distance, so it grows with the junction:
on a wide junction two cars "in the box at once" may be 40 m apart.  The conflict zone asks the question on
the paths themselves (as CommonRoad-RL's conflict zones do on lanelets): the **stretch** of a car's path is
the range of front-bumper route coordinates at which its body, lengthened by the safety distance at both
ends, overlaps the other car's **corridor**: every point within half the other car's width of the other
path's centre line.  Both cars inside their stretches at the same time is a collision.  At a right-angle
crossing the stretch is the car's length, twice the safety distance and the corridor's width long (the other
car's width: a crossing motorcycle's corridor is narrower than a car's, and its own stretch shorter).
"""

from __future__ import annotations

import numpy as np

from abts.world.geometry import bodies, cross, first_and_last, segment_distance

#: Front positions a stretch is first searched on (m); a lengthened body is 15 m long, so none slips through.
_SAMPLE_STEP_M = 0.25
#: How far beyond the junction (m) a corridor and a stretch are sought, beyond the lengthened body's reach.
_REACH_M = 20.0


def centre_segments(line, lo_m: float, hi_m: float) -> np.ndarray:
    """The centre line of ``line`` between route coordinates ``lo_m`` and ``hi_m`` as segments (M, 2, 2)."""
    inner = line.s[(line.s > lo_m) & (line.s < hi_m)]
    x, y, _ = line.at(np.concatenate([[lo_m], inner, [hi_m]]))
    points = np.stack([x, y], -1)
    return np.stack([points[:-1], points[1:]], axis=1)


def rectangle_segment_distance(rects: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance (N,) from each rectangle (N, 4, 2) to the nearest of the segments (M, 2, 2); 0 where one touches."""
    a, b = rects, np.roll(rects, -1, axis=1)
    ax, ay, bx, by = (v[:, :, None] for v in (a[..., 0], a[..., 1], b[..., 0], b[..., 1]))
    px, py, qx, qy = (v[None, None, :] for v in (segments[:, 0, 0], segments[:, 0, 1], segments[:, 1, 0], segments[:, 1, 1]))
    gap = segment_distance(ax, ay, bx, by, px, py, qx, qy, touching=True).min(axis=(1, 2))
    # a segment wholly inside a (convex) rectangle: its first point on the inner side of all four edges
    side = cross(bx - ax, by - ay, px - ax, py - ay)
    inside = ((side >= 0).all(axis=1) | (side <= 0).all(axis=1)).any(axis=1)
    return np.where(inside, 0.0, gap)


def stretch(
    line, lo_m: float, hi_m: float, other: np.ndarray, half_width_m: float, length_m: float, width_m: float, margin_m: float
) -> tuple[float, float]:
    """(first, last) front coordinates in [lo_m, hi_m] at which the body, lengthened by ``margin_m`` at both ends,
    comes within ``half_width_m`` of the centre segments ``other``; (nan, nan) if it never does.
    Boundaries are refined to about 1e-5 m."""

    def touches(s):
        s = np.atleast_1d(np.asarray(s, float))
        lengthened = bodies(line, s + margin_m, length_m + 2 * margin_m, width_m)
        return rectangle_segment_distance(lengthened, other) <= half_width_m

    return first_and_last(touches, lo_m, hi_m, _SAMPLE_STEP_M)


def _window(path, reach_m: float) -> tuple[float, float]:
    """Route coordinates from ``reach_m`` before a path's stop line to ``reach_m`` past its way through the junction."""
    return max(path.stop_m - reach_m, 0.0), path.edge_start_m[path.approach + 1] + reach_m


def conflict_stretches(
    line_a, path_a, line_b, path_b, size_a: tuple[float, float], size_b: tuple[float, float], margin_m: float
):
    """Each path's stretch against the other's corridor: ((a_first, a_last), (b_first, b_last)).  ``size_a``,
    ``size_b``: each car's (length, width) in m; a car's body is its own, the corridor it meets the other car's."""
    sizes = (size_a, size_b)
    windows = [_window(path, length + 2 * margin_m + _REACH_M) for path, (length, _) in zip((path_a, path_b), sizes)]
    centres = [centre_segments(line, *window) for line, window in zip((line_a, line_b), windows)]
    return tuple(
        stretch(line, *window, other, other_width / 2, length, width, margin_m)
        for line, window, other, (length, width), (_, other_width) in zip(
            (line_a, line_b), windows, centres[::-1], sizes, sizes[::-1]
        )
    )
