"""The locally refinable channel graph (paper section 4.1, eq. 12-16).

Every edge of the GVD graph becomes a *channel*: a sequence of intersecting free discs
C(x_k, r_M(x_k)) from one vertex to the other. Consecutive centres are certified free
segments, because x_{k+1} lies inside C(x_k) (eq. 14) or, where the paper's conditions cannot be
met (a corridor narrower than a couple of cells), the two discs together cover the segment.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np

from ..errors import PreparationStopped
from ..geometry import polyline_length
from ..maps.field import ClearanceField
from .gvd import GvdGraph


@dataclass(frozen=True, eq=False)
class Channel:
    """A channel edge: disc centres (N, 2) from vertex ``a`` to vertex ``b`` and their radii."""

    a: int
    b: int
    centres: np.ndarray
    radii: np.ndarray
    by_eq14: np.ndarray | None = None  # per step a -> b: chosen by eq. (14) (else covered by its discs)
    built_from_a: bool = True  # which end eq. (14)-(16) started from

    @cached_property
    def length_m(self) -> float:  # searches ask for it thousands of times; the centres never change
        return polyline_length(self.centres)

    def oriented_from(self, v: int) -> tuple[np.ndarray, np.ndarray]:
        """(centres, radii) read from vertex v to the other end."""
        if v == self.a:
            return self.centres, self.radii
        return self.centres[::-1], self.radii[::-1]

    def other(self, v: int) -> int:
        return self.b if v == self.a else self.a


def construct_channel(chain: np.ndarray, radii: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices into ``chain`` of the circle centres chosen by eq. (14)-(16), from chain[0],
    and for each step whether eq. (14) chose it (False: the final step or a fallback).

    The next point is the nearest one along the chain that is at least
    ``max(lam r_k, sqrt(r_k^2 - r_n^2))`` away, inside C(x_k), and whose common chord with C(x_k)
    crosses the segment (eq. 14; we also require the chord not to fall behind x_k, which eq. 14
    leaves implicit). Where no point qualifies we take the farthest chain point inside C(x_k),
    or the next chain point, so the construction always ends at the other vertex.
    """
    chain = np.ascontiguousarray(chain, dtype=float)
    return _construct(chain, np.ascontiguousarray(radii, dtype=float), float(lam))


@numba.njit(cache=True, nogil=True)
def _construct(chain, radii, lam):
    # compiled: one step per circle, looked up thousands of times per map. Distances are
    # hypot(), which is what numpy's hypot gives; the earlier Python loop took the distance to
    # the chain's end with math.dist, which can differ in the last bit (only an exact tie with
    # a radius could tell)
    n = len(chain)
    idx = np.empty(n + 1, dtype=np.int64)
    by_eq14 = np.empty(n + 1, dtype=np.bool_)
    idx[0] = 0
    m = 1
    k = 0
    step = 1.0
    if n > 1:
        step = math.inf
        for i in range(n - 1):
            step = min(step, math.hypot(chain[i + 1, 0] - chain[i, 0], chain[i + 1, 1] - chain[i, 1]))
    step = max(step, 1e-9)
    while True:
        xk0, xk1, rk = chain[k, 0], chain[k, 1], radii[k]
        if math.hypot(xk0 - chain[n - 1, 0], xk1 - chain[n - 1, 1]) <= rk or k >= n - 2:
            idx[m] = n - 1
            by_eq14[m - 1] = False
            return idx[:m + 1].copy(), by_eq14[:m].copy()
        hi = min(n - 1, k + 2 + int(3.0 * rk / step))
        chosen = -1
        last_inside = -1
        for j in range(k + 1, hi):
            d = math.hypot(chain[j, 0] - xk0, chain[j, 1] - xk1)
            rn = radii[j]
            if d <= rk:
                last_inside = j
                if chosen < 0 and d >= max(lam * rk, math.sqrt(max(rk * rk - rn * rn, 0.0))) \
                        and d * d >= rn * rn - rk * rk:
                    chosen = j
        by_eq14[m - 1] = chosen >= 0
        if chosen >= 0:
            k = chosen
        elif last_inside >= 0:
            k = last_inside
        else:
            k = k + 1
        idx[m] = k
        m += 1


def union_area(centres: np.ndarray, radii: np.ndarray) -> float:
    """Area covered by a chain of discs (consecutive overlaps removed; exact for chains)."""
    area = float(np.sum(np.pi * radii ** 2))
    return _minus_lenses(area, np.ascontiguousarray(centres, dtype=float), np.ascontiguousarray(radii, dtype=float))


@numba.njit(cache=True, nogil=True)
def _minus_lenses(area, centres, radii):
    for k in range(len(radii) - 1):
        d = math.hypot(centres[k + 1, 0] - centres[k, 0], centres[k + 1, 1] - centres[k, 1])
        area -= _lens_area(d, radii[k], radii[k + 1])
    return area


@numba.njit(cache=True, nogil=True)
def _lens_area(d, r1, r2):
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return math.pi * min(r1, r2) ** 2
    a1 = r1 * r1 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2 * r2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    tri = 0.5 * math.sqrt(max((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2), 0.0))
    return a1 + a2 - tri


