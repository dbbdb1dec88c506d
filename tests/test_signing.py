"""MAVLink 2 signing per vehicle (issue 13): the key comes from a file named in the fleet file,
both the GCS and the simulated vehicle sign, and each refuses (and counts) packets that are
unsigned, signed with another key, or replayed."""
from __future__ import annotations

import dataclasses
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs import protocol
from gcs.errors import LinkError
from gcs.link import COPTER_MODES, SIGNING_LINK_ID, LinkState, VehicleLink
from gcs.operations import FleetLinks
from mission_io.errors import MissionFormatError
from mission_io.fleet import load_fleet
from sim.__main__ import _parser, build, main
from sim.clock import SimClock
from sim.errors import SimError
from sim.fleetfile import configs_for_fleet
from sim.link import setup_signing
from sim.server import SimServer
from tests.simtools import UdpPeer, start_sim
from tests.test_link_security import mission
from tests.test_sim_fleetfile import fleet_text, free_udp_ports

KEY, OTHER_KEY = bytes(range(1, 33)), bytes(range(101, 133))


def signed_fleet(tmp_path, key_text, ports=(14561, 14562)):
    """A two-vehicle fleet file whose first vehicle has ``signing_key_file = "uav1.key"``."""
    (tmp_path / "uav1.key").write_bytes(key_text) if isinstance(key_text, bytes) else \
        (tmp_path / "uav1.key").write_text(key_text)
    text = fleet_text(ports).replace("sysid = 11\n", 'sysid = 11\nsigning_key_file = "uav1.key"\n', 1)
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    return path


def read_tlog(path):
    log = mavutil.mavlink_connection(str(path))
    return list(iter(log.recv_match, None))


def heartbeat():
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODES["STABILIZE"],
                                         mav.MAV_STATE_STANDBY, 3)


# --- the key in the fleet file ------------------------------------------------------------
@pytest.mark.parametrize("key_text", [KEY, KEY.hex() + "\n", KEY.hex().upper()], ids=["raw", "hex", "HEX"])
def test_the_key_file_holds_32_bytes_or_64_hex_digits(tmp_path, key_text):
    path = signed_fleet(tmp_path, key_text)
    a, b = load_fleet(path).vehicles
    assert (a.signing_key, a.signing_key_file, b.signing_key) == (KEY, tmp_path / "uav1.key", None)
    assert KEY.hex() not in repr(a) and str(KEY) not in repr(a)  # never in a log line
    sim_a, sim_b = configs_for_fleet(path)[0]
    assert (sim_a.signing_key, sim_b.signing_key) == (KEY, None)  # the simulator reads the same file


@pytest.mark.parametrize("key_text,what", [
    (None, "cannot read the signing key file"),
    (b"short", "must hold 32 bytes or 64 hexadecimal digits, it holds 5 bytes"),
    ("zz" * 32, "must hold 32 bytes or 64 hexadecimal digits"),
    (bytes(32), "all zeros"),
])
def test_a_bad_key_file_is_named_with_the_vehicle(tmp_path, key_text, what):
    path = signed_fleet(tmp_path, key_text or b"")
    if key_text is None:
        (tmp_path / "uav1.key").unlink()
    for load in (load_fleet, configs_for_fleet):
        with pytest.raises((MissionFormatError, SimError)) as err:
            load(path)
        text = str(err.value)
        assert str(path) in text and "uav1" in text and "signing_key_file" in text and what in text, text
        assert str(tmp_path / "uav1.key") in text


# --- signed links -------------------------------------------------------------------------
def test_a_signed_fleet_uploads_and_verifies_end_to_end(tmp_path):
    """GCS and simulator read one fleet file; every packet either way is signed; nothing is refused."""
    path = signed_fleet(tmp_path, KEY.hex(), ports=free_udp_ports(2))
    configs, origin = configs_for_fleet(path, readiness_s=0.5, upload_grace_s=0.0)
    server = SimServer(configs[:1], SimClock(10.0), log_origin=origin).start()
    items = mission(30)
    try:
        fleet = load_fleet(path)
        fleet.vehicles = fleet.vehicles[:1]
        with FleetLinks(fleet, tmp_path / "tlogs") as fl:
            assert fl.connect(10.0)["uav1"].ok
            link = fl.links["uav1"]
            protocol.upload(link, items)
            protocol.verify(link, items)
            assert link.state is LinkState.CONNECTED and link.signing
            assert not any(link.dropped.values()), link.dropped
    finally:
        server.stop()
    assert not any(server.vehicles[0].refused.values())
    msgs = read_tlog(tmp_path / "tlogs" / "uav1.tlog")
    assert {m.get_srcSystem() for m in msgs} == {11, 255}
    assert all(m._header.incompat_flags & mav.MAVLINK_IFLAG_SIGNED for m in msgs)  # both directions signed
    assert any(m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == 11 for m in msgs)


