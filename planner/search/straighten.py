"""Straightening of planned paths (issue 12; not in the paper): fewer, straighter legs.

CDPS picks one point per common chord of the discs along a path, so its paths turn a little at
many chords where one straight leg would do. Each turn is a waypoint, and every waypoint costs
a copter time and tracking error. Here each UAV's timed path is pulled straight where it may
be: from each kept breakpoint, the next kept one is the furthest whose straight motion at
constant velocity from the kept one (the same times at both ends) is certified free of the
inflated obstacles (``ClearanceField.certify_segments``) and keeps d_min from every other UAV's
path as it stands (the compiled check of the search).

What stays: the time of every kept breakpoint, hence every arrival time and the sum of them;
every wait (its two ends are always kept, so a wait never becomes a slow creep that ArduCopter
would fly at its own minimum speed); the speed limit (a chord is never longer than the path it
replaces over the same time). UAVs are straightened one after another, each against the other
UAVs' current paths, so the plan is conflict-free after every step.
"""
from __future__ import annotations

import time

import numpy as np

from ..maps.field import ClearanceField
from ..solution import TimedPath
from .spacetime import FOREVER_S, Pieces, SegmentSet


def anchors(p: TimedPath) -> np.ndarray:
    """Breakpoints that must stay: the ends, and both ends of every wait."""
    keep = np.zeros(len(p.t_s), dtype=bool)
    keep[0] = keep[-1] = True
    still = np.hypot(*np.diff(p.xy_m, axis=0).T) <= 1e-9
    keep[:-1] |= still
    keep[1:] |= still
    return keep


def straightened(p: TimedPath, field_: ClearanceField, others: SegmentSet, d_min: float) -> TimedPath:
    """``p`` with every breakpoint dropped that a straight, steady leg between its kept
    neighbours can replace (see the module docstring)."""
    n = len(p.t_s)
    if n < 3:
        return p
    fixed = anchors(p)
    t, xy = p.t_s, p.xy_m
    kept = [0]
    a = 0
    while a < n - 1:
        # the legs from a to every breakpoint up to the next anchor, certified in one batch
        stop = a + 1 + int(np.argmax(fixed[a + 1:]))
        ends = np.arange(a + 2, stop + 1)
        free = field_.certify_segments(np.repeat(xy[a][None, :], len(ends), axis=0), xy[ends]) if len(ends) else []
        b = a + 1
        for e, ok in zip(ends, free):
            if not ok or not others.clears_pieces(Pieces.of(t[[a, e]], xy[[a, e]]), d_min):
                break
            b = int(e)
        kept.append(b)
        a = b
    if len(kept) == n:
        return p
    return TimedPath(p.name, t[kept], xy[kept])


def straighten(paths: list[TimedPath], field_: ClearanceField, task, deadline: float,
               stats: dict | None = None) -> list[TimedPath]:
    """Every UAV's path straightened in turn against the others (stops at the deadline, with
    the paths straightened so far; ``stats['straightened_uavs']`` says how many were)."""
    paths = list(paths)
    until = (lambda q: q.arrival_s) if task.land_at_goal else (lambda q: FOREVER_S)
    if stats is not None:
        stats["straightened_uavs"] = 0
    for i in range(len(paths)):
        if time.perf_counter() > deadline:
            break
        if stats is not None:
            stats["straightened_uavs"] = i + 1
        others = SegmentSet.from_trajectories([(j, q.t_s, q.xy_m, 0.0, until(q))
                                               for j, q in enumerate(paths) if j != i])
        paths[i] = straightened(paths[i], field_, others, task.d_min_m)
    return paths