def build_channel(chain: np.ndarray, field_: ClearanceField, lam: float, radii: np.ndarray | None = None):
    """The channel of one GVD edge, built from both ends; the one covering more area is kept.

    Returns centres, radii and the eq. (14) flag of each step, all read from chain[0], and
    whether the construction started from chain[0]. ``radii`` (r_M along the chain) may be
    given when the caller has them already.
    """
    if radii is None:
        radii = field_.radius_at(chain)
    fwd, fwd_ok = construct_channel(chain, radii, lam)
    bwd, bwd_ok = construct_channel(chain[::-1], radii[::-1], lam)
    bwd, bwd_ok = (len(chain) - 1 - bwd)[::-1], bwd_ok[::-1]
    area_fwd, area_bwd = union_area(chain[fwd], radii[fwd]), union_area(chain[bwd], radii[bwd])
    if area_fwd >= area_bwd:
        return chain[fwd], radii[fwd], fwd_ok, True
    return chain[bwd], radii[bwd], bwd_ok, False


class LRCG:
    """The base channel graph: vertices with their free discs, channel edges, adjacency.

    It is built once per map and extended per task (start and goal points, shortcut paths);
    refinement never changes it (see ``refine.GraphView``).
    """

    def __init__(self, field_: ClearanceField, lam: float):
        self.field = field_
        self.lam = float(lam)
        self.points: list[np.ndarray] = []
        self.radii: list[float] = []
        self.kinds: list[str] = []
        self.edges: list[Channel] = []
        self.adj: list[list[tuple[int, int]]] = []  # per vertex: (neighbour, edge id)
        #: edges conflict-oriented refinement may refine: the map's channels and the embedded
        #: shortcut paths (Algorithm 2 names the initial edges; shortcut edges are channels too,
        #: and without refining them two UAVs on one shortcut could never pass side by side).
        #: Edges that join a start or goal to the graph are not refined.
        self.refinable: set[int] = set()

    @classmethod
    def from_gvd(cls, gvd: GvdGraph, field_: ClearanceField, lam: float = 0.6, should_stop=None) -> "LRCG":
        """The channels of every GVD edge; ``should_stop()`` (if given) is asked between
        channels, and a True answer raises ``PreparationStopped``."""
        g = cls(field_, lam)
        for p, kind in zip(gvd.points, gvd.kinds):
            g.add_vertex(p, kind)
        edges = [(a, b, chain) for a, b, chain in gvd.edges.values() if a != b]
        if edges:  # r_M of every chain point in one look-up
            chains = [chain for _, _, chain in edges]
            ends = np.cumsum([len(chain) for chain in chains])
            all_radii = np.split(field_.radius_at(np.vstack(chains)), ends[:-1])
        for (a, b, chain), radii in zip(edges, all_radii if edges else []):
            if should_stop is not None and should_stop():
                raise PreparationStopped("the LRCG")
            centres, radii, by_eq14, from_a = build_channel(chain, field_, lam, radii)
            g.add_edge(a, b, centres, radii, by_eq14, from_a)
        g.refinable = set(range(len(g.edges)))
        return g

    @property
    def n_vertices(self) -> int:
        return len(self.points)

    def add_vertex(self, xy, kind: str) -> int:
        xy = np.asarray(xy, dtype=float)
        self.points.append(xy)
        self.radii.append(float(self.field.radius_at(xy)))
        self.kinds.append(kind)
        self.adj.append([])
        return len(self.points) - 1

    def add_edge(self, a: int, b: int, centres, radii=None, by_eq14=None, built_from_a=True) -> int:
        centres = np.asarray(centres, dtype=float).copy()
        centres[0], centres[-1] = self.points[a], self.points[b]
        if radii is None:
            radii = self.field.radius_at(centres)
        eid = len(self.edges)
        self.edges.append(Channel(a, b, centres, np.asarray(radii, dtype=float), by_eq14, built_from_a))
        self.adj[a].append((b, eid))
        self.adj[b].append((a, eid))
        return eid

    def copy(self) -> "LRCG":
        """A copy that can be extended without touching this graph (channels are shared)."""
        g = LRCG(self.field, self.lam)
        g.points = list(self.points)
        g.radii = list(self.radii)
        g.kinds = list(self.kinds)
        g.edges = list(self.edges)
        g.adj = [list(a) for a in self.adj]
        g.refinable = set(self.refinable)
        return g

    def n_circles(self) -> int:
        return int(sum(len(e.radii) for e in self.edges))

    def components(self) -> np.ndarray:
        """Connected-component label of every vertex."""
        label = np.full(self.n_vertices, -1)
        comp = 0
        for s in range(self.n_vertices):
            if label[s] >= 0:
                continue
            stack = [s]
            label[s] = comp
            while stack:
                v = stack.pop()
                for w, _ in self.adj[v]:
                    if label[w] < 0:
                        label[w] = comp
                        stack.append(w)
            comp += 1
        return label