class Forger(UdpPeer):
    """A local socket sending fake HEARTBEATs as system 1's autopilot to ``target`` every 10 ms:
    unsigned (key None) or signed with a wrong key and a timestamp a day ahead."""

    def __init__(self, target, key: bytes | None):
        super().__init__()
        self.target, self.sent = target, 0
        self.mav = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:
            setup_signing(self.mav, key, {})
            self.mav.signing.timestamp += 86400 * 100_000

    def _run(self):
        while not self._stop.is_set():
            self.sock.sendto(heartbeat().pack(self.mav), self.target)
            self.sent += 1
            self._stop.wait(0.01)


def udpin_link(key):
    port = free_udp_ports(1)[0]
    return VehicleLink("uav1", f"udpin:127.0.0.1:{port}", 1, signing_key=key), ("127.0.0.1", port)


def test_forgers_who_speak_first_on_udpin_are_refused_and_the_vehicle_is_then_admitted():
    """On udpin the vehicle is whoever speaks first: the address check cannot tell a forger who
    is quicker. Without the key, fake HEARTBEATs for a vehicle that is not there yet make it look
    connected and take its place; with signing they are refused and counted, the vehicle is
    admitted when it speaks, and the spoofed upload abort changes nothing."""
    plain, target = udpin_link(None)
    try:
        with Forger(target, None):
            plain.wait_heartbeat(2.0)  # the control: an unsigned link believes the forger
            assert plain.peer is not None and plain.state is LinkState.CONNECTED
    finally:
        plain.close()

    link, target = udpin_link(KEY)
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    try:
        with Forger(target, None) as unsigned, Forger(target, OTHER_KEY) as forged:
            time.sleep(0.4)
            assert (link.state, link.peer) == (LinkState.WAITING, None)
            assert link.dropped["unsigned"] > 0 and link.dropped["signature"] > 0
            assert link.dropped["replayed"] == 0
            server.links[0].peer = target  # the vehicle dials the GCS
            link.wait_heartbeat(5.0)  # the forged timestamp a day ahead locked nobody out
            assert link.peer == ("127.0.0.1", server.ports[0]) and link.state is LinkState.CONNECTED
            denied = mav.MAVLink_mission_ack_message(255, 190, mav.MAV_MISSION_DENIED, mav.MAV_MISSION_TYPE_MISSION)
            items = mission(40)
            protocol.upload(link, items, progress=lambda k, n: [unsigned.sock.sendto(denied.pack(unsigned.mav), target),
                                                                forged.sock.sendto(denied.pack(forged.mav), target)])
            protocol.verify(link, items)
        assert unsigned.sent > 10 and forged.sent > 10
        assert link.dropped["address"] > 0  # once the vehicle is known, the forgers' address gives them away
        assert not any(server.vehicles[0].refused.values())
    finally:
        link.close()
        server.stop()


@pytest.mark.parametrize("vehicle_key,link_key,refused", [(KEY, OTHER_KEY, "signature"), (None, KEY, "unsigned")],
                         ids=["another-key", "vehicle-unsigned"])
def test_a_mismatched_key_fails_naming_the_vehicle_and_signing(vehicle_key, link_key, refused):
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=vehicle_key)
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1, signing_key=link_key)
    try:
        with pytest.raises(LinkError, match=rf"vehicle 'uav1' .*signing: packets refused \([0-9]+ {refused}\)"):
            link.wait_heartbeat(1.0)
        assert link.state is LinkState.WAITING and "signing" in link.describe_state()
        if vehicle_key is not None:
            assert server.vehicles[0].refused["signature"] > 0  # the vehicle refuses us too
    finally:
        link.close()
        server.stop()


def test_a_vehicle_that_signs_when_the_gcs_has_no_key_is_named():
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1)
    try:
        link.wait_heartbeat(5.0)  # pymavlink without a key reads signed packets
        with pytest.raises(LinkError, match="vehicle 'uav1' .*signing: the vehicle signs its packets but no "
                                            "signing key is set"):
            protocol.upload(link, mission(5), timeout_s=0.3, retries=1)
        assert server.vehicles[0].refused["unsigned"] > 0
    finally:
        link.close()
        server.stop()


