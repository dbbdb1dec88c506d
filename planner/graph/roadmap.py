"""Search spaces beside the LRCG: the free-space lattice and probabilistic roadmaps.

The lattice is the grid baselines' search space and the second space of LRCG-HCBS's
prioritised fallback and anytime search (``search.hcbs``); the roadmaps are CBS-MP's.

A ``Roadmap`` is a fixed undirected graph of points joined by straight, certified-free edges.
It offers what the low level (``planner.search.lowlevel``) needs of a search space -- ``key``,
``position(v)``, ``moves(v)`` -- plus ``distances_to(goal)``, the exact reverse-Dijkstra
heuristic (scipy on the whole graph at once, cached per goal). Moves are made on first use,
so a large lattice costs memory only where a search goes.

Edges are certified with the same distance field the LRCG uses (sphere tracing of r_M,
``ClearanceField.certify_segments``), so every planner flies in the same free space and is
judged by the same verifier. The low level searches a roadmap compiled (``sipp.CompiledRoadmap``).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..errors import PreparationStopped, TaskError
from ..maps.field import ClearanceField
from ..task import Task
from .refine import Move


class Distances:
    """Graph distances to one goal, read like the low level's heuristic dict (finite = reachable)."""

    __slots__ = ("d",)

    def __init__(self, d: np.ndarray):
        self.d = d

    def __getitem__(self, v: int) -> float:
        return float(self.d[v])

    def __contains__(self, v) -> bool:
        return isinstance(v, (int, np.integer)) and 0 <= v < len(self.d) and bool(np.isfinite(self.d[v]))


class Roadmap:
    """Points and certified straight edges between them; a search space for ``LowLevel``."""

    def __init__(self, points: np.ndarray, edges: np.ndarray, key: str):
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        self.key = key
        n = len(self.points)
        lengths = np.hypot(*(self.points[edges[:, 1]] - self.points[edges[:, 0]]).T)
        both = np.concatenate([edges, edges[:, ::-1]])
        self.graph = coo_matrix((np.concatenate([lengths, lengths]), (both[:, 0], both[:, 1])), shape=(n, n)).tocsr()
        self._moves: dict[int, list[Move]] = {}
        self._dist: dict[int, Distances] = {}

    @property
    def n_vertices(self) -> int:
        return len(self.points)

    @property
    def n_edges(self) -> int:
        return self.graph.nnz // 2

    def position(self, v: int) -> np.ndarray:
        return self.points[v]

    def moves(self, v: int) -> list[Move]:
        out = self._moves.get(v)
        if out is None:
            lo, hi = self.graph.indptr[v], self.graph.indptr[v + 1]
            p = self.points[v]
            out = [Move(int(w), np.stack([p, self.points[w]]), float(d), None)
                   for w, d in zip(self.graph.indices[lo:hi], self.graph.data[lo:hi])]
            self._moves[v] = out
        return out

    def distances_to(self, goal: int) -> Distances:
        h = self._dist.get(goal)
        if h is None:
            h = Distances(dijkstra(self.graph, directed=False, indices=goal))
            self._dist[goal] = h
        return h

    def components(self) -> np.ndarray:
        return connected_components(self.graph, directed=False)[1]

    def edge_segments(self) -> np.ndarray:
        """Every edge once, as an (n, 2, 2) array of endpoints (for drawing and tests)."""
        g = self.graph.tocoo()
        keep = g.row < g.col
        return np.stack([self.points[g.row[keep]], self.points[g.col[keep]]], axis=1)


#: pairs certified at once between two looks at ``should_stop`` (about 30 ms of sphere tracing)
CERTIFY_CHUNK = 65536


def _certified_pairs(field: ClearanceField, points: np.ndarray, pairs: np.ndarray, should_stop=None) -> np.ndarray:
    """The pairs (i, j) whose straight segment is certified free. With ``should_stop``, it is
    asked before each ``CERTIFY_CHUNK`` pairs (a 256 x 256 map's lattice has 2 M of them, about
    a second); ``PreparationStopped`` when it says stop."""
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    ok = np.zeros(len(pairs), dtype=bool)
    for lo in range(0, len(pairs), CERTIFY_CHUNK):
        if should_stop is not None and should_stop():
            raise PreparationStopped("the free-space lattice")
        part = pairs[lo:lo + CERTIFY_CHUNK]
        ok[lo:lo + len(part)] = field.certify_segments(points[part[:, 0]], points[part[:, 1]])
    return pairs[ok]


def _with_task_points(field: ClearanceField, points: np.ndarray, edges: np.ndarray, task: Task,
                      reach_m: float, what: str) -> tuple[np.ndarray, np.ndarray, list[int], list[int]]:
    """Add every start and goal as a vertex joined to the roadmap points it sees within reach_m."""
    tree = cKDTree(points) if len(points) else None
    extra_pts, extra_edges, starts, goals = [], [], [], []
    n = len(points)
    for u in task.uavs:
        for kind, out in (("start", starts), ("goal", goals)):
            p = np.asarray(getattr(u, kind), dtype=float)
            near = tree.query_ball_point(p, reach_m) if tree is not None else []
            near = np.array(sorted(near, key=lambda k: np.hypot(*(points[k] - p))), dtype=np.int64)
            ok = field.certify_segments(np.repeat(p[None], len(near), 0), points[near]) if len(near) else []
            seen = near[ok] if len(near) else near
            if len(seen) == 0:
                raise TaskError(f"UAV {u.name!r}: {kind} ({p[0]:.3f}, {p[1]:.3f}) sees no {what} vertex "
                                f"within {reach_m:.2f} m")
            vid = n + len(extra_pts)
            extra_pts.append(p)
            extra_edges.extend((vid, int(k)) for k in seen)
            out.append(vid)
    pts = np.vstack([points, np.array(extra_pts)]) if extra_pts else points
    e = np.vstack([edges, np.array(extra_edges, dtype=np.int64).reshape(-1, 2)])
    return pts, e, starts, goals


