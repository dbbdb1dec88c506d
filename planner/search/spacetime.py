"""Sets of moving obstacles as linear space-time segments, for fast validity checks.

A search asks thousands of times whether a short motion keeps d_min from a set of trajectories
(constraints, or the other UAVs' paths). ``SegmentSet`` stores every linear piece of those
trajectories as (t0, t1, position at t0, velocity) arrays; a query filters them by time overlap
and bounding box, then computes the exact closest approach of every remaining (motion piece,
segment) pair in closed form, in compiled loops (``stkernels``). ``separation`` is the verifier's independent
implementation of the same formula; the tests hold the two against each other.
"""
from __future__ import annotations

import math

import numpy as np

from . import stkernels as _k

FOREVER_S = 1e7
LONG_PIECE_S = 30.0  # pieces lasting longer go to the table's block of long pieces (see SegmentSet)


class Pieces:
    """A motion as linear pieces: start/end times, start positions and velocities (x and y apart).

    ``table`` packs them as rows (t0, t1, x, y, vx, vy) and ``box`` is (lox, loy, hix, hiy) of
    the points swept, as the compiled kernels take them; ``shift`` delays the whole motion."""

    __slots__ = ("hi", "lo", "shift", "t0", "t1", "table", "vx", "vy", "x", "y")

    def __init__(self, t0, t1, x, y, vx, vy, box=None):
        self.t0, self.t1, self.x, self.y, self.vx, self.vy = t0, t1, x, y, vx, vy
        if box is None:
            ex, ey = x + vx * (t1 - t0), y + vy * (t1 - t0)
            box = (min(x.min(), ex.min()), min(y.min(), ey.min()), max(x.max(), ex.max()), max(y.max(), ey.max()))
        self.lo = (float(box[0]), float(box[1]))
        self.hi = (float(box[2]), float(box[3]))
        table = np.empty((len(t0), 6))
        table[:, 0], table[:, 1], table[:, 2], table[:, 3], table[:, 4], table[:, 5] = t0, t1, x, y, vx, vy
        self.table = table
        self.shift = 0.0

    @classmethod
    def of(cls, mt: np.ndarray, mxy: np.ndarray) -> Pieces:
        """The pieces of a timed polyline (a single time: a point at that instant)."""
        mt = np.asarray(mt, dtype=float)
        mxy = np.asarray(mxy, dtype=float).reshape(-1, 2)
        if len(mt) == 2 and mt[1] > mt[0]:  # one straight move (most of them): plain floats
            t0, t1 = float(mt[0]), float(mt[1])
            (ax, ay), (bx, by) = mxy.tolist()
            dt = t1 - t0
            one = np.array
            return cls(one([t0]), one([t1]), one([ax]), one([ay]), one([(bx - ax) / dt]), one([(by - ay) / dt]),
                       (min(ax, bx), min(ay, by), max(ax, bx), max(ay, by)))
        if len(mt) > 1:
            dt = np.diff(mt)
            ok = dt > 0
            if ok.any():
                a = mxy[:-1][ok]
                v = (mxy[1:][ok] - a) / dt[ok][:, None]
                return cls(mt[:-1][ok], mt[1:][ok], a[:, 0], a[:, 1], v[:, 0], v[:, 1])
        z = np.zeros(1)
        return cls(mt[:1], mt[-1:], mxy[:1, 0], mxy[:1, 1], z, z)

    def shifted(self, dt: float) -> Pieces:
        """The same motion started dt later (positions at piece starts do not change)."""
        out = Pieces.__new__(Pieces)
        out.t0, out.t1 = self.t0 + dt, self.t1 + dt
        out.x, out.y, out.vx, out.vy, out.lo, out.hi = self.x, self.y, self.vx, self.vy, self.lo, self.hi
        out.table, out.shift = self.table, self.shift + dt
        return out


