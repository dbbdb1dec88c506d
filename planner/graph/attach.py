"""Connecting arbitrary free points (starts, goals) to the LRCG by certified straight segments.

A segment a-b is certified free when |ab| <= r_M(a) + r_M(b): the two free discs cover it.
A point is joined to the nearest channel disc centre it is certified to see, and from there along
that channel to both of its vertices. A point that sees no centre (deep in a pocket the GVD
pruning left out) walks the conservative free mask (8-neighbour steps, each certified) to the
first pixel that sees one, or that sees a graph vertex (an open field's GVD can be a single vertex
with no channel at all); the walk is then string-pulled with the same certificate.
"""
from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.spatial import cKDTree

from ..errors import PlannerError
from .lrcg import LRCG

MAX_DIRECT_VERTICES = 3


class CentreIndex:
    """Nearest-neighbour look-up of every channel disc centre of a graph."""

    def __init__(self, g: LRCG):
        pts, radii, owner = [], [], []
        for eid, ch in enumerate(g.edges):
            pts.append(ch.centres)
            radii.append(ch.radii)
            owner.extend((eid, i) for i in range(len(ch.radii)))
        self.points = np.vstack(pts) if pts else np.zeros((0, 2))
        self.radii = np.concatenate(radii) if radii else np.zeros(0)
        self.owner = owner
        self.tree = cKDTree(self.points) if len(self.points) else None
        self.r_max = float(self.radii.max()) if len(self.radii) else 0.0
        # the graph's vertices as arrays: joining a point looks at all of them, and a Python
        # loop over them per start and goal took seconds for hundreds of UAVs
        self.n_vertices = g.n_vertices
        self.vertex_points = np.array(g.points, dtype=float).reshape(-1, 2)
        self.vertex_radii = np.array(g.radii, dtype=float)
        self.vertex_joinable = np.array([k not in ("start", "goal") for k in g.kinds], dtype=bool)

    def near_vertices(self, g: LRCG, xy: np.ndarray, r: float, below: int) -> list[tuple[float, int]]:
        """(distance, id) of the vertices u < ``below`` of ``g`` (not starts or goals) that xy sees:
        ``|xy - u| <= r + r_M(u)``. Vertices this index was built with are screened with numpy
        (a nanometre of slack), and every distance is then taken with ``math.dist``, as before."""
        n = min(self.n_vertices, below)
        out = []
        if n:
            d = np.hypot(*(self.vertex_points[:n] - xy).T)
            hit = np.nonzero(self.vertex_joinable[:n] & (d <= r + self.vertex_radii[:n] + 1e-9))[0]
            out = [(math.dist(xy, g.points[u]), int(u)) for u in hit.tolist()]
            out = [(d_u, u) for d_u, u in out if d_u <= r + g.radii[u]]
        for u in range(n, below):  # vertices added to g after this index was made
            if g.kinds[u] in ("start", "goal"):
                continue
            d_u = math.dist(xy, g.points[u])
            if d_u <= r + g.radii[u]:
                out.append((d_u, u))
        return out

    def visible_from(self, xy, r: float) -> int | None:
        """Index of the nearest centre whose disc and C(xy, r) cover the segment between them."""
        if self.tree is None:
            return None
        idx = self.tree.query_ball_point(xy, r + self.r_max)
        if not idx:
            return None
        idx = np.asarray(idx)
        d = np.hypot(*(self.points[idx] - xy).T)
        ok = d <= r + self.radii[idx]
        if not ok.any():
            return None
        return int(idx[ok][np.argmin(d[ok])])


