"""The copter's state, its vertical motion, and the defaults its parameters start from.

State is in the vehicle's local East-North-Up frame (metres from its home, which is also its
EKF origin). Horizontal motion is the position controller's business (``poscontrol``, driven
by the flight modes); vertical motion is simpler: the climb rate steers towards the target
altitude at up to the climb or descent speed, slowing so as to stop at it (v <= sqrt(2 a d)),
with the vertical acceleration limited.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class CopterModel:
    """Defaults of the vehicle's parameters (ArduCopter's in brackets); PARAM_SET overrides them."""

    max_speed_m_s: float = 10.0  # WPNAV_SPEED [1000 cm/s]
    accel_m_s2: float = 2.5  # WPNAV_ACCEL [250 cm/s^2]
    climb_m_s: float = 2.5  # WPNAV_SPEED_UP [250 cm/s]
    descent_m_s: float = 1.5  # WPNAV_SPEED_DN [150 cm/s]
    land_m_s: float = 0.5  # LAND_SPEED [50 cm/s]
    vertical_accel_m_s2: float = 2.5
    frame_accel_max_m_s2: float = 5.7  # what the frame can do at all (30 degrees of lean)


@dataclass
class CopterState:
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))  # east, north, up (m)
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def step_vertical(self, target_up_m: float, climb_m_s: float, descent_m_s: float, accel_m_s2: float,
                      dt: float, ceiling_m: float = math.inf) -> None:
        """Advance the altitude dt towards target_up_m (never below ground nor above ceiling_m)."""
        target = min(target_up_m, ceiling_m)
        dz = target - self.pos[2]
        vz_max = climb_m_s if dz > 0 else descent_m_s
        vz_want = math.copysign(min(vz_max, math.sqrt(2.0 * accel_m_s2 * abs(dz))), dz)
        lim = accel_m_s2 * dt
        self.vel[2] += max(-lim, min(lim, vz_want - self.vel[2]))
        self.pos[2] += self.vel[2] * dt
        if self.pos[2] < 0.0:
            self.pos[2] = 0.0
            self.vel[2] = max(self.vel[2], 0.0)
        if self.pos[2] > ceiling_m:
            self.pos[2] = ceiling_m
            self.vel[2] = min(self.vel[2], 0.0)
