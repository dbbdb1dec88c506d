"""Exact distances between piecewise-linear trajectories over continuous time.

Between two consecutive breakpoints of either trajectory both move linearly, so their
difference D(s) = D0 + s W is linear too and |D(s)| is minimised in closed form at
s* = clamp(-D0.W / W.W, 0, 1). Nothing is sampled: the paper checks only the union of the
timestamps, which misses a closest approach inside an interval (two UAVs crossing mid-segment).
After its last time a trajectory holds its last point.
"""
from __future__ import annotations

import math

import numpy as np


def _relative(ta, xa, tb, xb, t_from: float, t_to: float | None):
    """Both trajectories at the union of their breakpoints within [t_from, t_to] (t_to defaults
    to the later end time); returns times, positions of a, positions of b."""
    ta = np.asarray(ta, dtype=float)
    tb = np.asarray(tb, dtype=float)
    xa = np.asarray(xa, dtype=float).reshape(-1, 2)
    xb = np.asarray(xb, dtype=float).reshape(-1, 2)
    if t_to is None:
        t_to = max(float(ta[-1]), float(tb[-1]), t_from)
    times = np.union1d(ta, tb)
    times = times[(times > t_from) & (times < t_to)]
    times = np.concatenate([[t_from], times, [t_to]]) if t_to > t_from else np.array([t_from])
    pa = np.stack([np.interp(times, ta, xa[:, 0]), np.interp(times, ta, xa[:, 1])], axis=1)
    pb = np.stack([np.interp(times, tb, xb[:, 0]), np.interp(times, tb, xb[:, 1])], axis=1)
    return times, pa, pb


def min_separation(ta, xa, tb, xb, t_from: float = 0.0, t_to: float | None = None):
    """(distance, time, position a, position b) of the closest approach over [t_from, t_to].

    ``t_to`` defaults to the later of the two end times (after which nothing moves).
    """
    times, pa, pb = _relative(ta, xa, tb, xb, t_from, t_to)
    d = pa - pb
    if len(times) == 1:
        return float(math.hypot(*d[0])), float(times[0]), pa[0], pb[0]
    d0 = d[:-1]
    w = d[1:] - d[:-1]
    ww = np.einsum("ij,ij->i", w, w)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(ww > 0, -np.einsum("ij,ij->i", d0, w) / ww, 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = d0 + s[:, None] * w
    dist = np.hypot(closest[:, 0], closest[:, 1])
    k = int(np.argmin(dist))
    t = float(times[k] + s[k] * (times[k + 1] - times[k]))
    va = pa[k] + s[k] * (pa[k + 1] - pa[k])
    vb = pb[k] + s[k] * (pb[k + 1] - pb[k])
    return float(dist[k]), t, va, vb


def violation_intervals(ta, xa, tb, xb, d_min: float, t_from: float = 0.0, t_to: float | None = None,
                        tol: float = 1e-9) -> list[tuple[float, float]]:
    """The time intervals over which the two are closer than ``d_min - tol`` (merged, sorted)."""
    times, pa, pb = _relative(ta, xa, tb, xb, t_from, t_to)
    d = pa - pb
    lim = d_min - tol
    if len(times) == 1:
        return [(float(times[0]), float(times[0]))] if math.hypot(*d[0]) < lim else []
    d0 = d[:-1]
    w = d[1:] - d[:-1]
    a = np.einsum("ij,ij->i", w, w)
    b = 2.0 * np.einsum("ij,ij->i", d0, w)
    c = np.einsum("ij,ij->i", d0, d0) - lim * lim
    out: list[tuple[float, float]] = []
    for k in np.nonzero((c < 0) | ((a > 0) & (b * b - 4 * a * c > 0)))[0]:
        if a[k] <= 1e-18:
            s0, s1 = (0.0, 1.0) if c[k] < 0 else (1.0, 0.0)
        else:
            disc = math.sqrt(max(b[k] * b[k] - 4 * a[k] * c[k], 0.0))
            s0 = max((-b[k] - disc) / (2 * a[k]), 0.0)
            s1 = min((-b[k] + disc) / (2 * a[k]), 1.0)
        if s1 <= s0:
            continue
        dt = times[k + 1] - times[k]
        lo, hi = float(times[k] + s0 * dt), float(times[k] + s1 * dt)
        if out and lo <= out[-1][1] + 1e-12:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def window_boxes(t, xy, edges: np.ndarray) -> np.ndarray:
    """(K, 4) boxes (x lo, y lo, x hi, y hi) holding the trajectory over each time window
    [edges[k], edges[k + 1]] (it holds its last point after its end). Between breakpoints it
    moves on a straight line, so the box of its positions at the window's ends and at the
    breakpoints inside holds the whole piece."""
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    pe = np.stack([np.interp(edges, t, xy[:, 0]), np.interp(edges, t, xy[:, 1])], axis=1)
    lo = np.minimum(pe[:-1], pe[1:])
    hi = np.maximum(pe[:-1], pe[1:])
    inner = (t > edges[0]) & (t < edges[-1])
    k = np.clip(np.searchsorted(edges, t[inner], side="right") - 1, 0, len(edges) - 2)
    np.minimum.at(lo, k, xy[inner])
    np.maximum.at(hi, k, xy[inner])
    return np.concatenate([lo, hi], axis=1)


def pair_lower_bounds(trajectories: list, until_first_arrival: bool = False, windows: int = 64) -> np.ndarray:
    """(n, n) numbers no larger than ``min_separation`` of each pair of trajectories (t, xy),
    for a caller that needs the exact distance only where it can matter: the least gap between
    the two boxes of one time window (``window_boxes``), over ``windows`` windows spanning every
    trajectory. With ``until_first_arrival``, the distance only up to the earlier of the two end
    times counts (``min_separation``'s ``t_to``), so only the windows that begin by then. The
    diagonal is infinite."""
    n = len(trajectories)
    windows = max(4, min(windows, 4_000_000 // max(1, n * n)))  # (n, n, windows) arrays: bounded memory
    end = max([float(np.asarray(t, dtype=float)[-1]) for t, _ in trajectories] + [0.0])
    edges = np.linspace(0.0, end, windows + 1) if end > 0 else np.array([0.0, 0.0])
    boxes = np.stack([window_boxes(t, xy, edges) for t, xy in trajectories]) if n else np.zeros((0, 1, 4))
    lo, hi = boxes[:, None, :, :2], boxes[:, None, :, 2:]
    lo2, hi2 = boxes[None, :, :, :2], boxes[None, :, :, 2:]
    gap = np.maximum(np.maximum(lo - hi2, lo2 - hi), 0.0)  # (n, n, K, 2)
    dist = np.hypot(gap[..., 0], gap[..., 1])
    if until_first_arrival:
        ends = np.array([float(np.asarray(t, dtype=float)[-1]) for t, _ in trajectories])
        first = np.minimum(ends[:, None], ends[None, :])
        dist = np.where(edges[None, None, :-1] <= first[:, :, None], dist, np.inf)
    out = dist.min(axis=2) - 1e-9 * (1.0 + np.abs(boxes).max()) if n else np.zeros((0, 0))
    np.fill_diagonal(out, np.inf)
    return out
