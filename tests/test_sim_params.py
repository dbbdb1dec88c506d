"""Parameters with ArduCopter's names, units and defaults; a set value changes the behaviour."""
from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from .simtools import (
    client,
    guided_takeoff,
    latlon_e7,
    read_log_rows,
    recv,
    start_mission,
    start_sim,
    upload_with_retries,
    wait_disarmed,
)

M = mav
DEFAULTS = {"WPNAV_RADIUS": 200.0, "WPNAV_SPEED": 1000.0, "WPNAV_ACCEL": 250.0, "WPNAV_JERK": 1.0,
            "PSC_JERK_XY": 5.0, "GUID_TIMEOUT": 3.0, "LOIT_BRK_ACCEL": 250.0, "RTL_ALT": 1500.0,
            "LAND_SPEED": 50.0, "MAV_SYSID": 1.0}


def name_of(m) -> str:
    return m.param_id if isinstance(m.param_id, str) else m.param_id.decode()


def read_param(c, name: str, timeout=2.0):
    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    m = recv(c, "PARAM_VALUE", timeout, cond=lambda m: name_of(m) == name)
    return None if m is None else m.param_value


def set_param(c, name: str, value: float, timeout=2.0):
    c.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    m = recv(c, "PARAM_VALUE", timeout, cond=lambda m: name_of(m) == name)
    return None if m is None else m.param_value


@pytest.fixture
def sim():
    s = start_sim(1, readiness_s=0.5)
    yield s
    s.stop()


def test_the_list_has_arducopters_names_defaults_and_units(sim):
    c = client(sim.ports[0], streams_hz=None)
    c.mav.param_request_list_send(1, 1)
    got = {}
    while True:
        m = recv(c, "PARAM_VALUE", 0.3)
        if m is None:
            break
        got[name_of(m)] = (m.param_value, m.param_index, m.param_count)
    assert {k: v[0] for k, v in got.items() if k in DEFAULTS} == DEFAULTS  # cm, cm/s, cm/s/s, m/s/s/s, s
    count = next(iter(got.values()))[2]
    assert count == len(got) and sorted(v[1] for v in got.values()) == list(range(count))


def test_read_by_name_and_by_index_and_set(sim):
    c = client(sim.ports[0], streams_hz=None)
    assert read_param(c, "WPNAV_RADIUS") == 200.0
    c.mav.param_request_read_send(1, 1, b"", 0)
    assert recv(c, "PARAM_VALUE").param_index == 0
    assert set_param(c, "WPNAV_RADIUS", 10.0) == 10.0
    assert read_param(c, "WPNAV_RADIUS") == 10.0
    assert set_param(c, "NO_SUCH_PARAM", 1.0, timeout=0.3) is None  # unknown: no answer
    sim.reboot(1)  # ArduCopter saves a set parameter
    time.sleep(0.05)
    assert read_param(c, "WPNAV_RADIUS") == 10.0


def test_guid_timeout_sets_how_long_a_lost_stream_is_flown_on(tmp_path):
    s = start_sim(1, speedup=10.0, readiness_s=0.5)
    try:
        c = client(s.ports[0], streams_hz=None)
        assert set_param(c, "GUID_TIMEOUT", 1.0) == 1.0
        guided_takeoff(c, 3.0)
        for _ in range(30):  # 3 s north at 1 m/s (velocity targets), then silence
            c.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0xDC7, 0, 0, 0, 1.0, 0, 0,
                                                     0, 0, 0, 0, 0)
            t_last = s.clock.now()
            time.sleep(0.1 / s.clock.speedup)
        time.sleep(5.0 / s.clock.speedup)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()
    at_last = min(rows, key=lambda r: abs(r["t_s"] - t_last))["y_m"]
    # 1 s on at 1 m/s, then a stop of about 0.5 m (ArduCopter), here up to 0.3 m longer: the
    # vehicle first closes the 0.1 m it ran behind, and its velocity integrator carries it on
    # (3 s on, the GUID_TIMEOUT default, would be 3.5-4 m)
    assert 1.1 <= rows[-1]["y_m"] - at_last <= 1.95


def test_wpnav_speed_is_the_cruise_speed_of_a_mission_without_change_speed(tmp_path):
    s = start_sim(1, speedup=20.0, readiness_s=0.5)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.05)
        assert set_param(c, "WPNAV_SPEED", 200.0) == 200.0  # cm/s
        items = [(0, 16, 0, 0, 0, 0, *latlon_e7(0, 0), 488.0), (3, 22, 0, 0, 0, 0, *latlon_e7(0, 0), 3.0),
                 (3, 16, 0, 0, 0, 0, *latlon_e7(20, 0), 3.0), (3, 21, 0, 0, 0, 0, *latlon_e7(20, 0), 0.0)]
        assert upload_with_retries(c, items) == M.MAV_MISSION_ACCEPTED
        start_mission(c)
        assert wait_disarmed(c, 10.0)
        time.sleep(0.02)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()
    ts = np.array([r["t_s"] for r in rows])
    xs = np.array([r["x_m"] for r in rows])
    assert 1.95 <= (np.diff(xs) / np.diff(ts)).max() <= 2.05
