"""Flyable trajectories: the planner's timed paths with acceleration and jerk limits.

The planner's paths (paper eq. 6-8) change velocity instantly at every breakpoint; no copter
can. Streamed to ArduCopter as they are, a vehicle lags 0.5 s at every start, overshoots half a
metre at every stop and cuts corners by a third of a metre (``shared/ARDUCOPTER.md``); fed an
acceleration-limited version it tracks within about 0.14 m and on time. This module makes that
version and nothing else: the fleet follows it and the verifier judges it.

How (a choice; the paper assumes constant speed). A piecewise-linear path is
``p(t) = p0 + sum_k dv_k R(t - t_k)`` with R the ramp ``max(s, 0)`` and dv_k the velocity step at
breakpoint k. Each R is replaced by R convolved with a kernel K_k = box(A_k) * box(B_k) centred
on t_k, with A_k = |dv_k| / a_max and B_k = a_max / j_max (both sqrt(|dv_k| / j_max) when the
step is small): the velocity then ramps with acceleration <= a_max and jerk <= j_max. Because
K_k is symmetric, the smoothed path equals the planned one outside [t_k - W_k/2, t_k + W_k/2]
(W_k = A_k + B_k): timing is kept exactly, nothing drifts, and the speed never exceeds the
planned one (it is an average of planned velocities). Inside a window the path deviates by at
most about |dv_k| W_k / 8: a stop is reached on the planned segment, slightly behind schedule;
a corner is cut on its inside. Where windows overlap and their accelerations add up past the
limit, the windows involved are widened until they do not. Everything is closed form.

The trajectories use only a share of the vehicle's limits (``gcs`` takes 40 %): ArduCopter shapes
every target through its own acceleration and jerk limits, and a trajectory that already uses
all of them leaves it nothing to correct errors with (SITL at 2.5 m/s^2: 16 fleet holds and
0.5 m errors on the 8-UAV task; at 1 m/s^2: 2 holds). Where a blended corner cuts into the
obstacle margin, ``tighten`` narrows just the windows there, down to ``TIGHTEST_SHARE`` of the
vehicle's limits (at its full limits the simulator overshot such a corner by 0.44 m).

Every vehicle of a fleet is delayed by the same ``delay_s`` (the largest half-window before a
departure at t = 0), so nobody moves before fleet time 0 and relative timing is unchanged.
Separation and clearance of the result are *not* assumed: ``FlyablePlan.sampled`` turns it into
timed paths (sampling error <= a_max dt^2 / 8) for ``planner.verify`` to judge.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import PlannerError
from .solution import SOLVED, Solution, TimedPath, merge_straight

SAMPLE_DT_S = 0.1
STRAIGHT_TOL_M = 0.03
TIGHTEST_SHARE = 0.6  # narrowed windows use at most this share of the vehicle's limits
WIDEN = 1.25  # factor by which overlapping windows are widened per round
LIMIT_TOL = 1.02  # accelerations up to 2 % over the limit are accepted (float round-off of sums)


@dataclass(frozen=True)
class MotionLimits:
    """What the vehicle can fly; ArduCopter's defaults (WPNAV_ACCEL 250 cm/s^2, PSC_JERK_XY 5)."""

    accel_m_s2: float = 2.5
    jerk_m_s3: float = 5.0

    def __post_init__(self) -> None:
        for key in ("accel_m_s2", "jerk_m_s3"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise PlannerError(f"motion limit {key} must be a finite number > 0, got {v!r}")

    def sampling_error_m(self, dt_s: float = SAMPLE_DT_S) -> float:
        """How far a chord of ``dt_s`` can be from the smooth path it samples."""
        return self.accel_m_s2 * dt_s * dt_s / 8.0


def _Q(s, A):
    """Second antiderivative of the box(A) CDF (see the module docstring)."""
    h = A / 2.0
    return np.where(s < -h, 0.0, np.where(s <= h, (s + h) ** 3 / (6.0 * A), s * s / 2.0 + A * A / 24.0))


def _q(s, A):
    h = A / 2.0
    return np.where(s < -h, 0.0, np.where(s <= h, (s + h) ** 2 / (2.0 * A), s))


def _h(s, A):
    return np.clip((s + A / 2.0) / A, 0.0, 1.0)


class SmoothPath:
    """One UAV's flyable trajectory: position, velocity and acceleration at any time."""

    def __init__(self, path: TimedPath, limits: MotionLimits, delay_s: float = 0.0,
                 straight_tol_m: float = STRAIGHT_TOL_M, hard_limits: MotionLimits | None = None):
        # breakpoints within a few cm of a straight steady motion are dropped first: a path
        # along many small channel discs would otherwise be all windows
        p = merge_straight(path.simplified(), straight_tol_m) if straight_tol_m > 0 else path.simplified()
        self.name = path.name
        self.planned = p
        self.limits = limits
        self.hard_limits = hard_limits or limits
        self.delay_s = float(delay_s)
        t, xy = p.t_s, p.xy_m
        v = np.diff(xy, axis=0) / np.maximum(np.diff(t), 1e-12)[:, None] if len(t) > 1 else np.zeros((0, 2))
        v_full = np.vstack([np.zeros((1, 2)), v, np.zeros((1, 2))])
        dv = np.diff(v_full, axis=0)  # one step per breakpoint
        keep = np.hypot(*dv.T) > 1e-9
        self.t_k, self.dv_k = t[keep], dv[keep]
        self.A_k, self.B_k = self._widths(np.hypot(*self.dv_k.T))
        self._enforce_limits()

    # --- windows --------------------------------------------------------------------------
    def _widths(self, mag, limits: MotionLimits | None = None):
        limits = limits or self.limits
        a, j = limits.accel_m_s2, limits.jerk_m_s3
        A = mag / a
        B = np.full_like(mag, a / j)
        small = A < B  # the step is too small to reach a_max: a triangle of acceleration
        A[small] = B[small] = np.sqrt(mag[small] / j)
        return A, B

    @property
    def half_windows(self) -> np.ndarray:
        return (self.A_k + self.B_k) / 2.0

    def _enforce_limits(self) -> None:
        """Widen windows whose summed accelerations or jerks break the *vehicle's* limits, or
        whose summed ramps overshoot the fastest planned speed (overlapping windows can do both).
        Overlaps may use the vehicle's headroom: widening them to the trajectory share would
        average a move-wait-move sequence over so long that it cuts through obstacles."""
        a, j = self.hard_limits.accel_m_s2, self.hard_limits.jerk_m_s3
        v = np.diff(self.planned.xy_m, axis=0) / np.maximum(np.diff(self.planned.t_s), 1e-12)[:, None]
        v_max = float(np.hypot(*v.T).max()) if len(v) else 0.0
        for _ in range(40):
            if len(self.t_k) < 2:
                return
            lo, hi = self.t_k - self.half_windows, self.t_k + self.half_windows
            overlapping = np.zeros(len(self.t_k), dtype=bool)
            overlapping[:-1] |= hi[:-1] > lo[1:]
            overlapping[1:] |= hi[:-1] > lo[1:]
            if not overlapping.any():
                return
            ts = np.arange(lo.min(), hi.max(), 0.005)
            acc = np.hypot(*self._sum(ts, _kernel_acc).T)
            jerk = np.abs(np.diff(acc)) / 0.005
            speed = np.hypot(*(self._velocity_plan(ts) + self._sum(ts, _kernel_vel)).T)
            bad_t = np.concatenate([ts[acc > a * LIMIT_TOL], ts[1:][jerk > j * 1.5], ts[speed > v_max * 1.001 + 1e-9]])
            if len(bad_t) == 0:
                return
            hit = overlapping & np.array([np.any((bad_t >= l) & (bad_t <= h)) for l, h in zip(lo, hi)])
            if not hit.any():
                return
            self.A_k[hit] *= WIDEN
            self.B_k[hit] *= WIDEN

    def tighten(self, fleet_times_s, factor: float = 0.7) -> bool:
        """Narrow the windows that contain any of ``fleet_times_s`` (less corner cut, more
        acceleration), never past ``TIGHTEST_SHARE`` of the vehicle's limits; False if none could."""
        t = np.atleast_1d(np.asarray(fleet_times_s, dtype=float)) - self.delay_s
        hit = np.array([np.any(np.abs(t - tk) <= hw + SAMPLE_DT_S) for tk, hw in zip(self.t_k, self.half_windows)],
                       dtype=bool)
        if not hit.any():
            return False
        h = self.hard_limits
        tightest = MotionLimits(h.accel_m_s2 * TIGHTEST_SHARE, h.jerk_m_s3 * TIGHTEST_SHARE)
        A_min, B_min = self._widths(np.hypot(*self.dv_k.T), tightest)
        A_new = np.maximum(self.A_k * factor, A_min)
        B_new = np.maximum(self.B_k * factor, B_min)
        changed = hit & ((A_new < self.A_k - 1e-12) | (B_new < self.B_k - 1e-12))
        self.A_k[changed], self.B_k[changed] = A_new[changed], B_new[changed]
        return bool(changed.any())

    # --- evaluation -----------------------------------------------------------------------
    def _windows_at(self, t) -> np.ndarray:
        """Indices of the windows that can reach any of the times ``t`` (a supervisor asks a
        handful of times every step: the loop over the path's other windows was most of its cost)."""
        if len(t) == 0 or len(self.t_k) == 0:
            return np.zeros(0, dtype=np.int64)
        reach = (self.A_k + self.B_k) / 2.0 + 1e-12
        return np.nonzero((self.t_k - reach < t.max()) & (self.t_k + reach > t.min()))[0]

    def _sum(self, t, kernel):
        return self._sums(np.atleast_1d(np.asarray(t, dtype=float)), (kernel,))[0]

    def _sums(self, t: np.ndarray, kernels) -> list[np.ndarray]:
        """Each kernel's sum over the windows at times ``t``, all in one pass over the windows."""
        outs = [np.zeros((len(t), 2)) for _ in kernels]
        for k in self._windows_at(t):
            tk, dv, A, B = self.t_k[k], self.dv_k[k], self.A_k[k], self.B_k[k]
            s = t - tk
            near = np.abs(s) < (A + B) / 2.0 + 1e-12
            if near.any():
                sn = s[near]
                for out, kernel in zip(outs, kernels):
                    out[near] += kernel(sn, A, B)[:, None] * dv
        return outs

    def state(self, tau):
        """(position, velocity, acceleration) at fleet time(s) ``tau``, each of shape (n, 2)."""
        t = np.atleast_1d(np.asarray(tau, dtype=float)) - self.delay_s
        d_pos, d_vel, acc = self._sums(t, (_kernel_pos, _kernel_vel, _kernel_acc))
        return self.planned.position(t).reshape(-1, 2) + d_pos, self._velocity_plan(t) + d_vel, acc

    def _velocity_plan(self, t):
        """The planned (piecewise-constant) velocity; the kernels replace its steps by ramps."""
        p = self.planned
        if len(p.t_s) < 2:
            return np.zeros((len(t), 2))
        v = np.diff(p.xy_m, axis=0) / np.maximum(np.diff(p.t_s), 1e-12)[:, None]
        k = np.searchsorted(p.t_s, t, side="right") - 1
        inside = (k >= 0) & (k < len(v))
        out = np.zeros((len(t), 2))
        out[inside] = v[k[inside]]
        return out

    @property
    def start_s(self) -> float:
        """Fleet time of the first motion."""
        return float(np.min(self.t_k - self.half_windows)) + self.delay_s if len(self.t_k) else self.delay_s

    @property
    def arrival_s(self) -> float:
        """Fleet time at which the vehicle is at rest at its goal for good."""
        return float(np.max(self.t_k + self.half_windows)) + self.delay_s if len(self.t_k) else self.delay_s

    def sampled(self, dt_s: float = SAMPLE_DT_S, t_end_s: float | None = None) -> TimedPath:
        """The trajectory as a timed path sampled every ``dt_s`` from fleet time 0."""
        end = max(self.arrival_s, t_end_s or 0.0)
        ts = np.arange(0.0, end, dt_s)
        ts = np.append(ts[ts < end - 1e-6], end) if end > 0 else np.zeros(1)
        return TimedPath(self.name, ts, self.state(ts)[0])


def _kernel_pos(s, A, B):
    """Smoothed ramp minus ramp (compact support: zero outside the window)."""
    return (_Q(s + B / 2.0, A) - _Q(s - B / 2.0, A)) / B - np.maximum(s, 0.0)


def _kernel_vel(s, A, B):
    return (_q(s + B / 2.0, A) - _q(s - B / 2.0, A)) / B - (s >= 0.0)


def _kernel_acc(s, A, B):
    return (_h(s + B / 2.0, A) - _h(s - B / 2.0, A)) / B


@dataclass
class FlyablePlan:
    """The flyable trajectories of a whole fleet on one time axis."""

    paths: dict[str, SmoothPath]
    delay_s: float
    limits: MotionLimits

    @property
    def end_s(self) -> float:
        return max(p.arrival_s for p in self.paths.values())

    def tighten(self, where: dict[str, list[float]]) -> bool:
        """Narrow the windows of each named path around the given fleet times (see
        ``SmoothPath.tighten``). The delay stays: a narrower window starts later, not earlier."""
        return any([self.paths[n].tighten(ts) for n, ts in where.items()])

    def sampled(self, dt_s: float = SAMPLE_DT_S) -> Solution:
        """A solution the verifier can judge (every path sampled up to the fleet's end)."""
        end = self.end_s
        return Solution(SOLVED, [p.sampled(dt_s, end) for p in self.paths.values()], planner="flyable")


def flyable_plan(solution: Solution, limits: MotionLimits | None = None,
                 straight_tol_m: float = STRAIGHT_TOL_M, hard_limits: MotionLimits | None = None) -> FlyablePlan:
    """Acceleration- and jerk-limited versions of every path of a solved plan, on one clock
    (``limits`` for the trajectories, ``hard_limits`` the vehicle's, for ``tighten``)."""
    if solution.status != SOLVED:
        raise PlannerError(f"only a solved plan can be flown, this one is {solution.status!r}")
    limits = limits or MotionLimits()
    raw = {p.name: SmoothPath(p, limits, 0.0, straight_tol_m, hard_limits) for p in solution.paths}
    delay = max([0.0] + [-p.start_s for p in raw.values()])
    for p in raw.values():
        p.delay_s = delay
    return FlyablePlan(raw, delay, limits)
