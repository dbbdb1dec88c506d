"""Small plane-geometry helpers: circle chords and segment tests."""
from __future__ import annotations

import math

import numpy as np


def cross2(u, v) -> np.ndarray:
    """z component of the cross product of 2-D vectors."""
    u = np.asarray(u)
    v = np.asarray(v)
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def chords(centres: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The common chords of every consecutive pair of circles: (crosses, phi_L, phi_R), arrays
    of n - 1 rows. ``crosses``: the pair meets in two points (neither inside the other, not
    apart); phi_L and phi_R, the chord's endpoints left and right of the vector from the first
    centre to the second, hold only where it does."""
    c = np.asarray(centres, dtype=float)
    r = np.asarray(radii, dtype=float)
    v = c[1:] - c[:-1]
    d = np.hypot(v[:, 0], v[:, 1])
    r1, r2 = r[:-1], r[1:]
    crosses = (np.abs(r1 - r2) < d) & (d < r1 + r2)
    ds = np.where(crosses, d, 1.0)
    a = (ds * ds + r1 * r1 - r2 * r2) / (2.0 * ds)
    h = np.sqrt(np.maximum(r1 * r1 - a * a, 0.0))
    e = v / ds[:, None]
    foot = c[:-1] + a[:, None] * e
    left = np.stack([-e[:, 1], e[:, 0]], axis=1)
    return crosses, foot + h[:, None] * left, foot - h[:, None] * left


def segments_cross_many(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Row by row of four (n, 2) arrays: whether segments p1-p2 and q1-q2 properly intersect
    (touching ends do not count)."""
    d1 = cross2(p2 - p1, q1 - p1)
    d2 = cross2(p2 - p1, q2 - p1)
    d3 = cross2(q2 - q1, p1 - q1)
    d4 = cross2(q2 - q1, p2 - q1)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def segments_cross(p1, p2, q1, q2) -> bool:
    """``segments_cross_many`` of one pair of segments."""
    rows = [np.asarray(x, dtype=float).reshape(1, 2) for x in (p1, p2, q1, q2)]
    return bool(segments_cross_many(*rows)[0])


def polyline_length(points) -> float:
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return 0.0
    if len(pts) == 2:  # most calls (graph moves): numpy's overhead is most of their time
        return math.hypot(pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1])
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())
