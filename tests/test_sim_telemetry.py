"""Telemetry as ArduCopter sends it: nothing but HEARTBEAT until asked; then what was asked."""
from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from .simtools import (
    client,
    command,
    drain,
    fresh,
    guided_takeoff,
    latlon_e7,
    recv,
    request_streams,
    set_mode,
    start_sim,
)

M = mav
# HEARTBEAT always; TIMESYNC and PARAM_VALUE are what ArduCopter also sends unasked
UNASKED_OK = {"HEARTBEAT", "TIMESYNC", "PARAM_VALUE", "STATUSTEXT"}


def kinds_for(c, seconds: float) -> dict[str, int]:
    """How many messages of each kind arrive in the next ``seconds`` of real time."""
    drain(c)
    seen: dict[str, int] = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = c.recv_match(blocking=True, timeout=0.05)
        if m is not None:
            seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    return seen


@pytest.fixture
def sim():
    s = start_sim(1, speedup=10.0, readiness_s=0.5)
    yield s
    s.stop()


def test_nothing_but_heartbeat_until_the_gcs_asks(sim):
    c = client(sim.ports[0], streams_hz=None)
    seen = kinds_for(c, 0.6)  # 6 s of vehicle time
    assert set(seen) <= UNASKED_OK and seen["HEARTBEAT"] >= 4, seen


@pytest.mark.slow
def test_set_message_interval_streams_that_message_at_that_rate_until_minus_one():
    s = start_sim(1, speedup=3.0, readiness_s=0.2)  # slow enough not to meet the 20 ms real-time floor
    try:
        c = client(s.ports[0], streams_hz=None)
        ack = command(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        seen = kinds_for(c, 0.6)  # 1.8 s of vehicle time at 10 Hz
        assert 14 <= seen.get("GLOBAL_POSITION_INT", 0) <= 22, seen
        assert set(seen) <= UNASKED_OK | {"GLOBAL_POSITION_INT"}, seen
        assert command(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0).result == 0
        seen = kinds_for(c, 0.6)  # the default rate: 5 Hz
        assert 6 <= seen.get("GLOBAL_POSITION_INT", 0) <= 12, seen
        assert command(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1).result == 0
        time.sleep(0.05)
        assert "GLOBAL_POSITION_INT" not in kinds_for(c, 0.3)
        c.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                0, 0, 0, 0, 0, 0)
        assert recv(c, "MESSAGE_INTERVAL").interval_us == -1
    finally:
        s.stop()


def test_an_unknown_message_cannot_be_given_an_interval(sim):
    c = client(sim.ports[0], streams_hz=None)
    assert command(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000).result == M.MAV_RESULT_FAILED


