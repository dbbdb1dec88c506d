"""The low level's SIPP, compiled (numba): the same search as ``LowLevel.search`` on an LRCG
view or a roadmap (the free-space lattice, PRMs).

``LowLevel.search`` in Python spent about 20 microseconds of interpreter time per departure it
tried, so the searches of dozens of UAVs took seconds. Here a view or a roadmap becomes arrays
once (``CompiledView``, ``CompiledRoadmap``: vertices, moves as CSR rows with their linear
pieces) and one kernel runs the whole search: safe intervals of a vertex are computed when it
is first reached, states are (vertex, safe interval), a blocked departure is retried ``wait``
apart (the first clear one found by one scan) while the arrival stays in the target's interval,
and the goal must be safe for ever after. The rules are those of ``lowlevel`` (its docstring),
kept in one place there; this is their compiled form, and the tests hold the two to the same
arrival times. The kernels carry their signatures: compiled (or loaded from numba's cache) at
import, not inside a plan. The deadline is a stop flag set by a watchdog thread (``stop``), not a
clock read through ``objmode``: a cached kernel with an ``objmode`` block compiled the kernels it
calls again at every load (issue 24).
"""
from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

from . import stkernels as K
from .stop import flag_set

FOUND, EXHAUSTED, EXPANSIONS, HORIZON, TIME = 0, 1, 2, 3, 4
LO, HI, BEST, CLOSED, PAR_STATE, PAR_MOVE, PAR_TD, PAR_TA, VERT = range(9)
COLS = 9
CELL_M = 1.0  # side of the cells the other UAVs' segments are binned by for safe intervals
STOP_EVERY = 16  # expansions between two reads of the stop flag (an expansion is tens of microseconds)


@njit("Tuple((float64[:, :], int64))(int64, float64[:, :], int64, int64[:], int64[:], float64[:, :], float64[:, :], float64, float64, int64[:], int64[:], float64[:])",
      cache=True, nogil=True)
def _ensure(v, st, used, beg, cnt, pos, seg, d_min, forever, cell_ptr, cell_rows, grid):
    """Safe intervals of vertex v into the state table (grown when full); only the segments
    of v's cell of the ``grid`` (x0, y0, cell, nx, ny; see ``K.cell_index``) can come near it."""
    if beg[v] >= 0:
        return st, used
    if seg.shape[0] == 0:
        iv = np.empty((1, 2))
        iv[0, 0], iv[0, 1] = 0.0, forever
    else:
        nx = int(grid[3])
        c = int(math.floor((pos[v, 1] - grid[1]) / grid[2])) * nx + int(math.floor((pos[v, 0] - grid[0]) / grid[2]))
        iv = K.safe_intervals_of_rows(seg, cell_rows[cell_ptr[c]:cell_ptr[c + 1]], pos[v, 0], pos[v, 1], d_min,
                                      1e-9, forever)
    m = iv.shape[0]
    if used + m > st.shape[0]:
        new = np.empty((max(2 * st.shape[0], used + m + 64), COLS))
        new[:used] = st[:used]
        st = new
    for k in range(m):
        r = used + k
        st[r, LO], st[r, HI] = iv[k, 0], iv[k, 1]
        st[r, BEST], st[r, CLOSED] = math.inf, 0.0
        st[r, PAR_STATE], st[r, PAR_MOVE], st[r, PAR_TD], st[r, PAR_TA] = -1.0, -1.0, 0.0, 0.0
        st[r, VERT] = v
    beg[v], cnt[v] = used, m
    return st, used + m


@njit("int64(float64[:, :], int64, int64, float64)",
      cache=True, nogil=True)
def _interval_at(st, b, c, t):
    """Index (within the vertex's intervals) of the interval holding t, or -1."""
    lo, hi = 0, c
    while lo < hi:  # last start <= t
        mid = (lo + hi) // 2
        if st[b + mid, LO] <= t:
            lo = mid + 1
        else:
            hi = mid
    k = lo - 1
    if k >= 0 and st[b + k, LO] <= t <= st[b + k, HI]:
        return k
    return -1


@njit("Tuple((boolean, float64[:, :], int64))(int64, float64, int64[:], float64[:, :], float64[:, :], float64, float64, int64, float64[:, :], int64, int64[:], int64[:], float64, int64[:], int64[:], float64[:], float64[:])",
      cache=True, nogil=True)
