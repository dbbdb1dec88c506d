"""The approximate generalized Voronoi diagram and its topological graph (paper eq. 9-11).

The GVD is the one-cell-thin, topology-preserving skeleton (scikit-image ``skeletonize``) of the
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

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage as ndi
from skimage.morphology import skeletonize

from .field import ClearanceField

EIGHT = np.ones((3, 3), dtype=bool)
JOINT, TERMINAL, LOOP = "joint", "terminal", "loop"


@dataclass
class GvdGraph:
    """Vertices (map-frame points with a kind) and edges (ordered point chains, ends included)."""

    points: list[np.ndarray] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)
    edges: dict[int, tuple[int, int, np.ndarray]] = field(default_factory=dict)
    skeleton: np.ndarray | None = None  # the GVD pixels (padded fine grid)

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


def build_gvd(field_: ClearanceField, spur_cells: int = 4) -> GvdGraph:
    """The GVD of ``field_.mask`` and its pruned topological graph."""
    skel = skeletonize(field_.mask)
    graph = _trace(skel, field_)
    _prune_spurs(graph, field_, spur_cells * field_.cell_m)
    graph.skeleton = skel
    return graph


def _neighbour_count(skel: np.ndarray) -> np.ndarray:
    """How many of its 8 neighbours each pixel has on the skeleton."""
    return ndi.convolve(skel.astype(np.int8), np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.int8), mode="constant")


def _trace(skel: np.ndarray, field_: ClearanceField) -> GvdGraph:
    count = _neighbour_count(skel)
    # a pixel with three or more skeleton neighbours; false joints on staircase corners end up
    # with two edges and are merged away by the pruning
    joint = skel & (count >= 3)
    terminal = skel & (count == 1)
    isolated = skel & (count == 0)
    vertex_mask = joint | terminal | isolated
    vlabels, nv = ndi.label(vertex_mask, structure=EIGHT)
    graph = GvdGraph()
    clearance = field_.clearance
    # one vertex per cluster, placed at its pixel of largest clearance
    vr, vc = np.nonzero(vertex_mask)
    if nv:
        lab = vlabels[vr, vc]
        order = np.lexsort((-clearance[vr, vc], lab))  # by label, best clearance first
        first = order[np.r_[True, lab[order][1:] != lab[order][:-1]]]
        is_joint = np.zeros(nv + 1, dtype=bool)
        np.logical_or.at(is_joint, lab, joint[vr, vc])
        for i in first:
            graph.add_vertex(field_.pixel_to_xy(vr[i], vc[i]), JOINT if is_joint[lab[i]] else TERMINAL)
    chains = skel & ~vertex_mask
    clabels, nc = ndi.label(chains, structure=EIGHT)
    h, w = skel.shape
    offsets = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    # vertex clusters that touch directly: an edge with no chain pixels between
    seen_pairs = set()
    for r, c in zip(vr, vc):
        a = vlabels[r, c] - 1
        for dr, dc in offsets:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and vlabels[rr, cc] and vlabels[rr, cc] - 1 != a:
                b = vlabels[rr, cc] - 1
                if (min(a, b), max(a, b)) not in seen_pairs:
                    seen_pairs.add((min(a, b), max(a, b)))
                    graph.add_edge(a, b, np.stack([graph.points[a], graph.points[b]]))
    if not nc:
        return graph
    slices = ndi.find_objects(clabels)
    for lab, sl in enumerate(slices, start=1):
        r0, c0 = sl[0].start, sl[1].start
        sub = clabels[sl] == lab
        pix = [(r0 + r, c0 + c) for r, c in zip(*np.nonzero(sub))]
        pixset = set(pix)
        # which vertex clusters does this chain touch, and at which of its pixels
        touch: dict[int, tuple[int, int]] = {}
        for r, c in pix:
            for dr, dc in offsets:
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and vlabels[rr, cc]:
                    touch.setdefault(vlabels[rr, cc] - 1, (r, c))
        if not touch:  # a closed loop with no vertex: give it one
            r, c = pix[0]
            v = graph.add_vertex(field_.pixel_to_xy(r, c), LOOP)
            pixset.discard((r, c))
            touch = {v: _neighbour_in(pixset, r, c, offsets)}
            _loop_edges(graph, field_, v, pixset, touch[v], offsets)
            continue
        vids = list(touch)
        if len(vids) == 1:
            _loop_edges(graph, field_, vids[0], pixset, touch[vids[0]], offsets)
            continue
        start = vids[0]
        parent = _bfs(pixset, touch[start], offsets)
        for other in vids[1:]:
            chain = _path_back(parent, touch[other])[::-1]  # from start's pixel to other's
            pts = field_.pixel_to_xy(np.array([p[0] for p in chain]), np.array([p[1] for p in chain]))
            graph.add_edge(start, other, np.vstack([graph.points[start], pts, graph.points[other]]))
    return graph


def _neighbour_in(pixset, r, c, offsets):
    for dr, dc in offsets:
        if (r + dr, c + dc) in pixset:
            return (r + dr, c + dc)
    return (r, c)


def _bfs(pixset, start, offsets) -> dict:
    parent = {start: None}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in offsets:
            q = (r + dr, c + dc)
            if q in pixset and q not in parent:
                parent[q] = (r, c)
                queue.append(q)
    return parent


def _path_back(parent: dict, end) -> list:
    out = []
    node = end
    while node is not None:
        out.append(node)
        node = parent.get(node)
    return out


def _loop_edges(graph: GvdGraph, field_: ClearanceField, v: int, pixset, start, offsets) -> None:
    """A chain that leaves vertex v and comes back: split it at its middle by a new vertex."""
    parent = _bfs(pixset, start, offsets)
    if len(parent) < 3:
        return  # a stub of a pixel or two: noise
    far = list(parent)[-1]
    chain = _path_back(parent, far)[::-1]
    if len(chain) < 3:
        return
    m = len(chain) // 2
    mid = graph.add_vertex(field_.pixel_to_xy(*chain[m]), LOOP)
    pts = field_.pixel_to_xy(np.array([p[0] for p in chain]), np.array([p[1] for p in chain]))
    graph.add_edge(v, mid, np.vstack([graph.points[v], pts[: m + 1]]))
    graph.add_edge(mid, v, np.vstack([pts[m:], graph.points[v]]))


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
