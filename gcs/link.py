"""One link per vehicle (pymavlink, MAVLink 2, GCS system 255 / component 190).

A reader thread parses everything the vehicle sends, keeps a telemetry cache and hands
messages to whoever waits for them; sends go out under a lock; a heartbeat goes out every
second; a watchdog marks the vehicle lost when its heartbeats stop.

ArduCopter sends nothing but HEARTBEAT (and TIMESYNC, PARAM_VALUE) on a GCS link until asked
(shared/ARDUCOPTER.md). So every second the link asks, with MAV_CMD_SET_MESSAGE_INTERVAL, for
each message of ``STREAMS`` that has not arrived for three of its intervals: at the start, after
a reboot (which forgets the rates) and when a request was lost.
"""
from __future__ import annotations

import logging
import math
import os
import queue
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")  # pymavlink reads this when it loads its dialect
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from .errors import LinkError  # noqa: E402

log = logging.getLogger(__name__)
GCS_SYSID, GCS_COMPID = 255, 190
#: ArduCopter's custom mode numbers by name, from pymavlink (GUIDED 4, LOITER 5, LAND 9, BRAKE 17, ...)
COPTER_MODES = {name: number for number, name in mavutil.mode_mapping_acm.items()}
LOST_AFTER_S = 3.0
#: a LOCAL_POSITION_NED this close to a GLOBAL_POSITION_INT (vehicle time) locates the local frame;
#: the local position is carried to the global fix's instant with its velocity (1 m/s^2 x 0.15 s^2 / 2 ~ 1 cm)
PAIR_WITHIN_MS = 150
#: the telemetry the GCS needs, with the rate it asks for (Hz of vehicle time)
STREAMS = {"GLOBAL_POSITION_INT": 10.0, "LOCAL_POSITION_NED": 10.0, "SYS_STATUS": 2.0, "GPS_RAW_INT": 2.0, "EKF_STATUS_REPORT": 2.0,
           "SYSTEM_TIME": 2.0, "MISSION_CURRENT": 2.0}


