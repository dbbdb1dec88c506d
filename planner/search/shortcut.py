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

from ..geometry import polyline_length
from ..graph.lrcg import LRCG
from .cdps import disc_chain, shortest_through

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


_GRIDS: dict[int, tuple] = {}  # id(field) -> (field, graph, ids, cells): one grid graph per field


def _grid_graph(field_):
    """The 8-connected graph of the field's certified cells (``ClearanceField.mask``: every
    segment between two neighbouring mask cells is certified free), edge weights in metres."""
    hit = _GRIDS.get(id(field_))
    if hit is not None and hit[0] is field_:
        return hit[1:]
    from scipy.sparse import coo_matrix

    mask = field_.mask
    h, w = mask.shape
    ids = -np.ones(mask.shape, dtype=np.int64)
    rows, cols = np.nonzero(mask)
    ids[rows, cols] = np.arange(len(rows))
    src, dst, cost = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        ok[ok] = mask[r2[ok], c2[ok]]
        a, b = ids[rows[ok], cols[ok]], ids[r2[ok], c2[ok]]
        length = math.hypot(dr, dc) * field_.cell_m
        src += [a, b]
        dst += [b, a]
        cost += [np.full(len(a), length)] * 2
    n = len(rows)
    graph = coo_matrix((np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()
    _GRIDS.clear()  # one map at a time is what a planning run needs
    _GRIDS[id(field_)] = (field_, graph, ids, np.stack([rows, cols], axis=1))
    return graph, ids, np.stack([rows, cols], axis=1)


def grid_shortcut(field_, a: np.ndarray, b: np.ndarray, limit_m: float) -> np.ndarray | None:
    """A certified any-angle path from a to b no longer than ``limit_m``, or None: Dijkstra on
    the field's certified cells (from the cell a sees to the one b sees), then certified string
    pulling and the elastic band. It finds the way round the blocks that the LRCG's channels
    may miss (a gap the GVD pruning left out), which the channel paths cannot offer."""
    from scipy.sparse.csgraph import dijkstra

    graph, ids, cells = _grid_graph(field_)
    ends = []
    for p in (a, b):
        r, c = field_.xy_to_pixel(np.asarray(p, dtype=float)[None, :])
        node = ids[int(r[0]), int(c[0])] if 0 <= r[0] < ids.shape[0] and 0 <= c[0] < ids.shape[1] else -1
        if node < 0 or not field_.certify_segments(p[None, :], field_.pixel_to_xy(*cells[node])[None, :])[0]:
            return None
        ends.append(int(node))
    # an 8-connected path is at most 1 / cos(22.5 deg) = 1.0824 times the any-angle one
    dist, pred = dijkstra(graph, indices=ends[0], return_predecessors=True, limit=1.09 * limit_m + 2 * field_.cell_m)
    if not np.isfinite(dist[ends[1]]):
        return None
    nodes = [ends[1]]
    while nodes[-1] != ends[0]:
        nodes.append(int(pred[nodes[-1]]))
    rc = cells[nodes[::-1]]
    pts = np.vstack([a, field_.pixel_to_xy(rc[:, 0], rc[:, 1]), b])
    pts = tighten(field_, string_pull(field_, pts, reach=len(pts)))
    return pts if polyline_length(pts) <= limit_m else None


def shortcut_path(g: LRCG, s: int, t: int, config, on_grid: bool = False) -> tuple:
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
        other = grid_shortcut(g.field, g.points[s], g.points[t], limit - 1e-6)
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
    none (the caller reports the timeout)."""
    orig = [v for v, k in enumerate(g.kinds) if k in ("joint", "terminal", "loop")]
    originals = np.array([g.points[v] for v in orig]) if orig else np.zeros((0, 2))
    radii = np.array([g.radii[v] for v in orig]) if orig else np.zeros(0)
    added = 0
    # (UAVs that swap places could share one shortcut flown both ways, but then they meet head
    # on along one line and the repair sends one round a detour: each computes its own)
    paths, replaced = [], []
    on_grid = len(starts) <= config.grid_shortcut_uavs
    for s, t in zip(starts, goals):
        best, other = shortcut_path(g, s, t, config, on_grid) if time.perf_counter() <= deadline else (None, None)
        paths.append(best)
        replaced.append(other)
    # a channel path that a grid path replaced is embedded too: another way round, for when the
    # shorter one runs past a UAV parked at its goal
    for s, t, pts, other in zip(starts, goals, paths, replaced):
        for p in (pts, other):
            if p is not None and len(p) >= 2:
                added += embed(g, s, t, p, orig, originals, radii)
    return added, paths
