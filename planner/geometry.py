"""Small plane-geometry helpers: circle chords and segment tests."""
from __future__ import annotations

import math

import numpy as np


def cross2(u, v) -> np.ndarray:
    """z component of the cross product of 2-D vectors."""
    u = np.asarray(u)
    v = np.asarray(v)
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def circles_cross(x1, r1: float, x2, r2: float) -> bool:
    """Whether two circles meet in two points (neither inside the other, not apart)."""
    d = math.dist(x1, x2)
    return abs(r1 - r2) < d < r1 + r2


def chord(x1, r1: float, x2, r2: float) -> tuple[np.ndarray, np.ndarray]:
    """(phi_L, phi_R): the common chord's endpoints left and right of the vector x1 -> x2.

    The circles must cross (``circles_cross``).
    """
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    v = x2 - x1
    d = math.hypot(v[0], v[1])
    a = (d * d + r1 * r1 - r2 * r2) / (2.0 * d)
    h = math.sqrt(max(r1 * r1 - a * a, 0.0))
    e = v / d
    foot = x1 + a * e
    left = np.array([-e[1], e[0]])
    return foot + h * left, foot - h * left


def segments_cross(p1, p2, q1, q2) -> bool:
    """Whether segments p1-p2 and q1-q2 properly intersect (touching ends do not count)."""
    d1 = cross2(np.subtract(p2, p1), np.subtract(q1, p1))
    d2 = cross2(np.subtract(p2, p1), np.subtract(q2, p1))
    d3 = cross2(np.subtract(q2, q1), np.subtract(p1, q1))
    d4 = cross2(np.subtract(q2, q1), np.subtract(p2, q1))
    return bool(d1 * d2 < 0 and d3 * d4 < 0)


def polyline_length(points) -> float:
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return 0.0
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())
