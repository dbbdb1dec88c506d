"""The geodetic frame: where the map frame sits on Earth (pymap3d does the geodesy).

The map frame is the local East-North-Up frame at the origin, rotated counter-clockwise by
``yaw_deg`` (the direction of the map's +x axis, measured from east towards north), with its
z axis up. Altitudes: the origin's altitude above mean sea level; vehicles fly at an altitude
relative to it (MAV_FRAME_GLOBAL_RELATIVE_ALT, relative to home).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from .errors import MissionFormatError

#: where a ground robot or drone can be: the Dead Sea shore (-430 m) to above Everest (8849 m),
#: with room; a value outside is a typo (feet for metres, a missing decimal point)
ALT_AMSL_RANGE_M = (-500.0, 10_000.0)


@dataclass(frozen=True)
class GeoFrame:
    """Map origin (WGS84 latitude/longitude, AMSL altitude) and the yaw of the map's +x axis."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        for key in ("lat_deg", "lon_deg", "alt_amsl_m", "yaw_deg"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise MissionFormatError("geo frame", key, f"must be a finite number, got {v!r}")
        if abs(self.lat_deg) > 90:
            raise MissionFormatError("geo frame", "lat_deg", f"must be within [-90, 90], got {self.lat_deg}")
        if abs(self.lon_deg) > 180:
            raise MissionFormatError("geo frame", "lon_deg", f"must be within [-180, 180], got {self.lon_deg}")
        lo, hi = ALT_AMSL_RANGE_M
        if not lo <= self.alt_amsl_m <= hi:
            raise MissionFormatError("geo frame", "alt_amsl_m", f"must be within [{lo:g}, {hi:g}] m above mean sea "
                                                                f"level, got {self.alt_amsl_m:g}")
        if abs(self.yaw_deg) > 360:
            raise MissionFormatError("geo frame", "yaw_deg", f"must be within [-360, 360], got {self.yaw_deg:g}")

    def _rot(self):
        a = math.radians(self.yaw_deg)
        return math.cos(a), math.sin(a)

    def map_to_enu(self, xy) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        c, s = self._rot()
        return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)

    def enu_to_map(self, en) -> np.ndarray:
        en = np.asarray(en, dtype=float)
        c, s = self._rot()
        return np.stack([c * en[..., 0] + s * en[..., 1], -s * en[..., 0] + c * en[..., 1]], axis=-1)

    def to_wgs84(self, xy, up_m=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat_deg, lon_deg, alt_amsl_m) of map-frame points, ``up_m`` above the origin's altitude.

        The map is taken to lie at the origin's altitude (vehicles hold an altitude, they do not
        fly the tangent plane), so the point is found whose ENU coordinates *at that altitude*
        are the map point's: a few fixed-point steps on top of pymap3d, exact to well under a
        millimetre within 10 km, and ``to_map`` is its inverse.
        """
        en = self.map_to_enu(xy)
        target_e, target_n = en[..., 0], en[..., 1]
        ce, cn = target_e.copy(), target_n.copy()
        for _ in range(4):
            lat, lon, _ = pymap3d.enu2geodetic(ce, cn, 0.0, self.lat_deg, self.lon_deg, self.alt_amsl_m)
            e, n, _ = pymap3d.geodetic2enu(lat, lon, self.alt_amsl_m, self.lat_deg, self.lon_deg, self.alt_amsl_m)
            ce = ce + (target_e - e)
            cn = cn + (target_n - n)
        lat, lon, _ = pymap3d.enu2geodetic(ce, cn, 0.0, self.lat_deg, self.lon_deg, self.alt_amsl_m)
        alt = np.full(np.shape(lat), self.alt_amsl_m) + np.asarray(up_m, dtype=float)
        return np.asarray(lat), np.asarray(lon), alt

    def to_map(self, lat_deg, lon_deg, alt_amsl_m=None) -> np.ndarray:
        """Map-frame (x, y) of WGS84 points (height ignored; the origin's altitude by default)."""
        alt = self.alt_amsl_m if alt_amsl_m is None else alt_amsl_m
        e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, alt, self.lat_deg, self.lon_deg, self.alt_amsl_m)
        return self.enu_to_map(np.stack([np.asarray(e), np.asarray(n)], axis=-1))
