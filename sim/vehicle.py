"""One simulated ArduCopter: identity, arming, modes, commands, parameters, telemetry, flight.

Behaviour follows ``shared/ARDUCOPTER.md`` by default (``VehicleConfig`` has the knobs): no
position estimate (hence no arming) before the readiness time, no telemetry but HEARTBEAT
until the GCS asks, missions stored and flown as ArduCopter does (``mission_store``, ``auto``),
GUIDED targets shaped and tracked as measured (``guided``, ``poscontrol``), LOITER, BRAKE,
LAND and RTL (``modes``), parameters with ArduCopter's names and units (``params``).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mav

from . import telemetry
from .auto import MissionRunner
from .geodesy import LocalGeodesy
from .guided import Guided, parse_target
from .kinematics import CopterModel, CopterState
from .legs import LegFlyer
from .link import MAX_SIGNING_STREAMS, SIGNING_REFUSALS, setup_signing
from .mission_store import MissionStore
from .modes import NEEDS_POSITION, Mode, flight_modes
from .params import Params
from .fence import FenceStore
from .poscontrol import Airframe, LoiterBrake, Setpoint
from .sensors import Battery, PositionNoise
from .streams import Streams

log = logging.getLogger(__name__)

# kept for code that imported the numbers from here
STABILIZE, AUTO, GUIDED, LOITER, RTL, LAND, BRAKE = (Mode.STABILIZE, Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL,
                                                     Mode.LAND, Mode.BRAKE)
SUPPORTED_MODES = (STABILIZE, AUTO, GUIDED, LOITER, RTL, LAND, BRAKE)
MODE_NAMES = {m: m.name for m in SUPPORTED_MODES}
DISARM_DELAY_S = 2.0  # after touchdown
TOUCHDOWN_M = 0.02
FAIL_TAKEOFF_CEILING_M = 0.3
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force


@dataclass
class VehicleConfig:
    """One vehicle: identity, where it stands, and how it differs from a healthy ArduCopter."""

    sysid: int
    port: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float = 0.0
    readiness_s: float = 40.0  # vehicle seconds from boot until GPS and EKF give a position (arming)
    upload_grace_s: float = 1.0  # uploads this soon after boot get NO_SPACE
    request_int: bool = False  # answer MISSION_COUNT with MISSION_REQUEST_INT (PX4) instead of MISSION_REQUEST
    wp_radius_m: float = 2.0  # WPNAV_RADIUS at first boot
    capacity: int = 700  # mission items the vehicle can store
    model: CopterModel = field(default_factory=CopterModel)  # first values of the speed parameters
    name: str = ""  # a fleet file's name for it (logs, CLI options)
    stream_unasked: bool = False  # stream the default telemetry from boot (ArduCopter: only when asked)
    battery_pct: float = 100.0  # charge at boot
    gps_fix: int = 3  # GPS_RAW_INT fix type once ready; below 3 the vehicle never gets a position
    ekf_healthy: bool = True  # False: the EKF never uses GPS (no position, no arming)
    gps_noise_m: float = 0.0  # standard deviation of white noise on the reported horizontal position
    speed_factor: float = 1.0  # flies at this fraction of the commanded horizontal speed
    fail_takeoff: bool = False  # takes off to 0.3 m and no higher (a motor problem)
    params: dict[str, float] = field(default_factory=dict)  # parameter values at first boot
    #: MAVLink 2 signing key (32 bytes): sign everything, refuse unsigned packets; None: no signing
    signing_key: bytes | None = field(default=None, repr=False)
    signing_streams: int = MAX_SIGNING_STREAMS  # signing streams it keeps; packets of any other are refused


class Vehicle:
    """The vehicle's state machine; the server feeds it messages and time."""

    Mode = Mode

    def __init__(self, cfg: VehicleConfig, clock, send, seed: int = 0):
        self.cfg = cfg
        self.clock = clock
        self.send = send  # send(message) towards the GCS
        self.mav = mav.MAVLink(None, srcSystem=cfg.sysid, srcComponent=1)
        self.mav.robust_parsing = True
        #: packets refused for signing, by reason (SIGNING_REFUSALS); kept across reboots, as the codec
        self.refused: dict[str, int] = dict.fromkeys(SIGNING_REFUSALS, 0)
        if cfg.signing_key is not None:
            setup_signing(self.mav, cfg.signing_key, self.refused, max_streams=cfg.signing_streams)
        m = cfg.model
        self.params = Params({"WPNAV_RADIUS": cfg.wp_radius_m * 100.0, "WPNAV_SPEED": m.max_speed_m_s * 100.0,
                              "WPNAV_ACCEL": m.accel_m_s2 * 100.0, "WPNAV_SPEED_UP": m.climb_m_s * 100.0,
                              "WPNAV_SPEED_DN": m.descent_m_s * 100.0, "LAND_SPEED": m.land_m_s * 100.0,
                              "MAV_SYSID": float(cfg.sysid), **cfg.params})
        self.log: list[tuple] = []
        self.streams = Streams(cfg.stream_unasked)
        self.battery = Battery(cfg.battery_pct)
        self.noise = PositionNoise(cfg.gps_noise_m, seed)
        self.geodesy = LocalGeodesy(cfg.lat_deg, cfg.lon_deg, cfg.alt_amsl_m)
        self.gcs = (255, 190)  # who the replies go to (learnt from the GCS's heartbeat)
        self.fence = FenceStore(self)  # kept over a reboot, as ArduCopter keeps it in storage
        self.boot()

    # --- life cycle -----------------------------------------------------------------------
    def boot(self) -> None:
        """Power on (also a reboot: mission, state and stream rates are lost; parameters are kept)."""
        self.boot_time = self.clock.now()
        self.state = CopterState()
        self.sp = Setpoint()
        self.airframe = Airframe()
        self.flyer = LegFlyer()
        self.guided = Guided()
        self.loiter = LoiterBrake()
        self.mode = Mode.STABILIZE
        self.armed = False
        self.landed = True
        self.auto_armed = False  # ArduCopter's: AUTO does nothing on the ground until MISSION_START
        self.alt_target_m = 0.0
        self.descent_m_s: float | None = None  # this step's descent speed if not WPNAV_SPEED_DN (landing)
        self.touchdown_at = None
        self.mission_speed_m_s: float | None = None  # None: WPNAV_SPEED
        self.home_e7 = (int(round(self.cfg.lat_deg * 1e7)), int(round(self.cfg.lon_deg * 1e7)))
        self.store = MissionStore(self)
        self.store.reset_home()
        self.seq = 1
        self.modes = {**flight_modes(), Mode.AUTO: MissionRunner(self)}
        self.streams.reset()
        self.last_log_t = -1.0
        self.gcs_heartbeat_s: float | None = None  # vehicle time of the GCS's last heartbeat
        self.gcs_failsafe = False
        self.gcs_failsafe_at_s: float | None = None
        self.battery_failsafe = False
        self._battery_low_since: float | None = None

    def ready(self) -> bool:
        """The readiness time has passed (GPS and EKF would be up on a healthy vehicle)."""
        return self.clock.now() - self.boot_time >= self.cfg.readiness_s

    def has_position(self) -> bool:
        """The EKF has a position: needed to arm and for the modes that navigate."""
        return self.ready() and self.cfg.gps_fix >= mav.GPS_FIX_TYPE_3D_FIX and self.cfg.ekf_healthy

    def gps_fix_type(self) -> int:
        return self.cfg.gps_fix if self.ready() else min(self.cfg.gps_fix, mav.GPS_FIX_TYPE_NO_FIX)

    # --- geometry (east + 1j * north, metres from home) ------------------------------------
    def here(self) -> complex:
        return complex(self.state.pos[0], self.state.pos[1])

    def enu_of_e7(self, lat_e7: int, lon_e7: int) -> complex:
        e, n = self.geodesy.en(lat_e7 / 1e7, lon_e7 / 1e7)
        return complex(e, n)

    def latlon_of(self, p: complex) -> tuple[float, float]:
        return self.geodesy.latlon(p.real, p.imag)

    def latlon(self) -> tuple[float, float]:
        """The true position, exactly (pymap3d)."""
        lat, lon, _ = pymap3d.enu2geodetic(self.state.pos[0], self.state.pos[1], 0.0, self.cfg.lat_deg,
                                           self.cfg.lon_deg, self.cfg.alt_amsl_m)
        return float(lat), float(lon)

    def reported_en(self) -> tuple[float, float]:
        p = self.here() + self.noise.sample()
        return p.real, p.imag

    def reported_latlon(self) -> tuple[float, float]:
        return self.latlon_of(self.here() + self.noise.sample())

    def alt_amsl_m(self) -> float:
        return self.cfg.alt_amsl_m + float(self.state.pos[2])

    def ground_speed_m_s(self) -> float:
        return math.hypot(self.state.vel[0], self.state.vel[1])

    def course_deg(self) -> float:
        return math.degrees(math.atan2(self.state.vel[0], self.state.vel[1])) % 360.0

    def time_boot_ms(self) -> int:
        return int((self.clock.now() - self.boot_time) * 1000) & 0xFFFFFFFF

    def time_usec(self) -> int:
        return int(self.clock.utc() * 1e6)

    # --- messages from the GCS ------------------------------------------------------------
    def handle(self, msg) -> None:
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.cfg.sysid):
            return  # for another vehicle
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.gcs = (msg.get_srcSystem(), msg.get_srcComponent())
            if msg.get_srcSystem() == int(self.params["MAV_GCS_SYSID"]):
                self.gcs_heartbeat_s = self.clock.now()
                self.gcs_failsafe = False  # as ArduCopter: cleared when the GCS is back (the mode stays)
        elif kind.startswith("MISSION_"):
            fence = getattr(msg, "mission_type", 0) == mav.MAV_MISSION_TYPE_FENCE
            (self.fence if fence else self.store).handle(msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg)
        elif kind == "SET_MODE":
            self.set_mode(int(msg.custom_mode))
        elif kind in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
            self._position_target(msg)
        elif kind == "REQUEST_DATA_STREAM":
            self.streams.request_stream(int(msg.req_stream_id), float(msg.req_message_rate), bool(msg.start_stop))
        elif kind.startswith("PARAM_"):
            self._param_message(msg, kind)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.send(self.mav.timesync_encode(int(self.clock.now() * 1e9), msg.ts1))

    def _param_message(self, msg, kind: str) -> None:
        if kind == "PARAM_REQUEST_LIST":
            for name in self.params.names():
                self._param_value(name)
            return
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if kind == "PARAM_REQUEST_READ":
            names = self.params.names()
            if not name and 0 <= msg.param_index < len(names):
                name = names[msg.param_index]
            self._param_value(name)
        elif kind == "PARAM_SET":
            if self.params.set(name, float(msg.param_value)) and name == "WPNAV_SPEED":
                self.set_mission_speed(None)  # a new default cruise speed applies at once
            self._param_value(name)

    def _param_value(self, name: str) -> None:
        if name not in self.params:
            return
        names = self.params.names()
        self.send(self.mav.param_value_encode(name.encode(), self.params.value(name), mav.MAV_PARAM_TYPE_REAL32,
                                              len(names), names.index(name)))

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_WARNING) -> None:
        log.info("vehicle %d: %s", self.cfg.sysid, text)
        self.send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def _ack(self, command: int, result: int) -> None:
        self.send(self.mav.command_ack_encode(command, result))

    def _command(self, msg) -> None:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        C = mav
        ok = {True: C.MAV_RESULT_ACCEPTED, False: C.MAV_RESULT_FAILED}
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(cmd, self._arm(p[0] >= 0.5, force=abs(p[1] - FORCE_MAGIC) < 1))
        elif cmd == C.MAV_CMD_DO_SET_MODE:
            self._ack(cmd, ok[self.set_mode(int(p[1]))])
        elif cmd == C.MAV_CMD_NAV_TAKEOFF:
            alt = msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z
            self._ack(cmd, ok[self._guided_takeoff(float(alt))])
        elif cmd == C.MAV_CMD_MISSION_START:
            started = self.mode == Mode.AUTO and self.armed and self.store.count() > 1
            if started:
                self.auto_armed = True
                self.modes[Mode.AUTO].goto(max(1, int(p[0])) if p[0] >= 1 else 1)
            self._ack(cmd, ok[started])
        elif cmd == C.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0])
            valid = 0 <= seq < self.store.count()
            if valid:
                self.goto_item(max(1, seq))
            self._ack(cmd, ok[valid])
        elif cmd == C.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                self.set_mission_speed(float(p[1]))
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE:
            known = int(p[0]) in telemetry.BUILDERS
            self._ack(cmd, C.MAV_RESULT_ACCEPTED if known else C.MAV_RESULT_UNSUPPORTED)
            if known:  # after the ACK, as ArduPilot queues it
                self.send_message(int(p[0]))
        elif cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            self.send_message(C.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        elif cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(cmd, ok[self.streams.set_interval(int(p[0]), float(p[1]))])
        elif cmd == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            self.send(self.mav.message_interval_encode(int(p[0]), int(self.streams.interval_us(int(p[0])))))
        elif cmd == C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and p[0] == 1:
            self._ack(cmd, C.MAV_RESULT_ACCEPTED)
            self.boot()
        else:
            self._ack(cmd, C.MAV_RESULT_UNSUPPORTED)

    def _arm(self, arm: bool, force: bool = False) -> int:
        if not arm:
            if not self.landed and self.state.pos[2] > 0.2 and not force:
                self.statustext("Disarm: vehicle is flying")
                return mav.MAV_RESULT_FAILED
            self.armed = False
            return mav.MAV_RESULT_ACCEPTED
        if self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if not self.has_position() and not force:
            self.statustext("PreArm: AHRS: waiting for home")
            self.statustext("PreArm: Need Position Estimate")
            return mav.MAV_RESULT_FAILED
        if self.mode == Mode.AUTO and self.store.count() <= 1 and not force:
            self.statustext("PreArm: Mode requires mission")
            return mav.MAV_RESULT_FAILED
        self.armed = True
        self.landed = True
        self.auto_armed = False
        self.touchdown_at = None
        return mav.MAV_RESULT_ACCEPTED

    def set_mode(self, number: int) -> bool:
        """Change mode as ArduCopter would; False (and a STATUSTEXT) if it refuses."""
        try:
            mode = Mode(number)
        except ValueError:
            return False
        if mode not in self.modes:
            return False
        if mode == self.mode:
            return True  # as ArduCopter: the same mode again changes nothing (a GUIDED target is kept)
        if mode in NEEDS_POSITION and not self.has_position():
            self.statustext(f"Mode change to {mode.name} failed: requires position")
            return False
        # the position controller starts from where the vehicle is and how it moves
        self.sp = Setpoint(self.here(), complex(self.state.vel[0], self.state.vel[1]), self.airframe.a)
        self.flyer.clear()
        self.mode = mode
        self.modes[mode].enter(self, self.clock.now())
        return True

    def goto_item(self, seq: int) -> None:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT."""
        self.modes[Mode.AUTO].goto(seq)
        if self.mode == Mode.AUTO:
            self.flyer.clear()  # the new item's leg starts from the setpoint as it is

    def _guided_takeoff(self, alt_m: float) -> bool:
        if self.mode != Mode.GUIDED or not self.armed or alt_m <= 0 or not self.landed:
            return False  # as ArduCopter: GUIDED, armed, on the ground
        self.begin_takeoff()
        self.guided.hold(self.here(), alt_m, self.clock.now())
        return True

    def begin_takeoff(self) -> None:
        if self.landed and self.cfg.fail_takeoff:
            self.statustext("Potential Thrust Loss (3)", mav.MAV_SEVERITY_EMERGENCY)
        self.landed = False
        self.touchdown_at = None

    def _position_target(self, msg) -> None:
        if self.mode != Mode.GUIDED:
            return  # ArduCopter takes targets in GUIDED only
        target = parse_target(msg, self, self.clock.now())
        if target is not None:
            self.guided.target = target

    # --- mission speed ----------------------------------------------------------------------
    def speed_m_s(self) -> float:
        return self.mission_speed_m_s or self.params.si("WPNAV_SPEED")

    def set_mission_speed(self, speed_m_s: float | None) -> None:
        """DO_CHANGE_SPEED (None: back to WPNAV_SPEED); a leg in flight takes it at once."""
        self.mission_speed_m_s = speed_m_s
        if self.mode == Mode.AUTO:
            self.flyer.set_speed(self.speed_m_s() * self.cfg.speed_factor, self.params.si("WPNAV_JERK"),
                                 self.params.si("WPNAV_ACCEL"))

    def fly_to(self, dest: complex, speed_m_s: float) -> None:
        """An S-curve leg from the setpoint to dest (AUTO, RTL, LAND)."""
        self.flyer.fly_to(self.sp.p, dest, speed_m_s * self.cfg.speed_factor, self.params.si("WPNAV_JERK"),
                          self.params.si("WPNAV_ACCEL"), self.sp.v)

    def track_step(self, dt: float) -> None:
        """Move the setpoint along the S-curve legs for one physics step."""
        p = self.params
        self.flyer.step(dt, self.sp, self.here(), complex(self.state.vel[0], self.state.vel[1]),
                        p.si("PSC_POSXY_P"), p.si("WPNAV_ACCEL") / p.si("WPNAV_JERK"))

    # --- messages to the GCS --------------------------------------------------------------
    def send_message(self, msg_id: int) -> bool:
        builder = telemetry.BUILDERS.get(msg_id)
        if builder is None:
            return False
        msg = builder(self)
        if msg is not None:
            self.send(msg)
        return True

    def send_due_telemetry(self, real_s: float) -> None:
        for msg_id in self.streams.due(self.clock.now(), real_s):
            self.send_message(msg_id)

    # --- flying ---------------------------------------------------------------------------
    def step(self, dt: float, now_s: float | None = None) -> None:
        """Advance the vehicle by dt simulated seconds, to now_s (default: the clock's time)."""
        now = self.clock.now() if now_s is None else now_s
        self.battery.step(dt, self.armed)
        self._gcs_failsafe_check(now)
        self._battery_failsafe_check(now)
        self.fence.check()
        if self.armed and not self.landed:
            self.modes[self.mode].step(self, now, dt)
            self._fly(dt)
        elif self.armed and self.mode == Mode.AUTO and self.auto_armed:
            self.modes[Mode.AUTO].step(self, now, dt)  # a started mission lifts off by itself
            if not self.landed:
                self._fly(dt)
        elif not self.armed and not self.landed:
            self._fall(dt)  # disarmed in the air
        if self.landed:
            self.state.vel[:] = 0.0
            self.airframe.reset()
            self.sp.hold(self.here())
        if now - self.last_log_t >= 0.1 - 1e-9:
            self.last_log_t = now
            # latitude and longitude (None here) are converted exactly when the log is written
            self.log.append((round(now, 4), None, None, float(self.state.pos[2]), float(self.state.pos[0]),
                             float(self.state.pos[1]), self.mode.name, self.seq, self.armed))

    def _gcs_failsafe_check(self, now: float) -> None:
        """ArduCopter's ground-station-loss failsafe: armed and flying, FS_GCS_ENABLE set, a GCS
        heard once and silent for FS_GCS_TIMEOUT: 'GCS Failsafe' and RTL (1) or LAND (5; every
        other action is modelled as LAND). In GUIDED too (FS_OPTIONS 0)."""
        action = int(self.params["FS_GCS_ENABLE"])
        if (action == 0 or self.gcs_failsafe or self.gcs_heartbeat_s is None or not self.armed or self.landed
                or now - self.gcs_heartbeat_s <= self.params.si("FS_GCS_TIMEOUT")):
            return
        self.gcs_failsafe = True
        self.gcs_failsafe_at_s = now  # vehicle time, for tests and logs: when it fired
        self.statustext("GCS Failsafe", mav.MAV_SEVERITY_CRITICAL)
        self.set_mode(RTL if action == 1 else LAND)

    def _battery_failsafe_check(self, now: float) -> None:
        """ArduCopter's low-battery failsafe: the voltage below BATT_LOW_VOLT (not 0) for
        BATT_LOW_TIMER while armed and flying: 'Battery 1 is low' and BATT_FS_LOW_ACT (0 warn,
        1 LAND, 2 RTL; other actions modelled as LAND). Once: it stays set for the flight. SITL,
        GUIDED at 1 m/s, BATT_LOW_TIMER 2 s: the texts and the mode change 2.1-2.2 s after the drop;
        LAND stopped it in 1.5 s (0.75 m on), RTL in 2 s (1.05 m) and climbed to RTL_ALT."""
        low = self.params["BATT_LOW_VOLT"]
        if self.battery_failsafe or low <= 0 or not self.armed or self.landed:
            self._battery_low_since = None
            return
        if self.battery.voltage_mv / 1000.0 >= low:
            self._battery_low_since = None
            return
        if self._battery_low_since is None:
            self._battery_low_since = now
        if now - self._battery_low_since < self.params.si("BATT_LOW_TIMER"):
            return
        self.battery_failsafe = True
        # as SITL says it: "Battery 1 is low 10.50V used 74 mAh", "Battery Failsafe" (severity 4)
        self.statustext(f"Battery 1 is low {self.battery.voltage_mv / 1000.0:.2f}V used "
                        f"{self.battery.consumed_mah:.0f} mAh", mav.MAV_SEVERITY_WARNING)
        self.statustext("Battery Failsafe", mav.MAV_SEVERITY_WARNING)
        action = int(self.params["BATT_FS_LOW_ACT"])
        if action:
            self.set_mode(RTL if action == 2 else LAND)

    def _fall(self, dt: float) -> None:
        self.state.vel[0] = self.state.vel[1] = 0.0
        self.state.vel[2] -= 9.81 * dt
        self.state.pos[2] = max(0.0, self.state.pos[2] + self.state.vel[2] * dt)
        if self.state.pos[2] <= 0.0:
            self.landed = True

    def _fly(self, dt: float) -> None:
        p = self.params
        accel = self.cfg.model.frame_accel_max_m_s2
        af = self.airframe
        af.pos_p, af.vel_p, af.vel_i = p.si("PSC_POSXY_P"), p.si("PSC_VELXY_P"), p.si("PSC_VELXY_I")
        pos, vel = self.airframe.step(self.here(), complex(self.state.vel[0], self.state.vel[1]), self.sp, dt, accel)
        self.state.pos[0], self.state.pos[1] = pos.real, pos.imag
        self.state.vel[0], self.state.vel[1] = vel.real, vel.imag
        ceiling = FAIL_TAKEOFF_CEILING_M if self.cfg.fail_takeoff else math.inf
        self.state.step_vertical(self.alt_target_m, p.si("WPNAV_SPEED_UP"), self.descent_m_s or p.si("WPNAV_SPEED_DN"),
                                 self.cfg.model.vertical_accel_m_s2, dt, ceiling)
        self.descent_m_s = None

    def land_step(self, now_s: float, mission: bool) -> None:
        """Descend (LAND_SPEED below LAND_ALT_LOW), and disarm DISARM_DELAY_S after touchdown."""
        p = self.params
        self.alt_target_m = 0.0
        high = self.state.pos[2] > p.si("LAND_ALT_LOW")
        self.descent_m_s = p.si("WPNAV_SPEED_DN") if high else p.si("LAND_SPEED")
        if self.state.pos[2] > TOUCHDOWN_M:
            return
        if self.touchdown_at is None:
            self.touchdown_at = now_s
        elif now_s - self.touchdown_at >= DISARM_DELAY_S:
            self.armed = False
            self.landed = True
            self.touchdown_at = None
            if mission:
                self.modes[Mode.AUTO].goto(1)  # as ArduCopter: back to 1, mode stays AUTO, no ITEM_REACHED
