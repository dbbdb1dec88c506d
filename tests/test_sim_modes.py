"""BRAKE, LOITER, LAND and RTL as ArduCopter flies them (shared/ARDUCOPTER.md)."""
from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from .simtools import (
    MODE_NUMBERS,
    client,
    command,
    guided_takeoff,
    latlon_e7,
    read_log_rows,
    recv,
    set_mode,
    start_sim,
    wait_disarmed,
)

M = mav
VELOCITY_ONLY = 0xDC7  # position, acceleration and yaw ignored


def cruise_north(sim, clients, speed_m_s: float, seconds: float) -> None:
    """Stream a velocity target to every vehicle for ``seconds`` of vehicle time (10 Hz)."""
    t_end = sim.clock.now() + seconds
    while sim.clock.now() < t_end:
        for k, c in enumerate(clients):
            c.mav.set_position_target_local_ned_send(0, k + 1, 1, M.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0,
                                                     speed_m_s, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.1 / sim.clock.speedup)


def stop_after_switch(rows, mode_name):
    """(distance to the final rest, time until slower than 5 cm/s, largest sideways offset)."""
    k = next(i for i, r in enumerate(rows) if r["mode"] == mode_name)
    after = rows[k:]
    ts = np.array([r["t_s"] for r in after])
    ps = np.array([complex(r["x_m"], r["y_m"]) for r in after])
    speed = np.abs(np.diff(ps)) / np.diff(ts)
    slow = np.nonzero(speed < 0.05)[0][0]
    return (ps[-1].imag - ps[0].imag, ts[slow] - ts[0], np.abs(ps.real - ps[0].real).max(),
            speed[0], ps.imag.max() - ps[-1].imag)


@pytest.fixture(scope="module")
def stops(tmp_path_factory):
    """Two vehicles at 1.1 m/s north in GUIDED; one switched to BRAKE, the other to LOITER."""
    sim = start_sim(2, speedup=10.0, readiness_s=0.5, spacing_m=20.0)
    try:
        clients = [client(port, streams_hz=None) for port in sim.ports]
        for k, c in enumerate(clients):
            guided_takeoff(c, 3.0, sysid=k + 1)
        cruise_north(sim, clients, 1.1, 4.0)
        assert set_mode(clients[0], "BRAKE", 1) == M.MAV_RESULT_ACCEPTED
        assert set_mode(clients[1], "LOITER", 2) == M.MAV_RESULT_ACCEPTED
        time.sleep(8.0 / sim.clock.speedup)
        back = [set_mode(c, "GUIDED", k + 1) for k, c in enumerate(clients)]
        logs = sim.write_logs(tmp_path_factory.mktemp("stops"))
        return {"BRAKE": read_log_rows(logs[0]), "LOITER": read_log_rows(logs[1]), "back": back}
    finally:
        sim.stop()


def test_brake_stops_with_a_slow_decay(stops):
    dist, t_stop, side, v0, overshoot = stop_after_switch(stops["BRAKE"], "BRAKE")
    print(f"BRAKE from {v0:.2f} m/s: {dist:.2f} m in {t_stop:.1f} s, {side:.3f} m sideways")
    assert 1.05 <= v0 <= 1.15
    assert 1.5 <= dist <= 1.95  # ArduCopter: 1.72 m
    assert 4.0 <= t_stop <= 6.0  # ArduCopter: 5.2 s
    assert side < 0.02 and overshoot < 0.02


def test_loiter_stops_within_a_metre_and_holds(stops):
    dist, t_stop, side, v0, overshoot = stop_after_switch(stops["LOITER"], "LOITER")
    print(f"LOITER from {v0:.2f} m/s: {dist:.2f} m in {t_stop:.1f} s, {side:.3f} m sideways")
    assert 0.7 <= dist <= 0.95  # ArduCopter: within 0.95 m
    assert 1.8 <= t_stop <= 2.8  # ArduCopter: 2.3 s
    # ArduCopter: 0.02 m sideways; past the point of rest by a few centimetres, as its velocity
    # integrator (which held the drag in cruise) unwinds: SITL's GUIDED stops overshot by 0.08 m
    assert side < 0.02 and overshoot < 0.08
    held = [r for r in stops["LOITER"] if r["mode"] == "LOITER"][-20:]
    assert max(abs(r["y_m"] - held[-1]["y_m"]) for r in held) < 0.02  # still settling the overshoot


def test_switching_back_to_guided_is_accepted(stops):
    assert stops["back"] == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_ACCEPTED]


def test_set_mode_message_changes_the_mode_too():
    s = start_sim(1, readiness_s=0.2)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.05)
        c.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_NUMBERS["LOITER"])
        assert recv(c, "HEARTBEAT", cond=lambda m: m.custom_mode == MODE_NUMBERS["LOITER"]) is not None
        assert command(c, M.MAV_CMD_DO_SET_MODE, 1, 12345).result == M.MAV_RESULT_FAILED  # no such mode
    finally:
        s.stop()


