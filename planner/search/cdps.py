"""Constrained dynamic programming search (paper section 5.2, Algorithm 3, eq. 37-38).

For one UAV's path, the multi-layer optional point set (OPS) is built from the free discs of
its points: a pair of crossing consecutive discs contributes the L points dividing their common
chord, a pair that does not cross contributes the two centres (Algorithm 3). Any point of one
layer sees any point of the next in a straight free segment (Remark 3). A backward dynamic
programme gives every point its shortest way to the goal, eta_H (eq. 37-38). A Space-Time A*
over the layers (SIPP-style, other UAVs as moving obstacles) then stops at the first state whose
travelled part *and* DP tail, flown at full speed and followed by standing at the goal, keep
d_min from every other UAV: the paper's arrival criterion.

Chord points keep the same margin from the chord ends as the LRCG sub-paths (``chord_margin``):
the chord ends lie on the disc boundaries, i.e. touch the inflated obstacles.
"""
from __future__ import annotations

import logging
import math
import time

import numpy as np
from numba import njit

from ..geometry import chords, polyline_length
from ..graph.refine import Move, chord_fractions
from ..maps.field import ClearanceField
from ..solution import TimedPath
from . import sipp
from .lowlevel import MAX_DEPARTURE_TRIES, GraphPath, LowLevel, SearchLimits
from .spacetime import FOREVER_S, Pieces, SegmentSet
from .stop import stop_flag

log = logging.getLogger(__name__)