KING_MOVES = ((0, 1), (1, 0), (1, 1), (1, -1))  # (row, column) steps, each undirected pair once
KNIGHT_MOVES = ((1, 2), (2, 1), (2, -1), (1, -2))


def grid_roadmap(field: ClearanceField, task: Task, spacing_m: float,
                 knight_moves: bool = False, should_stop=None) -> tuple[Roadmap, list[int], list[int]]:
    """The 8-connected lattice of the free space at ``spacing_m``, with the task's starts and goals
    (16-connected with ``knight_moves``: also the (1, 2) steps, so that a path's heading is off
    the straight line by at most 13 degrees instead of 22.5, and its length by 2.7 % instead of
    8.2 %).

    Lattice points are cell centres of a grid of ``spacing_m`` over the map; a point is a vertex
    when r_M > 0 there (certified free after inflation), a move to one of its 8 (or 16)
    neighbours is an edge when its segment is certified. Starts and goals are extra vertices
    joined to the lattice points they see within 1.5 spacings. ``should_stop``: asked while the
    edges are certified (``_certified_pairs``).
    """
    x0, y0, x1, y1 = field.grid.bounds_m
    nx, ny = max(1, int((x1 - x0) / spacing_m)), max(1, int((y1 - y0) / spacing_m))
    gx = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    gy = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    X, Y = np.meshgrid(gx, gy)  # rows are y, columns x
    free = field.radius_at(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(ny, nx) > 0
    ids = -np.ones((ny, nx), dtype=np.int64)
    ids[free] = np.arange(int(free.sum()))
    points = np.stack([X[free], Y[free]], axis=1)
    pairs = []
    rows, cols = np.nonzero(free)
    for dr, dc in KING_MOVES + (KNIGHT_MOVES if knight_moves else ()):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 < ny) & (c2 >= 0) & (c2 < nx)
        ok[ok] = free[r2[ok], c2[ok]]
        pairs.append(np.stack([ids[rows[ok], cols[ok]], ids[r2[ok], c2[ok]]], axis=1))
    edges = _certified_pairs(field, points, np.vstack(pairs), should_stop)
    reach = 1.5 * spacing_m * math.sqrt(2)
    pts, e, starts, goals = _with_task_points(field, points, edges, task, reach, "grid")
    return Roadmap(pts, e, f"grid:{spacing_m}:{16 if knight_moves else 8}:{id(field)}"), starts, goals


def sample_free(field: ClearanceField, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points drawn uniformly from the certified free space (rejection sampling)."""
    x0, y0, x1, y1 = field.grid.bounds_m
    out = np.zeros((0, 2))
    for _ in range(1000):
        if len(out) >= n:
            break
        cand = rng.uniform([x0, y0], [x1, y1], size=(max(64, 2 * (n - len(out))), 2))
        out = np.vstack([out, cand[field.radius_at(cand) > 0]])
    return out[:n]


def prm_star_neighbours(n: int) -> int:
    """Neighbours of the k-nearest PRM* (Karaman and Frazzoli, 2011) in the plane: it needs
    k(n) > e (1 + 1/d) ln n with d = 2; we take ceil(2 e ln n) (34 at n = 500). With a fixed k a
    denser roadmap only has shorter, more jagged edges; with k(n) its paths approach the
    shortest ones as N_V grows."""
    return max(1, math.ceil(2 * math.e * math.log(max(n, 2))))


def prm_roadmap(field: ClearanceField, task: Task, n_vertices: int, rng: np.random.Generator,
                k_neighbours: int = 0, key: str = "prm") -> tuple[Roadmap, list[int], list[int]]:
    """A k-nearest PRM of ``n_vertices`` uniform free samples plus the task's starts and goals.

    Starts and goals join the samples before connection (the usual PRM query), so each point
    is tried against its k nearest points (``k_neighbours``, or PRM*'s k(n) when 0); an edge
    is kept where its segment is certified. A start that sees none of them stays alone: the
    planner reports that its roadmap does not join start and goal, not a bad task.
    """
    samples = sample_free(field, n_vertices, rng)
    ends = np.array([p for u in task.uavs for p in (u.start, u.goal)], dtype=float)
    points = np.vstack([samples, ends])
    k = min((k_neighbours or prm_star_neighbours(len(points))) + 1, len(points))
    _, nb = cKDTree(points).query(points, k=k)
    pairs = np.stack([np.repeat(np.arange(len(points)), k - 1), nb[:, 1:].ravel()], axis=1)
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    edges = _certified_pairs(field, points, pairs)
    starts = [len(samples) + 2 * i for i in range(len(task.uavs))]
    return Roadmap(points, edges, key), starts, [s + 1 for s in starts]


def union(roadmaps: list[Roadmap], key: str) -> tuple[Roadmap, list[int]]:
    """Disjoint union of roadmaps (one per UAV for CBS-MP): one graph, and each one's id offset."""
    offsets, pts, edges, n = [], [], [], 0
    for r in roadmaps:
        offsets.append(n)
        pts.append(r.points)
        g = r.graph.tocoo()
        keep = g.row < g.col
        edges.append(np.stack([g.row[keep], g.col[keep]], axis=1) + n)
        n += r.n_vertices
    return Roadmap(np.vstack(pts), np.vstack(edges), key), offsets
