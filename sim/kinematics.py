"""A kinematic multicopter: speed and acceleration limits, braking into stops.

State in the vehicle's local East-North-Up frame (metres from its home). The controller
steers the velocity towards ``speed`` along the line to the target and brakes so as to stop
at it (v <= sqrt(2 a d)); the velocity changes by at most ``accel`` per second, so corners
and starts cost time as on a real copter. Vertical motion has its own limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class CopterModel:
    """Parameters (ArduCopter defaults in brackets)."""

    max_speed_m_s: float = 10.0  # WPNAV_SPEED [1000 cm/s]
    accel_m_s2: float = 2.5  # WPNAV_ACCEL [250 cm/s^2]
    climb_m_s: float = 2.5  # WPNAV_SPEED_UP [250 cm/s]
    descent_m_s: float = 1.5  # WPNAV_SPEED_DN [150 cm/s]
    land_m_s: float = 0.5  # LAND_SPEED [50 cm/s]
    vertical_accel_m_s2: float = 2.5


@dataclass
class CopterState:
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))  # east, north, up (m)
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def step_towards(self, target: np.ndarray, speed: float, model: CopterModel, dt: float,
                     brake: bool = True, v_down: float | None = None, v_end: float = 0.0) -> float:
        """Advance dt towards target at up to ``speed`` (horizontal); returns the remaining
        horizontal distance. With ``brake`` the vehicle slows so as to pass the target at
        ``v_end`` (0: stop there), as the position controller does into a corner."""
        d = target[:2] - self.pos[:2]
        dist = math.hypot(d[0], d[1])
        v_want = min(speed, model.max_speed_m_s)
        if brake:
            v_want = min(v_want, math.sqrt(v_end * v_end + 2.0 * model.accel_m_s2 * dist))
        desired = d / dist * v_want if dist > 1e-9 else np.zeros(2)
        dv = desired - self.vel[:2]
        n = math.hypot(dv[0], dv[1])
        lim = model.accel_m_s2 * dt
        if n > lim:
            dv *= lim / n
        self.vel[:2] += dv
        # vertical
        dz = target[2] - self.pos[2]
        vz_max = model.climb_m_s if dz > 0 else (v_down or model.descent_m_s)
        vz_want = math.copysign(min(vz_max, math.sqrt(2.0 * model.vertical_accel_m_s2 * abs(dz))), dz)
        dvz = vz_want - self.vel[2]
        limz = model.vertical_accel_m_s2 * dt
        self.vel[2] += max(-limz, min(limz, dvz))
        self.pos += self.vel * dt
        if self.pos[2] < 0.0:
            self.pos[2] = 0.0
            self.vel[2] = max(self.vel[2], 0.0)
        return math.hypot(*(target[:2] - self.pos[:2]))
