"""The low level of LRCG-HCBS (paper section 5.1.1): Space-Time A* on an LRCG view.

A state is (vertex, arrival time), kept once per safe interval of the vertex (SIPP). From a
vertex a UAV either waits or follows an edge at full speed (traversal time = polyline length / speed). A transition is valid only if
its motion keeps at least d_min from every constraint trajectory over the transition's time
interval, computed in closed form (``spacetime.SegmentSet``), never sampled. The goal test
also asks that standing at the goal from then on violates no later constraint.

Obstacles (the constraints of a constraint-tree node, or the other UAVs' paths) come as one
``SegmentSet``.

A failed search says why in ``LowLevel.last_reason`` (a ``SearchEnd``): only ``EXHAUSTED``
means that no path exists in the view; ``EXPANSIONS`` and ``TIME`` are budgets, ``HORIZON``
says that the time horizon or the cap on retried departures cut states off.
"""
from __future__ import annotations

import bisect
import heapq
import itertools
import math
import time
from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..graph.refine import GraphView, Move, Vertex
from ..graph.roadmap import Roadmap
from ..solution import TimedPath
from . import sipp
from .spacetime import FOREVER_S, SegmentSet, safe_intervals
from .stop import stop_flag

NO_TAIL = np.zeros(0, dtype=np.int64)  # the compiled search's plain goal test

# how often a blocked departure along one edge is retried, ``wait_s`` apart (one compiled call
# scans them, so a long wait for a crowd to pass costs little)
MAX_DEPARTURE_TRIES = 400



class SearchEnd(str, Enum):
    """Why a low-level search returned no path."""

    EXHAUSTED = "exhausted"  # every reachable state was expanded: there is no path in this view
    EXPANSIONS = "expansions"  # the expansion budget ran out
    TIME = "time"  # the deadline passed
    HORIZON = "horizon"  # the time horizon or the retry cap pruned states (not a proof)