def attach_point(g: LRCG, xy, kind: str, index: CentreIndex | None = None) -> int:
    """Add a vertex at ``xy`` to ``g`` with certified edges into the graph; returns its id."""
    xy = np.asarray(xy, dtype=float)
    field_ = g.field
    r = float(field_.radius_at(xy))
    if r <= 0.0:
        raise PlannerError(f"point ({xy[0]:.3f}, {xy[1]:.3f}) has no certified clearance from obstacles")
    index = index or CentreIndex(g)
    v = g.add_vertex(xy, kind)
    # straight to nearby vertices it sees
    near = index.near_vertices(g, xy, r, v)
    for _, u in sorted(near)[:MAX_DIRECT_VERTICES]:
        g.add_edge(v, u, np.stack([xy, g.points[u]]))
    c = index.visible_from(xy, r)
    prefix = [xy]
    if c is None:
        walk = _walk_to_visible(g, xy, index, below=v)
        if walk is None:
            if near:
                return v
            raise PlannerError(f"point ({xy[0]:.3f}, {xy[1]:.3f}) cannot be joined to the channel graph")
        prefix, c, u = walk
        if u is not None:  # the walk ends in sight of a vertex: one edge straight to it
            if not any(w == u for _, w in near):
                g.add_edge(v, u, np.vstack([np.asarray(prefix, dtype=float), g.points[u]]))
            return v
    eid, i = index.owner[c]
    ch = g.edges[eid]
    prefix = np.asarray(prefix, dtype=float)
    if i > 0:
        g.add_edge(v, ch.a, np.vstack([prefix, ch.centres[: i + 1][::-1]]))
    if i < len(ch.radii) - 1:
        g.add_edge(v, ch.b, np.vstack([prefix, ch.centres[i:]]))
    return v


def _walk_to_visible(g: LRCG, xy: np.ndarray, index: CentreIndex, below: int, max_pixels: int = 200_000):
    """Dijkstra on the free mask from xy to the first pixel that sees a channel centre or a
    vertex u < ``below``: (string-pulled walk without its end, centre index or None, vertex or None)."""
    field_ = g.field
    mask = field_.mask
    r0, c0 = field_.xy_to_pixel(xy)
    r_xy = float(field_.radius_at(xy))
    h, w = mask.shape
    # pixels next to xy that xy is certified to reach
    starts = []
    for dr in range(-2, 3):
        for dc in range(-2, 3):
            rr, cc = int(r0) + dr, int(c0) + dc
            if 0 <= rr < h and 0 <= cc < w and mask[rr, cc]:
                p = field_.pixel_to_xy(rr, cc)
                if math.dist(p, xy) <= r_xy + field_.clearance[rr, cc]:
                    starts.append((math.dist(p, xy), (rr, cc)))
    if not starts:
        return None
    dist = {}
    parent = {}
    heap = []
    for d, p in starts:
        dist[p] = d
        parent[p] = None
        heapq.heappush(heap, (d, p))
    steps = [(dr, dc, math.hypot(dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    popped = 0
    while heap and popped < max_pixels:
        d, p = heapq.heappop(heap)
        if d > dist.get(p, math.inf):
            continue
        popped += 1
        pxy = field_.pixel_to_xy(*p)
        c = index.visible_from(pxy, float(field_.clearance[p]))
        seen = [] if c is not None else index.near_vertices(g, pxy, float(field_.clearance[p]), below)
        if c is not None or seen:
            u = min(seen)[1] if seen else None
            chain = []
            node = p
            while node is not None:
                chain.append(node)
                node = parent[node]
            chain = chain[::-1]
            pts = field_.pixel_to_xy(np.array([q[0] for q in chain]), np.array([q[1] for q in chain]))
            pts = np.vstack([xy, pts, index.points[c] if u is None else g.points[u]])
            pulled = string_pull(pts, field_.radius_at(pts))
            return pulled[:-1], c, u
        for dr, dc, cost in steps:
            q = (p[0] + dr, p[1] + dc)
            if 0 <= q[0] < h and 0 <= q[1] < w and mask[q]:
                nd = d + cost * field_.cell_m
                if nd < dist.get(q, math.inf):
                    dist[q] = nd
                    parent[q] = p
                    heapq.heappush(heap, (nd, q))
    return None


def string_pull(points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Drop intermediate points while the shortcut stays certified (keeps both ends)."""
    keep = [0]
    i = 0
    n = len(points)
    while i < n - 1:
        j = n - 1
        while j > i + 1 and math.dist(points[i], points[j]) > radii[i] + radii[j]:
            j -= 1
        keep.append(j)
        i = j
    return points[keep]
