"""Spoofing a vehicle from another local UDP port changes nothing (issue 13).

Each test runs the built-in simulator on loopback (ports chosen free at run time), opens a GCS
link to it, and replays one attack from a socket of its own that sends packets carrying the
vehicle's system id and the autopilot's component id straight to the GCS's local port: a fake
MISSION_ACK (denied) during an upload, a fake COMMAND_ACK for "set mode RTL", fake HEARTBEATs
for a vehicle gone silent, a fake mission read-back during verification.
"""
from __future__ import annotations

import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs import protocol
from gcs.errors import CommandFailed, VerifyFailed
from gcs.link import COPTER_MODES, DROP_REASONS, VehicleLink
from mission_io.items import MissionItem
from tests.simtools import UdpPeer, latlon_e7, start_sim

FRAME = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT


def mission(n: int) -> list[MissionItem]:
    """Home, take-off, then waypoints on a line: n items in all."""
    lat, lon = latlon_e7(0.0, 0.0)
    items = [MissionItem(0, FRAME, mav.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon),
             MissionItem(1, FRAME, mav.MAV_CMD_NAV_TAKEOFF, z=2.0, x=lat, y=lon)]
    for k in range(2, n):
        lat, lon = latlon_e7(0.5 * k, 0.0)
        items.append(MissionItem(k, FRAME, mav.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon, z=2.0))
    return items


class Spoofer(UdpPeer):
    """Another local UDP socket that pretends to be vehicle ``sysid``'s autopilot and sends
    ``packets()`` (a function returning MAVLink messages) to the link's local port every
    ``period_s`` until stopped."""

    def __init__(self, link: VehicleLink, sysid: int, packets, period_s: float = 0.01):
        super().__init__()
        self.target = ("127.0.0.1", link.conn.port.getsockname()[1])
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.packets, self.period_s, self.sent = packets, period_s, 0

    def burst(self):
        for msg in self.packets():
            self.sock.sendto(msg.pack(self.mav), self.target)
            self.sent += 1

    def _run(self):
        while not self._stop.is_set():
            self.burst()
            self._stop.wait(self.period_s)


@pytest.fixture
def sim_link():
    """One simulated vehicle (system 1) and a GCS link to it; the vehicle gets no position (so it
    refuses RTL)."""
    server = start_sim(1, speedup=10.0, readiness_s=1e6)
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1)
    try:
        link.wait_heartbeat(10.0)
        yield server, link
    finally:
        link.close()
        server.stop()


def test_the_link_knows_where_its_vehicle_speaks_from(sim_link):
    server, link = sim_link
    assert link.peer == ("127.0.0.1", server.ports[0])
    assert link.dropped == dict.fromkeys(DROP_REASONS, 0)


def test_a_fake_denied_mission_ack_does_not_abort_an_upload(sim_link):
    _, link = sim_link
    items = mission(100)
    denied = mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_DENIED, mav.MAV_MISSION_TYPE_MISSION)
    with Spoofer(link, 1, lambda: [denied] * 3) as spoofer:
        # and right after item 22 went out, as in the attack that left 23 items on the vehicle
        protocol.upload(link, items, progress=lambda k, n: spoofer.burst() if k in (23, 50, 99) else None)
        protocol.verify(link, items)
    assert spoofer.sent >= 9
    assert link.dropped["address"] > 0


def test_a_fake_command_ack_does_not_fake_a_mode_change(sim_link):
    server, link = sim_link
    mode_before = link.telemetry.mode
    accepted = mav.MAVLink_command_ack_message(mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)
    rtl = COPTER_MODES["RTL"]
    with Spoofer(link, 1, lambda: [accepted]):
        # the real vehicle has no position and refuses RTL: its refusal is what the GCS reports
        with pytest.raises(CommandFailed, match="MAV_RESULT_FAILED"):
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, rtl, name="set mode RTL", timeout_s=0.5, retries=2)
        time.sleep(0.5)
        assert link.telemetry.mode == mode_before != rtl
        assert server.vehicles[0].mode.value == mode_before
        # a vehicle that never hears the command: no answer, whatever the spoofer says
        server.stop()
        with pytest.raises(CommandFailed, match="no answer"):
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, rtl, name="set mode RTL", timeout_s=0.3, retries=2)
    assert link.dropped["address"] > 0


