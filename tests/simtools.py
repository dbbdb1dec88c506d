"""Helpers for tests that talk to the simulator over real loopback sockets."""
from __future__ import annotations

import time

import pymap3d
from pymavlink import mavutil

from sim.clock import SimClock
from sim.server import SimServer
from sim.vehicle import VehicleConfig

HOME = (47.397742, 8.545594, 488.0)


def start_sim(n=1, speedup=20.0, readiness_s=1.0, faults=None, spacing_m=3.0, seed=0, **kw) -> SimServer:
    configs = []
    for i in range(n):
        lat, lon, _ = pymap3d.enu2geodetic(i * spacing_m, 0.0, 0.0, *HOME)
        configs.append(VehicleConfig(i + 1, 0, float(lat), float(lon), HOME[2], readiness_s=readiness_s,
                                     upload_grace_s=min(0.5, readiness_s), **kw))
    return SimServer(configs, SimClock(speedup), faults, seed=seed, log_origin=(*HOME, 0.0)).start()


def client(port: int, streams_hz: float | None = 5.0):
    """A pymavlink GCS connection to one simulated vehicle, heartbeat exchanged, and (as a GCS
    must ask an ArduCopter for telemetry) every stream group requested at ``streams_hz``."""
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    c.mav.heartbeat_send(6, 8, 0, 0, 0)
    hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    assert hb is not None, "the simulated vehicle sent no HEARTBEAT"
    if streams_hz:
        request_streams(c, streams_hz)
    return c


def request_streams(c, rate_hz: float, stream_id: int = mavutil.mavlink.MAV_DATA_STREAM_ALL) -> None:
    c.mav.request_data_stream_send(0, 0, stream_id, int(round(rate_hz)), 1)


def latlon_e7(east_m: float, north_m: float) -> tuple[int, int]:
    lat, lon, _ = pymap3d.enu2geodetic(east_m, north_m, 0.0, *HOME)
    return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))


def recv(c, types, timeout=3.0, cond=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = c.recv_match(type=types, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if m is not None and (cond is None or cond(m)):
            return m
    return None


def fresh(c, kind, timeout=3.0):
    """The next message of a kind after draining what is already queued."""
    while c.recv_match(blocking=False) is not None:
        pass
    return recv(c, kind, timeout)
