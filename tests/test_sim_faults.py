"""Vehicles that are not quite healthy: noisy GPS, slow flight, a failed takeoff."""
from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from .simtools import (
    client,
    command,
    enter_mode,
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


def positions(c, n: int) -> np.ndarray:
    """n reported positions (GLOBAL_POSITION_INT), metres east + 1j north of HOME."""
    ref = np.array(latlon_e7(0, 0), dtype=float)
    per_e7 = np.array(latlon_e7(1, 1), dtype=float) - ref  # 1e-7 degrees per metre, north and east
    out = []
    while len(out) < n:
        m = recv(c, "GLOBAL_POSITION_INT")
        out.append(complex((m.lon - ref[1]) / per_e7[1], (m.lat - ref[0]) / per_e7[0]))
    return np.array(out)


def noisy_positions(seed: int, n: int, tmp_path=None):
    s = start_sim(1, readiness_s=0.2, gps_noise_m=0.5, seed=seed)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.05)
        command(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50_000)
        ps = positions(c, n)
        rows = read_log_rows(s.write_logs(tmp_path)[0]) if tmp_path else None
        return ps, rows
    finally:
        s.stop()


@pytest.mark.slow
def test_gps_noise_is_on_the_reported_position_only_and_seeded(tmp_path):
    ps, rows = noisy_positions(7, 100, tmp_path)
    assert 0.38 <= np.std(ps.real) <= 0.62 and 0.38 <= np.std(ps.imag) <= 0.62
    assert abs(np.mean(ps)) < 0.2
    assert all(r["x_m"] == 0.0 and r["y_m"] == 0.0 for r in rows)  # the log has the true position
    again, _ = noisy_positions(7, 20)
    other, _ = noisy_positions(8, 20)
    assert np.allclose(again, ps[:20], atol=0.02)  # same seed, same noise (to the 1e-7 degree)
    assert not np.allclose(other, ps[:20], atol=0.02)


@pytest.mark.slow
def test_a_slow_vehicle_flies_a_mission_at_a_fraction_of_its_speed(tmp_path):
    s = start_sim(1, speedup=20.0, readiness_s=0.5, speed_factor=0.5)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.05)
        items = [(0, 16, 0, 0, 0, 0, *latlon_e7(0, 0), 488.0), (3, 22, 0, 0, 0, 0, *latlon_e7(0, 0), 3.0),
                 (2, 178, 1, 2.0, -1, 0, 0, 0, 0.0), (3, 16, 0, 0, 0, 0, *latlon_e7(15, 0), 3.0),
                 (3, 21, 0, 0, 0, 0, *latlon_e7(15, 0), 0.0)]
        assert upload_with_retries(c, items) == M.MAV_MISSION_ACCEPTED
        start_mission(c)
        assert wait_disarmed(c, 15.0)
        time.sleep(0.02)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()
    ts, xs = np.array([r["t_s"] for r in rows]), np.array([r["x_m"] for r in rows])
    assert 0.95 <= (np.diff(xs) / np.diff(ts)).max() <= 1.02  # half the 2 m/s of the mission
    assert abs(xs[-1] - 15.0) < 0.1  # and it still gets there


def test_a_slow_vehicle_in_guided_lags_a_moving_target_and_still_reaches_a_stopped_one(tmp_path):
    s = start_sim(1, speedup=20.0, readiness_s=0.5, speed_factor=0.6)
    try:
        c = client(s.ports[0], streams_hz=None)
        guided_takeoff(c, 3.0)
        t0 = s.clock.now()
        while (tau := s.clock.now() - t0) < 18.0:  # 6 m north at 1 m/s, then hold there
            north, vn = (tau, 1.0) if tau < 6.0 else (6.0, 0.0)
            lat, lon = latlon_e7(0.0, north)
            c.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0x9C0, lat, lon,
                                                      3.0, vn, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.1 / s.clock.speedup)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()
    rows = [r for r in rows if r["t_s"] >= t0]
    ts, ys = np.array([r["t_s"] for r in rows]), np.array([r["y_m"] for r in rows])
    v = np.diff(ys) / np.diff(ts)
    assert 0.55 <= v.max() <= 0.62  # capped at 0.6 x 1 m/s
    at_6s = ys[np.searchsorted(ts, t0 + 6.0)]
    assert at_6s < 4.0  # well behind the target
    assert abs(ys[-1] - 6.0) < 0.05  # the floor (0.6 x 0.5 m/s) still brings it to the stopped target


def test_a_failed_takeoff_is_accepted_but_never_climbs_above_30_cm():
    s = start_sim(1, speedup=20.0, readiness_s=0.5, fail_takeoff=True)
    try:
        c = client(s.ports[0], streams_hz=None)
        enter_mode(c, "GUIDED")
        assert command(c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        c.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0)
        ack_or_text = [recv(c, ["COMMAND_ACK", "STATUSTEXT"]), recv(c, ["COMMAND_ACK", "STATUSTEXT"])]
        kinds = {m.get_type(): m for m in ack_or_text if m is not None}
        assert kinds["COMMAND_ACK"].result == M.MAV_RESULT_ACCEPTED
        assert "thrust" in kinds["STATUSTEXT"].text.lower()
        time.sleep(0.5)  # 10 s of vehicle time
        assert 0.2 <= s.vehicle(1).state.pos[2] <= 0.3
    finally:
        s.stop()