@dataclass
class GraphPath:
    """A low-level result: the vertices visited, when, and the move (None = wait) between them."""

    vertices: list[Vertex]
    times: list[float]
    moves: list[Move | None]
    #: (times, points) of ``to_timed_path`` when the search worked them out already (lattice paths)
    trajectory: tuple[np.ndarray, np.ndarray] | None = None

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
    if gp.trajectory is not None:
        return TimedPath(name, *gp.trajectory).simplified()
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
        self.last_reason: SearchEnd | None = None
        self.expansions = 0  # over all searches, for the statistics
        self.compiled = True  # LRCG views go to the compiled search (``sipp``); False: this Python one
        self._views: dict = {}

    def _compiled_view(self, view, extra):
        if isinstance(view, Roadmap):
            key = (id(view), view.key)
            hit = self._views.get(key)
            if hit is None:
                hit = self._views[key] = sipp.CompiledRoadmap(view, self.speed)
            return hit
        key = (id(view.cache), view.key)
        hit = self._views.get(key)
        if hit is None or any(v not in hit.index for v in extra):
            hit = sipp.CompiledView(view, self.speed, extra, lambda: time.perf_counter() > self.limits.deadline)
            self._views[key] = hit
        return hit

    def _search_compiled(self, view, start, goal, obstacles, t_start: float, budget: int, arrive_by: float):
        """``search`` by the compiled kernel (same rules, see ``sipp``)."""
        try:
            cv = self._compiled_view(view, (start, goal))
        except sipp.Stopped:
            self.last_reason = SearchEnd.TIME
            return None
        s, g = cv.index[start], cv.index[goal]
        h = cv.h_seconds(g)
        if not math.isfinite(h[s]):
            self.last_reason = SearchEnd.EXHAUSTED
            return None
        t_max = t_start + 3.0 * h[s] + 1.5 * obstacles.last_finite_s + 30.0
        status, n, steps = sipp.search(s, g, float(t_start), h, cv.ptr, cv.mv_to, cv.mv_dur, cv.pptr, cv.pieces,
                                       cv.box, cv.pos, obstacles.table, float(self.d_min), float(self.limits.wait_s),
                                       float(t_max), int(budget), int(MAX_DEPARTURE_TRIES), float(FOREVER_S),
                                       NO_TAIL, float(self.speed), stop_flag(self.limits.deadline), float(arrive_by))
        self.expansions += int(n)
        if status == sipp.FOUND:
            self.last_reason = None
            return _steps_to_path(cv, steps)
        self.last_reason = {sipp.EXHAUSTED: SearchEnd.EXHAUSTED, sipp.EXPANSIONS: SearchEnd.EXPANSIONS,
                            sipp.HORIZON: SearchEnd.HORIZON, sipp.TIME: SearchEnd.TIME}[status]
        return None

    def heuristic(self, view: GraphView, goal: Vertex) -> dict:
        key = (view.key, goal)
        h = self._h_cache.get(key)
        if h is None:
            # a search space may know its distances faster than a Python Dijkstra (roadmaps do)
            own = getattr(view, "distances_to", None)
            h = own(goal) if own is not None else distances_to(view, goal)
            self._h_cache[key] = h
        return h

    def search(self, view: GraphView, start: Vertex, goal: Vertex, obstacles: SegmentSet,
               t_start: float = 0.0, max_expansions: int | None = None, h: dict | None = None,
               accept=None, arrive_by: float = math.inf) -> GraphPath | None:
        """The earliest-arriving valid path from start to goal, or None within the budget.

        States are (vertex, safe interval) as in SIPP: standing at a vertex is safe over a set
        of intervals computed in closed form against the obstacles, and only the earliest
        arrival in each interval is kept. A departure is tried at the arrival time; a blocked one
        is queued again ``wait_s`` later (lazily, in f order), and one that would arrive while
        the target is unsafe jumps straight to the target's next safe interval.

        ``h`` (metres to go, per vertex) replaces the graph-distance heuristic, and
        ``accept(vertex, t)`` the goal test (CDPS's arrival criterion); both must come together.
        ``arrive_by``: only a path arriving by then is wanted; the search ends (reason
        ``HORIZON``) as soon as every state left would arrive later (f, a lower bound, is past it).
        """
        budget = self.limits.max_expansions if max_expansions is None else max_expansions
        self.last_reason = SearchEnd.TIME
        if time.perf_counter() > self.limits.deadline:
            return None
        if self.compiled and h is None and accept is None and (hasattr(view, "cache") or isinstance(view, Roadmap)):
            return self._search_compiled(view, start, goal, obstacles, t_start, budget, arrive_by)
        if h is None:
            h = self.heuristic(view, goal)
        self.last_reason = SearchEnd.EXHAUSTED
        if start not in h:
            return None
        v_inv = 1.0 / self.speed
        wait = self.limits.wait_s
        d_min = self.d_min
        last_obstacle = obstacles.last_finite_s
        t_max = t_start + 3.0 * h[start] * v_inv + 1.5 * last_obstacle + 30.0
        safe_cache: dict[Vertex, list[tuple[float, float]]] = {}

        def safe(v):
            iv = safe_cache.get(v)
            if iv is None:
                iv = safe_intervals(obstacles, view.position(v), d_min)
                safe_cache[v] = iv
            return iv

        def interval_at(iv, t):
            k = bisect.bisect_right(iv, (t, math.inf)) - 1
            if k >= 0 and iv[k][0] <= t <= iv[k][1]:
                return k
            return None

        i0 = interval_at(safe(start), t_start)
        if i0 is None:
            return None
        tie = itertools.count()
        # heap entries: (f, tie, t, vertex, interval, move, tries); move None = an arrival state,
        # otherwise a departure along ``move`` tried at time t (waiting at the vertex until then)
        heap = [(t_start + h[start] * v_inv, next(tie), t_start, start, i0, None, 0)]
        best = {(start, i0): t_start}
        parents: dict[tuple, tuple] = {(start, i0): (None, None, t_start, t_start)}
        closed = set()
        expansions = 0
        speed = self.speed
        pruned = False

        def depart(state, m, td, tries, end_v, real_end):
            """Try leaving ``state`` along m at td; on a blocked motion, queue a later try.
            ``real_end``: the end of the safe interval before the time horizon cut it (giving
            up between the two is pruning, not exhaustion)."""
            nonlocal pruned
            cut = end_v < real_end
            w = m.to
            hw = h[w]
            dur = m.length_m * v_inv
            iv_w = safe(w)
            while td <= end_v:
                ta = td + dur
                j = interval_at(iv_w, ta)
                if j is None:  # would arrive while w is unsafe: leave when it is safe again
                    k = bisect.bisect_right(iv_w, (ta, math.inf))
                    if k >= len(iv_w):
                        return
                    td = max(td, iv_w[k][0] - dur) + 1e-9
                    continue
                if (w, j) in closed or best.get((w, j), math.inf) <= ta:
                    td = max(td, iv_w[j][1] - dur) + 1e-6  # aim for w's next safe interval instead
                    continue
                P = m.pieces(speed)
                if obstacles.clears_pieces(P, d_min, td):
                    best[(w, j)] = ta
                    parents[(w, j)] = (state, m, td, ta)
                    heapq.heappush(heap, (ta + hw * v_inv, next(tie), ta, w, j, None, 0))
                    td = max(td, iv_w[j][1] - dur) + 1e-6
                    continue
                # blocked: the next departure that clears, ``wait`` apart, found in one compiled
                # call (the tries between would fail the same check), queued in f order
                # (only while the arrival stays in w's interval j: past it the loop above decides)
                window = min(end_v, iv_w[j][1] - dur)
                left = max(0, min(MAX_DEPARTURE_TRIES - tries, int((window - td) / wait)))
                k = obstacles.first_clear(P, d_min, td + wait, wait, left) if left > 0 else -1
                if k < 0 and tries + left < MAX_DEPARTURE_TRIES and td + (left + 1) * wait <= end_v:
                    k = left  # try again once the arrival falls into w's next interval
                if k >= 0:
                    t_next = td + (k + 1) * wait
                    heapq.heappush(heap, (t_next + dur + hw * v_inv, next(tie), t_next, state[0], state[1],
                                          m, tries + k + 1))
                elif tries + left >= MAX_DEPARTURE_TRIES or (cut and td + (left + 1) * wait <= real_end):
                    pruned = True
                return
            if cut and td <= real_end and td + dur < 0.5 * FOREVER_S:  # (not a jump past w's last interval)
                pruned = True

        while heap:
            f, _, t, v, i, move, tries = heapq.heappop(heap)
            if f > arrive_by:
                self.expansions += expansions
                self.last_reason = SearchEnd.HORIZON
                return None
            state = (v, i)
            expansions += 1
            if expansions > budget:
                self.expansions += expansions
                self.last_reason = SearchEnd.EXPANSIONS
                return None
            if expansions & 63 == 0 and time.perf_counter() > self.limits.deadline:
                self.expansions += expansions
                self.last_reason = SearchEnd.TIME
                return None
            iv_v = safe(v)
            end_v = min(iv_v[i][1], t_max)
            if move is not None:
                depart(state, move, t, tries, end_v, iv_v[i][1])
                continue
            if state in closed:
                continue
            closed.add(state)
            if (v == goal and iv_v[i][1] >= FOREVER_S) if accept is None else accept(v, t):
                self.expansions += expansions
                self.last_reason = None
                return _unwind(parents, state, view)
            for m in view.moves(v):
                if m.to in h:
                    depart(state, m, t, 0, end_v, iv_v[i][1])
        self.expansions += expansions
        self.last_reason = SearchEnd.HORIZON if pruned else SearchEnd.EXHAUSTED
        return None


