"""GUIDED: position, velocity and acceleration targets streamed by the GCS, as ArduCopter takes them.

SET_POSITION_TARGET_GLOBAL_INT (relative-altitude frames; MAV_FRAME_GLOBAL(_INT) altitudes are
AMSL) and SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, metres from the EKF origin, which
is the vehicle's boot position; MAV_FRAME_LOCAL_OFFSET_NED, from where it is now) are accepted
in GUIDED only, with no ACK. The type_mask picks what is used: position only, position and
velocity, position, velocity and acceleration, velocity (and acceleration) only; yaw bits are
ignored. Between messages ArduCopter moves the target on by its own velocity and acceleration,
so a stream that stops does not stop the vehicle: after GUID_TIMEOUT the velocity and
acceleration are dropped and the vehicle stops where the moving target had got to.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from .poscontrol import Setpoint, limit_length, shape_to, shape_velocity

M = mav
IGNORE_POS = 0x7
IGNORE_VEL = 0x38
IGNORE_ACC = 0x1C0
RELATIVE_FRAMES = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                   M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
AMSL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}
LOCAL_FRAMES = {M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED}
MIN_CAP_SPEED_M_S = 0.5  # a slowed vehicle still closes on a stopped target at factor x this


class TargetKind(enum.Enum):
    POSITION = "position"  # position only: shaped towards it, nothing moves it on
    POS_VEL = "position+velocity"  # also acceleration when given
    VELOCITY = "velocity"  # velocity (and acceleration) only


@dataclass
class Target:
    kind: TargetKind
    p: complex  # east + 1j * north from the EKF origin (m); for VELOCITY the setpoint's own position
    v: complex
    a: complex
    alt_m: float  # above home
    type_mask: int
    received_s: float  # vehicle time of the last message


def parse_target(msg, vehicle, now_s: float) -> Target | None:
    """The target a SET_POSITION_TARGET_* message asks for, or None if it is not one ArduCopter takes."""
    mask = int(msg.type_mask)
    use_pos = (mask & IGNORE_POS) != IGNORE_POS
    use_vel = (mask & IGNORE_VEL) != IGNORE_VEL
    use_acc = (mask & IGNORE_ACC) != IGNORE_ACC
    if not (use_pos or use_vel):
        return None  # acceleration-only targets: not modelled
    frame = int(msg.coordinate_frame)
    here = complex(vehicle.state.pos[0], vehicle.state.pos[1])
    prev = vehicle.guided.target
    alt = prev.alt_m if prev is not None else float(vehicle.state.pos[2])
    if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        if frame not in RELATIVE_FRAMES | AMSL_FRAMES:
            return None
        p = vehicle.enu_of_e7(int(msg.lat_int), int(msg.lon_int)) if use_pos else here
        if use_pos:
            alt = float(msg.alt) - (vehicle.cfg.alt_amsl_m if frame in AMSL_FRAMES else 0.0)
    else:
        if frame not in LOCAL_FRAMES:
            return None
        offset = here if frame == M.MAV_FRAME_LOCAL_OFFSET_NED else 0j
        p = offset + complex(float(msg.y), float(msg.x)) if use_pos else here
        if use_pos:
            alt = -float(msg.z) + (vehicle.state.pos[2] if frame == M.MAV_FRAME_LOCAL_OFFSET_NED else 0.0)
    v = complex(float(msg.vy), float(msg.vx)) if use_vel else 0j  # NED -> east + 1j north
    a = complex(float(msg.afy), float(msg.afx)) if use_acc else 0j
    if not all(math.isfinite(x) for x in (p.real, p.imag, v.real, v.imag, a.real, a.imag, alt)):
        return None
    kind = TargetKind.POSITION if not use_vel else TargetKind.POS_VEL if use_pos else TargetKind.VELOCITY
    return Target(kind, p, v, a, alt, mask, now_s)


class Guided:
    """The GUIDED target and how the setpoint follows it."""

    def __init__(self):
        self.target: Target | None = None

    def hold(self, p: complex, alt_m: float, now_s: float) -> None:
        """Entering GUIDED (or taking off): stay at p."""
        self.target = Target(TargetKind.POSITION, p, 0j, 0j, alt_m, 0xFF8, now_s)

    def step(self, sp: Setpoint, now_s: float, dt: float, accel_m_s2: float, jerk_m_s3: float,
             timeout_s: float, speed_max_m_s: float, speed_factor: float) -> None:
        t = self.target
        if t is None:
            return
        if t.kind is not TargetKind.POSITION and now_s - t.received_s > timeout_s:
            t.v, t.a = 0j, 0j  # the stream is lost: stop where the target has got to
        # ArduCopter moves the target on by its velocity and acceleration between messages
        t.p += t.v * dt + t.a * (dt * dt / 2.0)
        t.v += t.a * dt
        # a slowed vehicle: capped at a fraction of the speed it is asked for
        cap = math.inf if speed_factor == 1.0 else speed_factor * max(abs(t.v), MIN_CAP_SPEED_M_S)
        if t.kind is TargetKind.VELOCITY:
            shape_velocity(sp, limit_length(t.v, cap), accel_m_s2, jerk_m_s3, dt, t.a, cap)
            t.p = sp.p
        else:
            shape_to(sp, t.p, t.v, t.a, accel_m_s2, jerk_m_s3, dt, correction_max=speed_max_m_s, speed_max=cap)
