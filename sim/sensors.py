"""What the vehicle knows about itself: battery, GPS fix, EKF health, and the noise on what it reports.

The GPS gets its fix and the EKF starts using it when the readiness time has passed (about 40 s
on a real ArduCopter); until then the vehicle has no position estimate: it reports no fix, EKF
attitude only, a zero position, and refuses to arm or to enter the modes that need a position.
"""
from __future__ import annotations

import random
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

#: EKF_STATUS_REPORT flags of an EKF that uses GPS
EKF_GOOD = (mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT | mav.EKF_POS_HORIZ_REL
            | mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS | mav.EKF_PRED_POS_HORIZ_REL | mav.EKF_PRED_POS_HORIZ_ABS)
EKF_NO_GPS = mav.EKF_ATTITUDE


@dataclass
class Battery:
    """A 4S LiPo that drains slowly while armed (about 20 minutes of hover from full)."""

    remaining_pct: float = 100.0
    cells: int = 4
    capacity_mah: float = 5000.0
    hover_current_a: float = 15.0
    idle_current_a: float = 0.3
    consumed_mah: float = 0.0
    current_a: float = 0.0

    def step(self, dt_s: float, armed: bool) -> None:
        self.current_a = self.hover_current_a if armed else self.idle_current_a
        used = self.current_a * dt_s / 3.6  # mAh
        self.consumed_mah += used
        self.remaining_pct = max(0.0, self.remaining_pct - 100.0 * used / self.capacity_mah)

    @property
    def cell_v(self) -> float:
        """Rested cell voltage from the charge (3.3 V empty, 4.2 V full), less the sag under load."""
        return 3.3 + 0.9 * self.remaining_pct / 100.0 - 0.006 * self.current_a

    @property
    def voltage_mv(self) -> int:
        return int(round(self.cells * self.cell_v * 1000.0))


class PositionNoise:
    """White noise on the reported horizontal position (seeded: the same seed, the same noise)."""

    def __init__(self, sigma_m: float, seed: int):
        self.sigma_m = sigma_m
        self.rng = random.Random(seed)

    def sample(self) -> complex:
        if self.sigma_m <= 0.0:
            return 0j
        return complex(self.rng.gauss(0.0, self.sigma_m), self.rng.gauss(0.0, self.sigma_m))