class _LazyMoves:
    """The moves of a lattice path, made as ``Move`` objects only when asked for (-1: a wait)."""

    def __init__(self, cv, index: np.ndarray):
        self.cv, self.index = cv, index

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int):
        m = int(self.index[k])
        return None if m < 0 else self.cv.moves[m]

    def __iter__(self):
        return (self[k] for k in range(len(self.index)))


def _roadmap_steps_to_path(cv, steps) -> GraphPath:
    """``_steps_to_path`` of a roadmap's search in a few array operations, with the trajectory
    ``to_timed_path`` would make (the same numbers): a lattice path has a move per 0.2 m and
    making each one an object, then a list of points again, was 8 % of an 8-UAV plan's time."""
    rows = steps[1:]
    v = rows[:, 0].astype(np.int64)
    prev_v = np.concatenate([steps[:1, 0].astype(np.int64), v[:-1]])
    prev_arrival = np.concatenate([steps[:1, 3], rows[:-1, 3]])
    wait = rows[:, 2] > prev_arrival + 1e-9
    pos = cv.pos
    # a move starts where the path's time stood: the wait's end, else the last arrival
    start = np.where(wait, rows[:, 2], prev_arrival)
    d = pos[v] - pos[prev_v]
    length = np.array([math.hypot(x, y) for x, y in d.tolist()])  # Move.cum_m's sums
    at = 1 + np.cumsum(1 + wait)  # where each move's arrival goes (entry 0: the start)
    n = int(at[-1]) if len(at) else 1
    t = np.empty(n)
    xy = np.empty((n, 2))
    ts_graph = np.empty(n)
    t[0] = ts_graph[0] = steps[0, 3]
    xy[0] = pos[int(steps[0, 0])]
    t[at - 1], xy[at - 1], ts_graph[at - 1] = start + length / cv.speed, pos[v], rows[:, 3]
    w = at[wait] - 2
    t[w], xy[w], ts_graph[w] = rows[wait, 2], pos[prev_v[wait]], rows[wait, 2]
    vertex = np.empty(n, dtype=np.int64)
    vertex[0] = int(steps[0, 0])
    vertex[at - 1] = v
    vertex[w] = prev_v[wait]
    move = np.full(n - 1, -1, dtype=np.int64)
    move[at - 2] = rows[:, 1].astype(np.int64)
    return GraphPath(vertex.tolist(), ts_graph.tolist(), _LazyMoves(cv, move), (t, xy))


