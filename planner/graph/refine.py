"""Channel sub-path homotopy and local refinement (paper eq. 17-33), as cheap overlays.

A constraint-tree node holds a ``GraphView``: the base LRCG plus a small map
``edge id -> L`` (the refinement state matrix, stored sparsely). The vertices and edges a
refinement adds depend only on the base graph, the edge and L, so they are built once in a
shared ``RefinementCache`` and every view that refines the same edge the same way reuses them;
branching a view copies a dict of a few entries, never the graph.

Choices where the paper is vague (said here so users know):
* The homotopy parameter of sub-path h is ``u_h = m + (1 - 2m)(h - 1)/(L - 1)`` with a chord
  margin m (default 0.1) instead of m = 0: the paper's outermost sub-paths run along the chord
  endpoints, which lie on the boundary of the free discs, i.e. touching obstacles.
* Extended vertices are also joined to their own parent vertex (the segment lies in the
  parent's disc), so a UAV standing at a vertex can step aside into a sub-path.
* The edge from an extended vertex to a neighbour J_N of its parent (eq. 25-26) keeps the
  paper's shape [extended vertex, channel(parent -> J_N) from its second centre on]; where that
  second centre is not inside the parent's disc (channel built from J_N's end) the parent itself
  is kept as the second point, so the edge stays certified.
* An edge whose chords fail (two consecutive discs do not cross, or two sub-paths would cross:
  sharp turns, or discs that grow fast along the channel as they do in open space, where the
  next disc swallows the chord) is refined into offset lanes instead (a departure from the
  paper, issue 12): lane h runs through the interior centres moved sideways by
  ``(2 u_h - 1) 0.8 r_k`` along the channel's normal, every segment of it and every link to the
  parent vertices and their neighbours certified by the distance field; lanes or links that
  fail are left out. Without them two UAVs swapping along one wide-open straight line had no
  way to pass. When fewer than two lanes survive, ``RefinementCache.get`` returns None and the
  edge stays as it is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..geometry import chords, polyline_length, segments_cross_many
from ..search.spacetime import Pieces
from .lrcg import LRCG

Vertex = int | tuple  # base vertices are ints; extended ones are ("x", edge, L, h, end)


class Move:
    """One traversable edge of a view, read from its tail: polyline points and length.

    A plain class with slots, not a dataclass: a plan makes thousands (every refinement and
    chain piece, every lattice step of a found path) and the dataclass's construction was 8 %
    of an 8-UAV plan's time. ``cum_m`` (distance along the polyline at each point) is worked
    out on first use. Compared by identity."""

    __slots__ = ("_cum", "_pieces", "base_edge", "length_m", "points", "to")

    def __init__(self, to: Vertex, points: np.ndarray, length_m: float, base_edge: int | None):
        self.to = to
        self.points = points
        self.length_m = length_m
        self.base_edge = base_edge  # the base channel it runs along, if it is one (refinable)
        self._cum = None
        self._pieces = None

    def __repr__(self) -> str:
        return f"Move(to={self.to!r}, {len(self.points)} points, {self.length_m:.3f} m, base_edge={self.base_edge})"

    @property
    def cum_m(self) -> np.ndarray:
        cum = self._cum
        if cum is None:
            p = self.points
            if len(p) == 2:  # most moves: a few microseconds of numpy saved on each
                cum = np.array([0.0, math.hypot(p[1, 0] - p[0, 0], p[1, 1] - p[0, 1])])
            else:
                steps = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.zeros(0)
                cum = np.concatenate([[0.0], np.cumsum(steps)])
            self._cum = cum
        return cum

    def pieces(self, speed: float) -> Pieces:
        """This move at ``speed`` as linear pieces starting at t = 0 (cached)."""
        if self._pieces is None:
            self._pieces = {}
        p = self._pieces.get(speed)
        if p is None:
            p = Pieces.of(self.cum_m / speed, self.points)
            self._pieces[speed] = p
        return p


@dataclass
class Refinement:
    """What refining one base edge into L sub-paths adds."""

    edge: int
    L: int
    positions: dict = field(default_factory=dict)  # extended vertex -> xy
    moves: dict = field(default_factory=dict)  # vertex -> list[Move] added at that vertex


def chord_fractions(L: int, margin: float) -> np.ndarray:
    """The homotopy parameters u_1..u_L of L sub-paths (or chord division points)."""
    if L == 1:
        return np.array([0.5])
    return margin + (1.0 - 2.0 * margin) * np.arange(L) / (L - 1)


def channel_chords(centres: np.ndarray, radii: np.ndarray):
    """Left and right chord endpoints z_L, z_R (eq. 17) of a channel, or None if a pair fails."""
    crosses, zl, zr = chords(centres, radii)
    if not crosses.all():
        return None
    return zl, zr


def sub_paths(centres: np.ndarray, radii: np.ndarray, L: int, margin: float = 0.1):
    """The L sub-paths of a channel with N > 2 discs (eq. 18-22): array (L, N-1, 2), or None."""
    chords = channel_chords(centres, radii)
    if chords is None:
        return None
    zl, zr = chords
    u = chord_fractions(L, margin)
    subs = zl[None, :, :] + u[:, None, None] * (zr - zl)[None, :, :]
    return subs if not _any_crossing(subs) else None


def _any_crossing(subs: np.ndarray) -> bool:
    """Whether two sub-paths cross (their segments between the same pair of chords meet)."""
    L = subs.shape[0]
    a, b = subs[:, :-1], subs[:, 1:]
    return any(segments_cross_many(a[h], b[h], a[g], b[g]).any() for h in range(L) for g in range(h + 1, L))


class RefinementCache:
    """Builds each (edge, L) refinement of one base graph once."""

    def __init__(self, base: LRCG, margin: float = 0.1, split_m: float = 0.0):
        self.base = base
        self.margin = margin
        self._built: dict[tuple[int, int], Refinement | None] = {}
        self._base_moves: dict[int, list[Move]] = {}
        self.split_m = split_m
        self._chains: dict[tuple, tuple] = {}
        self.waypoint_moves: dict[tuple, list[Move]] = {}
        self.waypoint_pos: dict[tuple, np.ndarray] = {}

    def split(self, v: Vertex, m: Move) -> Move:
        """A move longer than 1.5 ``split_m`` as a chain of pieces through waypoints about
        ``split_m`` apart (a departure from the paper, issue 12): a UAV can stop part-way along
        a long channel instead of needing the whole of it clear at once, which crowded searches
        failed for want of. Both directions of an edge share the waypoints (a waypoint joins its
        two neighbours both ways), so the graph stays symmetric. Returns the first piece from v."""
        if m.length_m <= 1.5 * self.split_m:
            return m
        half = 0.5 * m.length_m  # the polyline's midpoint tells parallel moves of one length apart
        mid = (round(float(np.interp(half, m.cum_m, m.points[:, 0])), 6),
               round(float(np.interp(half, m.cum_m, m.points[:, 1])), 6))
        key = (frozenset((v, m.to)), round(m.length_m, 9), mid)
        chain = self._chains.get(key)
        if chain is None:
            chain = self._build_chain(v, m, len(self._chains))
            self._chains[key] = chain
        first_end, fwd, bwd = chain
        return fwd[0] if v == first_end else bwd[-1]

    def _build_chain(self, v: Vertex, m: Move, cid: int) -> tuple:
        n = math.ceil(m.length_m / self.split_m)
        cum, pts = m.cum_m, m.points
        cuts = [m.length_m * k / n for k in range(n + 1)]
        at = np.empty((n + 1, 2))
        at[:, 0], at[:, 1] = np.interp(cuts, cum, pts[:, 0]), np.interp(cuts, cum, pts[:, 1])
        ways = [("w", cid, k) for k in range(1, n)]
        for k, w in enumerate(ways, start=1):
            self.waypoint_pos[w] = at[k]
        ends = [v, *ways, m.to]
        fwd, bwd = [], []
        for k in range(n):
            inner = (cum > cuts[k] + 1e-9) & (cum < cuts[k + 1] - 1e-9)
            piece = np.concatenate([at[k:k + 1], pts[inner], at[k + 1:k + 2]])
            length = polyline_length(piece)
            fwd.append(Move(ends[k + 1], piece, length, m.base_edge))
            bwd.append(Move(ends[k], piece[::-1].copy(), length, m.base_edge))
        for k, w in enumerate(ways, start=1):
            self.waypoint_moves[w] = [fwd[k], bwd[k - 1]]
        return v, fwd, bwd

    def base_moves(self, v: int) -> list[Move]:
        """The moves of the unrefined graph at base vertex v (``base_edge`` set where refinable)."""
        out = self._base_moves.get(v)
        if out is None:
            g = self.base
            out = []
            for nb, eid in g.adj[v]:
                centres, _ = g.edges[eid].oriented_from(v)
                out.append(Move(nb, centres, g.edges[eid].length_m, eid if eid in g.refinable else None))
            self._base_moves[v] = out
        return out

    def get(self, edge: int, L: int) -> Refinement | None:
        key = (edge, L)
        if key not in self._built:
            self._built[key] = self._build(edge, L)
        return self._built[key]

    def _build(self, eid: int, L: int) -> Refinement | None:
        g = self.base
        ch = g.edges[eid]
        ref = Refinement(eid, L)
        if len(ch.radii) > 2:
            subs = sub_paths(ch.centres, ch.radii, L, self.margin)
            if subs is None:
                return self._build_offsets(eid, L)
            for h in range(L):
                v1, v2 = ("x", eid, L, h, 0), ("x", eid, L, h, 1)
                ref.positions[v1], ref.positions[v2] = subs[h, 0], subs[h, -1]
                self._link(ref, v1, v2, subs[h], None)
                self._join_parent(ref, v1, ch.a, eid)
                self._join_parent(ref, v2, ch.b, eid)
        else:
            chords = channel_chords(ch.centres, ch.radii)
            if chords is None:
                return None
            zl, zr = chords
            for h, u in enumerate(chord_fractions(L, self.margin)):
                v = ("x", eid, L, h, 0)
                ref.positions[v] = zl[0] + u * (zr[0] - zl[0])
                self._join_parent(ref, v, ch.a, eid)
                self._join_parent(ref, v, ch.b, eid)
        return ref

    def _build_offsets(self, eid: int, L: int) -> Refinement | None:
        """Offset lanes of a channel whose chords fail (see the module docstring)."""
        g = self.base
        ch = g.edges[eid]
        c, r = ch.centres, ch.radii
        if len(r) < 3 or L < 2:
            return None
        tangent = np.zeros_like(c)
        tangent[1:-1] = c[2:] - c[:-2]
        norm = np.hypot(*tangent[1:-1].T)
        if (norm <= 0).any():
            return None
        normal = np.stack([-tangent[1:-1, 1], tangent[1:-1, 0]], axis=1) / norm[:, None]
        f = g.field
        ref = Refinement(eid, L)
        lanes = 0
        for h, u in enumerate(chord_fractions(L, self.margin)):
            pts = c[1:-1] + ((2 * u - 1) * 0.8 * r[1:-1])[:, None] * normal
            full = np.vstack([c[:1], pts, c[-1:]])
            if not f.certify_segments(full[:-1], full[1:]).all():
                continue
            lanes += 1
            v1, v2 = ("x", eid, L, h, 0), ("x", eid, L, h, 1)
            ref.positions[v1], ref.positions[v2] = pts[0], pts[-1]
            if len(pts) > 1:
                self._link(ref, v1, v2, pts, None)
            self._link(ref, v1, ch.a, np.stack([pts[0], c[0]]), None)
            self._link(ref, v2, ch.b, np.stack([pts[-1], c[-1]]), None)
            for v, parent in ((v1, ch.a), (v2, ch.b)):
                xy = ref.positions[v]
                for nb, other in g.adj[parent]:
                    if other == eid:
                        continue
                    centres, _ = g.edges[other].oriented_from(parent)
                    line = np.vstack([xy, centres[1:]]) if len(centres) > 2 else np.vstack([xy, centres[-1:]])
                    if f.certify_segments(line[:1], line[1:2]).all():
                        self._link(ref, v, nb, line, None)
        if lanes < 2:
            return None
        return ref

    def _link(self, ref: Refinement, u: Vertex, w: Vertex, points: np.ndarray, base_edge) -> None:
        length = polyline_length(points)
        ref.moves.setdefault(u, []).append(Move(w, points, length, base_edge))
        ref.moves.setdefault(w, []).append(Move(u, points[::-1], length, base_edge))

    def _join_parent(self, ref: Refinement, v: Vertex, parent: int, own_edge: int) -> None:
        """Edges from extended vertex v to its parent and to the parent's other neighbours."""
        g = self.base
        xy = ref.positions[v]
        p_xy, p_r = g.points[parent], g.radii[parent]
        self._link(ref, v, parent, np.stack([xy, p_xy]), None)
        for nb, eid in g.adj[parent]:
            if eid == own_edge:
                continue
            centres, _ = g.edges[eid].oriented_from(parent)
            if len(centres) > 2 and math.dist(centres[1], p_xy) <= p_r:
                pts = np.vstack([xy, centres[1:]])
            else:
                pts = np.vstack([xy, centres])
            self._link(ref, v, nb, pts, None)


