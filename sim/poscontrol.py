"""The horizontal position controller of a copter, and the airframe that follows it.

Horizontal vectors are complex numbers, ``east + 1j * north`` (metres, m/s, m/s^2): sums,
lengths and rotations come for free and a step costs a few microseconds.

Two layers, as in ArduCopter's AC_PosControl:

* a **setpoint** (the controller's desired position, velocity and acceleration), moved by the
  flight mode. AUTO sets it from its S-curves; GUIDED *shapes* it towards the GCS's target with
  ``shape_to`` (a square-root controller on the position error with the feed-forward velocity
  and acceleration added, the acceleration limited to WPNAV_ACCEL and its change to PSC_JERK_XY);
  BRAKE and LOITER slow it down with ``shape_velocity`` and ``loiter_brake``.
* the **airframe**: a position P loop (PSC_POSXY_P) into a velocity PI loop (PSC_VELXY_P,
  PSC_VELXY_I) with the setpoint's acceleration as feed-forward; the acceleration asked for is
  reached with a first-order lag (the attitude controller's input time constant, ATC_INPUT_TC),
  and the frame feels a drag proportional to its speed. Drag and lag are why a copter runs a few
  centimetres behind its setpoint and about 0.1 m behind while accelerating: ArduCopter SITL
  needed 0.28 m/s^2 of tilt to hold 0.95 m/s, and its velocity integrator takes seconds to
  take that over from the P terms.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

_EPS = 1e-9


def dot(a: complex, b: complex) -> float:
    return a.real * b.real + a.imag * b.imag


def limit_length(v: complex, limit: float) -> complex:
    n = abs(v)
    return v * (limit / n) if n > limit else v


def sqrt_correction(error: float, gain: float, second_order_limit: float) -> float:
    """A rate that closes ``error`` (>= 0): proportional near zero, and beyond the point where
    that would need more than ``second_order_limit`` to stop, the rate from which it can stop
    in the remaining error (sqrt(2 a d)), joined without a step."""
    linear = second_order_limit / (gain * gain)
    if error <= linear:
        return gain * error
    return math.sqrt(2.0 * second_order_limit * (error - linear / 2.0))


def limit_accel_for_turns(direction: complex, accel: complex, accel_max: float) -> complex:
    """Limit an acceleration to accel_max but keep at least 1/sqrt(2) of it for turning
    (across ``direction``, the wanted velocity), so corners are flown without overshoot."""
    if abs(accel) <= accel_max:
        return accel
    n = abs(direction)
    if n < _EPS:
        return limit_length(accel, accel_max)
    u = direction / n
    along = dot(accel, u)
    cross = accel - along * u
    if along * along <= abs(cross) ** 2:
        return limit_length(accel, accel_max)
    cross = limit_length(cross, accel_max / math.sqrt(2.0))
    along_max = math.sqrt(max(0.0, accel_max * accel_max - abs(cross) ** 2))
    return cross + max(-along_max, min(along_max, along)) * u


@dataclass
class Setpoint:
    """The position controller's desired state."""

    p: complex = 0j
    v: complex = 0j
    a: complex = 0j

    def hold(self, p: complex) -> None:
        self.p, self.v, self.a = p, 0j, 0j

    def _jerk_limited(self, accel_target: complex, jerk_max: float, dt: float) -> None:
        self.a += limit_length(accel_target - self.a, jerk_max * dt)

    def _advance(self, dt: float, speed_max: float = math.inf) -> None:
        self.p += self.v * dt + self.a * (dt * dt / 2.0)
        self.v = limit_length(self.v + self.a * dt, speed_max)


def shape_to(sp: Setpoint, p_t: complex, v_t: complex, a_t: complex, accel_max: float, jerk_max: float,
             dt: float, correction_max: float = math.inf, speed_max: float = math.inf) -> None:
    """Move the setpoint one step towards a moving target (position, velocity and acceleration
    feed-forward): the jerk-limited kinematic shaping ArduCopter applies to GUIDED targets.
    The position error asks for a correction velocity (gain jerk / (2 accel), half the
    acceleration reserved for it), added to the target's velocity, then steered to as ``shape_velocity`` does."""
    sp._advance(dt, speed_max)  # to the end of the step, where the target is; then steer
    err = p_t - sp.p
    dist = abs(err)
    v_cmd = v_t
    if dist > _EPS:
        rate = sqrt_correction(dist, 0.5 * jerk_max / accel_max, 0.5 * accel_max)
        v_cmd = v_t + err * (min(rate, correction_max, dist / dt) / dist)
    _steer_velocity(sp, limit_length(v_cmd, speed_max), accel_max, jerk_max, dt, a_t)