# --- the link faults and reboots of python -m sim ------------------------------------------
def sim_args(*argv):
    from sim.__main__ import _parser

    return _parser().parse_args(["--vehicles", "2", *argv])


def test_the_cli_fault_options_reach_each_link():
    from sim.__main__ import build, events, link_faults
    from sim.clock import SimClock

    args = sim_args("--loss", "0.1", "--duplicate", "0.2", "--reorder", "0.3", "--latency", "0.05",
                    "--outage", "2=10,5", "--reboot", "1=30", "--reboot", "40", "--speedup", "10")
    configs, _ = build(args)
    ev = events(args, configs)
    assert ev.reboots == {1: [30.0, 40.0], 2: [40.0]} and ev.outages == {2: [(10.0, 5.0)]}
    clock = SimClock(10.0)
    faults = link_faults(args, configs, ev, clock)
    t0 = time.monotonic() - clock.now() / 10.0
    for sysid in (1, 2):
        f = faults[sysid]
        assert (f.loss, f.duplicate, f.reorder, f.latency_s) == (0.1, 0.2, 0.3, 0.05)
    assert faults[1].outage is None
    start, end = faults[2].outage  # vehicle seconds 10-15 at 10x: real seconds 1-1.5 after the start
    assert start - t0 == pytest.approx(1.0, abs=0.01) and end - start == pytest.approx(0.5, abs=1e-6)
    assert link_faults(sim_args(), configs, events(sim_args(), configs), clock) is None  # a clean link


@pytest.mark.parametrize("fault,sends,expect", [
    ("duplicate", [b"a"], [b"a", b"a"]),
    ("reorder", [b"a", b"b"], [b"b", b"a"]),
    ("latency", [b"a"], [b"a"]),
    ("outage", [b"a"], []),
])
def test_each_fault_happens_on_the_wire(fault, sends, expect):
    """What the vehicle sends, as the GCS's socket receives it, with one fault at certainty."""
    import socket

    from sim.link import Faults, UdpLink

    now = time.monotonic()
    faults = {"duplicate": Faults(duplicate=1.0), "reorder": Faults(reorder=1.0),
              "latency": Faults(latency_s=0.2), "outage": Faults(outage=(now, now + 60.0))}[fault]
    link = UdpLink(0, faults)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    try:
        link.peer = gcs.getsockname()
        for data in sends:
            link.send(data)
        link.flush()
        got = []

        def receive(seconds):
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                link.flush()
                try:
                    got.append(gcs.recv(100))
                except socket.timeout:
                    pass

        if fault == "latency":
            receive(0.1)
            assert got == []  # not yet
        receive(0.3)
        assert got == expect
    finally:
        gcs.close()
        link.close()


def test_a_scheduled_reboot_happens_on_the_vehicle_clock():
    from sim.clock import SimClock
    from sim.server import SimServer
    from sim.vehicle import VehicleConfig

    from .simtools import HOME

    clock = SimClock(stepped=True)
    server = SimServer([VehicleConfig(1, 0, *HOME), VehicleConfig(2, 0, *HOME)], clock)
    try:
        server.reboot_at(2, 5.0)
        clock.advance(4.9)
        server.poll()
        assert [v.boot_time for v in server.vehicles] == [0.0, 0.0]
        clock.advance(0.2)
        server.poll()
        assert server.vehicle(1).boot_time == 0.0 and server.vehicle(2).boot_time == pytest.approx(5.1)
    finally:
        server.stop()


@pytest.mark.parametrize("argv,what", [
    (["--outage", "nobody=1,2"], "--outage 'nobody=1,2': no vehicle 'nobody'"),
    (["--outage", "5"], "--outage '5': must be [WHO=]START,DURATION"),
    (["--outage", "1=5,0"], "must be a number of seconds > 0"),
    (["--outage", "1=1,2", "--outage", "1=5,1"], "one outage per vehicle"),
    (["--reboot", "2=-1"], "--reboot '2=-1': '-1' must be a number of seconds >= 0"),
    (["--duplicate", "2"], "--duplicate and --reorder must be in [0, 1]"),
    (["--latency", "-1"], "--latency in [0, 60]"),
])
def test_a_bad_fault_option_is_one_line_naming_it(argv, what, capsys):
    from sim.__main__ import main

    assert main(["--vehicles", "2", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and what in err, err


def test_a_second_simulator_cannot_take_a_port_in_use():
    """Two simulators on one UDP port would share its datagrams (a vehicle of one answering the
    GCS of the other): the second one's bind fails, naming the vehicle."""
    from sim.link import UdpLink
    from sim.server import SimServer
    from sim.vehicle import VehicleConfig

    first = UdpLink(0)
    try:
        with pytest.raises(OSError, match=rf"vehicle 3: cannot bind UDP 127.0.0.1:{first.port}"):
            SimServer([VehicleConfig(sysid=3, port=first.port, lat_deg=47.4, lon_deg=8.5)])
    finally:
        first.close()
