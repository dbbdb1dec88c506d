"""Sets of moving obstacles as linear space-time segments, for fast validity checks.

A search asks thousands of times whether a short motion keeps d_min from a set of trajectories
(constraints, or the other UAVs' paths). ``SegmentSet`` stores every linear piece of those
trajectories as (t0, t1, position at t0, velocity) arrays; a query filters them by time overlap
and bounding box, then computes the exact closest approach of every remaining (motion piece,
segment) pair in closed form, all in numpy. ``separation`` is the verifier's independent
implementation of the same formula; the tests hold the two against each other.
"""
from __future__ import annotations

import numpy as np

FOREVER_S = 1e7


class Pieces:
    """A motion as linear pieces: start/end times, start positions and velocities (x and y apart)."""

    __slots__ = ("t0", "t1", "x", "y", "vx", "vy", "lo", "hi")

    def __init__(self, t0, t1, x, y, vx, vy):
        self.t0, self.t1, self.x, self.y, self.vx, self.vy = t0, t1, x, y, vx, vy
        ex, ey = x + vx * (t1 - t0), y + vy * (t1 - t0)
        self.lo = (min(x.min(), ex.min()), min(y.min(), ey.min()))
        self.hi = (max(x.max(), ex.max()), max(y.max(), ey.max()))

    @classmethod
    def of(cls, mt: np.ndarray, mxy: np.ndarray) -> "Pieces":
        """The pieces of a timed polyline (a single time: a point at that instant)."""
        mt = np.asarray(mt, dtype=float)
        mxy = np.asarray(mxy, dtype=float).reshape(-1, 2)
        if len(mt) > 1:
            dt = np.diff(mt)
            ok = dt > 0
            if ok.any():
                a = mxy[:-1][ok]
                v = (mxy[1:][ok] - a) / dt[ok][:, None]
                return cls(mt[:-1][ok], mt[1:][ok], a[:, 0], a[:, 1], v[:, 0], v[:, 1])
        z = np.zeros(1)
        return cls(mt[:1], mt[-1:], mxy[:1, 0], mxy[:1, 1], z, z)

    def shifted(self, dt: float) -> "Pieces":
        """The same motion started dt later (positions at piece starts do not change)."""
        out = Pieces.__new__(Pieces)
        out.t0, out.t1 = self.t0 + dt, self.t1 + dt
        out.x, out.y, out.vx, out.vy, out.lo, out.hi = self.x, self.y, self.vx, self.vy, self.lo, self.hi
        return out