class GraphView:
    """The LRCG of one constraint-tree node: base graph + refined edges (an overlay)."""

    def __init__(self, base: LRCG, cache: RefinementCache, refined: dict[int, int] | None = None):
        self.base = base
        self.cache = cache
        self.refined: dict[int, int] = dict(refined or {})
        self._moves: dict[Vertex, list[Move]] = {}
        self._touching: dict[int, list[Refinement]] = {}
        self._refs = [r for r in (cache.get(e, L) for e, L in self.refined.items()) if r is not None]
        for ref in self._refs:
            for v in ref.moves:
                if isinstance(v, int):
                    self._touching.setdefault(v, []).append(ref)

    @property
    def key(self) -> tuple:
        return tuple(sorted(self.refined.items()))

    def refine(self, counts: dict[int, int], should_stop=None) -> GraphView:
        """A new view with the given edges refined into L sub-paths (refined edges stay as they
        are); once ``should_stop()`` says so, the edges not refined yet stay as they are."""
        new = dict(self.refined)
        for k, (eid, L) in enumerate(counts.items()):
            if should_stop is not None and k % 4 == 3 and should_stop():
                break
            if eid not in new and self.cache.get(eid, L) is not None:
                new[eid] = L
        if new == self.refined:
            return self
        return GraphView(self.base, self.cache, new)

    def refinements(self) -> list[Refinement]:
        """The refinements this view adds to the base graph."""
        return list(self._refs)

    def position(self, v: Vertex) -> np.ndarray:
        if isinstance(v, int):
            return self.base.points[v]
        if v[0] == "w":
            return self.cache.waypoint_pos[v]
        return self.cache.get(v[1], v[2]).positions[v]

    def moves(self, v: Vertex) -> list[Move]:
        """Every edge leaving v in this view (a long one: the first piece of its chain, see
        ``RefinementCache.split``)."""
        out = self._moves.get(v)
        if out is not None:
            return out
        if isinstance(v, int):
            out = list(self.cache.base_moves(v))
            for ref in self._touching.get(v, ()):
                out.extend(ref.moves[v])
        elif v[0] == "w":
            out = list(self.cache.waypoint_moves[v])
        else:
            out = list(self.cache.get(v[1], v[2]).moves[v])
        if self.cache.split_m > 0 and not (isinstance(v, tuple) and v[0] == "w"):
            out = [self.cache.split(v, m) for m in out]
        self._moves[v] = out
        return out