def test_fake_heartbeats_do_not_keep_a_silent_vehicle_connected(sim_link):
    server, link = sim_link
    link.lost_after_s = 1.0  # as with the default 3 s, sooner
    assert not link.lost
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODES["STABILIZE"],
                                       mav.MAV_STATE_STANDBY, 3)
    with Spoofer(link, 1, lambda: [hb], period_s=0.05):
        server.stop()  # the vehicle falls silent
        deadline = time.monotonic() + 10.0
        while not link.lost and time.monotonic() < deadline:
            time.sleep(0.1)
        assert link.lost
        assert link.age_s("HEARTBEAT") > 1.0
    assert link.dropped["address"] > 10


def test_a_fake_read_back_does_not_make_verification_pass(sim_link):
    _, link = sim_link
    items = mission(100)
    protocol.upload(link, items[:23])  # what the vehicle really holds: 23 of the 100 items

    def fake_read_back():
        out = [mav.MAVLink_mission_count_message(255, 190, len(items), mav.MAV_MISSION_TYPE_MISSION)]
        for it in items:
            it = protocol.as_stored(it)
            out.append(mav.MAVLink_mission_item_int_message(
                255, 190, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2, it.param3,
                it.param4, it.x, it.y, it.z, mav.MAV_MISSION_TYPE_MISSION))
        return out

    with Spoofer(link, 1, fake_read_back, period_s=0.02):
        # the spoofed read-back is arriving (and dropped) before the verification starts: on a
        # busy machine the spoofer's thread may not have run yet (a loaded CI run verified first)
        deadline = time.monotonic() + 10.0
        while link.dropped["address"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.dropped["address"] > 0  # the spoofed read-back arrived and was dropped
        with pytest.raises(VerifyFailed, match="23 items on the vehicle, 100 sent"):
            protocol.verify(link, items)


def test_other_systems_and_components_are_dropped_and_counted():
    """Packets of another system, or of another component than the autopilot (except
    STATUSTEXT), are not believed even from the vehicle's own address."""
    from gcs.link import OTHER_COMPONENTS_MAY_SEND

    link = VehicleLink.__new__(VehicleLink)
    link.sysid, link.dropped = 1, dict.fromkeys(DROP_REASONS, 0)
    enc = {key: mav.MAVLink(None, srcSystem=key[0], srcComponent=key[1]) for key in [(1, 1), (2, 1), (1, 154)]}

    def message(key, msg):
        return enc[key].decode(bytearray(msg.pack(enc[key])))

    hb = mav.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3)
    text = mav.MAVLink_statustext_message(6, b"gimbal ok")
    assert link._believe(message((1, 1), hb))
    assert not link._believe(message((2, 1), hb))
    assert not link._believe(message((1, 154), hb))
    assert "STATUSTEXT" in OTHER_COMPONENTS_MAY_SEND and link._believe(message((1, 154), text))
    assert link.dropped == {**dict.fromkeys(DROP_REASONS, 0), "system": 1, "component": 1}


