"""Shortcut-path embedding (paper section 5.3): near-optimal single-UAV paths put into the LRCG.

Channel centre lines run in the middle of corridors, so the best path of a UAV can leave the
best channel path. For each UAV we take several bounded-suboptimal channel paths (within
``shortcut_suboptimality`` of the best; found by re-running Dijkstra with the edges of the paths
found so far made more expensive, a simple stand-in for the focal search the paper cites), run
the unconstrained CDPS (the DP optimum through their optional point sets) on each, and keep the
shortest result as the shortcut path (for fleets of up to ``grid_shortcut_uavs``, a certified
any-angle path on the field's grid replaces it when shorter: a departure from the paper, issue
12, for the ways round blocks that no channel path takes, see ``grid_shortcut``). Its points that lie in the free disc of an original
vertex become new vertices joined to that vertex, and the pieces of the shortcut path between
them become new edges. The CDPS result is then pulled tight: straight segments that the
distance field certifies free (sphere tracing) replace runs of points, and an elastic-band pass
pulls each remaining point towards its neighbours while its segments stay certified, which lets
the path cut across open junctions and round corners that the chords of narrow circles would
keep it away from.
"""
from __future__ import annotations

import heapq
import itertools
import math
import time

import numpy as np
from numba import njit

from ..geometry import polyline_length
from ..graph.lrcg import LRCG
from .cdps import disc_chain, shortest_through
from .stop import flag_set, stop_flag

PENALTY = 1.6


def _dijkstra(g: LRCG, s: int, t: int, weight: dict) -> list[int] | None:
    """Edge ids of the shortest s-t path with edge lengths scaled by ``weight``."""
    dist = {s: 0.0}
    prev: dict[int, tuple[int, int]] = {}
    tie = itertools.count()
    heap = [(0.0, next(tie), s)]
    while heap:
        d, _, v = heapq.heappop(heap)
        if v == t:
            break
        if d > dist.get(v, math.inf):
            continue
        for w, eid in g.adj[v]:
            nd = d + g.edges[eid].length_m * weight.get(eid, 1.0)
            if nd < dist.get(w, math.inf):
                dist[w] = nd
                prev[w] = (v, eid)
                heapq.heappush(heap, (nd, next(tie), w))
    if t not in dist:
        return None
    out = []
    v = t
    while v != s:
        v, eid = prev[v]
        out.append(eid)
    return out[::-1]