def _steps_to_path(cv, steps) -> GraphPath:
    """A GraphPath from the compiled search's steps (vertex, move, t_depart, t_arrive)."""
    if isinstance(cv, sipp.CompiledRoadmap):
        return _roadmap_steps_to_path(cv, steps)
    vertices = [cv.vertices[int(steps[0, 0])]]
    times = [float(steps[0, 3])]
    moves: list = []
    for row in steps[1:]:
        v, m, t_depart, t_arrive = int(row[0]), int(row[1]), float(row[2]), float(row[3])
        if t_depart > times[-1] + 1e-9:
            vertices.append(vertices[-1])
            times.append(t_depart)
            moves.append(None)
        vertices.append(cv.vertices[v])
        times.append(t_arrive)
        moves.append(cv.moves[m])
    return GraphPath(vertices, times, moves)


def _unwind(parents: dict, state, view: GraphView) -> GraphPath:
    """Rebuild the path: each step is (wait until the departure, then the move)."""
    steps = []
    while state is not None:
        parent, move, t_depart, t_arrive = parents[state]
        steps.append((state[0], parent, move, t_depart, t_arrive))
        state = parent
    steps.reverse()
    vertices = [steps[0][0]]
    times = [steps[0][4]]
    moves: list = []
    for v, _parent, move, t_depart, t_arrive in steps[1:]:
        if t_depart > times[-1] + 1e-9:
            vertices.append(vertices[-1])
            times.append(t_depart)
            moves.append(None)
        vertices.append(v)
        times.append(t_arrive)
        moves.append(move)
    return GraphPath(vertices, times, moves)
