"""A fleet without sockets for driving the supervisor step by step: a clock moved by hand and
links whose vehicles are wherever the caller puts them (the supervisor's tests and its benchmark)."""
from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from mission_io.geo import GeoFrame

from ..link import COPTER_MODES, Telemetry


class SteppedClock:
    """Monotonic seconds that move only when told (``sleep`` moves them too)."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(seconds, 0.0)


@dataclass
class FakeLink:
    """A vehicle in GUIDED, armed, wherever ``be_at`` puts it; records the targets it is sent."""

    name: str
    sysid: int
    clock: SteppedClock
    geo: GeoFrame
    telemetry: Telemetry = field(default_factory=Telemetry)
    lost: bool = False
    clock_rate: float = 1.0
    targets: list = field(default_factory=list)
    one_way_s: float = 0.0  # the link's latency each way (what ``RoundTrips`` would measure)
    #: targets offered while this is set are never sent (a dead or blocked link)
    blocked: bool = False
    last_target_sent: tuple | None = None

    def __post_init__(self):
        self.telemetry.mode, self.telemetry.armed = COPTER_MODES["GUIDED"], True

    @property
    def round_trips(self):
        return SimpleNamespace(one_way_s=self.one_way_s)

    def send(self, kind, *args):
        if kind == "set_position_target_local_ned":
            self.targets.append(args)

    pending_since: float | None = None

    def offer_target(self, tag, kind, *args):
        if self.blocked:
            if self.pending_since is None:
                self.pending_since = self.clock.now()
            return
        self.pending_since = None
        self.send(kind, *args)
        self.last_target_sent = (self.clock.now(), tag)

    def be_at(self, xy, vel=(0.0, 0.0)):
        """A position (and velocity) in the map frame, taken now."""
        lat, lon, _ = self.geo.to_wgs84(np.asarray(xy, float))
        self.telemetry.lat_deg, self.telemetry.lon_deg = float(lat), float(lon)
        e, n = self.geo.map_to_enu(np.asarray(vel, float))
        self.telemetry.vel_ne_m_s = (float(n), float(e))
        self.telemetry.position_at = self.clock.now()
        self.telemetry.fix = (float(lat), float(lon), float(n), float(e), self.clock.now())
        # the EKF origin is the map origin: local north/east are the map point's ENU coordinates
        east, north = self.geo.map_to_enu(np.asarray(xy, float))
        self.telemetry.local_pairs = [(float(lat), float(lon), 3.0, float(north), float(east), -3.0)]

    def target_speed(self) -> float:
        vn, ve = self.targets[-1][8:10]
        return float(np.hypot(vn, ve))