@pytest.mark.parametrize("stream,kinds", [
    (M.MAV_DATA_STREAM_POSITION, {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"}),
    (M.MAV_DATA_STREAM_EXTENDED_STATUS, {"SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT"}),
    (M.MAV_DATA_STREAM_EXTRA2, {"VFR_HUD"}),
    (M.MAV_DATA_STREAM_EXTRA3, {"SYSTEM_TIME", "EKF_STATUS_REPORT", "BATTERY_STATUS"}),
])
def test_request_data_stream_sends_arducopters_groups(sim, stream, kinds):
    c = client(sim.ports[0], streams_hz=None)
    time.sleep(0.1)  # ready: LOCAL_POSITION_NED needs the EKF origin
    request_streams(c, 4, stream)
    seen = set(kinds_for(c, 0.5))
    assert seen - UNASKED_OK == kinds
    c.mav.request_data_stream_send(0, 0, stream, 4, 0)  # start_stop = 0
    time.sleep(0.05)
    assert set(kinds_for(c, 0.3)) <= UNASKED_OK


def test_all_streams_and_request_message(sim):
    c = client(sim.ports[0], streams_hz=None)
    time.sleep(0.1)
    request_streams(c, 4)
    seen = set(kinds_for(c, 0.5))
    assert {"GLOBAL_POSITION_INT", "SYS_STATUS", "GPS_RAW_INT", "VFR_HUD", "SYSTEM_TIME", "EKF_STATUS_REPORT",
            "BATTERY_STATUS", "MISSION_CURRENT", "ATTITUDE"} <= seen
    assert command(c, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    home = recv(c, "HOME_POSITION")
    assert (home.latitude, home.longitude) == latlon_e7(0, 0)


def test_a_reboot_forgets_the_stream_rates(sim):
    c = client(sim.ports[0])
    assert "SYS_STATUS" in kinds_for(c, 0.3)
    sim.reboot(1)
    assert set(kinds_for(c, 0.4)) <= UNASKED_OK


def test_stream_unasked_restores_the_default_streams():
    s = start_sim(1, stream_unasked=True)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.1)
        assert {"GLOBAL_POSITION_INT", "SYS_STATUS", "SYSTEM_TIME", "MISSION_CURRENT"} <= set(kinds_for(c, 0.3))
    finally:
        s.stop()


def test_no_position_before_ready_then_gps_fix_ekf_and_home():
    s = start_sim(1, speedup=10.0, readiness_s=10.0)
    try:
        c = client(s.ports[0], streams_hz=10)
        gps, ekf, pos = recv(c, "GPS_RAW_INT"), recv(c, "EKF_STATUS_REPORT"), recv(c, "GLOBAL_POSITION_INT")
        assert s.clock.now() < 9.0, "the test was too slow to see the vehicle before it was ready"
        assert gps.fix_type == M.GPS_FIX_TYPE_NO_FIX
        assert ekf.flags == M.EKF_ATTITUDE
        assert (pos.lat, pos.lon) == (0, 0)  # no position estimate yet
        c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        assert recv(c, "HOME_POSITION", 0.3) is None  # no home yet
        gps = recv(c, "GPS_RAW_INT", 3.0, cond=lambda m: m.fix_type == M.GPS_FIX_TYPE_3D_FIX)
        assert gps is not None and gps.satellites_visible >= 6
        ekf = recv(c, "EKF_STATUS_REPORT")
        good = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_HORIZ_REL
                | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
        assert ekf.flags == good
        pos = recv(c, "GLOBAL_POSITION_INT")
        assert (pos.lat, pos.lon) == latlon_e7(0, 0)
    finally:
        s.stop()


@pytest.mark.parametrize("option", [{"gps_fix": 1}, {"ekf_healthy": False}])
def test_without_gps_or_a_healthy_ekf_the_vehicle_never_gets_a_position(option):
    s = start_sim(1, readiness_s=0.2, **option)
    try:
        c = client(s.ports[0], streams_hz=10)
        time.sleep(0.1)
        assert recv(c, "EKF_STATUS_REPORT").flags == M.EKF_ATTITUDE
        assert recv(c, "GPS_RAW_INT").fix_type == option.get("gps_fix", M.GPS_FIX_TYPE_3D_FIX)
        assert command(c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_FAILED
        assert command(c, M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_FAILED  # GUIDED needs a position
    finally:
        s.stop()


def test_the_battery_drains_slowly_while_armed():
    s = start_sim(1, speedup=40.0, readiness_s=0.5, battery_pct=80.0)
    try:
        c = client(s.ports[0], streams_hz=2)
        first = recv(c, "SYS_STATUS")
        assert first.battery_remaining == 80 and 15000 < first.voltage_battery < 16800  # 4S
        guided_takeoff(c, 2.0)
        t0 = s.clock.now()
        time.sleep(1.0)  # about 40 s of vehicle time
        status = fresh(c, "SYS_STATUS")
        battery = recv(c, "BATTERY_STATUS")
        drained = 80 - status.battery_remaining
        assert 1 <= drained <= 6, (drained, s.clock.now() - t0)  # about 5 % a minute in a hover
        assert status.voltage_battery < first.voltage_battery
        assert battery.battery_remaining == status.battery_remaining and battery.current_consumed > 0
    finally:
        s.stop()


def test_a_guided_target_gets_no_ack_and_is_echoed(sim):
    c = client(sim.ports[0])
    guided_takeoff(c, 3.0)
    lat, lon = latlon_e7(2.0, 1.0)
    c.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0x9F8, lat, lon, 4.0,
                                              0, 0, 0, 0, 0, 0, 0, 0)
    echo = recv(c, ["POSITION_TARGET_GLOBAL_INT", "COMMAND_ACK"], cond=lambda m: m.get_type() == "COMMAND_ACK"
                or (m.lat_int, m.lon_int) == (lat, lon))
    assert echo.get_type() == "POSITION_TARGET_GLOBAL_INT"
    assert echo.type_mask == 0x9F8 and abs(echo.alt - 4.0) < 1e-6
    assert set_mode(c, "GUIDED") == M.MAV_RESULT_ACCEPTED  # the same mode again: the target is kept
    assert (fresh(c, "POSITION_TARGET_GLOBAL_INT").lat_int, recv(c, "POSITION_TARGET_GLOBAL_INT").lon_int) == (lat, lon)


def test_timesync_is_answered(sim):
    c = client(sim.ports[0], streams_hz=None)
    c.mav.timesync_send(0, 123456789)
    reply = recv(c, "TIMESYNC", cond=lambda m: m.ts1 == 123456789)
    assert reply is not None and reply.tc1 > 0