def _polyline(g: LRCG, s: int, edge_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    pts, rad = [g.points[s][None, :]], [np.array([g.radii[s]])]
    v = s
    for eid in edge_ids:
        centres, radii = g.edges[eid].oriented_from(v)
        pts.append(centres[1:])
        rad.append(radii[1:])
        v = g.edges[eid].other(v)
    return np.vstack(pts), np.concatenate(rad)


def channel_paths(g: LRCG, s: int, t: int, k: int, bound: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to k distinct channel paths from s to t, each within ``bound`` times the shortest."""
    weight: dict[int, float] = {}
    found, seen = [], set()
    best = None
    for _ in range(2 * k):
        ids = _dijkstra(g, s, t, weight)
        if ids is None:
            break
        length = sum(g.edges[e].length_m for e in ids)
        best = length if best is None else best
        if length <= bound * best and tuple(ids) not in seen:
            seen.add(tuple(ids))
            found.append(_polyline(g, s, ids))
            if len(found) >= k:
                break
        for e in ids:
            weight[e] = weight.get(e, 1.0) * PENALTY
    return found


def string_pull(field_, pts: np.ndarray, reach: int = 40) -> np.ndarray:
    """Greedy string pulling with certified segments (sphere tracing the distance field):
    from each kept point, jump to the farthest of the next ``reach`` points it sees."""
    out = [0]
    i = 0
    n = len(pts)
    while i < n - 1:
        cand = np.arange(min(n - 1, i + reach), i + 1, -1)
        ok = field_.certify_segments(np.repeat(pts[i:i + 1], len(cand), axis=0), pts[cand]) if len(cand) else []
        hit = np.nonzero(ok)[0]
        i = int(cand[hit[0]]) if len(hit) else i + 1
        out.append(i)
    return pts[out]


def tighten(field_, pts: np.ndarray, rounds: int = 12) -> np.ndarray:
    """Pull each interior point towards the segment joining its neighbours (an elastic band),
    as far as both of its segments stay certified; then drop points that became redundant.
    Odd and even points move in turn, so each batch of moves is independent."""
    pts = pts.copy()
    alphas = np.array([1.0, 0.5, 0.25, 0.125])
    na = len(alphas)
    for _ in range(rounds):
        moved = 0.0
        for parity in (1, 2):
            ks = np.arange(parity, len(pts) - 1, 2)
            if len(ks) == 0:
                continue
            target = 0.5 * (pts[ks - 1] + pts[ks + 1])
            cand = pts[ks][:, None, :] + alphas[None, :, None] * (target - pts[ks])[:, None, :]  # (k, a, 2)
            prev = np.repeat(pts[ks - 1][:, None, :], na, axis=1)
            nxt = np.repeat(pts[ks + 1][:, None, :], na, axis=1)
            flat = cand.reshape(-1, 2)
            ok = field_.certify_segments(np.vstack([prev.reshape(-1, 2), flat]), np.vstack([flat, nxt.reshape(-1, 2)]))
            good = (ok[: len(flat)] & ok[len(flat):]).reshape(len(ks), na)
            has = good.any(axis=1)
            first = np.argmax(good, axis=1)
            new = cand[np.arange(len(ks)), first]
            if has.any():
                moved = max(moved, float(np.hypot(*(new[has] - pts[ks[has]]).T).max()))
                pts[ks[has]] = new[has]
        if moved < 1e-3:
            break
    return string_pull(field_, pts)


# the 16 moves of the grid search (row, col): 8 neighbours and 8 knight moves
GRID_MOVES = np.array([(dr, dc) for dr in range(-2, 3) for dc in range(-2, 3)
                       if (abs(dr), abs(dc)) in ((0, 1), (1, 0), (1, 1), (1, 2), (2, 1))], dtype=np.int64)


def _grid_astar(mask, r0, c0, r1, c1, limit, moves, stop=None):
    """``_grid_astar_kernel`` (below), with no stop flag unless one is given."""
    from .stop import NEVER

    return _grid_astar_kernel(mask, r0, c0, r1, c1, float(limit), moves, NEVER if stop is None else stop)


@njit("int64[:, :](boolean[:, :], int64, int64, int64, int64, float64, int64[:, :], int64[:])", cache=True, nogil=True)
def _grid_astar_kernel(mask, r0, c0, r1, c1, limit, moves, stop):
    """The shortest 16-connected path of mask cells from (r0, c0) to (r1, c1), lengths in cells,
    as an array of (row, col) from start to goal; empty when it is longer than ``limit`` cells,
    when there is none, or when the ``stop`` flag (``search.stop``) is set (read every 256
    cells taken from the heap). A* with the straight-line distance.

    The segment between two 8-neighbours of the mask is certified free (``ClearanceField``); a
    knight move is too when the two cells it passes through are mask cells (each of its points
    is within 0.56 of a cell side of one of the four centres). Knight moves make the grid metric
    within 2.7 % of the true one (8-connected: 8.2 %), so that of two ways round a block the
    search rarely picks the longer one by a tie: an 8-connected search found two of exactly one
    length round a block, 10.85 m and 11.01 m once pulled tight. It replaces a scipy Dijkstra
    over a graph of the whole mask: 5 -> 2.5 ms a UAV on the scale bench's maps, 6.5 -> 5 ms on
    the paper's 300 x 300 maps (string pulling included)."""
    h, w = mask.shape
    n = h * w
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    start, goal = r0 * w + c0, r1 * w + c1
    g[start] = 0.0
    heap = [(math.hypot(r1 - r0, c1 - c0), start)]
    found = False
    popped = 0
    while len(heap) > 0:
        _f, v = heapq.heappop(heap)
        popped += 1
        if (popped & 255) == 0 and flag_set(stop) != 0:
            break
        if closed[v]:
            continue
        closed[v] = True
        if v == goal:
            found = True
            break
        r, c = v // w, v % w
        for k in range(moves.shape[0]):
            dr, dc = moves[k, 0], moves[k, 1]
            rr, cc = r + dr, c + dc
            if rr < 0 or rr >= h or cc < 0 or cc >= w or not mask[rr, cc]:
                continue
            if abs(dc) == 2 and not (mask[r, c + dc // 2] and mask[rr, c + dc // 2]):
                continue
            if abs(dr) == 2 and not (mask[r + dr // 2, c] and mask[r + dr // 2, cc]):
                continue
            u = rr * w + cc
            if closed[u]:
                continue
            ng = g[v] + math.hypot(dr, dc)
            if ng < g[u] - 1e-12:
                f = ng + math.hypot(r1 - rr, c1 - cc)
                if f <= limit:
                    g[u] = ng
                    parent[u] = v
                    heapq.heappush(heap, (f, u))
    if not found:
        return np.zeros((0, 2), dtype=np.int64)
    k, v = 1, goal
    while v != start:
        v = parent[v]
        k += 1
    out = np.empty((k, 2), dtype=np.int64)
    v = goal
    for j in range(k - 1, -1, -1):
        out[j, 0], out[j, 1] = v // w, v % w
        v = parent[v]
    return out


#: the grid shortcut searches a grid of at most this many cells: a map whose field has more
#: (a 256 x 256 Moving AI map read at 1 m per cell has a 5122 x 5122 field at 5 cm) is searched
#: on blocks of k x k field cells (``SearchGrid``). Measured on Berlin_1_256 at 1 m per cell, 8
#: UAVs: the whole 26 M-cell field took 0.4-3.2 s per UAV (10.4 s for the 8, no deadline could
#: stop it); blocks of 3 (2.9 M cells) 0.01-0.3 s, paths within 0.15 % of the field's once pulled
#: tight; blocks of 6 (0.7 M) 0.004-0.05 s, but 0.05-0.7 % longer, and 4.5 % for one UAV whose
#: shortest way takes a 1 m street that 0.3 m blocks lose. Maps of the paper's size (300 x 300
#: field cells) are searched cell by cell.
GRID_SHORTCUT_MAX_CELLS = 4_000_000


class SearchGrid:
    """The mask the grid shortcut searches: the field's own (``k == 1``) or, on a big map, blocks
    of k x k field cells, k the least that keeps the grid under ``GRID_SHORTCUT_MAX_CELLS``.

    A block is a search cell when the field certifies a free margin of S / sqrt(2) (S = k
    field cells, plus a micrometre) at its centre: every point of the segment to an 8-neighbour
    block, and of a knight move over two search cells, is within S / sqrt(2) of a centre, so the
    search's moves stay free, as the field's own mask promises for its cells. It loses passages
    narrower than about 1.4 S + 2 r that the field's mask keeps (the channel paths still offer
    them: the grid path only replaces a channel path when it is shorter)."""

    def __init__(self, field_, max_cells: int = GRID_SHORTCUT_MAX_CELLS):
        self.field = field_
        h, w = field_.mask.shape
        self.k = k = max(1, math.ceil(math.sqrt(h * w / max_cells)))
        self.cell_m = k * field_.cell_m
        if k == 1:
            self.mask = np.ascontiguousarray(field_.mask, dtype=np.bool_)
            return
        rows = np.arange(math.ceil(h / k)) * k + 0.5 * (k - 1)
        cols = np.arange(math.ceil(w / k)) * k + 0.5 * (k - 1)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        xy = field_.pixel_to_xy(rr, cc).reshape(-1, 2)
        margin = np.asarray(field_.radius_at(xy)).reshape(len(rows), len(cols))
        self.mask = np.ascontiguousarray(margin >= self.cell_m / math.sqrt(2.0) + 1e-6)

    def centres(self, rows, cols) -> np.ndarray:
        """Map-frame centres of search cells."""
        k = self.k
        return self.field.pixel_to_xy(np.asarray(rows) * k + 0.5 * (k - 1), np.asarray(cols) * k + 0.5 * (k - 1))

    def cell_of(self, p: np.ndarray) -> tuple[int, int] | None:
        """The search cell nearest p whose centre p sees along a certified segment: the cell of
        p or, on blocks, one of its 8 neighbours (a point near a wall lies in a block that is
        not a search cell); None when there is none."""
        row, col = self.field.xy_to_pixel_float(p[None, :])
        k, (h, w) = self.k, self.mask.shape
        r0 = int(math.floor((float(row[0]) - 0.5 * (k - 1)) / k + 0.5))
        c0 = int(math.floor((float(col[0]) - 0.5 * (k - 1)) / k + 0.5))
        ring = ((0, 0),) if k == 1 else tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1))
        cand = [(r0 + dr, c0 + dc) for dr, dc in ring
                if 0 <= r0 + dr < h and 0 <= c0 + dc < w and self.mask[r0 + dr, c0 + dc]]
        if not cand:
            return None
        xy = self.centres([r for r, _ in cand], [c for _, c in cand])
        ok = self.field.certify_segments(np.repeat(p[None, :], len(cand), axis=0), xy)
        order = np.argsort(np.hypot(*(xy - p).T))
        for i in order:
            if ok[i]:
                return cand[int(i)]
        return None


_SEARCH_GRIDS: dict[int, tuple] = {}


def search_grid(field_) -> SearchGrid:
    """The field's ``SearchGrid``, built once per field (a few of them live at a time)."""
    hit = _SEARCH_GRIDS.get(id(field_))
    if hit is not None and hit[0] is field_:
        return hit[1]
    grid = SearchGrid(field_)
    if len(_SEARCH_GRIDS) >= 4:
        _SEARCH_GRIDS.pop(next(iter(_SEARCH_GRIDS)))
    _SEARCH_GRIDS[id(field_)] = (field_, grid)
    return grid


def grid_shortcut(field_, a: np.ndarray, b: np.ndarray, limit_m: float, deadline: float = math.inf,
                  grid: SearchGrid | None = None) -> np.ndarray | None:
    """A certified any-angle path from a to b no longer than ``limit_m``, or None: the shortest
    16-connected path over the search grid's cells (``SearchGrid``: the field's certified cells,
    or blocks of them on a big map), from the cell a sees to the one b sees (``_grid_astar``),
    then certified string pulling and the elastic band. It finds the way round
    the blocks that the LRCG's channels may miss (a gap the GVD pruning left out), which the
    channel paths cannot offer. (The cell path searched on the mask at twice the cell size, a
    quarter of the cells, was 3x faster but its paths pulled tight worse: the scale bench's
    single-UAV task 10.93 m instead of 10.85 m, the paper's 8-UAV scenario1 task 125.36 s
    instead of 124.55 s; so blocks are only for maps too big to search cell by cell.) None too
    when the deadline passes during the search. ``grid``: the search grid (default the field's
    own, ``search_grid``)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if limit_m < float(np.hypot(*(b - a))):
        return None  # no path is shorter than the straight line (the channel path may be it)
    sg = grid if grid is not None else search_grid(field_)
    ends = [sg.cell_of(p) for p in (a, b)]
    if ends[0] is None or ends[1] is None:
        return None
    # a 16-connected path is at most 1.0274 times the any-angle one (8-connected: 1.0824)
    limit_cells = (1.04 * limit_m + 2 * sg.cell_m) / sg.cell_m if math.isfinite(limit_m) else np.inf
    rc = _grid_astar(sg.mask, *ends[0], *ends[1], float(limit_cells), GRID_MOVES, stop_flag(deadline))
    if len(rc) == 0:
        return None
    pts = np.vstack([a, sg.centres(rc[:, 0], rc[:, 1]), b])
    pts = tighten(field_, string_pull(field_, pts, reach=len(pts)))
    return pts if polyline_length(pts) <= limit_m else None


def shortcut_path(g: LRCG, s: int, t: int, config, on_grid: bool = False, deadline: float = math.inf) -> tuple:
    """The shortest unconstrained CDPS path over the bounded-suboptimal channel paths, pulled
    tight with certified straight segments (the elastic band only on the winner: it is the
    costly part and does not change which candidate is shortest by much); with ``on_grid``,
    the grid path instead when it is shorter. Returns (the shortcut path, the channel path it
    replaced or None); either may be None."""
    best, best_len = None, math.inf
    for centres, radii in channel_paths(g, s, t, config.shortcut_paths, config.shortcut_suboptimality):
        pts = string_pull(g.field, shortest_through(centres, radii, config.cdps_layer_points, config.chord_margin))
        length = polyline_length(pts)
        if length < best_len:
            best, best_len = pts, length
    best = tighten(g.field, best) if best is not None else None
    if on_grid:
        limit = polyline_length(best) if best is not None else math.inf
        other = grid_shortcut(g.field, g.points[s], g.points[t], limit - 1e-6, deadline)
        if other is not None:
            return other, best
    return best, None


def embed(g: LRCG, s: int, t: int, pts: np.ndarray, orig_ids: list[int], originals: np.ndarray,
          radii: np.ndarray) -> int:
    """Put a shortcut path into g; returns how many vertices were added."""
    chain = [s]
    cut = [0]
    links: dict[int, int] = {}
    for k in range(1, len(pts) - 1):
        d = np.hypot(*(originals - pts[k]).T)
        seen = np.nonzero(d <= radii)[0]
        if len(seen):
            links[k] = orig_ids[int(seen[np.argmin(d[seen])])]
            cut.append(k)
    cut.append(len(pts) - 1)
    added = 0
    for k in cut[1:-1]:
        v = g.add_vertex(pts[k], "shortcut")
        added += 1
        g.add_edge(v, links[k], np.stack([pts[k], g.points[links[k]]]))
        chain.append(v)
    chain.append(t)
    for a, b, ka, kb in zip(chain[:-1], chain[1:], cut[:-1], cut[1:]):
        if kb > ka:
            g.refinable.add(g.add_edge(a, b, disc_chain(g.field, pts[ka:kb + 1])))
    return added


def embed_shortcuts(g: LRCG, starts: list[int], goals: list[int], config, deadline: float = math.inf) -> tuple[int, list]:
    """Shortcut-path embedding for every UAV; returns the number of vertices added and the
    shortcut path (points, or None) of every UAV. Past the deadline the remaining UAVs get
    none and nothing more is embedded (the caller reports the timeout)."""
    orig = [v for v, k in enumerate(g.kinds) if k in ("joint", "terminal", "loop")]
    originals = np.array([g.points[v] for v in orig]) if orig else np.zeros((0, 2))
    radii = np.array([g.radii[v] for v in orig]) if orig else np.zeros(0)
    added = 0
    # (UAVs that swap places could share one shortcut flown both ways, but then they meet head
    # on along one line and the repair sends one round a detour: each computes its own)
    paths, replaced = [], []
    on_grid = len(starts) <= config.grid_shortcut_uavs
    for s, t in zip(starts, goals):
        best, other = shortcut_path(g, s, t, config, on_grid, deadline) if time.perf_counter() <= deadline else (None, None)
        paths.append(best)
        replaced.append(other)
    # a channel path that a grid path replaced is embedded too: another way round, for when the
    # shorter one runs past a UAV parked at its goal
    for s, t, pts, other in zip(starts, goals, paths, replaced):
        if time.perf_counter() > deadline:  # the plan ends in a timeout: embedding the rest is time lost
            break
        for p in (pts, other):
            if p is not None and len(p) >= 2:
                added += embed(g, s, t, p, orig, originals, radii)
    return added, paths