def _tail_clear(v, t, tail_next, pos, seg, d_min, speed, goal, st, used, beg, cnt, forever, cell_ptr, cell_rows,
                cell_run, grid):
    """CDPS's arrival criterion at vertex v, time t (see ``search``); each leg of the tail is
    checked against the segments of the cells it crosses (the whole table took 11 us an
    expansion, most of CDPS's time)."""
    lim = d_min - 1e-9
    mot = np.zeros((1, 6))
    u = v
    tt = t
    while tail_next[u] >= 0:
        w = tail_next[u]
        dx, dy = pos[w, 0] - pos[u, 0], pos[w, 1] - pos[u, 1]
        length = math.sqrt(dx * dx + dy * dy)
        if length > 0.0 and seg.shape[0] > 0:
            dur = length / speed
            mot[0, 0], mot[0, 1], mot[0, 2], mot[0, 3] = 0.0, dur, pos[u, 0], pos[u, 1]
            mot[0, 4], mot[0, 5] = dx / dur, dy / dur
            lox, hix = min(pos[u, 0], pos[w, 0]), max(pos[u, 0], pos[w, 0])
            loy, hiy = min(pos[u, 1], pos[w, 1]), max(pos[u, 1], pos[w, 1])
            if K.closest_in_cells(seg, cell_ptr, cell_rows, cell_run, grid, mot, tt, lox, loy, hix, hiy, d_min,
                                  lim)[0] < lim:
                return False, st, used
        tt += length / speed
        u = w
    st, used = _ensure(goal, st, used, beg, cnt, pos, seg, d_min, forever, cell_ptr, cell_rows, grid)
    j = _interval_at(st, beg[goal], cnt[goal], tt)
    return (j >= 0 and st[beg[goal] + j, HI] >= forever), st, used


@njit("Tuple((int64, int64, float64[:, :]))(int64, int64, float64, float64[:], int64[:], int64[:], float64[:], int64[:], float64[:, :], float64[:, :], float64[:, :], float64[:, :], float64, float64, float64, int64, int64, float64, int64[:], float64, int64[:], float64)",
      cache=True, nogil=True)
