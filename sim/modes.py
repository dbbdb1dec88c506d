"""Flight modes other than AUTO (``auto``): each moves the position controller's setpoint.

Mode numbers are ArduCopter's, from pymavlink's mapping. Stopping behaviours were measured on a
real ArduCopter (shared/ARDUCOPTER.md): from 1.1 m/s LOITER stops within 0.95 m in 2.3 s and
holds; BRAKE decays slowly (1.72 m in 5.2 s): its velocity controller has the gain
PSC_JERK_XY / 7.5 m/s^2 (BRAKE's fixed deceleration limit), a 1.5 s time constant.
"""
from __future__ import annotations

import enum

from pymavlink import mavutil

from .poscontrol import Setpoint, shape_velocity

Mode = enum.IntEnum("Mode", {name: number for number, name in mavutil.mode_mapping_acm.items()})
Mode.__doc__ = "ArduCopter's custom modes (HEARTBEAT.custom_mode)."
BRAKE_DECEL_M_S2 = 7.5  # ArduCopter's BRAKE_MODE_DECEL_RATE


class RtlPhase(enum.Enum):
    CLIMB = "climb"  # stop and climb to RTL_ALT
    RETURN = "return"  # straight home
    LOITER = "loiter"  # RTL_LOIT_TIME above home
    DESCEND = "descend"  # land


def stopping_point(sp: Setpoint, accel_m_s2: float) -> complex:
    """Where the setpoint would stop braking at accel_m_s2."""
    speed = abs(sp.v)
    return sp.p + sp.v * (speed / (2.0 * accel_m_s2)) if speed > 1e-6 else sp.p


class FlightMode:
    """What a mode does on entry and at every physics step."""

    def enter(self, v, now_s: float) -> None:
        v.alt_target_m = float(v.state.pos[2])

    def step(self, v, now_s: float, dt: float) -> None:
        raise NotImplementedError


class Guided(FlightMode):
    def enter(self, v, now_s):
        super().enter(v, now_s)
        v.guided.hold(stopping_point(v.sp, v.params.si("WPNAV_ACCEL")), v.alt_target_m, now_s)

    def step(self, v, now_s, dt):
        p = v.params
        v.guided.step(v.sp, now_s, dt, p.si("WPNAV_ACCEL"), p.si("PSC_JERK_XY"), p.si("GUID_TIMEOUT"),
                      p.si("WPNAV_SPEED"), v.cfg.speed_factor)
        v.alt_target_m = v.guided.target.alt_m


class Loiter(FlightMode):
    """No pilot: brake as LOITER does with centred sticks, then hold."""

    def enter(self, v, now_s):
        super().enter(v, now_s)
        v.loiter.accel_m_s2 = 0.0

    def step(self, v, now_s, dt):
        p = v.params
        drag = p.si("LOIT_ACC_MAX") / p.si("LOIT_SPEED")  # the modelled drag: full deceleration at full speed
        v.loiter.step(v.sp, drag, p.si("LOIT_BRK_ACCEL"), p.si("LOIT_BRK_JERK"), dt)


class Brake(FlightMode):
    def step(self, v, now_s, dt):
        shape_velocity(v.sp, 0j, BRAKE_DECEL_M_S2, v.params.si("PSC_JERK_XY"), dt)
        if abs(v.sp.v) < 1e-3:
            v.sp.hold(v.sp.p)


class Land(Loiter):
    """Stop where it is (as LOITER brakes) and descend at once."""

    def step(self, v, now_s, dt):
        super().step(v, now_s, dt)
        v.land_step(now_s, mission=False)


class Rtl(FlightMode):
    """Stop, climb to RTL_ALT (or stay higher), fly straight home, wait RTL_LOIT_TIME, land."""

    def __init__(self, mission: bool = False):
        self.mission = mission  # an RTL item of a mission: the mission's landing rules
        self.phase = RtlPhase.CLIMB
        self.loiter_until_s = 0.0

    def enter(self, v, now_s):
        super().enter(v, now_s)
        self.phase = RtlPhase.CLIMB
        v.alt_target_m = max(v.params.si("RTL_ALT"), float(v.state.pos[2]))
        v.fly_to(stopping_point(v.sp, v.params.si("WPNAV_ACCEL")), v.params.si("WPNAV_SPEED"))

    def step(self, v, now_s, dt):
        v.track_step(dt)
        if self.phase is RtlPhase.CLIMB:
            if v.state.pos[2] >= v.alt_target_m - 0.1 and v.flyer.finished():
                self.phase = RtlPhase.RETURN
                v.fly_to(0j, v.params.si("RTL_SPEED") or v.params.si("WPNAV_SPEED"))
        elif self.phase is RtlPhase.RETURN:
            if v.flyer.finished() and abs(v.here()) <= max(v.params.si("WPNAV_RADIUS"), 0.2):
                self.phase = RtlPhase.LOITER
                self.loiter_until_s = now_s + v.params.si("RTL_LOIT_TIME")
        elif self.phase is RtlPhase.LOITER:
            if now_s >= self.loiter_until_s:
                self.phase = RtlPhase.DESCEND
        else:
            v.land_step(now_s, mission=self.mission)


class Stabilize(Loiter):
    """Nobody is on the sticks of a simulated copter: it brakes and holds, like LOITER."""


def flight_modes() -> dict[Mode, FlightMode]:
    """One instance of each supported mode except AUTO, which the vehicle adds (it owns the mission)."""
    return {Mode.STABILIZE: Stabilize(), Mode.GUIDED: Guided(), Mode.LOITER: Loiter(), Mode.BRAKE: Brake(),
            Mode.LAND: Land(), Mode.RTL: Rtl()}


#: modes ArduCopter refuses to enter without a position estimate
NEEDS_POSITION = {Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.BRAKE}