def dedupe(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The path's points with repeats (waits) removed."""
    keep = [0]
    for k in range(1, len(points)):
        if np.hypot(*(points[k] - points[keep[-1]])) > tol:
            keep.append(k)
    return points[keep]


def optional_point_set(centres: np.ndarray, radii: np.ndarray, L: int, margin: float) -> list[np.ndarray]:
    """Algorithm 3: the layers of the OPS of a circle sequence (first and last: start, goal)."""
    layers = [centres[:1]]
    u = chord_fractions(L, margin)
    n = len(centres)
    last_single = 0  # index of the centre the last single-point layer holds, or -1
    crosses, left, right = chords(centres, radii)
    for k in range(1, n):
        if crosses[k - 1]:
            zl, zr = left[k - 1], right[k - 1]
            layers.append(zl[None, :] + u[:, None] * (zr - zl)[None, :])
            last_single = -1
        else:
            if last_single != k - 1:
                layers.append(centres[k - 1:k])
            layers.append(centres[k:k + 1])
            last_single = k
    if last_single != n - 1:
        layers.append(centres[n - 1:n])
    return layers


def tail_costs(layers: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """eq. (37)-(38): eta_H per point (metres to the goal) and the argmin next point l*
    (the first of equal ones). Compiled (``_tail_costs``): the layer-by-layer numpy form spent
    most of its time in call overhead, a few hundred small layers per path."""
    counts = np.array([len(x) for x in layers], dtype=np.int64)
    off = np.concatenate([[0], np.cumsum(counts)])
    eta, nxt = _tail_costs(np.ascontiguousarray(np.concatenate(layers), dtype=float), off)
    n = len(layers)
    return ([eta[off[k]:off[k + 1]] for k in range(n)],
            [nxt[off[k]:off[k + 1]] for k in range(n - 1)] + [None])


@njit("Tuple((float64[:], int64[:]))(float64[:, :], int64[:])", cache=True, nogil=True)
def _tail_costs(pts, off):
    """``tail_costs`` of layers stored one after the other (layer k: rows off[k]..off[k+1])."""
    eta = np.zeros(pts.shape[0])
    nxt = np.zeros(pts.shape[0], dtype=np.int64)
    for k in range(len(off) - 3, -1, -1):
        for a in range(off[k], off[k + 1]):
            best, arg = np.inf, 0
            for b in range(off[k + 1], off[k + 2]):
                cost = math.hypot(pts[a, 0] - pts[b, 0], pts[a, 1] - pts[b, 1]) + eta[b]
                if cost < best:
                    best, arg = cost, b - off[k + 1]
            eta[a], nxt[a] = best, arg
    return eta, nxt


def dp_path(layers, nxt, k: int, i: int) -> np.ndarray:
    """The DP tail from point i of layer k to the goal."""
    pts = [layers[k][i]]
    for kk in range(k, len(layers) - 1):
        i = int(nxt[kk][i])
        pts.append(layers[kk + 1][i])
    return np.array(pts)


class LayerGraph:
    """The multi-layer optional point graph: forward edges between adjacent layers only."""

    def __init__(self, layers: list[np.ndarray]):
        self.layers = layers
        self.key = ("ops", id(self))
        self._moves: dict[tuple[int, int], list[Move]] = {}

    def position(self, v) -> np.ndarray:
        return self.layers[v[0]][v[1]]

    def moves(self, v) -> list[Move]:
        out = self._moves.get(v)
        if out is None:
            k, i = v
            out = []
            if k + 1 < len(self.layers):
                p = self.layers[k][i]
                for j, q in enumerate(self.layers[k + 1]):
                    out.append(Move((k + 1, j), np.stack([p, q]), float(np.hypot(*(q - p))), None))
            self._moves[v] = out
        return out


def shortest_through(centres: np.ndarray, radii: np.ndarray, L: int, margin: float) -> np.ndarray:
    """The unconstrained CDPS path: the DP optimum through the OPS (used by shortcut embedding)."""
    layers = optional_point_set(centres, radii, L, margin)
    _eta, nxt = tail_costs(layers)
    return dp_path(layers, nxt, 0, 0)


class LayerProblem:
    """What CDPS needs of one path before it meets any other UAV: the OPS layers, the DP tail
    (eta_H, l*) and the layer graph as the compiled SIPP takes it. It depends on the path's
    points only, so the polisher builds it once per shortcut seed and reuses it in every search
    against new obstacles (building it was a third of a seed's CDPS)."""

    def __init__(self, name: str, pts: np.ndarray, field_: ClearanceField, speed: float, L: int, margin: float):
        self.name, self.speed = name, float(speed)
        pts = dedupe(pts)
        self.layers = optional_point_set(pts, field_.radius_at(pts), L, margin) if len(pts) >= 2 else []
        self.eta, self.nxt = tail_costs(self.layers) if len(self.layers) >= 2 else ([], [])
        self._arrays = None

    @property
    def empty(self) -> bool:
        return len(self.layers) < 2

    def arrays(self):
        """(pos, ptr, to, durations, pieces, piece rows, boxes, tail_next, h) for ``sipp.search``."""
        if self._arrays is None:
            layers = self.layers
            sizes = [len(a) for a in layers]
            off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
            pos = np.ascontiguousarray(np.vstack(layers), dtype=float)
            ptr, to, mv_len, pieces, boxes = _layer_moves(pos, off, self.speed)
            tail_next = np.full(int(off[-1]), -1, dtype=np.int64)
            for k in range(len(layers) - 1):
                tail_next[off[k]: off[k + 1]] = off[k + 1] + np.asarray(self.nxt[k], dtype=np.int64)
            h = np.concatenate(self.eta) / self.speed
            self._arrays = (pos, ptr, to, mv_len / self.speed, pieces,
                            np.arange(len(pieces) + 1, dtype=np.int64), boxes, tail_next, h)
        return self._arrays


def optimise_path(path: TimedPath | LayerProblem, field_: ClearanceField, obstacles: SegmentSet, speed: float,
                  d_min: float, L: int, margin: float, limits: SearchLimits,
                  arrive_by: float = math.inf) -> TimedPath | None:
    """CDPS of one path (or of its prepared ``LayerProblem``) against moving obstacles; None when
    no path (arriving by ``arrive_by``) was found."""
    problem = path if isinstance(path, LayerProblem) else LayerProblem(path.name, path.xy_m, field_, speed, L,
                                                                        margin)
    if problem.empty:
        return None
    layers, eta, nxt, speed = problem.layers, problem.eta, problem.nxt, problem.speed
    if COMPILED:
        return _optimise_compiled(problem, obstacles, d_min, limits, arrive_by)
    graph = LayerGraph(layers)
    h = {(k, i): float(eta[k][i]) for k in range(len(layers)) for i in range(len(layers[k]))}
    goal = layers[-1][0]

    def accept(v, t) -> bool:
        tail = dp_path(layers, nxt, *v)
        if len(tail) > 1:
            steps = np.hypot(*np.diff(tail, axis=0).T)
            tt = t + np.concatenate([[0.0], np.cumsum(steps)]) / speed
            if not obstacles.clears_pieces(Pieces.of(tt, tail), d_min):
                return False
            t = float(tt[-1])
        return obstacles.clears_standing(goal, t, d_min)

    low = LowLevel(speed, d_min, limits)
    gp = low.search(graph, (0, 0), (len(layers) - 1, 0), obstacles, h=h, accept=accept, arrive_by=arrive_by)
    if gp is None:
        return None
    return _with_tail(problem.name, gp, graph, layers, nxt, speed)


COMPILED = True  # the layer search by the compiled SIPP (``sipp.search``); False: ``LowLevel.search``


def _optimise_compiled(problem: LayerProblem, obstacles: SegmentSet, d_min: float, limits: SearchLimits,
                       arrive_by: float) -> TimedPath | None:
    """The same search over the layers as ``optimise_path``'s Python one, by the compiled SIPP:
    moves from every point of a layer to every point of the next, the DP tail as the arrival
    criterion."""
    if time.perf_counter() > limits.deadline:
        return None
    pos, ptr, to, durations, pieces, piece_rows, boxes, tail_next, h = problem.arrays()
    goal = len(pos) - 1
    t_max = 3.0 * h[0] + 1.5 * obstacles.last_finite_s + 30.0
    speed = problem.speed
    status, _, steps = sipp.search(0, goal, 0.0, h, ptr, to, durations, piece_rows, pieces,
                                   boxes, pos, obstacles.table, float(d_min),
                                   float(limits.wait_s), float(t_max), int(limits.max_expansions),
                                   int(MAX_DEPARTURE_TRIES), float(FOREVER_S), tail_next, float(speed),
                                   stop_flag(limits.deadline), float(arrive_by))
    if status != sipp.FOUND:
        return None
    ts, xy = [float(steps[0, 3])], [pos[int(steps[0, 0])]]
    for v, _m, t_depart, t_arrive in steps[1:]:
        if t_depart > ts[-1] + 1e-9:
            ts.append(float(t_depart))
            xy.append(xy[-1])
        ts.append(float(t_arrive))
        xy.append(pos[int(v)])
    u = int(steps[-1, 0])
    while tail_next[u] >= 0:
        w = int(tail_next[u])
        ts.append(ts[-1] + float(np.hypot(*(pos[w] - pos[u]))) / speed)
        xy.append(pos[w])
        u = w
    return TimedPath(problem.name, np.array(ts), np.array(xy)).simplified()


@njit("Tuple((int64[:], int64[:], float64[:], float64[:, :], float64[:, :]))(float64[:, :], int64[:], float64)",
      cache=True, nogil=True)
def _layer_moves(pos, off, speed):
    """The layer graph as the compiled SIPP takes it: a straight move from every point of a
    layer (points ``off[k]`` to ``off[k + 1]`` of ``pos``) to every point of the next, as CSR
    rows ``ptr`` with targets, lengths, one linear piece (t0, t1, x, y, vx, vy) and box each.
    (Built with numpy per layer pair before: about a millisecond of per-call overhead for each
    CDPS, a third of the anytime rounds.)"""
    nl = off.shape[0] - 1
    nv = off[nl]
    m = 0
    for k in range(nl - 1):
        m += (off[k + 1] - off[k]) * (off[k + 2] - off[k + 1])
    ptr = np.zeros(nv + 1, dtype=np.int64)
    to = np.empty(m, dtype=np.int64)
    length = np.empty(m)
    pieces = np.zeros((m, 6))
    boxes = np.empty((m, 4))
    q = 0
    for k in range(nl - 1):
        for u in range(off[k], off[k + 1]):
            ptr[u + 1] = ptr[u] + off[k + 2] - off[k + 1]
            for w in range(off[k + 1], off[k + 2]):
                dx, dy = pos[w, 0] - pos[u, 0], pos[w, 1] - pos[u, 1]
                d = math.hypot(dx, dy)
                dur = d / speed
                pieces[q, 1], pieces[q, 2], pieces[q, 3] = dur, pos[u, 0], pos[u, 1]
                if dur > 0:
                    pieces[q, 4], pieces[q, 5] = dx / dur, dy / dur
                boxes[q, 0], boxes[q, 1] = min(pos[u, 0], pos[w, 0]), min(pos[u, 1], pos[w, 1])
                boxes[q, 2], boxes[q, 3] = max(pos[u, 0], pos[w, 0]), max(pos[u, 1], pos[w, 1])
                to[q] = w
                length[q] = d
                q += 1
    for u in range(off[nl - 1], nv):  # the last layer: no moves
        ptr[u + 1] = ptr[u]
    return ptr, to, length, pieces, boxes


def _with_tail(name: str, gp: GraphPath, graph: LayerGraph, layers, nxt, speed: float) -> TimedPath:
    ts = [gp.times[0]]
    xy = [graph.position(gp.vertices[0])]
    for k, m in enumerate(gp.moves):
        ts.append(gp.times[k + 1])
        xy.append(xy[-1] if m is None else m.points[-1])
    tail = dp_path(layers, nxt, *gp.vertices[-1])
    for q in tail[1:]:
        ts.append(ts[-1] + float(np.hypot(*(q - xy[-1]))) / speed)
        xy.append(q)
    return TimedPath(name, np.array(ts), np.array(xy)).simplified()


def disc_chain(field_: ClearanceField, pts: np.ndarray) -> np.ndarray:
    """A certified polyline resampled into a chain of crossing free discs (a channel), so that
    refinement can split it into parallel sub-paths and CDPS finds room beside it: points every
    0.9 disc radius along it (consecutive discs then overlap, so every pair has a common chord).
    The polyline's own points are kept, so every two consecutive points lie on one of its
    segments."""
    out = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        length = float(np.hypot(*(b - a)))
        t = 0.0
        while True:
            r = float(field_.radius_at(a + (b - a) * (t / length))) if length > 0 else 0.0
            t += max(0.9 * r, field_.cell_m)
            if t >= length:
                break
            out.append(a + (b - a) * (t / length))
        out.append(b)
    return np.array(out)


# a resampled shortcut seed is used when its DP optimum is at most this much longer than the
# polyline (the chords of neighbouring discs of very different radii can fall out of order)
CHAIN_SLACK = 1.01


def shortcut_seeds(field_: ClearanceField, shortcut: np.ndarray | None, config,
                   with_chain: bool = True) -> list[np.ndarray]:
    """The CDPS seeds a UAV's shortcut path gives: the polyline itself (its few discs hold its
    shortest way, but most of them touch an obstacle at a corner, so its OPS leaves no room to
    step aside) and the polyline as a disc chain (``disc_chain``), whose chords give room to
    pass a UAV standing or flying beside the line: measured on the fleet-scale bench, the
    polyline alone found no path past the others for 17 of 32 UAVs, the chain for 6.
    ``with_chain=False``: the polyline only."""
    if shortcut is None or len(shortcut) < 2:
        return []
    seeds = [shortcut]
    if not with_chain:
        return seeds
    chain = disc_chain(field_, shortcut)
    if len(chain) > len(shortcut):
        best = shortest_through(chain, field_.radius_at(chain), config.cdps_layer_points, config.chord_margin)
        if polyline_length(best) <= CHAIN_SLACK * polyline_length(shortcut):
            seeds.append(chain)
    return seeds


class PreparedSeeds:
    """Each UAV's shortcut seeds (``shortcut_seeds``) as ``LayerProblem``s, built on first use:
    one set for the plan, shared by ``post_process``, the prioritised fallback and the anytime
    rounds (``polisher``), which polish the same seeds against new obstacles again and again."""

    def __init__(self, field_: ClearanceField, task, config, seeds: list):
        self._field, self._task, self._config, self._seeds = field_, task, config, seeds
        self._problems: dict[int, list[LayerProblem]] = {}

    def __getitem__(self, i: int) -> list[LayerProblem]:
        if i not in self._problems:
            c = self._config
            self._problems[i] = [LayerProblem(self._task.uavs[i].name, pts, self._field, self._task.speed_m_s,
                                              c.cdps_layer_points, c.chord_margin) for pts in self._seeds[i]]
        return self._problems[i]


def post_process(paths: list[TimedPath], field_: ClearanceField, task, config, free_s: list[float],
                 seeds: PreparedSeeds, deadline: float) -> list[TimedPath]:
    """CDPS on every UAV's path in a seeded random order, the others as moving obstacles.

    Besides the UAV's own path, its shortcut path (when there is one) seeds more CDPS runs
    (``seeds[i]``, from ``shortcut_seeds``): a UAV that HCBS sent round a detour to let another
    pass can often do better by waiting and then flying its shortest way, which local
    optimisation of the detour cannot reach. A UAV that already arrives in its own shortest
    time (``free_s[i]``, ``Hcbs.free_s``) is left as it is.
    """
    rng = np.random.default_rng(config.seed)
    paths = list(paths)
    limits = SearchLimits(config.max_expansions, deadline, config.wait_s)
    for i in rng.permutation(len(paths)):
        if time.perf_counter() > deadline:
            log.info("CDPS stopped by the deadline")
            break
        t_end = (lambda p: p.arrival_s) if task.land_at_goal else (lambda p: FOREVER_S)
        items = [(j, p.t_s, p.xy_m, 0.0, t_end(p)) for j, p in enumerate(paths) if j != i]
        obstacles = SegmentSet.from_trajectories(items)
        if free_s[i] > 0 and paths[i].arrival_s <= free_s[i] + 1e-6:
            continue  # already flies its shortcut path without waiting: nothing to gain
        for seed in [paths[i], *seeds[i]]:
            better = optimise_path(seed, field_, obstacles, task.speed_m_s, task.d_min_m,
                                   config.cdps_layer_points, config.chord_margin, limits)
            if better is not None and better.arrival_s < paths[i].arrival_s - 1e-9:
                paths[i] = better
    return paths


def polisher(field_: ClearanceField, task, config, seeds: PreparedSeeds, free_s: list[float], deadline: float):
    """``polish(i, path, obstacles, with_seeds=True, arrive_by=inf)`` for the prioritised
    fallback of HCBS and the anytime search: the best of CDPS on the path (none when ``path``
    is None) and (``with_seeds``) on UAV i's shortcut seeds (``shortcut_seeds``) against the
    given obstacles, arriving earlier than the path and by ``arrive_by``, or None. The shortcut
    seeds go first: when one of them gives a path flown without waiting, nothing shorter is left
    to find, and the path's own CDPS (the costliest: a graph path has the most discs) is
    skipped. ``free_s[i]``: UAV i's own shortest flight time (``Hcbs.free_s``)."""
    limits = SearchLimits(config.max_expansions, deadline, config.wait_s)

    def polish(i: int, path: TimedPath | None, obstacles: SegmentSet, with_seeds: bool = True,
               arrive_by: float = math.inf) -> TimedPath | None:
        best = None
        for seed in (seeds[i] if with_seeds else []) + ([path] if path is not None else []):
            if time.perf_counter() > deadline or (best is not None and best.arrival_s <= free_s[i] * (1 + 1e-3)):
                break
            held = best or path
            by = arrive_by if held is None else min(arrive_by, held.arrival_s)  # only a better path is kept
            better = optimise_path(seed, field_, obstacles, task.speed_m_s, task.d_min_m, config.cdps_layer_points,
                                   config.chord_margin, limits, by)
            if better is not None and (held is None or better.arrival_s < held.arrival_s - 1e-9):
                best = better
        return best

    return polish