def search(start, goal, t_start, h, ptr, mv_to, mv_dur, mv_pptr, pieces, mv_box, pos, seg, d_min, wait,
           t_max, budget, max_tries, forever, tail_next, speed, stop, arrive_by):
    """The SIPP search; returns (status, expansions, steps) with steps rows (vertex, move,
    t_depart, t_arrive) from the start (move -1 on the first row). ``arrive_by`` (inf: none):
    the search ends (HORIZON) once every state left would arrive later. ``stop`` (int64[1],
    ``stop.stop_flag(deadline)``): the search ends (TIME) within ``STOP_EVERY`` expansions of it
    becoming non-zero.

    With a non-empty ``tail_next`` (CDPS: each vertex's next point on its DP tail, -1 at the
    goal) the goal test is CDPS's arrival criterion instead: the tail flown at ``speed`` from
    the state, then standing at ``goal`` for ever, keeps d_min from every segment."""
    nv = pos.shape[0]
    beg = np.full(nv, -1, dtype=np.int64)
    cnt = np.zeros(nv, dtype=np.int64)
    st = np.empty((256, COLS))
    used = 0
    empty = np.empty((0, 4))
    # the other UAVs' segments binned by 1 m cells: a vertex's safe intervals scanned all of them
    # (about 14 us a vertex with 64 UAVs)
    # (and every move's closest approach: about 6 us a move, most of the search), over a grid that
    # holds every vertex (a move's pieces outside it are checked against the whole table)
    grid = np.empty(5)
    grid[0], grid[1], grid[2] = pos[:, 0].min() - CELL_M, pos[:, 1].min() - CELL_M, CELL_M
    grid[3] = int((pos[:, 0].max() - grid[0]) / CELL_M) + 2
    grid[4] = int((pos[:, 1].max() - grid[1]) / CELL_M) + 2
    cell_ptr, cell_rows, cell_run = K.cell_index(seg, grid[0], grid[1], CELL_M, int(grid[3]), int(grid[4]), d_min)
    st, used = _ensure(start, st, used, beg, cnt, pos, seg, d_min, forever, cell_ptr, cell_rows, grid)
    i0 = _interval_at(st, beg[start], cnt[start], t_start)
    if i0 < 0 or not np.isfinite(h[start]):
        return EXHAUSTED, 0, empty
    s0 = beg[start] + i0
    st[s0, BEST] = t_start
    st[s0, PAR_TD], st[s0, PAR_TA] = t_start, t_start
    v_inv = 1.0  # durations come in seconds already
    heap = [(t_start + h[start], 0, t_start, start, i0, -1, 0)]
    tie = 1
    expansions = 0
    pruned = False
    lim = d_min - 1e-9
    found = -1
    while len(heap) > 0:
        f, _, t, v, i, move, tries = heapq.heappop(heap)
        if f > arrive_by:  # f is a lower bound of the arrival (h admissible), popped in order
            return HORIZON, expansions, empty
        expansions += 1
        if expansions > budget:
            return EXPANSIONS, expansions, empty
        if expansions % STOP_EVERY == 0 and flag_set(stop) != 0:
            return TIME, expansions, empty
        b = beg[v]
        sv = b + i
        real_end = st[sv, HI]
        end_v = min(real_end, t_max)
        cut = end_v < real_end
        if move < 0:
            if st[sv, CLOSED] > 0:
                continue
            st[sv, CLOSED] = 1.0
            if tail_next.shape[0] == 0:
                if v == goal and real_end >= forever:
                    found = sv
                    break
            else:
                ok, st, used = _tail_clear(v, t, tail_next, pos, seg, d_min, speed, goal, st, used, beg, cnt, forever,
                                           cell_ptr, cell_rows, cell_run, grid)
                if ok:
                    found = sv
                    break
            first, last = ptr[v], ptr[v + 1]
        else:
            first, last = move, move + 1
        for m in range(first, last):
            w = mv_to[m]
            hw = h[w]
            if not np.isfinite(hw):
                continue
            td = t
            my_tries = 0 if move < 0 else tries
            dur = mv_dur[m]
            st, used = _ensure(w, st, used, beg, cnt, pos, seg, d_min, forever, cell_ptr, cell_rows, grid)
            bw, cw = beg[w], cnt[w]
            mot = pieces[mv_pptr[m]:mv_pptr[m + 1]]
            lox, loy, hix, hiy = mv_box[m, 0], mv_box[m, 1], mv_box[m, 2], mv_box[m, 3]
            gave_up = False
            while td <= end_v:
                ta = td + dur
                j = _interval_at(st, bw, cw, ta)
                if j < 0:  # would arrive while w is unsafe: leave when it is safe again
                    kk = 0
                    while kk < cw and st[bw + kk, LO] <= ta:
                        kk += 1
                    if kk >= cw:
                        gave_up = True
                        break
                    td = max(td, st[bw + kk, LO] - dur) + 1e-9
                    continue
                sw = bw + j
                if st[sw, CLOSED] > 0 or st[sw, BEST] <= ta:
                    td = max(td, st[sw, HI] - dur) + 1e-6  # aim for w's next safe interval instead
                    continue
                clear, row = True, -1
                if seg.shape[0] > 0:
                    d, row = K.closest_in_cells(seg, cell_ptr, cell_rows, cell_run, grid, mot, td, lox, loy, hix, hiy,
                                                d_min, lim)
                    clear = d >= lim
                if clear:
                    st[sw, BEST] = ta
                    st[sw, PAR_STATE], st[sw, PAR_MOVE], st[sw, PAR_TD], st[sw, PAR_TA] = sv, m, td, ta
                    heapq.heappush(heap, (ta + hw * v_inv, tie, ta, w, j, -1, 0))
                    tie += 1
                    td = max(td, st[sw, HI] - dur) + 1e-6
                    continue
                if K.stands_for_ever(seg, row, forever):  # a UAV parked in the way: no later start clears
                    gave_up = True
                    break
                window = min(end_v, st[sw, HI] - dur)
                left = max(0, min(max_tries - my_tries, int((window - td) / wait)))
                k = K.first_clear_shift_in_cells(seg, cell_ptr, cell_rows, cell_run, grid, mot, td + wait, wait, left,
                                                 lox, loy, hix, hiy, d_min, forever) if left > 0 else -1
                if k == -2:
                    gave_up = True
                    break
                if k < 0 and my_tries + left < max_tries and td + (left + 1) * wait <= end_v:
                    k = left
                if k >= 0:
                    t_next = td + (k + 1) * wait
                    heapq.heappush(heap, (t_next + dur + hw * v_inv, tie, t_next, v, i, m, my_tries + k + 1))
                    tie += 1
                elif my_tries + left >= max_tries or (cut and td + (left + 1) * wait <= real_end):
                    pruned = True
                gave_up = True
                break
            if not gave_up and cut and td <= real_end and td + dur < 0.5 * forever:
                pruned = True
    if found < 0:
        return (HORIZON if pruned else EXHAUSTED), expansions, empty
    # unwind
    n = 0
    s = found
    while s >= 0:
        n += 1
        s = int(st[s, PAR_STATE])
    steps = np.empty((n, 4))
    s = found
    r = n - 1
    while s >= 0:
        steps[r, 1] = st[s, PAR_MOVE]
        steps[r, 2] = st[s, PAR_TD]
        steps[r, 3] = st[s, PAR_TA]
        steps[r, 0] = st[s, VERT]
        s = int(st[s, PAR_STATE])
        r -= 1
    return FOUND, expansions, steps