def test_land_descends_in_place_at_land_speed_and_disarms_after_touchdown(tmp_path):
    s = start_sim(1, speedup=20.0, readiness_s=0.5)
    try:
        c = client(s.ports[0], streams_hz=None)
        guided_takeoff(c, 3.0)
        assert set_mode(c, "LAND") == M.MAV_RESULT_ACCEPTED
        assert wait_disarmed(c, 5.0)
        time.sleep(0.02)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()
    landing = [r for r in rows if r["mode"] == "LAND"]
    ts = np.array([r["t_s"] for r in landing])
    alt = np.array([r["alt_rel_m"] for r in landing])
    steady = (alt < 2.5) & (alt > 0.5)
    rate = -np.polyfit(ts[steady], alt[steady], 1)[0]
    assert 0.45 <= rate <= 0.55  # LAND_SPEED 50 cm/s
    touchdown = ts[np.nonzero(alt <= 0.02)[0][0]]
    disarmed = next(r["t_s"] for r in landing if not r["armed"])
    assert 1.9 <= disarmed - touchdown <= 2.3
    assert max(np.hypot(r["x_m"], r["y_m"]) for r in landing) < 0.05  # in place


@pytest.mark.slow
def test_rtl_climbs_to_rtl_alt_first_then_flies_home_and_lands(tmp_path):
    s = start_sim(1, speedup=20.0, readiness_s=0.5, params={"RTL_ALT": 600, "RTL_LOIT_TIME": 1000})
    try:
        c = client(s.ports[0], streams_hz=None)
        guided_takeoff(c, 3.0)
        lat, lon = latlon_e7(6.0, 4.0)
        for _ in range(3):  # fly out: a position target stays put, once is enough (three for safety)
            c.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0x9F8, lat, lon,
                                                      3.0, 0, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(12.0 / s.clock.speedup)
        assert set_mode(c, "RTL") == M.MAV_RESULT_ACCEPTED
        assert wait_disarmed(c, 10.0)
        time.sleep(0.02)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()
    rtl = [r for r in rows if r["mode"] == "RTL"]
    start = complex(rtl[0]["x_m"], rtl[0]["y_m"])
    assert abs(start - (6 + 4j)) < 0.2
    top = next(i for i, r in enumerate(rtl) if r["alt_rel_m"] >= 5.9)
    assert all(abs(complex(r["x_m"], r["y_m"]) - start) < 0.1 for r in rtl[:top])  # climbed in place
    assert max(r["alt_rel_m"] for r in rtl) <= 6.1
    landed = [r for r in rtl if r["alt_rel_m"] < 0.05]
    assert landed and abs(complex(landed[0]["x_m"], landed[0]["y_m"])) < 0.3  # at home
    assert not rtl[-1]["armed"]


def test_the_ground_station_loss_failsafe_lands_a_vehicle_whose_gcs_falls_silent():
    """FS_GCS_ENABLE 5 (Land), FS_GCS_TIMEOUT 2 s on vehicle 1, FS_GCS_ENABLE 0 (ArduCopter's
    default) on vehicle 2; both in GUIDED at 3 m, the GCS heard once and then silent: vehicle 1
    says 'GCS Failsafe' and lands after 2 s, vehicle 2 hovers on. A heartbeat clears the failsafe."""
    sim = start_sim(2, speedup=10.0, readiness_s=0.5, spacing_m=20.0)
    try:
        clients = [client(port, streams_hz=None) for port in sim.ports]
        for k, c in enumerate(clients):
            guided_takeoff(c, 3.0, sysid=k + 1)
        c1 = clients[0]
        for name, value in (("FS_GCS_ENABLE", 5), ("FS_GCS_TIMEOUT", 2)):
            c1.mav.param_set_send(1, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32)
        for c in clients:
            c.mav.heartbeat_send(6, 8, 0, 0, 0)
        last = sim.clock.now()
        deadline = time.monotonic() + 5.0
        while sim.vehicle(1).mode.name != "LAND" and time.monotonic() < deadline:
            time.sleep(0.01)
        v1 = sim.vehicle(1)
        assert v1.mode.name == "LAND"
        # judged on the vehicle's own clock (a loaded machine delays this test's thread, not the rule):
        # it fired FS_GCS_TIMEOUT after the last heartbeat it heard, which was the one sent above
        assert v1.gcs_heartbeat_s >= last - 0.5
        assert 2.0 < v1.gcs_failsafe_at_s - v1.gcs_heartbeat_s <= 2.2
        assert "GCS Failsafe" in " ".join(recv_texts(c1))
        assert sim.vehicle(2).mode.name == "GUIDED" and sim.vehicle(2).armed
        c1.mav.heartbeat_send(6, 8, 0, 0, 0)
        time.sleep(0.5 / sim.clock.speedup)
        assert not sim.vehicle(1).gcs_failsafe and sim.vehicle(1).mode.name == "LAND"  # the mode stays
        assert wait_disarmed(c1, timeout=20.0)
    finally:
        sim.stop()


def recv_texts(c, timeout_s: float = 1.0) -> list[str]:
    """The STATUSTEXTs queued on a connection."""
    out = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = c.recv_match(type="STATUSTEXT", blocking=True, timeout=0.1)
        if msg is not None:
            out.append(msg.text)
    return out
