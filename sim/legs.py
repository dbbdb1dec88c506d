"""Straight legs flown on S-curves, blended through corners as far as WPNAV_RADIUS allows.

Each leg has its own 1-D jerk-limited profile (``scurve``) from rest (or the speed it starts
with) to rest at its end. Passing a waypoint without a hold, ArduCopter starts the next leg
while the current one is still slowing down and adds the two motions: along a straight line
the speed carries through, at a corner the path is rounded. How early the next leg may start
is limited by how far the blended path passes from the corner, which must stay within the
waypoint radius; the waypoint counts as reached halfway through the overlap. With a 10 cm
radius a corner is cut by at most 10 cm and the copter slows nearly to a stop.
"""
from __future__ import annotations

from dataclasses import dataclass

from .poscontrol import Setpoint, dot
from .scurve import Profile, plan_leg

_EPS = 1e-9


@dataclass
class Leg:
    origin: complex  # east + 1j * north, metres
    unit: complex
    length_m: float
    profile: Profile
    t0_s: float
    speed_m_s: float  # the cruise speed it was planned for

    @property
    def end(self) -> complex:
        return self.origin + self.unit * self.length_m

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.profile.duration_s

    def offset(self, t_s: float) -> tuple[complex, complex, complex]:
        """Displacement from the origin, velocity and acceleration at time t_s."""
        s, v, a = self.profile.at(t_s - self.t0_s)
        return self.unit * s, self.unit * v, self.unit * a


def make_leg(start: complex, dest: complex, t_s: float, speed_m_s: float, jerk_m_s3: float, accel_m_s2: float,
             v_start: complex = 0j) -> Leg:
    """A leg from start to dest beginning at t_s, carrying on the along-track part of v_start."""
    d = dest - start
    length = abs(d)
    unit = d / length if length > _EPS else 1 + 0j
    v0 = max(0.0, dot(v_start, unit))
    return Leg(start, unit, length, plan_leg(length, v0, speed_m_s, jerk_m_s3, accel_m_s2), t_s, speed_m_s)


def blend_overlap_s(this: Leg, nxt: Profile, next_unit: complex, radius_m: float) -> float:
    """How long the next leg (from rest at this leg's end) may overlap this leg's slow-down so
    that the blended path passes within radius_m of the corner halfway through the overlap."""
    longest = min(this.profile.last_pulse_s, nxt.first_pulse_s)
    if longest <= 0.0:
        return 0.0

    def miss_m(overlap_s: float) -> float:
        half = overlap_s / 2.0
        left = this.length_m - this.profile.at(this.profile.duration_s - half)[0]
        gone = nxt.at(half)[0]
        return abs(-this.unit * left + next_unit * gone)

    if miss_m(longest) <= radius_m:
        return longest
    lo, hi = 0.0, longest
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if miss_m(mid) <= radius_m else (lo, mid)
    return lo


class LegFlyer:
    """The S-curve setpoint generator: the leg being flown and the next one while blending.

    Legs run on the flyer's own track clock. Like ArduCopter's waypoint controller it slows
    that clock when the vehicle falls behind its setpoint (speed along the track less the
    position error times PSC_POSXY_P, over the setpoint's speed, plus 5 %), filtered with the
    time constant WPNAV_ACCEL / WPNAV_JERK: the profile waits for a vehicle that lags.
    """

    def __init__(self):
        self.t_s = 0.0  # track time
        self.time_scale = 1.0
        self.clear()

    def clear(self) -> None:
        self.legs: list[Leg] = []
        self.pending: Leg | None = None  # the next leg, waiting for its start time
        self.overlap_s = 0.0
        self.reach_s = 0.0  # when the blended waypoint counts as reached (track time)

    @property
    def current(self) -> Leg | None:
        return self.legs[-1] if self.legs else None

    def fly_to(self, start: complex, dest: complex, speed_m_s: float, jerk_m_s3: float, accel_m_s2: float,
               v_start: complex = 0j) -> Leg:
        """Forget any leg and fly straight from start to dest."""
        self.clear()
        self.legs = [make_leg(start, dest, self.t_s, speed_m_s, jerk_m_s3, accel_m_s2, v_start)]
        return self.legs[0]

    def plan_blend(self, dest: complex, speed_m_s: float, radius_m: float, jerk_m_s3: float,
                   accel_m_s2: float) -> None:
        """Schedule the leg after the current one, to start early enough to round the corner."""
        this = self.current
        if this is None:
            return
        nxt = make_leg(this.end, dest, 0.0, speed_m_s, jerk_m_s3, accel_m_s2)
        self.overlap_s = blend_overlap_s(this, nxt.profile, nxt.unit, radius_m)
        self._schedule(this, nxt)

    def _schedule(self, this: Leg, nxt: Leg) -> None:
        nxt.t0_s = this.t_end_s - self.overlap_s
        self.reach_s = this.t_end_s - self.overlap_s / 2.0
        self.pending = nxt

    def passed_waypoint(self) -> bool:
        """The waypoint between the current leg and the planned next one counts as reached."""
        return self.t_s >= self.reach_s

    def finished(self) -> bool:
        return self.pending is None and all(self.t_s >= leg.t_end_s for leg in self.legs)

    def set_speed(self, speed_m_s: float, jerk_m_s3: float, accel_m_s2: float) -> None:
        """Re-plan the newest leg from where its profile is now at the new cruise speed."""
        leg = self.current
        if leg is None or self.t_s >= leg.t_end_s or abs(speed_m_s - leg.speed_m_s) < 1e-6:
            return
        s, v, _ = leg.profile.at(self.t_s - leg.t0_s)
        leg.profile = plan_leg(leg.length_m - s, v, speed_m_s, jerk_m_s3, accel_m_s2, s0_m=s)
        leg.t0_s, leg.speed_m_s = self.t_s, speed_m_s
        if self.pending is not None:  # its start depends on when this leg ends
            self.overlap_s = min(self.overlap_s, leg.profile.last_pulse_s)
            self._schedule(leg, self.pending)

    def step(self, dt: float, sp: Setpoint, pos: complex, vel: complex, pos_p: float, scale_tc_s: float) -> None:
        """Advance the track clock (slower for a lagging vehicle) and set the setpoint to the
        sum of the active legs."""
        speed = abs(sp.v)
        want = 1.0
        if speed > _EPS:
            u = sp.v / speed
            want = min(1.0, max(0.0, 0.05 + (dot(vel, u) - pos_p * dot(sp.p - pos, u)) / speed))
        self.time_scale += (want - self.time_scale) * min(1.0, dt / scale_tc_s)
        self.t_s += dt * self.time_scale
        t_s = self.t_s
        if self.pending is not None and t_s >= self.pending.t0_s:
            self.legs.append(self.pending)
            self.pending = None
        while len(self.legs) > 1 and t_s >= self.legs[0].t_end_s:
            self.legs.pop(0)  # the next leg starts where this one ended: nothing is lost
        if not self.legs:
            return
        p, v, a = self.legs[0].origin, 0j, 0j
        for leg in self.legs:
            dp, dv, da = leg.offset(t_s)
            p, v, a = p + dp, v + dv, a + da
        # the setpoint moves at the track clock's rate
        sp.p, sp.v, sp.a = p, v * self.time_scale, a * self.time_scale ** 2