class SegmentSet:
    """Linear pieces of trajectories, each valid over a time window."""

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

    def __len__(self) -> int:
        return len(self.t0)

    @classmethod
    def empty(cls) -> "SegmentSet":
        z = np.zeros(0)
        return cls(z, z, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64))

    @classmethod
    def from_trajectories(cls, items) -> "SegmentSet":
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

    def min_distance(self, mt: np.ndarray, mxy: np.ndarray, d_limit: float = np.inf,
                     skip_owner: int | None = None) -> float:
        """Closest approach of a motion (times mt, points mxy) to any segment; values at or
        above ``d_limit`` may be reported as ``d_limit`` (the bounding-box filter drops them)."""
        return self.min_distance_pieces(Pieces.of(mt, mxy), d_limit, skip_owner)

    def min_distance_pieces(self, P: Pieces, d_limit: float = np.inf, skip_owner: int | None = None) -> float:
        """``min_distance`` for a motion given as ``Pieces``."""
        if len(self.t0) == 0:
            return d_limit
        ta, tb = P.t0[0], P.t1[-1]
        cand = (self.t0 <= tb) & (self.t1 >= ta)
        cand &= (self.lox <= P.hi[0] + d_limit) & (self.hix >= P.lo[0] - d_limit)
        cand &= (self.loy <= P.hi[1] + d_limit) & (self.hiy >= P.lo[1] - d_limit)
        if skip_owner is not None:
            cand &= self.owner != skip_owner
        idx = np.flatnonzero(cand)
        if len(idx) == 0:
            return d_limit
        st0, st1 = self.t0[idx], self.t1[idx]
        lo_t = np.maximum(P.t0[:, None], st0)
        hi_t = np.minimum(P.t1[:, None], st1)
        span = hi_t - lo_t
        valid = span >= 0
        # positions of both at the start of the common interval, and the relative velocity
        dx = (P.x[:, None] + P.vx[:, None] * (lo_t - P.t0[:, None])) - (self.x[idx] + self.vx[idx] * (lo_t - st0))
        dy = (P.y[:, None] + P.vy[:, None] * (lo_t - P.t0[:, None])) - (self.y[idx] + self.vy[idx] * (lo_t - st0))
        wx = P.vx[:, None] - self.vx[idx]
        wy = P.vy[:, None] - self.vy[idx]
        ww = wx * wx + wy * wy
        with np.errstate(invalid="ignore", divide="ignore"):
            tau = np.where(ww > 0, -(dx * wx + dy * wy) / ww, 0.0)
        tau = np.minimum(np.maximum(tau, 0.0), np.maximum(span, 0.0))
        cx = dx + wx * tau
        cy = dy + wy * tau
        d2 = np.where(valid, cx * cx + cy * cy, np.inf)
        return float(np.sqrt(d2.min()))

    def clears(self, mt: np.ndarray, mxy: np.ndarray, d_min: float, skip_owner: int | None = None) -> bool:
        """Whether the motion keeps at least d_min (less a nanometre) from every segment."""
        return self.min_distance(mt, mxy, d_min, skip_owner) >= d_min - 1e-9

    def clears_pieces(self, P: Pieces, d_min: float) -> bool:
        """``clears`` for a motion given as ``Pieces``."""
        return self.min_distance_pieces(P, d_min) >= d_min - 1e-9

    def clears_standing(self, p: np.ndarray, t_from: float, d_min: float) -> bool:
        """Whether standing at p from t_from on keeps d_min from every segment."""
        return self.clears(np.array([t_from, FOREVER_S]), np.stack([p, p]), d_min)


def unsafe_intervals(segments: SegmentSet, p: np.ndarray, d_min: float, tol: float = 1e-9) -> list[tuple[float, float]]:
    """Merged time intervals during which standing at p is closer than d_min to a segment."""
    if len(segments) == 0:
        return []
    rel = segments.p0 - p
    v = segments.vel
    a = np.einsum("ij,ij->i", v, v)
    b = 2.0 * np.einsum("ij,ij->i", rel, v)
    lim = d_min - tol
    c = np.einsum("ij,ij->i", rel, rel) - lim * lim
    dur = segments.t1 - segments.t0
    s0 = np.full(len(a), np.inf)
    s1 = np.full(len(a), -np.inf)
    still = a <= 1e-18
    s0[still & (c < 0)] = 0.0
    s1[still & (c < 0)] = dur[still & (c < 0)]
    moving = ~still
    disc = b * b - 4 * a * c
    ok = moving & (disc > 0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        lo = np.where(ok, (-b - root) / (2 * a), np.inf)
        hi = np.where(ok, (-b + root) / (2 * a), -np.inf)
    s0 = np.where(ok, np.maximum(lo, 0.0), s0)
    s1 = np.where(ok, np.minimum(hi, dur), s1)
    keep = s1 > s0
    if not keep.any():
        return []
    starts = segments.t0[keep] + s0[keep]
    ends = segments.t0[keep] + s1[keep]
    order = np.argsort(starts)
    out: list[tuple[float, float]] = []
    for s, e in zip(starts[order], ends[order]):
        if out and s <= out[-1][1]:
            if e > out[-1][1]:
                out[-1] = (out[-1][0], float(e))
        else:
            out.append((float(s), float(e)))
    return out


def safe_intervals(segments: SegmentSet, p: np.ndarray, d_min: float) -> list[tuple[float, float]]:
    """The complement of ``unsafe_intervals`` in [0, FOREVER_S]: when standing at p is safe."""
    out = []
    t = 0.0
    for s, e in unsafe_intervals(segments, p, d_min):
        if s > t:
            out.append((t, s))
        t = max(t, e)
    if t < FOREVER_S:
        out.append((t, FOREVER_S))
    return out