@njit("float64[:](int64, int64[:], int64[:], float64[:], int64)",
      cache=True, nogil=True)
def distances(goal, ptr, mv_to, mv_len, nv):
    """Graph distance (metres) from every vertex to ``goal`` over symmetric moves (Dijkstra)."""
    dist = np.full(nv, np.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    while len(heap) > 0:
        d, v = heapq.heappop(heap)
        if d > dist[v]:
            continue
        for m in range(ptr[v], ptr[v + 1]):
            w = mv_to[m]
            nd = d + mv_len[m]
            if nd < dist[w] - 1e-12:
                dist[w] = nd
                heapq.heappush(heap, (nd, w))
    return dist

class Stopped(Exception):
    """Building a ``CompiledView`` was stopped (at a deadline)."""


@njit("float64[:](float64[:, :], int64[:])", cache=True, nogil=True)
def _cum_along(pts, counts):
    """Distance along each polyline at each of its points, for polylines stored one after the
    other in ``pts`` (``counts`` points each); the same sums as ``Move.cum_m``, point after point."""
    out = np.empty(pts.shape[0])
    k = 0
    for c in counts:
        for j in range(c):
            if j == 0:
                out[k] = 0.0
            else:
                out[k] = out[k - 1] + math.hypot(pts[k, 0] - pts[k - 1, 0], pts[k, 1] - pts[k - 1, 1])
            k += 1
    return out


def _move_pieces(moves, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every move's ``Move.pieces(speed)`` in one table (rows t0, t1, x, y, vx, vy, move after
    move), the row offsets of each move, and each move's box (lox, loy, hix, hiy); built in one
    pass over all the points (one ``Pieces`` object per move cost most of a view's build: 0.37 s
    of 15 000 moves on a 48-UAV view). A move without a piece of positive duration is one row
    standing at its first point, as ``Pieces.of`` makes it."""
    m = len(moves)
    if m == 0:
        return np.zeros((0, 6)), np.zeros(1, dtype=np.int64), np.zeros((0, 4))
    counts = np.array([len(mv.points) for mv in moves], dtype=np.int64)
    pts = np.vstack([mv.points for mv in moves]).astype(float)
    t = _cum_along(pts, counts) / speed  # not each Move's cum_m: 40 % of a view's build
    owner = np.repeat(np.arange(m), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    k = np.arange(len(t) - 1)
    inner = owner[k] == owner[k + 1]
    dt = t[1:] - t[:-1]
    seg = k[inner & (dt > 0)]
    rows_of = np.bincount(owner[seg], minlength=m)
    still = np.flatnonzero(rows_of == 0)  # moves that stand: one row each
    dur = dt[seg][:, None]
    vel = (pts[seg + 1] - pts[seg]) / dur
    table = np.column_stack([t[seg], t[seg + 1], pts[seg], vel])
    last = first + counts - 1
    standing = np.column_stack([t[first[still]], t[last[still]], pts[first[still]], np.zeros((len(still), 2))])
    order = np.argsort(np.concatenate([owner[seg], still]), kind="stable")
    table = np.ascontiguousarray(np.vstack([table, standing])[order])
    pptr = np.concatenate([[0], np.cumsum(np.maximum(rows_of, 1))]).astype(np.int64)
    lo = np.column_stack([np.minimum.reduceat(pts[:, 0], first), np.minimum.reduceat(pts[:, 1], first)])
    hi = np.column_stack([np.maximum.reduceat(pts[:, 0], first), np.maximum.reduceat(pts[:, 1], first)])
    return table, pptr, np.column_stack([lo, hi])


class CompiledView:
    """A GraphView (every vertex reachable from the base graph) as arrays, for one speed."""

    def __init__(self, view, speed: float, extra=(), should_stop=None):
        """``should_stop()``, asked every 32 vertices, raises ``Stopped`` when it says so."""
        index: dict = {}
        order: list = []
        stack = list(range(view.base.n_vertices)) + list(extra)
        for v in stack:
            if v not in index:
                index[v] = len(order)
                order.append(v)
        k = 0
        moves_of: list[list] = []
        while k < len(order):
            if should_stop is not None and k % 32 == 31 and should_stop():
                raise Stopped
            v = order[k]
            ms = view.moves(v)
            moves_of.append(ms)
            for m in ms:
                if m.to not in index:
                    index[m.to] = len(order)
                    order.append(m.to)
            k += 1
        self.index, self.vertices = index, order
        self.moves = [m for ms in moves_of for m in ms]
        ptr = np.zeros(len(order) + 1, dtype=np.int64)
        ptr[1:] = np.cumsum([len(ms) for ms in moves_of])
        self.ptr = ptr
        self.mv_to = np.array([index[m.to] for m in self.moves], dtype=np.int64)
        self.mv_len = np.array([m.length_m for m in self.moves], dtype=float)
        self.mv_dur = self.mv_len / speed
        self.pieces, self.pptr, self.box = _move_pieces(self.moves, speed)
        self.pos = np.array([view.position(v) for v in order], dtype=float).reshape(-1, 2)
        self.speed = speed
        self._h: dict = {}

    def h_seconds(self, goal: int) -> np.ndarray:
        """Seconds to the goal at full speed, per vertex (inf: unreachable)."""
        h = self._h.get(goal)
        if h is None:
            h = distances(goal, self.ptr, self.mv_to, self.mv_len, len(self.vertices)) / self.speed
            self._h[goal] = h
        return h


class _Identity:
    """Vertex numbers of a roadmap, which are already 0..n-1 (CompiledView's ``index``)."""

    def __init__(self, n: int):
        self.n = n

    def __getitem__(self, v):
        return int(v)

    def __contains__(self, v) -> bool:
        return isinstance(v, (int, np.integer)) and 0 <= v < self.n


class _RoadmapMoves:
    """A roadmap's moves, in CSR order, made as ``Move`` objects only when a path is unwound."""

    def __init__(self, roadmap, owner, to, lengths):
        self.roadmap, self.owner, self.to, self.lengths = roadmap, owner, to, lengths

    def __getitem__(self, m: int):
        from ..graph.refine import Move

        u = int(self.owner[m])
        w = int(self.to[m])
        pts = self.roadmap.points
        return Move(w, pts[[u, w]], float(self.lengths[m]), None)


class CompiledRoadmap:
    """A ``Roadmap`` (points joined by straight certified edges) as the arrays ``search`` takes,
    with the same attributes as ``CompiledView``; built with numpy in one pass (a 0.2 m lattice
    of a 15 m map has about 45 000 moves, too many for one ``Move`` object each)."""

    def __init__(self, roadmap, speed: float):
        g = roadmap.graph
        n = roadmap.n_vertices
        self.ptr = np.ascontiguousarray(g.indptr, dtype=np.int64)
        self.mv_to = np.ascontiguousarray(g.indices, dtype=np.int64)
        self.mv_len = np.ascontiguousarray(g.data, dtype=float)
        self.mv_dur = self.mv_len / speed
        owner = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.ptr))
        a, b = roadmap.points[owner], roadmap.points[self.mv_to]
        dur = np.maximum(self.mv_dur, 1e-300)
        velocity = (b - a) / dur[:, None]
        self.pieces = np.ascontiguousarray(np.column_stack([np.zeros(len(owner)), self.mv_dur, a, velocity]))
        self.pptr = np.arange(len(owner) + 1, dtype=np.int64)
        self.box = np.ascontiguousarray(np.column_stack([np.minimum(a, b), np.maximum(a, b)]))
        self.pos = np.ascontiguousarray(roadmap.points, dtype=float)
        self.index, self.vertices = _Identity(n), range(n)
        self.moves = _RoadmapMoves(roadmap, owner, self.mv_to, self.mv_len)
        self.speed = speed
        self._h: dict = {}

    h_seconds = CompiledView.h_seconds
