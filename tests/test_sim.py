"""The simulator as a vehicle: driven by pymavlink over real sockets, and by MAVSDK."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.flightlog import read_log
from sim.link import Faults

from .simtools import HOME as HOME_
from .simtools import (
    MODE_NUMBERS,
    client,
    download_with_retries,
    drain,
    fresh,
    latlon_e7,
    recv,
    start_sim,
    upload_with_retries,
)

C = mav


def mission_items():
    """home, takeoff 3 m, speed 2 m/s, waypoint 10 m east, waypoint with 1.5 s hold, land."""
    return [(C.MAV_FRAME_GLOBAL, 16, 0, 0, *latlon_e7(0, 0), 488.0),
            (3, 22, 0, 0, *latlon_e7(0, 0), 3.0),
            (2, 178, 1, 2.0, 0, 0, 0.0),
            (3, 16, 0, 0.5, *latlon_e7(10, 0), 3.0),
            (3, 16, 1.5, 0, *latlon_e7(10, 10), 3.0),
            (3, 21, 0, 0, *latlon_e7(10, 10), 0.0)]


def upload_raw(c, items, sysid=1, answer=True):
    c.mav.mission_count_send(sysid, 1, len(items), 0)
    requests = []
    while True:
        m = recv(c, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 3.0)
        if m is None or m.get_type() == "MISSION_ACK":
            return m, requests
        requests.append(m.get_type())
        if not answer:
            return None, requests
        fr, cmd, p1, p2, x, y, z = items[m.seq]
        c.mav.mission_item_int_send(sysid, 1, m.seq, fr, cmd, 0, 1, p1, p2, 0, 0, x, y, z, 0)


def download_raw(c, sysid=1):
    c.mav.mission_request_list_send(sysid, 1, 0)
    cnt = recv(c, "MISSION_COUNT")
    out = []
    for seq in range(cnt.count):
        c.mav.mission_request_int_send(sysid, 1, seq, 0)
        out.append(recv(c, "MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
    c.mav.mission_ack_send(sysid, 1, 0, 0)
    return out


@pytest.fixture
def sim():
    s = start_sim(1)
    time.sleep(0.1)
    yield s
    s.stop()


def test_heartbeat_and_streams_look_like_arducopter(sim):
    c = client(sim.ports[0])
    hb = recv(c, "HEARTBEAT")
    assert hb.type == C.MAV_TYPE_QUADROTOR and hb.autopilot == C.MAV_AUTOPILOT_ARDUPILOTMEGA
    for kind in ("SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "VFR_HUD", "MISSION_CURRENT",
                 "SYSTEM_TIME"):
        assert recv(c, kind) is not None, kind
    c.mav.command_long_send(1, 1, C.MAV_CMD_REQUEST_MESSAGE, 0, C.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    av = recv(c, "AUTOPILOT_VERSION")
    assert av.capabilities & C.MAV_PROTOCOL_CAPABILITY_MISSION_INT


def test_system_time_runs_at_the_speedup(sim):
    c = client(sim.ports[0])
    a = fresh(c, "SYSTEM_TIME")
    t = time.monotonic()
    time.sleep(1.0)
    b = fresh(c, "SYSTEM_TIME")
    rate = (b.time_unix_usec - a.time_unix_usec) / 1e6 / (time.monotonic() - t)
    assert 15 < rate < 25  # 20x, give or take the message spacing


def test_upload_is_answered_with_mission_request_and_read_back_as_arducopter_stores_it(sim):
    c = client(sim.ports[0])
    time.sleep(0.1)
    ack, requests = upload_raw(c, mission_items())
    assert ack.type == C.MAV_MISSION_ACCEPTED
    assert set(requests) == {"MISSION_REQUEST"}  # the deprecated form, as ArduCopter
    back = download_raw(c)
    assert len(back) == 6
    assert (back[0].x, back[0].y) == latlon_e7(0, 0) and back[0].frame == C.MAV_FRAME_GLOBAL  # home
    assert back[3].param2 == 0.0  # acceptance radius dropped
    assert back[4].param1 == 1.0  # hold stored as whole seconds
    assert back[5].param4 == 1.0  # LAND read back with param4 = 1


def test_px4_style_requests_int():
    s = start_sim(1, request_int=True)
    try:
        c = client(s.ports[0])
        time.sleep(0.1)
        ack, requests = upload_raw(c, mission_items())
        assert ack.type == 0 and set(requests) == {"MISSION_REQUEST_INT"}
    finally:
        s.stop()


def test_upload_right_after_boot_gets_no_space():
    # a grace long enough that a busy machine's connect does not outlast it (0.5 s did, under load)
    s = start_sim(1, readiness_s=30.0, speedup=1.0, upload_grace_s=30.0)
    try:
        c = client(s.ports[0])
        ack, _ = upload_raw(c, mission_items())
        assert ack.type == C.MAV_MISSION_NO_SPACE
    finally:
        s.stop()


@pytest.mark.parametrize("bad,result", [
    ((3, 31337, 0, 0, 0, 0, 3.0), C.MAV_MISSION_UNSUPPORTED),
    ((C.MAV_FRAME_LOCAL_NED, 16, 0, 0, 0, 0, 3.0), C.MAV_MISSION_UNSUPPORTED_FRAME),
    ((3, 16, math.nan, 0, 0, 0, 3.0), C.MAV_MISSION_INVALID_PARAM1),
])
def test_mission_ack_errors(sim, bad, result):
    c = client(sim.ports[0])
    time.sleep(0.1)
    items = mission_items()
    items[3] = (*bad[:4], *latlon_e7(5, 0), bad[6]) if bad[4] == 0 and bad[0] != C.MAV_FRAME_LOCAL_NED else bad
    ack, _ = upload_raw(c, items)
    assert ack.type == result
    # uploads are not atomic: the items before the bad one stay
    assert len(download_raw(c)) == 3


def test_wrong_sequence_gets_invalid_sequence_and_is_asked_again(sim):
    c = client(sim.ports[0])
    time.sleep(0.1)
    c.mav.mission_count_send(1, 1, 3, 0)
    first = recv(c, "MISSION_REQUEST")
    assert first.seq == 0
    c.mav.mission_item_int_send(1, 1, 2, 3, 16, 0, 1, 0, 0, 0, 0, 0, 0, 3.0, 0)  # out of order
    ack = recv(c, "MISSION_ACK")
    again = recv(c, "MISSION_REQUEST")
    assert ack.type == C.MAV_MISSION_INVALID_SEQUENCE and again.seq == 0


def test_too_many_items_is_no_space(sim):
    c = client(sim.ports[0])
    time.sleep(0.1)
    c.mav.mission_count_send(1, 1, 5000, 0)
    assert recv(c, "MISSION_ACK").type == C.MAV_MISSION_NO_SPACE


def test_clear_all_keeps_home_only(sim):
    c = client(sim.ports[0])
    time.sleep(0.1)
    upload_raw(c, mission_items())
    c.mav.mission_clear_all_send(1, 1, 0)
    assert recv(c, "MISSION_ACK").type == 0
    assert len(download_raw(c)) == 1


def test_messages_for_another_system_are_ignored(sim):
    c = client(sim.ports[0])
    c.mav.mission_request_list_send(7, 1, 0)
    assert recv(c, "MISSION_COUNT", timeout=1.0) is None


def test_arming_is_refused_until_ready_and_without_a_mission_in_auto():
    s = start_sim(1, readiness_s=200.0, speedup=1.0)
    try:
        c = client(s.ports[0])
        c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack, texts = ack_and_texts(c, 400)
        assert ack.result == C.MAV_RESULT_FAILED
        assert any("PreArm" in t for t in texts)
    finally:
        s.stop()
    s = start_sim(1)
    try:
        c = client(s.ports[0])
        time.sleep(0.2)
        c.mav.command_long_send(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0)  # AUTO, no mission
        recv(c, "COMMAND_ACK")
        c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack, texts = ack_and_texts(c, 400)
        assert ack.result == C.MAV_RESULT_FAILED
        assert any("mission" in t.lower() for t in texts)
    finally:
        s.stop()


def ack_and_texts(c, command):
    texts = []
    while True:
        m = recv(c, ["COMMAND_ACK", "STATUSTEXT"])
        assert m is not None, "no COMMAND_ACK"
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.command == command:
            return m, texts


def fly(c, sim):
    for cmd in ((176, 1, 4), (400, 1, 0)):
        c.mav.command_long_send(1, 1, cmd[0], 0, cmd[1], cmd[2], 0, 0, 0, 0, 0)
        assert recv(c, "COMMAND_ACK", cond=lambda m, k=cmd[0]: m.command == k).result == 0
    c.mav.command_long_send(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0)
    c.mav.command_long_send(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0)


@pytest.mark.slow
def test_flies_a_mission_like_arducopter(sim):
    c = client(sim.ports[0])
    time.sleep(0.1)
    upload_raw(c, mission_items())
    # when the vehicle sent each MISSION_ITEM_REACHED, in its own physics time: the physics runs
    # in fixed steps whatever the load, while the time a message is read here is late by this
    # process's own delays (times 20 at the simulator's 20x)
    vehicle, now, sent_at = sim.vehicles[0], [0.0], {}
    real_step, real_send = vehicle.step, vehicle.send

    def step(dt, now_s=None):
        now[0] = now_s if now_s is not None else sim.clock.now()
        real_step(dt, now_s)

    def send(msg):
        if msg.get_type() == "MISSION_ITEM_REACHED":
            sent_at.setdefault(msg.seq, now[0])
        real_send(msg)
    vehicle.step, vehicle.send = step, send
    fly(c, sim)
    reached = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        m = recv(c, ["MISSION_ITEM_REACHED", "HEARTBEAT"], 1.0)
        if m is None:
            continue
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        elif reached and not m.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED:
            break
    assert reached == [2, 3, 4]  # TAKEOFF + DO_CHANGE_SPEED coalesced into 2; LAND never reported
    t = sent_at
    # ideal: 10 m at 2 m/s = 5 s per leg. On S-curves (WPNAV_JERK 1 m/s^3) starting from rest
    # costs sqrt(v / j) = 1.41 s and so does stopping; waypoint 3 (no hold) is blended into the
    # 90 deg corner as far as the 2 m WPNAV_RADIUS allows (the 0.5 m acceptance radius is
    # ignored) and counts as reached halfway through the blend, 1.4 s before its leg would end
    # (and a little later: the profile's clock slows while the vehicle lags behind it)
    assert 5.0 + 1.41 + 1.41 - 1.4 - 0.3 <= t[3] - t[2] <= 5.0 + 1.41 + 1.41 - 1.4 + 0.6
    # the next leg began 1.4 s before that and stops (1.41 s late twice); the 1.5 s hold is
    # stored as 1 s and counts from reaching the waypoint
    assert 5.0 + 1.41 + 1.41 - 1.4 + 1.0 - 0.3 <= t[4] - t[3] <= 5.0 + 1.41 + 1.41 - 1.4 + 1.0 + 0.6
    time.sleep(0.1)  # the log samples every 0.1 s of vehicle time: let it record the disarm
    log = sim.vehicles[0].log
    final = np.array(log[-1][4:6])
    assert np.hypot(*(final - [10.0, 10.0])) < 0.1  # landed at the LAND point
    assert log[-1][8] is False  # disarmed after landing


@pytest.mark.slow
def test_uploads_survive_20_percent_loss():
    s = start_sim(1, faults={1: Faults(loss=0.2, duplicate=0.05, reorder=0.05)}, seed=3)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.1)
        items = [(fr, cmd, p1, p2, 0.0, math.nan if cmd == 16 and k else 0.0, x, y, z)
                 for k, (fr, cmd, p1, p2, x, y, z) in enumerate(mission_items() * 2)]
        assert upload_with_retries(c, items) == C.MAV_MISSION_ACCEPTED
        back = download_with_retries(c)
        assert [(m.command, m.x, m.y) for m in back[1:]] == [(it[1], it[6], it[7]) for it in items[1:]]
    finally:
        s.stop()


def test_items_read_back_as_arducopter_stores_them(sim):
    c = client(sim.ports[0], streams_hz=None)
    time.sleep(0.1)
    x, y = latlon_e7(5, 5)
    nan = math.nan
    items = [(0, 16, 0, 0, 0, 0, *latlon_e7(0, 0), 488.0),  # home placeholder
             (3, 22, 0, 0, 0, nan, *latlon_e7(0, 0), 3.0),  # TAKEOFF, yaw NaN
             (3, 16, 1.7, 0.5, 0, nan, x, y, 3.0),  # WAYPOINT: hold 1.7 s, radius 0.5 m, yaw NaN
             (2, 93, 2.5, -1, -1, -1, x, y, 3.0),  # NAV_DELAY 2.5 s, sent in MAV_FRAME_MISSION
             (2, 178, 1, 1.5, -1, 0, 0, 0, 0.0),  # DO_CHANGE_SPEED in MAV_FRAME_MISSION
             (3, 21, 0, 0, 0, 0, x, y, 0.0),  # LAND, param4 0
             (3, 20, 0, 0, 0, 0, x, y, 3.0)]  # RETURN_TO_LAUNCH with a position
    assert upload_with_retries(c, items) == C.MAV_MISSION_ACCEPTED
    home, takeoff, wp, delay, speed, land, rtl = download_with_retries(c)
    assert (home.x, home.y, home.frame) == (*latlon_e7(0, 0), C.MAV_FRAME_GLOBAL)
    assert takeoff.param4 == 0.0 and wp.param4 == 0.0  # a NaN yaw is not stored
    assert wp.param1 == 1.0 and wp.param2 == 0.0  # whole-second hold, no acceptance radius
    assert delay.param1 == pytest.approx(2.5) and delay.param2 == -1  # seconds kept as a float
    assert land.param4 == 1.0
    for item in (delay, speed, rtl):  # items without a position: frame 0 at 0, 0, 0
        assert (item.frame, item.x, item.y, item.z) == (C.MAV_FRAME_GLOBAL, 0, 0, 0.0), item
    assert speed.param2 == pytest.approx(1.5)


def test_reboot_loses_the_mission(sim):
    c = client(sim.ports[0])
    time.sleep(0.1)
    upload_raw(c, mission_items())
    sim.reboot(1)
    time.sleep(0.1)
    assert len(download_raw(c)) == 1


def test_flight_logs_are_written_and_read(sim, tmp_path):
    time.sleep(0.3)
    paths = sim.write_logs(tmp_path)
    lg = read_log(paths[0])
    assert lg.sysid == 1 and len(lg.t_s) > 2 and np.all(np.diff(lg.t_s) > 0)
    assert np.allclose(lg.xy_m[0], [0.0, 0.0], atol=1e-6)


def test_mavsdk_sees_two_vehicles_uploads_downloads_and_starts_one():
    pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw

    s = start_sim(2)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        for port in s.ports:
            assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == ConnectionResult.SUCCESS
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and len([x for x in sdk.get_systems() if x.is_connected()]) < 2:
            time.sleep(0.1)
        systems = [x for x in sdk.get_systems() if x.is_connected()]
        assert sorted(x.get_system_id() for x in systems) == [1, 2]
        time.sleep(0.3)
        for system in systems:
            items = [MissionItem(k, fr, cmd, 1 if k == 0 else 0, 1, p1, p2, 0.0, 0.0, x, y, z, 0)
                     for k, (fr, cmd, p1, p2, x, y, z) in enumerate(mission_items())]
            raw = MissionRaw(system)
            raw.upload_mission(items)
            back = raw.download_mission()
            assert [it.command for it in back] == [it.command for it in items]
        one = systems[0]
        Action(one).arm()
        MissionRaw(one).start_mission()
        vehicle = s.vehicle(one.get_system_id())
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and vehicle.state.pos[2] < 1.0:
            time.sleep(0.05)
        assert vehicle.armed and vehicle.state.pos[2] >= 1.0, "MAVSDK started the mission: the vehicle climbs"
    finally:
        sdk.destroy()
        s.stop()


def test_stepped_clock_moves_only_when_advanced():
    import pymap3d

    from sim.clock import SimClock
    from sim.server import SimServer
    from sim.vehicle import VehicleConfig

    lat, lon, _ = pymap3d.enu2geodetic(0, 0, 0, *HOME_)
    clock = SimClock(stepped=True)
    s = SimServer([VehicleConfig(1, 0, float(lat), float(lon), HOME_[2], readiness_s=0.0, upload_grace_s=0.0)],
                  clock).start()
    try:
        # a stopped clock sends no HEARTBEAT (it is due once a vehicle second): be known first
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{s.ports[0]}", source_system=255, source_component=190)
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        time.sleep(0.05)
        clock.advance(1.0)
        assert recv(c, "HEARTBEAT") is not None
        for cmd in ((176, 1, 4), (400, 1, 0)):
            c.mav.command_long_send(1, 1, cmd[0], 0, cmd[1], cmd[2], 0, 0, 0, 0, 0)
            assert recv(c, "COMMAND_ACK", cond=lambda m, k=cmd[0]: m.command == k).result == 0
        c.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 5.0)
        assert recv(c, "COMMAND_ACK", cond=lambda m: m.command == 22).result == 0
        time.sleep(0.3)
        v = s.vehicle(1)
        assert v.state.pos[2] == 0.0  # no simulated time has passed
        for _ in range(100):
            clock.advance(0.1)
            time.sleep(0.002)
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline and v.state.pos[2] < 4.9:
            time.sleep(0.01)
        assert 4.9 <= v.state.pos[2] <= 5.05
    finally:
        s.stop()


def test_targets_that_came_in_while_the_simulator_was_held_up_do_not_pull_the_vehicle_ahead():
    """The simulator's thread can be held up (a busy machine); the GUIDED targets streamed in the
    meantime wait in the socket. ArduCopter moves a target on by its velocity until the next one,
    so a target taken at the start of the hold-up would be moved on for the whole hold-up, and the
    vehicle pulled ahead of the stream (0.2 m after 0.6 s at 1 m/s): they are taken after it."""
    from sim.clock import SimClock
    from sim.server import SimServer
    from sim.vehicle import VehicleConfig

    clock = SimClock(stepped=True)
    s = SimServer([VehicleConfig(1, 0, *HOME_, readiness_s=0.0, upload_grace_s=0.0)], clock)  # polled here
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{s.ports[0]}", source_system=255, source_component=190)

    def run(seconds, dt=0.02):
        for _ in range(int(round(seconds / dt))):
            clock.advance(dt)
            time.sleep(0.0005)  # loopback delivery
            s.poll()

    def north_target(tau):  # 1 m/s north at 3 m, position + velocity
        c.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0x9C0, tau, 0, -3.0,
                                                 1.0, 0, 0, 0, 0, 0, 0, 0)
    try:
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        run(1.0)
        c.mav.set_mode_send(1, 1, MODE_NUMBERS["GUIDED"])
        run(0.2)
        c.mav.command_long_send(1, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        run(0.2)
        c.mav.command_long_send(1, 1, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0)
        run(10.0)
        v = s.vehicle(1)
        assert abs(v.state.pos[2] - 3.0) < 0.05
        t0, ahead = clock.now(), []
        for tick in range(80):  # 10 Hz for 8 s; a 0.6 s hold-up at 4 s
            north_target(tick / 10)
            time.sleep(0.0005)
            if 40 <= tick < 45:
                continue  # sent while the simulator is held up
            if tick == 45:
                clock.advance(0.6)
                s.poll()
            else:
                run(0.1)
            if tick >= 30:  # past the start from rest, which lags (ArduCopter: 0.5 s)
                ahead.append(v.state.pos[1] - (clock.now() - t0))
        assert max(ahead) <= 0.05 and min(ahead) >= -0.1, (max(ahead), min(ahead))
    finally:
        c.close()
        s.stop()


@pytest.mark.slow
def test_an_outage_silences_the_link_both_ways_and_it_comes_back():
    s = start_sim(1, speedup=5.0, readiness_s=0.2)
    try:
        c = client(s.ports[0], streams_hz=None)
        s.silence(1, 0.6)
        t_end = time.monotonic() + 0.6
        c.mav.command_long_send(1, 1, C.MAV_CMD_REQUEST_MESSAGE, 0, C.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                0, 0, 0, 0, 0, 0)  # lost on the way in
        drain(c)
        assert recv(c, ["HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION"], 0.4) is None
        time.sleep(max(0.0, t_end - time.monotonic()))
        assert recv(c, "HEARTBEAT", 2.0) is not None  # back
        assert recv(c, ["COMMAND_ACK", "AUTOPILOT_VERSION"], 0.3) is None
        now = time.monotonic()
        s.set_faults(1, Faults(outage=(now, now + 0.3)))  # the same with Faults directly
        drain(c)
        assert recv(c, "HEARTBEAT", 0.25) is None
        assert recv(c, "HEARTBEAT", 2.0) is not None
        s.silence(1)  # for good
        drain(c)
        assert recv(c, "HEARTBEAT", 0.5) is None
    finally:
        s.stop()


def test_the_simulator_in_a_process_of_its_own_answers_writes_its_logs_and_refuses_a_port_in_use(tmp_path):
    """``gcs demo`` runs the simulator in its own process (``sim.process``): its vehicle answers
    over loopback UDP, its flight log is written by the child on request, and a port that is
    taken is an error in the parent, naming the vehicle."""
    import socket

    from sim.process import SimProcess
    from sim.vehicle import VehicleConfig

    proc = SimProcess([VehicleConfig(7, 0, *HOME_, readiness_s=0.0)], speedup=5.0, log_origin=(*HOME_, 0.0))
    try:
        c = client(proc.ports[0], streams_hz=None)
        assert recv(c, "HEARTBEAT", cond=lambda m: m.get_srcSystem() == 7) is not None
        logs = proc.write_logs(tmp_path / "logs")
        assert [p.name for p in logs] == ["vehicle7.jsonl"] and logs[0].stat().st_size > 0
        c.close()
    finally:
        proc.stop()
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(OSError, match=f"vehicle 3: cannot bind UDP 127.0.0.1:{taken.getsockname()[1]}"):
            SimProcess([VehicleConfig(3, taken.getsockname()[1], *HOME_)], speedup=1.0)
    finally:
        taken.close()
