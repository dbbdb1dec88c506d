"""Helpers for tests that talk to the simulator over real loopback sockets."""
from __future__ import annotations

import json
import time
from pathlib import Path

import pymap3d
from pymavlink import mavutil

from sim.clock import SimClock
from sim.server import SimServer
from sim.vehicle import VehicleConfig

HOME = (47.397742, 8.545594, 488.0)
MODE_NUMBERS = {name: number for number, name in mavutil.mode_mapping_acm.items()}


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


def drain(c) -> None:
    """Read away what is already queued."""
    while c.recv_match(blocking=False) is not None:
        pass


def fresh(c, kind, timeout=3.0):
    """The next message of a kind after draining what is already queued."""
    drain(c)
    return recv(c, kind, timeout)


def command(c, cmd: int, *params: float, sysid: int = 1, timeout: float = 3.0):
    """Send a COMMAND_LONG and return its COMMAND_ACK (None if none came). What is queued is read
    away first: a client that has not read for a while has a full socket buffer (small UDP
    datagrams cost about a kilobyte of it each) and would drop the ACK."""
    drain(c)
    p = list(params) + [0.0] * (7 - len(params))
    c.mav.command_long_send(sysid, 1, cmd, 0, *p)
    return recv(c, "COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)


def set_mode(c, mode_name: str, sysid: int = 1) -> int:
    """MAV_CMD_DO_SET_MODE with ArduCopter's custom mode number; returns the ACK's result."""
    number = MODE_NUMBERS[mode_name]
    ack = command(c, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, number, sysid=sysid)
    assert ack is not None, f"no COMMAND_ACK for mode {mode_name}"
    return ack.result


def guided_takeoff(c, alt_m: float, sysid: int = 1, timeout: float = 10.0) -> None:
    """GUIDED, arm, take off, and wait (on telemetry) until within 0.1 m of alt_m."""
    M = mavutil.mavlink
    deadline = time.monotonic() + timeout
    while set_mode(c, "GUIDED", sysid) != M.MAV_RESULT_ACCEPTED:  # refused until it has a position
        assert time.monotonic() < deadline, f"vehicle {sysid} never accepted GUIDED"
        time.sleep(0.05)
    assert command(c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=sysid).result == M.MAV_RESULT_ACCEPTED
    assert command(c, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m, sysid=sysid).result == M.MAV_RESULT_ACCEPTED
    up = recv(c, "GLOBAL_POSITION_INT", timeout, cond=lambda m: m.relative_alt >= (alt_m - 0.1) * 1000)
    assert up is not None, f"vehicle {sysid} did not climb to {alt_m} m"


def read_log_rows(path) -> list[dict]:
    """The rows of a flight log written by SimServer.write_logs."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
