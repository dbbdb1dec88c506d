"""One simulated ArduCopter: modes, arming, commands, mission storage and mission execution.

Behaviour follows ``shared/ARDUCOPTER.md`` by default (see ``VehicleConfig`` for the knobs):
a readiness delay before arming (and NO_SPACE for uploads in the first second), home replaces
item 0, hold times stored as whole seconds, the acceptance radius dropped in favour of the
waypoint radius WPNAV_RADIUS (2 m) with blending through waypoints that have no hold,
MISSION_ITEM_REACHED coalesced for a NAV item and the DO items completing with it, LAND never
reported but ending in a disarm 2 s after touchdown with MISSION_CURRENT back at 1.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mav

from .kinematics import CopterModel, CopterState
from .mission_store import MissionStore

log = logging.getLogger(__name__)

STABILIZE, AUTO, GUIDED, LOITER, RTL, LAND = 0, 3, 4, 5, 6, 9
MODE_NAMES = {STABILIZE: "STABILIZE", AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND"}
NAV_COMMANDS = {mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_DELAY,
                mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH}
DISARM_DELAY_S = 2.0


@dataclass
class VehicleConfig:
    """One vehicle: identity, where it stands, and how strictly it behaves like ArduCopter."""

    sysid: int
    port: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float = 0.0
    readiness_s: float = 40.0  # vehicle seconds from boot until it can arm (GPS, EKF)
    upload_grace_s: float = 1.0  # uploads this soon after boot get NO_SPACE
    request_int: bool = False  # answer MISSION_COUNT with MISSION_REQUEST_INT (PX4) instead of MISSION_REQUEST
    wp_radius_m: float = 2.0  # WPNAV_RADIUS
    capacity: int = 700  # mission items the vehicle can store
    model: CopterModel = field(default_factory=CopterModel)


class Vehicle:
    """The vehicle's state machine; the server feeds it messages and time."""

    def __init__(self, cfg: VehicleConfig, clock, send):
        self.cfg = cfg
        self.clock = clock
        self.send = send  # send(message) towards the GCS
        self.mav = mav.MAVLink(None, srcSystem=cfg.sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.params = {"WPNAV_RADIUS": cfg.wp_radius_m * 100.0, "WPNAV_SPEED": cfg.model.max_speed_m_s * 100.0,
                       "WPNAV_ACCEL": cfg.model.accel_m_s2 * 100.0, "MAV_SYSID": float(cfg.sysid)}
        self.log: list[tuple] = []
        self.intervals = dict(DEFAULT_INTERVALS_US)  # message id -> microseconds (vehicle time)
        self.gcs = (255, 190)  # who the replies go to (learnt from the GCS's heartbeat)
        self.boot()

    # --- life cycle -----------------------------------------------------------------------
    def boot(self) -> None:
        """Power on (also a reboot: mission and state are lost)."""
        self.boot_time = self.clock.now()
        self.state = CopterState()
        self.mode = STABILIZE
        self.armed = False
        self.store = MissionStore(self)
        self.home_e7 = (int(round(self.cfg.lat_deg * 1e7)), int(round(self.cfg.lon_deg * 1e7)))
        self.store.reset_home()
        self.seq = 1
        self.nav_started = False
        self.hold_until = None
        self.delay_until = None
        self.touchdown_at = None
        self.land_xy = None
        self.speed = self.cfg.model.max_speed_m_s
        self.guided_target = None
        self.last_log_t = -1.0

    def ready(self) -> bool:
        return self.clock.now() - self.boot_time >= self.cfg.readiness_s

    # --- geometry -------------------------------------------------------------------------
    def enu_of(self, lat_e7: int, lon_e7: int, up: float = 0.0) -> np.ndarray:
        e, n, _ = pymap3d.geodetic2enu(lat_e7 / 1e7, lon_e7 / 1e7, self.cfg.alt_amsl_m, self.cfg.lat_deg,
                                       self.cfg.lon_deg, self.cfg.alt_amsl_m)
        return np.array([float(e), float(n), up])

    def latlon(self) -> tuple[float, float]:
        lat, lon, _ = pymap3d.enu2geodetic(self.state.pos[0], self.state.pos[1], 0.0, self.cfg.lat_deg,
                                           self.cfg.lon_deg, self.cfg.alt_amsl_m)
        return float(lat), float(lon)

    # --- messages from the GCS ------------------------------------------------------------
    def handle(self, msg) -> None:
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.cfg.sysid):
            return  # for another vehicle
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.gcs = (msg.get_srcSystem(), msg.get_srcComponent())
            return
        if kind.startswith("MISSION_"):
            self.store.handle(msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg)
        elif kind == "SET_MODE":
            self._set_mode(int(msg.custom_mode))
        elif kind == "PARAM_REQUEST_READ":
            self._param_value(msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode())
        elif kind == "PARAM_REQUEST_LIST":
            for name in self.params:
                self._param_value(name)
        elif kind == "PARAM_SET":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            name = name.rstrip("\x00")
            if name in self.params:
                self.params[name] = float(msg.param_value)
                self._apply_params()
            self._param_value(name)

    def _apply_params(self) -> None:
        self.cfg.wp_radius_m = self.params["WPNAV_RADIUS"] / 100.0
        self.cfg.model.max_speed_m_s = self.params["WPNAV_SPEED"] / 100.0
        self.cfg.model.accel_m_s2 = self.params["WPNAV_ACCEL"] / 100.0

    def _param_value(self, name: str) -> None:
        name = name.rstrip("\x00")
        if name not in self.params:
            return
        names = list(self.params)
        self.send(self.mav.param_value_encode(name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32,
                                              len(names), names.index(name)))

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_WARNING) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def _ack(self, command: int, result: int) -> None:
        self.send(self.mav.command_ack_encode(command, result))

    def _command(self, msg) -> None:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        C = mav
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(cmd, self._arm(p[0] >= 0.5, force=abs(p[1] - 21196) < 1))
        elif cmd == C.MAV_CMD_DO_SET_MODE:
            self._ack(cmd, C.MAV_RESULT_ACCEPTED if self._set_mode(int(p[1])) else C.MAV_RESULT_FAILED)
        elif cmd == C.MAV_CMD_NAV_TAKEOFF:
            alt = msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z
            if self.mode == GUIDED and self.armed and alt > 0:
                self.guided_target = np.array([self.state.pos[0], self.state.pos[1], float(alt)])
                self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            else:
                self._ack(cmd, C.MAV_RESULT_FAILED)
        elif cmd == C.MAV_CMD_MISSION_START:
            if self.mode == AUTO and self.armed and self.store.count() > 1:
                self._goto_item(max(1, int(p[0])) if p[0] >= 1 else 1)
                self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            else:
                self._ack(cmd, C.MAV_RESULT_FAILED)
        elif cmd == C.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0])
            if 0 <= seq < self.store.count():
                self._goto_item(max(1, seq))
                self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            else:
                self._ack(cmd, C.MAV_RESULT_FAILED)
        elif cmd == C.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                self.speed = float(p[1])
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE:
            self._ack(cmd, C.MAV_RESULT_ACCEPTED if self.send_message(int(p[0])) else C.MAV_RESULT_UNSUPPORTED)
        elif cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_message(C.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
        elif cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(p[0])] = p[1]
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
        elif cmd == C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and p[0] == 1:
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            self.boot()
        else:
            self._ack(cmd, C.MAV_RESULT_UNSUPPORTED)

    def _arm(self, arm: bool, force: bool = False) -> int:
        if not arm:
            if self.state.pos[2] > 0.2 and not force:
                self.statustext("Disarm: vehicle is flying")
                return mav.MAV_RESULT_FAILED
            self.armed = False
            return mav.MAV_RESULT_ACCEPTED
        if not self.ready() and not force:
            self.statustext("PreArm: AHRS: waiting for home")
            self.statustext("PreArm: Need Position Estimate")
            return mav.MAV_RESULT_FAILED
        if self.mode == AUTO and self.store.count() <= 1:
            self.statustext("PreArm: Mode requires mission")
            return mav.MAV_RESULT_FAILED
        self.armed = True
        self.touchdown_at = None
        return mav.MAV_RESULT_ACCEPTED

    def _set_mode(self, mode: int) -> bool:
        if mode not in MODE_NAMES:
            return False
        if mode == AUTO and self.mode != AUTO:
            self.seq = max(1, self.seq)
            self.nav_started = False
        if mode in (LOITER, GUIDED):
            self.guided_target = self.state.pos.copy()
        self.mode = mode
        return True

    # --- messages to the GCS --------------------------------------------------------------
    def send_message(self, msg_id: int) -> bool:
        m = self.mav
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
            self.send(m.autopilot_version_encode(caps, (4 << 24) | (7 << 16), 0, 0, 0, b"\0" * 8, b"\0" * 8,
                                                 b"\0" * 8, 0, 0, self.cfg.sysid))
        elif msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            self.send(m.home_position_encode(self.home_e7[0], self.home_e7[1], int(self.cfg.alt_amsl_m * 1000),
                                             0, 0, 0, [1, 0, 0, 0], 0, 0, 0))
        elif msg_id in STREAMS:
            STREAMS[msg_id](self)
        else:
            return False
        return True

    def heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        self.send(self.mav.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode,
                                            status))

    def time_boot_ms(self) -> int:
        return int((self.clock.now() - self.boot_time) * 1000) & 0xFFFFFFFF

    def global_position(self) -> None:
        lat, lon = self.latlon()
        v = self.state.vel
        self.send(self.mav.global_position_int_encode(self.time_boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                      int((self.cfg.alt_amsl_m + self.state.pos[2]) * 1000),
                                                      int(self.state.pos[2] * 1000), int(v[1] * 100), int(v[0] * 100),
                                                      int(-v[2] * 100), 0))

    def local_position(self) -> None:
        p, v = self.state.pos, self.state.vel
        self.send(self.mav.local_position_ned_encode(self.time_boot_ms(), p[1], p[0], -p[2], v[1], v[0], -v[2]))

    def sys_status(self) -> None:
        s = 0x2 | 0x4 | 0x8 | 0x20 | 0x8000  # gyro, accel, mag, gps, motor outputs (roughly)
        self.send(self.mav.sys_status_encode(s, s, s if self.ready() else 0, 100, 16000, 500, 90, 0, 0, 0, 0, 0, 0))

    def vfr_hud(self) -> None:
        v = self.state.vel
        gs = math.hypot(v[0], v[1])
        hdg = int(math.degrees(math.atan2(v[0], v[1]))) % 360
        self.send(self.mav.vfr_hud_encode(gs, gs, hdg, 50 if self.armed else 0, self.state.pos[2], v[2]))

    def mission_current(self) -> None:
        total = self.store.count()
        self.send(self.mav.mission_current_encode(self.seq if total > 1 else 0, max(0, total - 1)))

    def system_time(self) -> None:
        self.send(self.mav.system_time_encode(int(self.clock.utc() * 1e6), self.time_boot_ms()))

    # --- flying ---------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance the vehicle by dt simulated seconds."""
        now = self.clock.now()
        if not self.armed:
            self.state.vel[:] = 0.0
        elif self.mode == AUTO:
            self._run_mission(dt, now)
        elif self.mode in (GUIDED, LOITER):
            target = self.guided_target if self.guided_target is not None else self.state.pos
            self.state.step_towards(target, self.speed, self.cfg.model, dt)
        elif self.mode == LAND:
            self._land_here(dt, now)
        elif self.mode == RTL:
            self._rtl(dt, now)
        else:
            self.state.step_towards(self.state.pos.copy(), 0.0, self.cfg.model, dt)
        if now - self.last_log_t >= 0.1 - 1e-9:
            self.last_log_t = now
            lat, lon = self.latlon()
            self.log.append((round(now, 4), lat, lon, float(self.state.pos[2]), float(self.state.pos[0]),
                             float(self.state.pos[1]), MODE_NAMES.get(self.mode, str(self.mode)), self.seq,
                             self.armed))

    def _goto_item(self, seq: int) -> None:
        self.seq = seq
        self.nav_started = False
        self.hold_until = None
        self.delay_until = None
        self.land_xy = None

    def _complete(self, reached_seq: int) -> None:
        """A NAV item is done: run the DO items after it, report the last seq (coalesced)."""
        k = reached_seq + 1
        last = reached_seq
        while k < self.store.count() and self.store.items[k].command not in NAV_COMMANDS:
            self._run_do(self.store.items[k])
            last = k
            k += 1
        self.send(self.mav.mission_item_reached_encode(last))
        self._goto_item(k)

    def _run_do(self, it) -> None:
        if it.command == mav.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
            self.speed = float(it.param2)

    def _run_mission(self, dt: float, now: float) -> None:
        items = self.store.items
        # DO items at the head of the mission run at once
        while self.seq < len(items) and items[self.seq].command not in NAV_COMMANDS and not self.nav_started:
            self._run_do(items[self.seq])
            self.seq += 1
        if self.seq >= len(items):
            self.state.step_towards(self.state.pos.copy(), 0.0, self.cfg.model, dt)  # mission done: hold
            return
        it = items[self.seq]
        first = not self.nav_started
        self.nav_started = True
        c = it.command
        if c == mav.MAV_CMD_NAV_TAKEOFF:
            target = np.array([self.state.pos[0], self.state.pos[1], float(it.z)])
            self.state.step_towards(target, 0.0, self.cfg.model, dt)
            if self.state.pos[2] >= it.z - 0.1:
                self._complete(self.seq)
        elif c == mav.MAV_CMD_NAV_WAYPOINT:
            target = self.enu_of(it.x, it.y, float(it.z))
            hold = it.param1
            nxt = next((x for x in items[self.seq + 1:] if x.command in NAV_COMMANDS), None)
            v_end = 0.0
            if hold <= 0 and nxt is not None and nxt.command == mav.MAV_CMD_NAV_WAYPOINT:
                # blend through the corner at a speed that shrinks with the turn (S-curves)
                here = target[:2] - self.state.pos[:2]
                there = self.enu_of(nxt.x, nxt.y)[:2] - target[:2]
                n1, n2 = math.hypot(*here), math.hypot(*there)
                if n1 > 1e-6 and n2 > 1e-6:
                    v_end = self.speed * max(0.0, float(np.dot(here, there)) / (n1 * n2))
            remaining = self.state.step_towards(target, self.speed, self.cfg.model, dt, brake=True, v_end=v_end)
            dist3 = math.hypot(remaining, target[2] - self.state.pos[2])
            if self.hold_until is None and dist3 <= self.cfg.wp_radius_m:
                if hold <= 0:
                    self._complete(self.seq)
                    return
                self.hold_until = now + hold
            if self.hold_until is not None and now >= self.hold_until:
                self._complete(self.seq)
        elif c == mav.MAV_CMD_NAV_DELAY:
            if first or self.delay_until is None:
                self.delay_until = self._delay_target(it, now)
            self.state.step_towards(self.state.pos.copy(), 0.0, self.cfg.model, dt)
            if now >= self.delay_until:
                self._complete(self.seq)
        elif c == mav.MAV_CMD_NAV_LOITER_TIME:
            target = self.enu_of(it.x, it.y, float(it.z)) if (it.x or it.y) else self.state.pos.copy()
            remaining = self.state.step_towards(target, self.speed, self.cfg.model, dt)
            if self.hold_until is None and remaining <= self.cfg.wp_radius_m:
                self.hold_until = now + max(0.0, it.param1)
            if self.hold_until is not None and now >= self.hold_until:
                self._complete(self.seq)
        elif c == mav.MAV_CMD_NAV_LAND:
            if self.land_xy is None:
                self.land_xy = self.enu_of(it.x, it.y)[:2] if (it.x or it.y) else self.state.pos[:2].copy()
            target = np.array([*self.land_xy, self.state.pos[2]])
            off = math.hypot(*(target[:2] - self.state.pos[:2]))
            if (off > 0.05 or math.hypot(*self.state.vel[:2]) > 0.1) and self.touchdown_at is None:
                self.state.step_towards(target, self.speed, self.cfg.model, dt)
            else:
                self._land_here(dt, now, mission=True)
        elif c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._rtl(dt, now)

    def _delay_target(self, it, now: float) -> float:
        if it.param1 >= 0:
            return now + float(it.param1)
        utc = self.clock.utc()
        day = utc - (utc % 86400.0)
        target = day + it.param2 * 3600 + it.param3 * 60 + it.param4
        if target < utc - 0.5:
            target += 3600 if it.param2 < 0 else 86400  # a target already past rolls over
        return now + (target - utc)

    def _land_here(self, dt: float, now: float, mission: bool = False) -> None:
        target = np.array([self.state.pos[0], self.state.pos[1], 0.0])
        self.state.step_towards(target, 0.0, self.cfg.model, dt, v_down=self.cfg.model.land_m_s)
        if self.state.pos[2] <= 0.02:
            if self.touchdown_at is None:
                self.touchdown_at = now
            elif now - self.touchdown_at >= DISARM_DELAY_S:
                self.armed = False
                self.touchdown_at = None
                if mission:
                    self.seq = 1  # as ArduCopter: back to 1, mode stays AUTO, no ITEM_REACHED
                    self.nav_started = False

    def _rtl(self, dt: float, now: float) -> None:
        home = np.array([0.0, 0.0, max(self.state.pos[2], 1.0)])
        if math.hypot(*self.state.pos[:2]) > 0.2 and self.touchdown_at is None:
            self.state.step_towards(home, self.speed, self.cfg.model, dt)
        else:
            self._land_here(dt, now, mission=self.mode == AUTO)


STREAMS = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: Vehicle.heartbeat,
    mav.MAVLINK_MSG_ID_SYS_STATUS: Vehicle.sys_status,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Vehicle.global_position,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Vehicle.local_position,
    mav.MAVLINK_MSG_ID_VFR_HUD: Vehicle.vfr_hud,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: Vehicle.mission_current,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: Vehicle.system_time,
}
#: default stream intervals in microseconds of vehicle time
DEFAULT_INTERVALS_US = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000, mav.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 200_000, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 200_000,
    mav.MAVLINK_MSG_ID_VFR_HUD: 500_000, mav.MAVLINK_MSG_ID_MISSION_CURRENT: 500_000,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 500_000,
}
