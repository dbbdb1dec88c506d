"""The messages a vehicle reports, built from its state (what ArduCopter puts in each field).

Each builder takes the vehicle and returns a message, or None when ArduCopter would not send
it now (no LOCAL_POSITION_NED or HOME_POSITION before the EKF has an origin; no
POSITION_TARGET_GLOBAL_INT outside GUIDED). Positions are the vehicle's *estimate*: the true
position plus the configured GPS noise, and zero before it has a position at all.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from .sensors import EKF_GOOD, EKF_NO_GPS

M = mav
INT16_MAX = 32767
#: SYS_STATUS sensor bits: gyro, accel, mag, baro, GPS, motor outputs, battery, AHRS
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
            | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_AHRS)


def heartbeat(v):
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
    if v.mode in (v.Mode.AUTO, v.Mode.GUIDED, v.Mode.LOITER, v.Mode.RTL, v.Mode.LAND, v.Mode.BRAKE):
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    status = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
    return v.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(v.mode), status)


def sys_status(v):
    healthy = _SENSORS if v.has_position() else _SENSORS & ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS)
    b = v.battery
    return v.mav.sys_status_encode(_SENSORS, _SENSORS, healthy, 150 if v.armed else 80, b.voltage_mv,
                                   int(round(b.current_a * 100)), int(round(b.remaining_pct)), 0, 0, 0, 0, 0, 0)


def battery_status(v):
    b = v.battery
    cells = [int(round(b.cell_v * 1000))] * b.cells + [65535] * (10 - b.cells)
    return v.mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
                                       int(round(b.current_a * 100)), int(b.consumed_mah), -1,
                                       int(round(b.remaining_pct)))


def gps_raw_int(v):
    fix = v.gps_fix_type()
    if fix >= M.GPS_FIX_TYPE_2D_FIX:
        lat, lon = v.reported_latlon()
        return v.mav.gps_raw_int_encode(v.time_usec(), fix, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                        int(v.alt_amsl_m() * 1000), 121, 200, int(v.ground_speed_m_s() * 100),
                                        int(v.course_deg() * 100), 10)
    return v.mav.gps_raw_int_encode(v.time_usec(), fix, 0, 0, 0, 9999, 9999, 0, 0, 3)


def ekf_status_report(v):
    flags = EKF_GOOD if v.has_position() else EKF_NO_GPS
    variance = 0.02 if v.has_position() else 1.0
    return v.mav.ekf_status_report_encode(flags, variance, variance, variance, 0.01, 0.0)


def global_position_int(v):
    if not v.has_position():
        # ArduPilot sends the last location it had: none yet
        return v.mav.global_position_int_encode(v.time_boot_ms(), 0, 0, 0, 0, 0, 0, 0, 65535)
    lat, lon = v.reported_latlon()
    vel = v.state.vel
    return v.mav.global_position_int_encode(v.time_boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)),
                                            int(round(v.alt_amsl_m() * 1000)), int(round(v.state.pos[2] * 1000)),
                                            int(round(vel[1] * 100)), int(round(vel[0] * 100)),
                                            int(round(-vel[2] * 100)), int(v.course_deg() * 100) % 36000)


def local_position_ned(v):
    if not v.has_position():
        return None
    e, n = v.reported_en()
    p, vel = v.state.pos, v.state.vel
    return v.mav.local_position_ned_encode(v.time_boot_ms(), n, e, -p[2], vel[1], vel[0], -vel[2])


def attitude(v):
    # level enough for a GCS display; yaw along the track
    return v.mav.attitude_encode(v.time_boot_ms(), 0.0, 0.0, math.radians(v.course_deg()), 0.0, 0.0, 0.0)


def vfr_hud(v):
    gs = v.ground_speed_m_s()
    return v.mav.vfr_hud_encode(gs, gs, int(v.course_deg()) % 360, 50 if v.armed else 0, v.alt_amsl_m(),
                                v.state.vel[2])


def mission_current(v):
    total = v.store.count()
    return v.mav.mission_current_encode(v.seq if total > 1 else 0, max(0, total - 1))


def system_time(v):
    return v.mav.system_time_encode(int(v.clock.utc() * 1e6), v.time_boot_ms())


def home_position(v):
    if not v.has_position():
        return None
    lat, lon = v.home_e7
    return v.mav.home_position_encode(lat, lon, int(v.cfg.alt_amsl_m * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)


def position_target_global_int(v):
    t = v.guided.target if v.mode == v.Mode.GUIDED else None
    if t is None:
        return None
    lat, lon = v.latlon_of(t.p)
    return v.mav.position_target_global_int_encode(
        v.time_boot_ms(), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, t.type_mask, int(round(lat * 1e7)),
        int(round(lon * 1e7)), t.alt_m, t.v.imag, t.v.real, 0.0, t.a.imag, t.a.real, 0.0, 0.0, 0.0)


def position_target_local_ned(v):
    t = v.guided.target if v.mode == v.Mode.GUIDED else None
    if t is None:
        return None
    return v.mav.position_target_local_ned_encode(v.time_boot_ms(), M.MAV_FRAME_LOCAL_NED, t.type_mask, t.p.imag,
                                                  t.p.real, -t.alt_m, t.v.imag, t.v.real, 0.0, t.a.imag, t.a.real,
                                                  0.0, 0.0, 0.0)


def extended_sys_state(v):
    if not v.armed or v.landed:
        landed = M.MAV_LANDED_STATE_ON_GROUND
    elif v.state.vel[2] > 0.2:
        landed = M.MAV_LANDED_STATE_TAKEOFF
    elif v.mode == v.Mode.LAND or v.state.vel[2] < -0.2 and v.mode == v.Mode.RTL:
        landed = M.MAV_LANDED_STATE_LANDING
    else:
        landed = M.MAV_LANDED_STATE_IN_AIR
    return v.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)


def autopilot_version(v):
    caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
    return v.mav.autopilot_version_encode(caps, (4 << 24) | (7 << 16), 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0,
                                          0, v.cfg.sysid)


BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status_report,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
