"""Helpers for tests that talk to the simulator over real loopback sockets."""
from __future__ import annotations

import json
import re
import socket
import threading
import time
from pathlib import Path

import pymap3d
from pymavlink import mavutil

from sim.clock import SimClock
from sim.server import SimServer
from sim.vehicle import VehicleConfig

HOME = (47.397742, 8.545594, 488.0)


class UdpPeer:
    """A loopback UDP socket with a thread running ``_run`` for the life of a ``with`` block
    (spoofers, forgers, radio bridges); ``_run`` returns once ``_stop`` is set."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        raise NotImplementedError

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
MODE_NUMBERS = {name: number for number, name in mavutil.mode_mapping_acm.items()}


def start_sim(n=1, speedup=20.0, readiness_s=1.0, faults=None, spacing_m=3.0, seed=0, **kw) -> SimServer:
    kw.setdefault("upload_grace_s", min(0.5, readiness_s))
    configs = []
    for i in range(n):
        lat, lon, _ = pymap3d.enu2geodetic(i * spacing_m, 0.0, 0.0, *HOME)
        configs.append(VehicleConfig(i + 1, 0, float(lat), float(lon), HOME[2], readiness_s=readiness_s,
                                     **kw))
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


def enter_mode(c, mode_name: str, sysid: int = 1, timeout: float = 10.0) -> None:
    """Ask for a mode until it is accepted (a vehicle without a position yet refuses GUIDED)."""
    deadline = time.monotonic() + timeout
    while set_mode(c, mode_name, sysid) != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < deadline, f"vehicle {sysid} never accepted {mode_name}"
        time.sleep(0.05)


def guided_takeoff(c, alt_m: float, sysid: int = 1, timeout: float = 10.0) -> None:
    """GUIDED, arm, take off, and wait (on telemetry: GLOBAL_POSITION_INT is asked for if it is
    not streamed yet) until within 0.1 m of alt_m."""
    M = mavutil.mavlink
    enter_mode(c, "GUIDED", sysid, timeout)
    assert command(c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=sysid).result == M.MAV_RESULT_ACCEPTED
    assert command(c, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m, sysid=sysid).result == M.MAV_RESULT_ACCEPTED
    if command(c, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, sysid=sysid) is not None \
            and recv(c, "MESSAGE_INTERVAL", 1.0).interval_us <= 0:
        command(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000, sysid=sysid)
    up = recv(c, "GLOBAL_POSITION_INT", timeout, cond=lambda m: m.relative_alt >= (alt_m - 0.1) * 1000)
    assert up is not None, f"vehicle {sysid} did not climb to {alt_m} m"


def read_log_rows(path) -> list[dict]:
    """The rows of a flight log written by SimServer.write_logs."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def upload_with_retries(c, items, sysid=1, timeout=20.0):
    """A GCS's upload, also on a lossy link: repeat the count until asked, repeat an item until
    the next one is asked for; returns the final MISSION_ACK's result. Items are tuples
    (frame, command, param1, param2, param3, param4, x, y, z), item 0 a home placeholder."""
    deadline = time.monotonic() + timeout
    c.mav.mission_count_send(sysid, 1, len(items), 0)
    asked = None
    while time.monotonic() < deadline:
        m = recv(c, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 0.15)
        if m is None:  # lost: the count, a request, an item or the final ACK
            if asked is None:
                c.mav.mission_count_send(sysid, 1, len(items), 0)
            else:
                fr, cmd, p1, p2, p3, p4, x, y, z = items[asked]
                c.mav.mission_item_int_send(sysid, 1, asked, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0)
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type != mavutil.mavlink.MAV_MISSION_INVALID_SEQUENCE:
                return m.type
            continue
        asked = m.seq
        fr, cmd, p1, p2, p3, p4, x, y, z = items[m.seq]
        c.mav.mission_item_int_send(sysid, 1, m.seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0)
    raise AssertionError("upload did not finish")


def download_with_retries(c, sysid=1, timeout=20.0):
    """The stored mission (MISSION_ITEM_INT messages), asking again for what was lost."""
    deadline = time.monotonic() + timeout
    cnt = None
    while cnt is None and time.monotonic() < deadline:
        c.mav.mission_request_list_send(sysid, 1, 0)
        cnt = recv(c, "MISSION_COUNT", 0.15)
    out = []
    for seq in range(cnt.count):
        item = None
        while item is None and time.monotonic() < deadline:
            c.mav.mission_request_int_send(sysid, 1, seq, 0)
            item = recv(c, "MISSION_ITEM_INT", 0.15, cond=lambda m, k=seq: m.seq == k)
        out.append(item)
    c.mav.mission_ack_send(sysid, 1, 0, 0)
    return out


def start_mission(c, sysid: int = 1, timeout: float = 10.0) -> None:
    """As ArduCopter wants it: GUIDED, arm, AUTO, MISSION_START (waits until GUIDED is accepted)."""
    M = mavutil.mavlink
    enter_mode(c, "GUIDED", sysid, timeout)
    assert command(c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=sysid).result == M.MAV_RESULT_ACCEPTED
    assert set_mode(c, "AUTO", sysid) == M.MAV_RESULT_ACCEPTED
    assert command(c, M.MAV_CMD_MISSION_START, sysid=sysid).result == M.MAV_RESULT_ACCEPTED


def wait_disarmed(c, timeout: float) -> bool:
    """Wait for a HEARTBEAT without the armed flag."""
    armed = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return recv(c, "HEARTBEAT", timeout, cond=lambda m: not m.base_mode & armed) is not None


def read_until_tau(proc, lines: list[str], at_tau: float) -> float:
    """Read a `gcs` CLI's output until a progress line shows tau >= at_tau; that tau (every line
    read is appended to ``lines``)."""
    while True:
        line = proc.stdout.readline()
        assert line, "gcs ended before tau %.1f s:\n%s" % (at_tau, "".join(lines))
        lines.append(line)
        m = re.search(r"tau +(-?[\d.]+) s rate", line)
        if m and float(m.group(1)) >= at_tau:
            return float(m.group(1))
