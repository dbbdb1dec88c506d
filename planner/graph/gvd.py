"""The approximate generalized Voronoi diagram and its topological graph (paper eq. 9-11).

The GVD is the one-cell-thin, topology-preserving skeleton (directional thinning, ``thinning``) of the
conservative free mask of the distance field. Thinning a free region down to its centre lines
gives the set of points equidistant from the two nearest obstacle boundaries, to within a cell,
and it keeps every hole: so it includes the GVD of a single non-convex obstacle and of the map
border, and it stays connected inside every free-space component.

Topological graph: joint vertices are skeleton pixels with three or more branches (adjacent joint
pixels are merged into one vertex), terminal vertices have one neighbour, and edges are the
ordered pixel chains between vertices. A loop with no vertex on it gets one. Spurs left by grid
noise are pruned: a terminal branch is removed when its length is at most
``max(spur_cells * cell, r_M(joint))``, i.e. when it lies inside the joint's free disc, so any
point of it sees the joint in a straight line and nothing reachable is lost.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import PreparationStopped
from ..maps.field import ClearanceField
from .gvdtrace import trace
from .thinning import thin

JOINT, TERMINAL, LOOP = "joint", "terminal", "loop"


@dataclass
class GvdGraph:
    """Vertices (map-frame points with a kind) and edges (ordered point chains, ends included)."""

    points: list[np.ndarray] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)
    edges: dict[int, tuple[int, int, np.ndarray]] = field(default_factory=dict)
    skeleton: np.ndarray | None = None  # the GVD pixels (padded fine grid)
    thinning_s: float = 0.0  # of the build time, how long the thinning took

    def add_vertex(self, xy, kind: str) -> int:
        self.points.append(np.asarray(xy, dtype=float))
        self.kinds.append(kind)
        return len(self.points) - 1

    def add_edge(self, a: int, b: int, chain: np.ndarray) -> int:
        key = max(self.edges, default=-1) + 1
        self.edges[key] = (a, b, np.asarray(chain, dtype=float))
        return key

    def degree(self) -> np.ndarray:
        deg = np.zeros(len(self.points), dtype=int)
        for a, b, _ in self.edges.values():
            deg[a] += 1
            deg[b] += 1
        return deg

    def incident(self) -> list[list[int]]:
        inc: list[list[int]] = [[] for _ in self.points]
        for key, (a, b, _) in self.edges.items():
            inc[a].append(key)
            if b != a:
                inc[b].append(key)
        return inc


def build_gvd(field_: ClearanceField, spur_cells: int = 4, should_stop=None) -> GvdGraph:
    """The GVD of ``field_.mask`` and its pruned topological graph.

    ``should_stop()``, if given, is asked while thinning and between the steps after it; a True
    answer raises ``PreparationStopped``.
    """
    t0 = time.perf_counter()
    skel = thin(field_.mask, should_stop)
    thinning_s = time.perf_counter() - t0
    if should_stop is not None and should_stop():
        raise PreparationStopped("the GVD graph")
    graph = _trace(skel, field_)
    _prune_spurs(graph, field_, spur_cells * field_.cell_m)
    graph.skeleton = skel
    graph.thinning_s = thinning_s
    return graph


def _trace(skel: np.ndarray, field_: ClearanceField) -> GvdGraph:
    """Vertices and edges of the skeleton (the pixel work is compiled: ``gvdtrace``)."""
    t = trace(skel, field_.clearance)
    graph = GvdGraph()
    vertex_pixels = np.concatenate([t.cluster_pixel, t.loop_pixel])
    points = field_.pixel_to_xy(*t.rows_cols(vertex_pixels)).reshape(-1, 2)
    kinds = [JOINT if j else TERMINAL for j in t.cluster_joint] + [LOOP] * len(t.loop_pixel)
    graph.points = list(points)
    graph.kinds = kinds
    chain_xy = field_.pixel_to_xy(*t.rows_cols(t.chain)).reshape(-1, 2)
    for key, (a, b, s, e) in enumerate(zip(t.edge_a.tolist(), t.edge_b.tolist(), t.edge_start.tolist(),
                                           t.edge_end.tolist())):
        graph.edges[key] = (a, b, np.vstack([points[a], chain_xy[s:e], points[b]]))
    return graph


def chain_length(chain: np.ndarray) -> float:
    return float(np.hypot(*np.diff(chain, axis=0).T).sum()) if len(chain) > 1 else 0.0


def _prune_spurs(graph: GvdGraph, field_: ClearanceField, min_len: float) -> None:
    """Remove short terminal branches, then merge the joints left with two edges."""
    for _ in range(3):
        inc = graph.incident()
        removed = False
        for v, edges in enumerate(inc):
            if graph.kinds[v] != TERMINAL or len(edges) != 1:
                continue
            key = edges[0]
            if key not in graph.edges:
                continue
            a, b, chain = graph.edges[key]
            other = b if a == v else a
            if len(inc[other]) < 3:
                continue  # never cut the last link of a component
            r_joint = float(field_.radius_at(graph.points[other]))
            if chain_length(chain) <= max(min_len, r_joint):
                del graph.edges[key]
                graph.kinds[v] = "removed"
                inc[other].remove(key)
                removed = True
        _merge_degree_two(graph)
        if not removed:
            break
    _drop_removed_vertices(graph)


def _merge_degree_two(graph: GvdGraph) -> None:
    inc = graph.incident()
    for v, edges in enumerate(inc):
        if graph.kinds[v] != JOINT or len(edges) != 2:
            continue
        k1, k2 = edges
        if k1 not in graph.edges or k2 not in graph.edges or k1 == k2:
            continue
        a1, b1, c1 = graph.edges[k1]
        a2, b2, c2 = graph.edges[k2]
        u, c1 = (a1, c1) if b1 == v else (b1, c1[::-1])  # chain u -> v
        w_, c2 = (b2, c2) if a2 == v else (a2, c2[::-1])  # chain v -> w
        if u == v or w_ == v or u == w_:
            continue  # would make a self-loop: keep the vertex
        del graph.edges[k1]
        del graph.edges[k2]
        graph.add_edge(u, w_, np.vstack([c1, c2[1:]]))
        graph.kinds[v] = "removed"
        inc = graph.incident()


def _drop_removed_vertices(graph: GvdGraph) -> None:
    keep = [i for i, k in enumerate(graph.kinds) if k != "removed"]
    remap = {old: new for new, old in enumerate(keep)}
    graph.points = [graph.points[i] for i in keep]
    graph.kinds = [graph.kinds[i] for i in keep]
    graph.edges = {n: (remap[a], remap[b], c) for n, (a, b, c) in enumerate(graph.edges.values())}
