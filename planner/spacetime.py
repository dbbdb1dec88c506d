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
        self.lo = np.minimum(self.p0, p1)
        self.hi = np.maximum(self.p0, p1)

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
        if len(self.t0) == 0:
            return np.inf
        ta, tb = float(mt[0]), float(mt[-1])
        lo = mxy.min(axis=0) - d_limit
        hi = mxy.max(axis=0) + d_limit
        cand = (self.t0 <= tb) & (self.t1 >= ta)
        cand &= (self.lo[:, 0] <= hi[0]) & (self.hi[:, 0] >= lo[0]) & (self.lo[:, 1] <= hi[1]) & (self.hi[:, 1] >= lo[1])
        if skip_owner is not None:
            cand &= self.owner != skip_owner
        idx = np.nonzero(cand)[0]
        if len(idx) == 0:
            return d_limit
        # motion pieces (k) against candidate segments (n)
        if len(mt) == 1:
            pa, pt0, pt1, pv = mxy[:1], mt[:1], mt[:1], np.zeros((1, 2))
        else:
            dt = np.diff(mt)
            ok = dt > 0
            if not ok.any():
                pa, pt0, pt1, pv = mxy[:1], mt[:1], mt[:1], np.zeros((1, 2))
            else:
                pa = mxy[:-1][ok]
                pt0, pt1 = mt[:-1][ok], mt[1:][ok]
                pv = (mxy[1:][ok] - pa) / dt[ok][:, None]
        s_t0, s_t1 = self.t0[idx][None, :], self.t1[idx][None, :]
        s_p0, s_v = self.p0[idx][None, :, :], self.vel[idx][None, :, :]
        lo_t = np.maximum(pt0[:, None], s_t0)
        hi_t = np.minimum(pt1[:, None], s_t1)
        valid = hi_t >= lo_t
        if not valid.any():
            return d_limit
        p_at = pa[:, None, :] + pv[:, None, :] * (lo_t - pt0[:, None])[..., None]
        q_at = s_p0 + s_v * (lo_t - s_t0)[..., None]
        d0 = p_at - q_at
        w = pv[:, None, :] - s_v
        ww = np.einsum("knj,knj->kn", w, w)
        with np.errstate(invalid="ignore", divide="ignore"):
            tau = np.where(ww > 0, -np.einsum("knj,knj->kn", d0, w) / ww, 0.0)
        tau = np.clip(tau, 0.0, np.maximum(hi_t - lo_t, 0.0))
        closest = d0 + w * tau[..., None]
        dist = np.hypot(closest[..., 0], closest[..., 1])
        return float(np.min(np.where(valid, dist, np.inf)))

    def clears(self, mt: np.ndarray, mxy: np.ndarray, d_min: float, skip_owner: int | None = None) -> bool:
        """Whether the motion keeps at least d_min (less a nanometre) from every segment."""
        return self.min_distance(mt, mxy, d_min, skip_owner) >= d_min - 1e-9

    def clears_standing(self, p: np.ndarray, t_from: float, d_min: float) -> bool:
        """Whether standing at p from t_from on keeps d_min from every segment."""
        return self.clears(np.array([t_from, FOREVER_S]), np.stack([p, p]), d_min)
