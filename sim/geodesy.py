"""Fast conversions between a vehicle's local East-North metres and WGS84, exact to a millimetre.

pymap3d costs about 0.1 ms a call, and a fleet of vehicles converts positions hundreds of times
a second (telemetry, GUIDED targets), under the same interpreter lock as the GCS it is tested
with. So each vehicle keeps a reference point converted exactly by pymap3d and the Jacobian
there, and works linearly around it; it moves the reference when it gets RECENTRE_M away.
Within 50 m the linear error is below a millimetre (the map is flat to that precision).
Flight logs are converted exactly, with pymap3d, when they are written.
"""
from __future__ import annotations

import pymap3d

RECENTRE_M = 50.0
_STEP_M = 1.0


class LocalGeodesy:
    """East/north metres from (lat0, lon0) at altitude alt0 <-> latitude/longitude in degrees."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float):
        self.origin = (lat0_deg, lon0_deg, alt0_m)
        self._centre(0.0, 0.0)

    def _exact(self, e: float, n: float) -> tuple[float, float]:
        lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *self.origin)
        return float(lat), float(lon)

    def _centre(self, e: float, n: float) -> None:
        self.ref_en = (e, n)
        self.ref_ll = self._exact(e, n)
        (la_e, lo_e), (la_w, lo_w) = self._exact(e + _STEP_M, n), self._exact(e - _STEP_M, n)
        (la_n, lo_n), (la_s, lo_s) = self._exact(e, n + _STEP_M), self._exact(e, n - _STEP_M)
        h = 2.0 * _STEP_M
        self.jac = ((la_e - la_w) / h, (la_n - la_s) / h, (lo_e - lo_w) / h, (lo_n - lo_s) / h)
        a, b, c, d = self.jac
        det = a * d - b * c
        self.inv = (d / det, -b / det, -c / det, a / det)

    def latlon(self, e: float, n: float) -> tuple[float, float]:
        de, dn = e - self.ref_en[0], n - self.ref_en[1]
        if de * de + dn * dn > RECENTRE_M * RECENTRE_M:
            self._centre(e, n)
            return self.ref_ll
        a, b, c, d = self.jac
        return self.ref_ll[0] + a * de + b * dn, self.ref_ll[1] + c * de + d * dn

    def en(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        dlat, dlon = lat_deg - self.ref_ll[0], lon_deg - self.ref_ll[1]
        a, b, c, d = self.inv
        e, n = self.ref_en[0] + a * dlat + b * dlon, self.ref_en[1] + c * dlat + d * dlon
        if (e - self.ref_en[0]) ** 2 + (n - self.ref_en[1]) ** 2 > RECENTRE_M * RECENTRE_M:
            e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, self.origin[2], *self.origin)  # far: exact
            return float(e), float(n)
        return e, n