class SegmentSet:
    """Linear pieces of trajectories, each valid over a time window.

    The pieces are also kept as one table sorted by start time (``stkernels`` layout), which the
    compiled checks scan; the numpy arrays stay for code that reads them."""

    def __init__(self, t0, t1, p0, vel, owner):
        self.t0 = np.asarray(t0, dtype=float)
        self.t1 = np.asarray(t1, dtype=float)
        self.p0 = np.asarray(p0, dtype=float).reshape(-1, 2)
        self.vel = np.asarray(vel, dtype=float).reshape(-1, 2)
        self.owner = np.asarray(owner, dtype=np.int64)
        dur = np.minimum(self.t1 - self.t0, FOREVER_S)[:, None]
        p1 = self.p0 + self.vel * dur
        lo = np.minimum(self.p0, p1)
        hi = np.maximum(self.p0, p1)
        self.lox, self.loy, self.hix, self.hiy = lo[:, 0].copy(), lo[:, 1].copy(), hi[:, 0].copy(), hi[:, 1].copy()
        self.x, self.y = self.p0[:, 0].copy(), self.p0[:, 1].copy()
        self.vx, self.vy = self.vel[:, 0].copy(), self.vel[:, 1].copy()
        # short pieces sorted by start time, with the running maximum of their end times (a query
        # skips every row before the first that can still overlap it), then the long ones
        # (standing at a goal for ever) in a block of their own
        long = (self.t1 - self.t0) > LONG_PIECE_S
        order = np.concatenate([np.flatnonzero(~long)[np.argsort(self.t0[~long], kind="stable")],
                                np.flatnonzero(long)[np.argsort(self.t0[long], kind="stable")]])
        running = np.concatenate([np.maximum.accumulate(self.t1[order[: int((~long).sum())]]),
                                  np.full(int(long.sum()), np.inf)]) if len(order) else np.zeros(0)
        self.table = np.ascontiguousarray(np.column_stack(
            [self.t0, self.t1, self.x, self.y, self.vx, self.vy, self.lox, self.loy, self.hix, self.hiy])[order])
        self.table = np.ascontiguousarray(np.column_stack([self.table, running]))
        self.last_finite_s = float(self.t1[self.t1 < FOREVER_S].max()) if (self.t1 < FOREVER_S).any() else 0.0

    def _owner_sorted(self) -> np.ndarray:
        """The owners in the table's row order (the running maxima stay valid bounds)."""
        long = (self.t1 - self.t0) > LONG_PIECE_S
        order = np.concatenate([np.flatnonzero(~long)[np.argsort(self.t0[~long], kind="stable")],
                                np.flatnonzero(long)[np.argsort(self.t0[long], kind="stable")]])
        return self.owner[order]

    def __len__(self) -> int:
        return len(self.t0)

    @classmethod
    def empty(cls) -> SegmentSet:
        z = np.zeros(0)
        return cls(z, z, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64))

    @classmethod
    def from_trajectories(cls, items) -> SegmentSet:
        """items: (owner, t_s, xy_m, t_from, t_to); a trajectory holds its last point afterwards."""
        t0s, t1s, p0s, vels, owners = [], [], [], [], []
        for owner, t, xy, t_from, t_to in items:
            t = np.asarray(t, dtype=float)
            xy = np.asarray(xy, dtype=float).reshape(-1, 2)
            if len(t) > 1:
                dt = np.diff(t)
                ok = dt > 0
                a, b = t[:-1][ok], t[1:][ok]
                vel = (xy[1:][ok] - xy[:-1][ok]) / dt[ok][:, None]
                lo, hi = np.maximum(a, t_from), np.minimum(b, t_to)
                keep = hi >= lo
                p_lo = xy[:-1][ok][keep] + vel[keep] * (lo[keep] - a[keep])[:, None]
                t0s.append(lo[keep])
                t1s.append(hi[keep])
                p0s.append(p_lo)
                vels.append(vel[keep])
                owners.append(np.full(int(keep.sum()), owner))
            if t_to > t[-1]:
                t0s.append([max(t[-1], t_from)])
                t1s.append([t_to])
                p0s.append(xy[-1:])
                vels.append(np.zeros((1, 2)))
                owners.append([owner])
        if not t0s:
            return cls.empty()
        return cls(np.concatenate(t0s), np.concatenate(t1s), np.vstack(p0s), np.vstack(vels),
                   np.concatenate(owners))

    @classmethod
    def concat(cls, sets: list[SegmentSet]) -> SegmentSet:
        """One set holding the segments of several (cheaper than rebuilding from trajectories)."""
        sets = [x for x in sets if len(x)]
        if not sets:
            return cls.empty()
        if len(sets) == 1:
            return sets[0]
        return cls(np.concatenate([x.t0 for x in sets]), np.concatenate([x.t1 for x in sets]),
                   np.vstack([x.p0 for x in sets]), np.vstack([x.vel for x in sets]),
                   np.concatenate([x.owner for x in sets]))

    def min_distance(self, mt: np.ndarray, mxy: np.ndarray, d_limit: float = np.inf,
                     skip_owner: int | None = None) -> float:
        """Closest approach of a motion (times mt, points mxy) to any segment; values at or
        above ``d_limit`` may be reported as ``d_limit`` (the bounding-box filter drops them)."""
        return self.min_distance_pieces(Pieces.of(mt, mxy), d_limit, skip_owner)

    def min_distance_pieces(self, P: Pieces, d_limit: float = np.inf, skip_owner: int | None = None,
                            stop_below: float = -1.0) -> float:
        """``min_distance`` for a motion given as ``Pieces``; with ``stop_below`` it returns as
        soon as some distance under it is found (a yes/no question needs no exact minimum)."""
        if len(self.t0) == 0:
            return d_limit
        table = self.table
        if skip_owner is not None:
            table = np.ascontiguousarray(table[self._owner_sorted() != skip_owner])
            if len(table) == 0:
                return d_limit
        return float(_k.min_distance(table, P.table, P.shift, P.lo[0], P.lo[1], P.hi[0], P.hi[1],
                                     float(d_limit), float(stop_below)))

    def clears(self, mt: np.ndarray, mxy: np.ndarray, d_min: float, skip_owner: int | None = None) -> bool:
        """Whether the motion keeps at least d_min (less a nanometre) from every segment."""
        return self.min_distance_pieces(Pieces.of(mt, mxy), d_min, skip_owner, d_min - 1e-9) >= d_min - 1e-9

    def clears_pieces(self, P: Pieces, d_min: float, shift: float = 0.0) -> bool:
        """``clears`` for a motion given as ``Pieces`` (started ``shift`` seconds later)."""
        if len(self.t0) == 0:
            return True
        return _k.min_distance(self.table, P.table, P.shift + shift, P.lo[0], P.lo[1], P.hi[0], P.hi[1],
                               d_min, d_min - 1e-9) >= d_min - 1e-9

    def first_clear(self, P: Pieces, d_min: float, shift: float, step: float, tries: int) -> int:
        """The first k < tries for which the motion started at shift + k step clears, or -1."""
        if len(self.t0) == 0:
            return 0
        return int(_k.first_clear_shift(self.table, P.table, P.shift + shift, step, tries,
                                        P.lo[0], P.lo[1], P.hi[0], P.hi[1], d_min, math.inf))

    def clears_standing(self, p: np.ndarray, t_from: float, d_min: float) -> bool:
        """Whether standing at p from t_from on keeps d_min from every segment."""
        return self.clears(np.array([t_from, FOREVER_S]), np.stack([p, p]), d_min)


def unsafe_intervals(segments: SegmentSet, p: np.ndarray, d_min: float, tol: float = 1e-9) -> list[tuple[float, float]]:
    """Merged time intervals during which standing at p is closer than d_min to a segment."""
    if len(segments) == 0:
        return []
    iv = _k.unsafe_intervals(segments.table, float(p[0]), float(p[1]), float(d_min), tol)
    return [(float(a), float(b)) for a, b in iv]


def safe_intervals(segments: SegmentSet, p: np.ndarray, d_min: float) -> list[tuple[float, float]]:
    """The complement of ``unsafe_intervals`` in [0, FOREVER_S]: when standing at p is safe."""
    if len(segments) == 0:
        return [(0.0, FOREVER_S)]
    return [tuple(r) for r in _k.safe_intervals(segments.table, float(p[0]), float(p[1]), float(d_min), 1e-9,
                                                  FOREVER_S).tolist()]