def test_udpin_sends_only_to_the_vehicle_that_spoke_first():
    """On udpin the vehicle dials us: sends go to the address it first spoke from, never to a
    spoofer that spoke later (pymavlink itself would send to every address that ever spoke)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = VehicleLink("uav1", f"udpin:127.0.0.1:{port}", 1)
    vehicle, spoofer = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (vehicle, spoofer):
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.2)
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3, 3)
        real = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        vehicle.sendto(hb.pack(real), ("127.0.0.1", port))
        link.wait_heartbeat(5.0)
        assert link.peer == vehicle.getsockname()
        fake = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        for _ in range(5):
            spoofer.sendto(hb.pack(fake), ("127.0.0.1", port))
        time.sleep(0.3)
        assert link.dropped["address"] == 5 and link.peer == vehicle.getsockname()
        link.send("command_long", 1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        got_vehicle = 0
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not got_vehicle:
            try:
                vehicle.recv(1024)
                got_vehicle += 1
            except socket.timeout:
                pass
        assert got_vehicle
        with pytest.raises(socket.timeout):
            while True:
                spoofer.recv(1024)  # nothing ever arrives here
    finally:
        link.close()
        vehicle.close()
        spoofer.close()


# --- a failure names its cause ------------------------------------------------------------
@pytest.mark.slow
def test_a_vehicle_lost_mid_upload_is_named_lost(sim_link):
    from gcs.errors import LinkError

    server, link = sim_link
    link.lost_after_s = 1.0  # as with the default 3 s, sooner
    with pytest.raises(LinkError, match=r"lost \(no HEARTBEAT for [0-9.]+ s\): no request after item 2[23]"):
        protocol.upload(link, mission(100), timeout_s=0.5, retries=2,
                        progress=lambda k, n: server.silence(1) if k == 23 else None)


@pytest.mark.slow
def test_a_vehicle_rebooted_mid_upload_is_named_rebooted(sim_link):
    from gcs.errors import GcsError

    server, link = sim_link
    items = mission(100)
    deadline = time.monotonic() + 10.0
    while not (link.clock_rate_known and (link.telemetry.time_boot_s or 0.0) > 5.0) and time.monotonic() < deadline:
        time.sleep(0.1)  # the link knows the vehicle's boot time (so that it can see it go back)
    with pytest.raises(GcsError, match=r"rebooted \(its boot time went back\): no request after item 2[23]"):
        protocol.upload(link, items, timeout_s=0.5, retries=2,
                        progress=lambda k, n: server.reboot(1) if k == 23 else None)


def test_a_mission_that_vanished_is_named_rebooted(sim_link):
    server, link = sim_link
    items = mission(30)
    protocol.upload(link, items)
    reboots = link.telemetry.reboots
    server.reboot(1)
    time.sleep(1.0)
    with pytest.raises(VerifyFailed, match=r"rebooted.*its mission vanished \(1 items on the vehicle, 30 sent\)"):
        protocol.verify(link, items, reboots)


def test_a_refusal_is_named_by_its_result(sim_link):
    from gcs.errors import MissionRejected

    _, link = sim_link
    with pytest.raises(MissionRejected, match="MAV_MISSION_NO_SPACE"):
        protocol.upload(link, mission(800))


# --- live link state ----------------------------------------------------------------------
@pytest.mark.slow
def test_link_state_is_live_a_late_vehicle_is_admitted_and_a_silent_one_is_lost():
    """WAITING until the vehicle first speaks (it may come up after the GCS), CONNECTED while its
    heartbeats arrive, LOST with the age of the last one when they stop, CONNECTED again when it
    comes back, REBOOTED when its boot time goes back."""
    import math

    from gcs.link import LinkState
    from sim.clock import SimClock
    from sim.link import Faults
    from sim.server import SimServer
    from sim.vehicle import VehicleConfig
    from tests.simtools import HOME
    from tests.test_sim_fleetfile import free_udp_ports

    def wait_for(state, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while link.state is not state and time.monotonic() < deadline:
            time.sleep(0.05)
        assert link.state is state, f"link {link.describe_state()} after {timeout_s} s, expected {state.name}"

    port = free_udp_ports(1)[0]
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{port}", 1, lost_after_s=1.0)
    server = None
    try:
        time.sleep(0.3)  # nobody there yet
        assert link.state is LinkState.WAITING and link.age_s("HEARTBEAT") == math.inf
        server = SimServer([VehicleConfig(1, port, *HOME, readiness_s=1e6)], SimClock(10.0)).start()
        wait_for(LinkState.CONNECTED)  # the vehicle that came up later is admitted
        server.silence(1)
        wait_for(LinkState.LOST)
        assert link.age_s("HEARTBEAT") > 1.0 and link.describe_state().startswith("lost (no HEARTBEAT for ")
        server.set_faults(1, Faults())
        wait_for(LinkState.CONNECTED)  # back
        deadline = time.monotonic() + 5.0
        while (link.telemetry.time_boot_s or 0.0) < 5.0 and time.monotonic() < deadline:
            time.sleep(0.05)  # the link knows the vehicle's boot time (so that it can see it go back)
        server.reboot(1)
        wait_for(LinkState.REBOOTED)
    finally:
        link.close()
        if server is not None:
            server.stop()


# --- every URL is checked when the fleet file is read ---------------------------------------
@pytest.mark.parametrize("url,what", [
    ("compute:evil", "unknown scheme 'compute:'"),
    ("udpin:127.0.0.1:99999", "port 1-65535"),
    ("udpout:127.0.0.1:0", "port 1-65535"),
    ("udpout:300.1.1.1:14550", "not an IPv4 address or a hostname"),
    ("udpout:bad_host:14550", "not an IPv4 address or a hostname"),
    ("udpout:[::1]:14550", "IPv4 address or a hostname"),
    ("tcp:localhost", "needs tcp:HOST:PORT"),
    ("serial:dev/ttyUSB0:57600", "absolute device path"),
    ("serial:/dev/ttyUSB0:12345", "baud rate 12345 is not a standard rate"),
    ("dev/ttyUSB0", "unknown scheme"),
    (5, "must be a connection string"),
])
def test_a_bad_url_in_a_fleet_file_is_named_with_the_vehicle_key_and_file(tmp_path, url, what):
    from mission_io.errors import MissionFormatError
    from mission_io.fleet import load_fleet
    from tests.test_sim_fleetfile import fleet_text

    path = tmp_path / "fleet.toml"
    path.write_text(fleet_text([14561, 14562]).replace('"udpout:127.0.0.1:14562"', repr(url).replace("'", '"')))
    with pytest.raises(MissionFormatError) as err:
        load_fleet(path)
    assert f"{path}: uav[1] 'uav2': url: " in str(err.value) and what in str(err.value), str(err.value)


@pytest.mark.parametrize("url", ["serial:/dev/ttyUSB0:57600", "serial:/dev/ttyACM0", "/dev/ttyACM0",
                                 "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0:921600",
                                 "tcp:localhost:5760", "udpin:0.0.0.0:14550", "udpbcast:192.168.1.255:14550"])
def test_good_urls_pass(tmp_path, url):
    from mission_io.fleet import load_fleet
    from tests.test_sim_fleetfile import fleet_text

    path = tmp_path / "fleet.toml"
    path.write_text(fleet_text([14561, 14562]).replace("udpout:127.0.0.1:14562", url))
    assert load_fleet(path).vehicles[1].url == url


def test_a_port_out_of_range_is_one_line_from_the_cli_and_no_thread_traceback(tmp_path, capsys):
    from gcs.cli import main
    from tests.test_sim_fleetfile import fleet_text

    hooked = []
    old_hook, threading.excepthook = threading.excepthook, hooked.append
    try:
        path = tmp_path / "fleet.toml"
        path.write_text(fleet_text([14561, 99999]))
        assert main(["status", "--fleet", str(path)]) == 2
    finally:
        threading.excepthook = old_hook
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "uav2" in err and "url" in err and str(path) in err, err
    assert hooked == []


def test_a_position_at_0_north_0_east_is_no_position():
    """ArduPilot sends GLOBAL_POSITION_INT with lat = lon = 0 until its EKF has a position."""
    from gcs.link import RoundTrips, SampleTimes, Telemetry

    link = VehicleLink.__new__(VehicleLink)
    link.telemetry, link._seen, link._rebooted_at = Telemetry(), {}, None
    link._sample_times, link.clock_rate, link.round_trips = SampleTimes(), 1.0, RoundTrips()
    link._cache(mav.MAVLink_global_position_int_message(1000, 0, 0, 0, 0, 0, 0, 0, 65535))
    assert (link.telemetry.lat_deg, link.telemetry.fix) == (None, None)
    link._cache(mav.MAVLink_global_position_int_message(1100, 473977420, 85455940, 488000, 0, 0, 0, 0, 65535))
    assert (link.telemetry.lat_deg, link.telemetry.lon_deg) == (47.397742, 8.545594)


def test_every_kind_of_item_reads_back_as_the_one_storage_model_says(sim_link):
    """The ground station's read-back check and the simulated ArduCopter's store use one model
    (mission_io.arducopter_storage): a mission with every command it stores, sent with values
    ArduCopter does not keep as sent (fractional jump targets and holds, NaN yaws, an acceptance
    radius, delay fields), verifies, and each item read back is exactly as_stored(sent)."""
    from mission_io.arducopter_storage import as_stored

    _, link = sim_link
    lat, lon = latlon_e7(1.0, 0.0)
    items = mission(3) + [
        MissionItem(3, FRAME, mav.MAV_CMD_NAV_WAYPOINT, param1=2.7, param2=1.5, param4=float("nan"), x=lat, y=lon, z=2.0),
        MissionItem(4, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=0.8, param3=-1.0),
        MissionItem(5, mav.MAV_FRAME_MISSION, mav.MAV_CMD_NAV_DELAY, param1=-1.0, param2=13.0, param3=5.0, param4=9.0),
        MissionItem(6, mav.MAV_FRAME_MISSION, mav.MAV_CMD_NAV_DELAY, param1=2.25, param2=-1.0, param3=-1.0, param4=-1.0),
        MissionItem(7, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_JUMP, param1=3.9, param2=2.0),
        MissionItem(8, FRAME, mav.MAV_CMD_NAV_LAND, x=lat, y=lon),
        MissionItem(9, mav.MAV_FRAME_MISSION, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    protocol.upload(link, items)
    protocol.verify(link, items)
    got = protocol.download(link)
    for sent, back in zip(items[1:], got[1:]):
        want = as_stored(sent)
        assert (back.command, back.frame, back.x, back.y) == (want.command, want.frame, want.x, want.y), sent
        assert [back.param1, back.param2, back.param3, back.param4] == pytest.approx(
            [want.param1, want.param2, want.param3, want.param4], nan_ok=True), sent
    jump = got[7]
    assert (jump.param1, jump.param2, jump.frame, jump.x) == (3.0, 2.0, mav.MAV_FRAME_GLOBAL, 0)
