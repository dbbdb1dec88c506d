"""Jerk-limited 1-D motion profiles along a straight leg (what ArduCopter's S-curves do in AUTO).

A profile is a start state (distance, speed, zero acceleration) and a list of pieces of
constant jerk. Every change of speed is a *pulse*: the acceleration ramps up at the jerk limit,
may stay at the acceleration limit, and ramps down again, so it starts and ends at zero
acceleration and its distance is the mean of the two speeds times its duration. A leg is a
pulse up to the cruise speed (or less, if the leg is short), a cruise and a pulse down to rest
at the leg's end. ArduPilot ramps its jerk in ATC_INPUT_TC (0.15 s); constant jerk pieces are
close enough for timing, and keep the formulas exact.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

_EPS = 1e-9


def pulse_time_s(dv_m_s: float, jerk_m_s3: float, accel_m_s2: float) -> float:
    """Duration of a speed change of |dv| that starts and ends at zero acceleration."""
    dv = abs(dv_m_s)
    if dv * jerk_m_s3 <= accel_m_s2 * accel_m_s2:
        return 2.0 * math.sqrt(dv / jerk_m_s3)
    return dv / accel_m_s2 + accel_m_s2 / jerk_m_s3


def pulse_distance_m(v_from: float, v_to: float, jerk_m_s3: float, accel_m_s2: float) -> float:
    """Distance covered by a pulse: it is symmetric, so the mean speed is the mean of the ends."""
    return 0.5 * (v_from + v_to) * pulse_time_s(v_to - v_from, jerk_m_s3, accel_m_s2)


def _pulse(dv_m_s: float, jerk_m_s3: float, accel_m_s2: float) -> list[tuple[float, float]]:
    """The (duration, jerk) pieces of a pulse changing the speed by dv (signed)."""
    if abs(dv_m_s) < _EPS:
        return []
    sign = 1.0 if dv_m_s > 0 else -1.0
    dv = abs(dv_m_s)
    if dv * jerk_m_s3 <= accel_m_s2 * accel_m_s2:
        tj = math.sqrt(dv / jerk_m_s3)
        return [(tj, sign * jerk_m_s3), (tj, -sign * jerk_m_s3)]
    tj = accel_m_s2 / jerk_m_s3
    return [(tj, sign * jerk_m_s3), (dv / accel_m_s2 - tj, 0.0), (tj, -sign * jerk_m_s3)]


@dataclass(frozen=True)
class Profile:
    """Distance, speed and acceleration along a leg as functions of the time since its start."""

    s0_m: float
    v0_m_s: float
    pieces: tuple[tuple[float, float], ...]  # (duration s, jerk m/s^3)
    first_pulse_s: float = 0.0  # the speed-up at the start (where a blend may overlap the leg before)
    last_pulse_s: float = 0.0  # the stop at the end (where a blend may overlap the next leg)
    _knots: list = field(init=False, repr=False, compare=False)  # (t, s, v, a) at each piece start
    _times: list = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        knots, t, s, v, a = [], 0.0, self.s0_m, self.v0_m_s, 0.0
        for dur, j in self.pieces:
            knots.append((t, s, v, a))
            s, v, a = _advance(s, v, a, j, dur)
            t += dur
        knots.append((t, s, v, a))
        object.__setattr__(self, "_knots", knots)
        object.__setattr__(self, "_times", [k[0] for k in knots])

    @property
    def duration_s(self) -> float:
        return self._knots[-1][0]

    @property
    def end_m(self) -> float:
        return self._knots[-1][1]

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(distance m, speed m/s, acceleration m/s^2) at t_s after the start (held at the end)."""
        if t_s <= 0.0:
            k0 = self._knots[0]
            return k0[1], k0[2], 0.0
        if t_s >= self.duration_s:
            k = self._knots[-1]
            return k[1], k[2], 0.0
        i = bisect.bisect_right(self._times, t_s) - 1
        t0, s, v, a = self._knots[i]
        return _advance(s, v, a, self.pieces[i][1], t_s - t0)


def _advance(s: float, v: float, a: float, j: float, dt: float) -> tuple[float, float, float]:
    return (s + v * dt + a * dt * dt / 2.0 + j * dt ** 3 / 6.0, v + a * dt + j * dt * dt / 2.0, a + j * dt)


def plan_leg(length_m: float, v0_m_s: float, cruise_m_s: float, jerk_m_s3: float, accel_m_s2: float,
             s0_m: float = 0.0) -> Profile:
    """A profile from s0 at speed v0 to rest at s0 + length, cruising at up to cruise_m_s.

    If the leg is too short to stop in at the jerk limit, the jerk is raised so that it still
    stops at the end (a harder stop rather than an overshoot)."""
    J, A = jerk_m_s3, accel_m_s2
    length = max(0.0, length_m)
    v0 = max(0.0, v0_m_s)
    vc = max(_EPS, cruise_m_s)
    stop = pulse_distance_m(v0, 0.0, J, A)
    if stop >= length - _EPS:
        if v0 <= _EPS or length <= _EPS:
            return Profile(s0_m, 0.0, ())
        j_hard = max(J, v0 ** 3 / (length * length))  # fits v0 * sqrt(v0 / j) = length, no accel limit
        pieces = _pulse(-v0, j_hard, math.inf)
        return Profile(s0_m, v0, tuple(pieces), 0.0, sum(d for d, _ in pieces))

    def need(vp: float) -> float:  # distance to change to vp, then stop
        return pulse_distance_m(v0, vp, J, A) + pulse_distance_m(vp, 0.0, J, A)

    if need(vc) <= length:
        vp = vc
    elif vc < v0:
        # slowing to the new cruise speed does not fit: stop from v0 directly, after cruising at v0
        vp = v0
    else:
        lo, hi = v0, vc  # need() grows with vp above v0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if need(mid) <= length else (lo, mid)
        vp = lo
    cruise_s = (length - need(vp)) / vp if vp > _EPS else 0.0
    up, down = _pulse(vp - v0, J, A), _pulse(-vp, J, A)
    pieces = up + ([(cruise_s, 0.0)] if cruise_s > _EPS else []) + down
    return Profile(s0_m, v0, tuple(pieces), sum(d for d, _ in up), sum(d for d, _ in down))