def test_python_m_sim_signs_with_a_key_file(tmp_path, capsys):
    (tmp_path / "k").write_text(KEY.hex())
    configs, _ = build(_parser().parse_args(["--vehicles", "2", "--signing-key", str(tmp_path / "k")]))
    assert [c.signing_key for c in configs] == [KEY, KEY]
    (tmp_path / "bad").write_text("nope")
    assert main(["--signing-key", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--signing-key" in err and str(tmp_path / "bad") in err


def test_a_signing_vehicle_answers_only_whoever_signs():
    """The simulated vehicle answers whoever last sent to it (as SITL does), but with a key only
    whoever last sent a correctly signed packet: a forger cannot divert its replies."""
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1, signing_key=KEY)
    try:
        link.wait_heartbeat(5.0)
        with Forger(("127.0.0.1", server.ports[0]), None) as unsigned, \
                Forger(("127.0.0.1", server.ports[0]), OTHER_KEY) as forged:
            for f in (unsigned, forged):
                f.sock.settimeout(0.5)
            time.sleep(0.3)
            assert link.state is LinkState.CONNECTED and link.age_s("HEARTBEAT") < 1.1
            for f in (unsigned, forged):
                with pytest.raises(socket.timeout):
                    f.sock.recv(1024)  # not one reply
        refused = server.vehicles[0].refused
        assert refused["unsigned"] > 10 and refused["signature"] > 10
        assert server.links[0].peer[1] == link.conn.port.getsockname()[1]  # still the GCS
    finally:
        link.close()
        server.stop()


def test_the_demo_simulator_signs_for_a_signed_fleet(tmp_path):
    from gcs.demo import sim_for_fleet

    fleet = load_fleet(signed_fleet(tmp_path, KEY))  # starts from telemetry: the simulator needs places
    fleet = dataclasses.replace(fleet, vehicles=[dataclasses.replace(v, start=(2.0 + 2 * k, 2.0))
                                                 for k, v in enumerate(fleet.vehicles)])
    server = sim_for_fleet(fleet, speedup=10.0).start()
    try:
        with FleetLinks(server.fleet) as fl:
            results = fl.connect(5.0)
            assert all(r.ok for r in results.values()), results  # the GCS refuses an unsigned uav1
            assert fl.links["uav1"].dropped.get("unsigned", 0) == 0
    finally:
        server.stop()


def _download_in_another_process(port: int, key: bytes) -> subprocess.CompletedProcess:
    """What a second `gcs` command does: a process of its own opens a signed link and reads the mission."""
    code = ("import sys; from gcs.link import VehicleLink; from gcs import protocol\n"
            f"link = VehicleLink('uav1', 'udpout:127.0.0.1:{port}', 1, signing_key=bytes.fromhex('{key.hex()}'))\n"
            "link.wait_heartbeat(5.0); print(len(protocol.download(link, timeout_s=0.5, retries=3))); link.close()\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_gcs_commands_one_after_another_share_one_signing_stream():
    # ArduPilot keeps 16 signing streams until it reboots and ignores any further one: a stream per
    # process would lock out the 17th command. Here the vehicle keeps one stream only.
    server = start_sim(1, speedup=10.0, signing_key=KEY, signing_streams=1)
    try:
        for _ in range(2):
            done = _download_in_another_process(server.ports[0], KEY)
            assert done.returncode == 0, done.stderr[-600:]
        assert server.vehicle(1).refused["streams full"] == 0
    finally:
        server.stop()


def test_a_vehicle_with_its_signing_streams_full_refuses_a_new_one():
    server = start_sim(1, speedup=10.0, signing_key=KEY, signing_streams=1)
    url = f"udpout:127.0.0.1:{server.ports[0]}"
    first = VehicleLink("uav1", url, 1, signing_key=KEY)
    # another stream of the same key, as another host's link id makes; a bare connection, so
    # that no packet goes out on the first link's stream before its link id is set
    second = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    second.setup_signing(KEY, sign_outgoing=True, link_id=SIGNING_LINK_ID % 255 + 1)
    try:
        first.wait_heartbeat(5.0)
        deadline = time.monotonic() + 2.0
        while server.vehicle(1).refused["streams full"] == 0 and time.monotonic() < deadline:
            second.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
            time.sleep(0.05)
        assert server.vehicle(1).refused["streams full"] > 0
        assert server.vehicle(1).refused["replayed"] == 0
    finally:
        first.close()
        second.close()
        server.stop()
