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


#: how far (pixels) the walk looks for its first pixel from the point it joins
REACH_PIXELS = 2


def _disc_march(field_, a: np.ndarray, b: np.ndarray, r_b: float, max_steps: int = 200) -> list | None:
    """Points from a towards b, each the last one's certified radius further (sphere tracing),
    until b's disc (radius ``r_b``) is reached: each point's disc meets the next one's, so the
    chain a, points, b is certified like any other chain of the graph. None when the march stalls
    (the segment grazes an obstacle) or takes more than ``max_steps``. It joins a point whose own
    certified margin is a sliver (within a cell of a wall) to the mask, where one disc test to
    the nearest pixels fails: about one such point in ten was refused ("cannot be joined to the
    channel graph") on the warehouse map, though the planner certified it free."""
    d = math.dist(a, b)
    if d <= 0:
        return []
    u = (np.asarray(b, dtype=float) - a) / d
    out = []
    t = 0.0
    for _ in range(max_steps):
        r = float(field_.radius_at(a + t * u))
        if r < 1e-6:
            return None
        if t + r + r_b >= d:
            return out
        t += r
        out.append(a + t * u)
    return None


def _walk_to_visible(g: LRCG, xy: np.ndarray, index: CentreIndex, below: int, max_pixels: int = 200_000):
    """Dijkstra on the free pixels from xy to the first pixel that sees a channel centre or a
    vertex u < ``below``: (string-pulled walk without its end, centre index or None, vertex or None).

    It walks the conservative free mask, where every 8-neighbour step is certified, and also the
    pixels of positive clearance off the mask (a sliver of free space along a wall, or a slot
    just wider than the UAV): a step there is taken when the two discs cover it or a chain of
    discs does (``_disc_march``, whose points join the walk). A start or goal within about a
    cell of a wall lies among such pixels: walking the mask alone refused about one in ten of
    the points the planner certifies free on the warehouse map."""
    field_ = g.field
    mask = field_.mask
    clearance = field_.clearance
    r0, c0 = field_.xy_to_pixel(xy)
    r_xy = float(field_.radius_at(xy))
    h, w = mask.shape

    def step_chain(a, r_a, q) -> list | None:
        """The points between a and pixel q's centre that certify the step, or None."""
        b = field_.pixel_to_xy(*q)
        r_b = max(float(clearance[q]), 0.0)
        if math.dist(a, b) <= r_a + r_b:
            return []
        return _disc_march(field_, a, b, r_b)

    dist: dict[tuple[int, int], float] = {}
    parent: dict[tuple[int, int], tuple[int, int] | None] = {}
    via: dict[tuple[int, int], list] = {}  # the march points before each pixel on its best walk
    heap = []
    # pixels next to xy that xy is certified to reach
    for dr in range(-REACH_PIXELS, REACH_PIXELS + 1):
        for dc in range(-REACH_PIXELS, REACH_PIXELS + 1):
            q = (int(r0) + dr, int(c0) + dc)
            if not (0 <= q[0] < h and 0 <= q[1] < w and clearance[q] > 0):
                continue
            chain = step_chain(xy, r_xy, q)
            if chain is None:
                continue
            d = math.dist(field_.pixel_to_xy(*q), xy)
            if d < dist.get(q, math.inf):
                dist[q], parent[q], via[q] = d, None, chain
                heapq.heappush(heap, (d, q))
    if not heap:
        return None
    steps = [(dr, dc, math.hypot(dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    popped = 0
    while heap and popped < max_pixels:
        d, p = heapq.heappop(heap)
        if d > dist.get(p, math.inf):
            continue
        popped += 1
        pxy = field_.pixel_to_xy(*p)
        c = index.visible_from(pxy, float(clearance[p]))
        seen = [] if c is not None else index.near_vertices(g, pxy, float(clearance[p]), below)
        if c is not None or seen:
            u = min(seen)[1] if seen else None
            chain = []
            node = p
            while node is not None:
                chain.append(node)
                node = parent[node]
            pts = [xy]
            for q in chain[::-1]:
                pts.extend(via[q])
                pts.append(field_.pixel_to_xy(*q))
            pts = np.vstack(pts + [index.points[c] if u is None else g.points[u]])
            pulled = string_pull(pts, field_.radius_at(pts))
            return pulled[:-1], c, u
        for dr, dc, cost in steps:
            q = (p[0] + dr, p[1] + dc)
            if not (0 <= q[0] < h and 0 <= q[1] < w and clearance[q] > 0):
                continue
            nd = d + cost * field_.cell_m
            if nd >= dist.get(q, math.inf):
                continue
            chain = [] if mask[p] and mask[q] else step_chain(pxy, float(clearance[p]), q)
            if chain is None:
                continue
            dist[q], parent[q], via[q] = nd, p, chain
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
