"""The low level of LRCG-HCBS (paper section 5.1.1): Space-Time A* on an LRCG view.

A state is (vertex, arrival time). From a vertex a UAV either waits ``wait_s`` or follows an
edge at full speed (traversal time = polyline length / speed). A transition is valid only if
its motion keeps at least d_min from every constraint trajectory over the transition's time
interval, computed in closed form (``spacetime.SegmentSet``), never sampled. The goal test
also asks that standing at the goal from then on violates no later constraint.

Obstacles (the constraints of a constraint-tree node, or the other UAVs' paths) come as one
``SegmentSet``.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .refine import GraphView, Move, Vertex
from .solution import TimedPath
from .spacetime import FOREVER_S, SegmentSet

# states at one vertex less than this apart in time count as one (the earlier one can wait)
TIME_BUCKET_S = 0.05


@dataclass
class GraphPath:
    """A low-level result: the vertices visited, when, and the move (None = wait) between them."""

    vertices: list[Vertex]
    times: list[float]
    moves: list[Move | None]

    @property
    def arrival_s(self) -> float:
        return self.times[-1]

    def base_edges(self) -> list[tuple[int, float, float]]:
        """The refinable base edges traversed, with their time intervals (for Algorithm 2)."""
        return [(m.base_edge, self.times[k], self.times[k + 1]) for k, m in enumerate(self.moves)
                if m is not None and m.base_edge is not None]


def motion(m: Move, t0: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and points of following move m from time t0 at full speed."""
    return t0 + m.cum_m / speed, m.points


def to_timed_path(name: str, gp: GraphPath, view: GraphView, speed: float) -> TimedPath:
    """The timed trajectory of a graph path (waits are repeated points)."""
    ts = [gp.times[0]]
    xy = [view.position(gp.vertices[0])]
    for k, m in enumerate(gp.moves):
        if m is None:
            ts.append(gp.times[k + 1])
            xy.append(xy[-1])
            continue
        t, p = motion(m, gp.times[k], speed)
        ts.extend(t[1:])
        xy.extend(p[1:])
    return TimedPath(name, np.array(ts), np.array(xy)).simplified()


def distances_to(view: GraphView, goal: Vertex) -> dict:
    """Graph distance (metres) from every vertex of the view to ``goal`` (Dijkstra)."""
    dist = {goal: 0.0}
    heap = [(0.0, 0, goal)]
    tie = itertools.count(1)
    while heap:
        d, _, v = heapq.heappop(heap)
        if d > dist.get(v, math.inf):
            continue
        for m in view.moves(v):
            nd = d + m.length_m
            if nd < dist.get(m.to, math.inf) - 1e-12:
                dist[m.to] = nd
                heapq.heappush(heap, (nd, next(tie), m.to))
    return dist


@dataclass
class SearchLimits:
    """Budgets of one low-level search."""

    max_expansions: int = 20000
    deadline: float = math.inf  # time.perf_counter() value
    wait_s: float = 0.5


class LowLevel:
    """Space-Time A* for one UAV; obstacles are the constraints it must respect."""

    def __init__(self, speed: float, d_min: float, limits: SearchLimits):
        self.speed = speed
        self.d_min = d_min
        self.limits = limits
        self._h_cache: dict[tuple, dict] = {}

    def heuristic(self, view: GraphView, goal: Vertex) -> dict:
        key = (view.key, goal)
        h = self._h_cache.get(key)
        if h is None:
            h = distances_to(view, goal)
            self._h_cache[key] = h
        return h

    def search(self, view: GraphView, start: Vertex, goal: Vertex, obstacles: SegmentSet,
               t_start: float = 0.0, max_expansions: int | None = None) -> GraphPath | None:
        """The earliest-arriving valid path from start to goal, or None within the budget."""
        budget = self.limits.max_expansions if max_expansions is None else max_expansions
        h = self.heuristic(view, goal)
        if start not in h:
            return None
        v_inv = 1.0 / self.speed
        wait = self.limits.wait_s
        finite = obstacles.t1[obstacles.t1 < FOREVER_S]
        last_obstacle = float(finite.max()) if len(finite) else 0.0
        d_min = self.d_min
        t_max = t_start + 4.0 * h[start] * v_inv + 2.0 * last_obstacle + 60.0
        start_xy = view.position(start)
        if not obstacles.clears(np.array([t_start]), start_xy[None, :], d_min):
            return None
        tie = itertools.count()
        heap = [(t_start + h[start] * v_inv, next(tie), t_start, start, None, None)]
        parents: dict[tuple, tuple] = {}
        closed = set()
        expansions = 0
        while heap:
            f, _, t, v, parent, move = heapq.heappop(heap)
            key = (v, round(t / TIME_BUCKET_S))
            if key in closed:
                continue
            closed.add(key)
            parents[key] = (parent, move, t)
            pos = view.position(v)
            if v == goal and obstacles.clears_standing(pos, t, d_min):
                return _unwind(parents, key)
            expansions += 1
            if expansions > budget or (expansions & 255 == 0 and time.perf_counter() > self.limits.deadline):
                return None
            if t > t_max:
                continue
            tw = t + wait
            if obstacles.clears(np.array([t, tw]), np.stack([pos, pos]), d_min):
                heapq.heappush(heap, (tw + h[v] * v_inv, next(tie), tw, v, key, None))
            for m in view.moves(v):
                hv = h.get(m.to)
                if hv is None:
                    continue
                mt, mxy = motion(m, t, self.speed)
                if (m.to, round(mt[-1] / TIME_BUCKET_S)) in closed:
                    continue
                if obstacles.clears(mt, mxy, d_min):
                    heapq.heappush(heap, (mt[-1] + hv * v_inv, next(tie), float(mt[-1]), m.to, key, m))
        return None


def _unwind(parents: dict, key) -> GraphPath:
    vertices, times, moves = [], [], []
    while key is not None:
        parent, move, t = parents[key]
        vertices.append(key[0])
        times.append(t)
        moves.append(move)
        key = parent
    vertices.reverse()
    times.reverse()
    moves.reverse()
    return GraphPath(vertices, times, moves[1:])