@dataclass
class Telemetry:
    """The latest of what the vehicle said about itself."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_rel_m: float | None = None
    mode: int | None = None
    armed: bool = False
    vel_ne_m_s: tuple[float, float] | None = None  # north, east ground velocity
    position_at: float | None = None  # time.monotonic() the position arrived
    #: (lat_deg, lon_deg, north m/s, east m/s, arrived) of one GLOBAL_POSITION_INT, replaced as a
    #: whole so that a reader in another thread never mixes two messages
    fix: tuple[float, float, float, float, float] | None = None
    #: where the vehicle's local NED frame (its EKF origin) is: pairs of one GLOBAL_POSITION_INT
    #: and the LOCAL_POSITION_NED of the same instant, (lat_deg, lon_deg, relative alt m, north m,
    #: east m, down m), newest last
    local_pairs: list = field(default_factory=list)
    _global_for_pairing: tuple | None = None
    mission_seq: int | None = None
    last_reached: int | None = None
    gps_fix: int | None = None  # GPS_FIX_TYPE
    satellites: int | None = None
    ekf_flags: int | None = None  # EKF_STATUS_REPORT.flags
    battery_pct: int | None = None  # -1: not measured
    battery_v: float | None = None
    time_boot_s: float | None = None
    reboots: int = 0  # boot time went back
    last_heartbeat: float | None = None  # time.monotonic()
    vehicle_utc_s: float | None = None  # SYSTEM_TIME, with the local time it arrived
    vehicle_utc_at: float | None = None
    boot_utc_s: float | None = None  # vehicle UTC at its boot (SYSTEM_TIME unix time - boot time)
    position_utc_s: float | None = None  # vehicle UTC at which lat/lon/alt were measured
    status_texts: list[str] = field(default_factory=list)

    def vehicle_utc_now(self, rate: float = 1.0) -> float | None:
        """The vehicle's UTC now, extrapolated from its last SYSTEM_TIME at ``rate`` (its clock
        runs ``rate`` times wall time in a sped-up simulation)."""
        if self.vehicle_utc_s is None:
            return None
        return self.vehicle_utc_s + (time.monotonic() - self.vehicle_utc_at) * rate


class VehicleLink:
    """A connection to one vehicle, its reader thread and telemetry cache."""

    def __init__(self, name: str, url: str, sysid: int):
        self.name, self.url, self.sysid = name, url, sysid
        self.telemetry = Telemetry()
        self._send_lock = threading.Lock()
        self._waiters: list[tuple[set, queue.Queue]] = []
        self._waiters_lock = threading.Lock()
        self._stop = threading.Event()
        self.clock_rate = 1.0
        self._utc_samples: list[tuple[float, float]] = []
        self._seen: dict[str, float] = {}  # message type -> time.monotonic() of the last one
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=GCS_SYSID, source_component=GCS_COMPID,
                                                   autoreconnect=True, dialect="ardupilotmega")
        except Exception as exc:  # pymavlink raises many kinds for a bad endpoint
            raise LinkError(name, url, f"cannot open the link ({exc})") from None
        self.conn.mav.robust_parsing = True
        self._threads = [threading.Thread(target=self._read, name=f"link-{name}", daemon=True),
                         threading.Thread(target=self._beat, name=f"hb-{name}", daemon=True)]
        for t in self._threads:
            t.start()

    # --- sending ------------------------------------------------------------------------
    def send(self, builder, *args) -> None:
        """Send ``conn.mav.<builder>_send(*args)`` under the link's lock."""
        with self._send_lock:
            getattr(self.conn.mav, builder + "_send")(*args)

    def _beat(self) -> None:
        while not self._stop.is_set():
            try:
                self.send("heartbeat", mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
                if not self.lost:
                    self.request_missing_streams()
            except OSError as exc:
                log.debug("%s: heartbeat not sent: %s", self.name, exc)
            self._stop.wait(1.0)

    def request_missing_streams(self) -> None:
        """Ask for every wanted message that has not arrived for three of its intervals."""
        now = time.monotonic()
        for kind, hz in STREAMS.items():
            age = now - self._seen.get(kind, -1e9)
            if age * self.clock_rate > 3.0 / hz + 0.5:
                msg_id = getattr(mav, f"MAVLINK_MSG_ID_{kind}")
                self.send("command_long", self.sysid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz,
                          0, 0, 0, 0, 0)

    # --- receiving ----------------------------------------------------------------------
    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:  # a broken datagram or a closed socket
                if self._stop.is_set():
                    return
                log.debug("%s: read error: %s", self.name, exc)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.sysid:
                continue
            self._cache(msg)
            with self._waiters_lock:
                for types, q in self._waiters:
                    if msg.get_type() in types:
                        q.put(msg)

    def _cache(self, msg) -> None:
        t = self.telemetry
        kind = msg.get_type()
        self._seen[kind] = time.monotonic()
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            boot_s = boot_ms / 1000.0
            if t.time_boot_s is not None and boot_s < t.time_boot_s - 1.0:
                t.reboots += 1  # its clock went back: the vehicle rebooted (and forgot our streams)
                self._seen.clear()
            t.time_boot_s = boot_s
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            t.last_heartbeat = time.monotonic()
            t.mode = msg.custom_mode
            t.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "GLOBAL_POSITION_INT":
            t.lat_deg, t.lon_deg, t.alt_rel_m = msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0
            t.vel_ne_m_s = (msg.vx / 100.0, msg.vy / 100.0)
            t.position_at = time.monotonic()
            t.fix = (t.lat_deg, t.lon_deg, *t.vel_ne_m_s, t.position_at)
            t._global_for_pairing = (msg.time_boot_ms, t.lat_deg, t.lon_deg, t.alt_rel_m, *t.vel_ne_m_s)
        elif kind == "LOCAL_POSITION_NED":
            g = t._global_for_pairing
            if g is not None and abs(msg.time_boot_ms - g[0]) <= PAIR_WITHIN_MS and (g[1], g[2]) != (0.0, 0.0):
                dt = (msg.time_boot_ms - g[0]) / 1000.0  # carry the local position back to the global fix's instant
                pair = (g[1], g[2], g[3], msg.x - msg.vx * dt, msg.y - msg.vy * dt, msg.z - msg.vz * dt)
                t.local_pairs = (t.local_pairs + [pair])[-20:]
            if t.boot_utc_s is not None:
                t.position_utc_s = t.boot_utc_s + msg.time_boot_ms / 1000.0
        elif kind == "MISSION_CURRENT":
            t.mission_seq = msg.seq
        elif kind == "MISSION_ITEM_REACHED":
            t.last_reached = msg.seq
        elif kind == "SYSTEM_TIME" and msg.time_unix_usec:
            now = time.monotonic()
            t.vehicle_utc_s, t.vehicle_utc_at = msg.time_unix_usec / 1e6, now
            t.boot_utc_s = t.vehicle_utc_s - msg.time_boot_ms / 1000.0
            self._utc_samples.append((now, t.vehicle_utc_s))
            self._utc_samples = self._utc_samples[-20:]
            (a0, u0), (a1, u1) = self._utc_samples[0], self._utc_samples[-1]
            if a1 - a0 > 1.0:
                self.clock_rate = max(0.01, (u1 - u0) / (a1 - a0))
        elif kind == "GPS_RAW_INT":
            t.gps_fix, t.satellites = msg.fix_type, msg.satellites_visible
        elif kind == "EKF_STATUS_REPORT":
            t.ekf_flags = msg.flags
        elif kind == "SYS_STATUS":
            t.battery_pct, t.battery_v = msg.battery_remaining, msg.voltage_battery / 1000.0
        elif kind == "STATUSTEXT":
            t.status_texts = (t.status_texts + [msg.text])[-20:]

    def subscribe(self, *types: str) -> queue.Queue:
        q: queue.Queue = queue.Queue()
        with self._waiters_lock:
            self._waiters.append((set(types), q))
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        with self._waiters_lock:
            self._waiters = [(t, x) for t, x in self._waiters if x is not q]

    def age_s(self, kind: str) -> float:
        """Real seconds since the last message of a kind (inf: never)."""
        seen = self._seen.get(kind)
        return math.inf if seen is None else time.monotonic() - seen

    @property
    def lost(self) -> bool:
        """The watchdog: no heartbeat for LOST_AFTER_S."""
        hb = self.telemetry.last_heartbeat
        return hb is None or time.monotonic() - hb > LOST_AFTER_S

    def wait_heartbeat(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.lost:
                return
            time.sleep(0.05)
        raise LinkError(self.name, self.url, f"no HEARTBEAT from system {self.sysid} within {timeout_s:g} s")

    def vehicle_utc_now(self) -> float | None:
        return self.telemetry.vehicle_utc_now(self.clock_rate)

    @property
    def clock_rate_known(self) -> bool:
        """True once SYSTEM_TIME has been seen for more than a second (the rate is measured)."""
        samples = self._utc_samples
        return len(samples) >= 2 and samples[-1][0] - samples[0][0] > 1.0

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(1.0)
        try:
            self.conn.close()
        except OSError:
            pass