def shape_velocity(sp: Setpoint, v_t: complex, accel_max: float, jerk_max: float, dt: float,
                   a_t: complex = 0j, speed_max: float = math.inf) -> None:
    """Move the setpoint's velocity towards v_t with acceleration feed-forward a_t (also BRAKE,
    and GUIDED velocity targets). The correction is proportional to the velocity error with
    gain jerk / accel, so a large accel_max with a small jerk gives BRAKE its slow decay."""
    sp._advance(dt, speed_max)
    _steer_velocity(sp, v_t, accel_max, jerk_max, dt, a_t)


def _steer_velocity(sp: Setpoint, v_t: complex, accel_max: float, jerk_max: float, dt: float, a_t: complex) -> None:
    """The setpoint's next acceleration: towards v_t, limited, plus the feed-forward, jerk-limited."""
    ev = v_t - sp.v
    n = abs(ev)
    accel = ev * (min(sqrt_correction(n, jerk_max / accel_max, jerk_max), n / dt) / n) if n > _EPS else 0j
    accel = limit_accel_for_turns(v_t, accel, accel_max) + a_t
    sp._jerk_limited(accel, jerk_max, dt)


@dataclass
class LoiterBrake:
    """LOITER with centred sticks: the wanted speed decays by the frame's modelled drag
    (LOIT_ACC_MAX at LOIT_SPEED) plus a braking deceleration that rises at LOIT_BRK_JERK
    up to LOIT_BRK_ACCEL; once stopped the setpoint holds where it came to rest."""

    accel_m_s2: float = 0.0  # the braking deceleration reached so far

    def step(self, sp: Setpoint, drag_per_s: float, brake_accel_m_s2: float, brake_jerk_m_s3: float,
             dt: float) -> None:
        speed = abs(sp.v)
        if speed < 1e-3:
            sp.hold(sp.p)
            return
        u = sp.v / speed
        # proportional braking (gain 1/s, half the velocity P gain) up to the braking limit
        want = min(brake_accel_m_s2, sqrt_correction(speed, 1.0, brake_accel_m_s2))
        self.accel_m_s2 += max(-brake_jerk_m_s3 * dt, min(brake_jerk_m_s3 * dt, want - self.accel_m_s2))
        decel = drag_per_s * speed + self.accel_m_s2
        new_speed = max(0.0, speed - decel * dt)
        sp.p += u * (speed + new_speed) / 2.0 * dt
        sp.v = u * new_speed
        sp.a = -u * decel if new_speed > 0 else 0j


@dataclass
class Airframe:
    """The vehicle's horizontal response to its setpoint."""

    pos_p: float = 1.0  # PSC_POSXY_P, 1/s
    vel_p: float = 2.0  # PSC_VELXY_P, 1/s
    vel_i: float = 1.0  # PSC_VELXY_I, 1/s^2
    lag_s: float = 0.15  # ATC_INPUT_TC: how fast the frame's tilt follows the acceleration asked for
    # linear drag, 1/s: SITL's copter needed 0.28 m/s^2 of tilt to fly on at 0.95 m/s (and
    # 0.10 m/s^2 at 0.29 m/s); fitted to its logs with the loops above, 0.3 1/s
    drag_per_s: float = 0.3
    a: complex = 0j  # acceleration the frame's tilt produces now
    integral: complex = 0j  # the velocity loop's I term, m/s^2

    def reset(self) -> None:
        self.a, self.integral = 0j, 0j

    def step(self, p: complex, v: complex, sp: Setpoint, dt: float, accel_max: float) -> tuple[complex, complex]:
        """The vehicle's next (position, velocity) after dt."""
        accel = self.a - self.drag_per_s * v
        p += v * dt + accel * (dt * dt / 2.0)
        v += accel * dt
        # steer from where it is now towards where the setpoint is now
        v_err = sp.v + (sp.p - p) * self.pos_p - v
        accel_cmd = sp.a + v_err * self.vel_p + self.integral
        if abs(accel_cmd) < accel_max:  # as ArduCopter, the integrator stops growing at the limit
            self.integral += v_err * (self.vel_i * dt)
        accel_cmd = limit_length(accel_cmd, accel_max)
        self.a += (accel_cmd - self.a) * (1.0 - math.exp(-dt / self.lag_s))
        return p, v
