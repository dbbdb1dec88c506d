"""Links that recover, replay protection that survives a restart, a dead TCP vehicle (issue 27).

On loopback, ports chosen free at run time: a simulated vehicle behind a radio bridge that
restarts with a new source port; signed packets captured, the ground station restarted, the
packets replayed; a TCP vehicle that dies and comes back; a serial device unplugged.
"""
from __future__ import annotations

import logging
import os
import select
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs import protocol
from gcs.errors import LinkError
from gcs.link import REPEER_SILENT_S, LinkState, VehicleLink, signing_timestamp_now, signing_timestamp_of
from gcs.signing_state import SigningMemory, key_id, state_dir
from sim.link import setup_signing
from tests.simtools import UdpPeer, start_sim
from tests.test_link_security import mission
from tests.test_serial_link import PtyBridge
from tests.test_signing import KEY, OTHER_KEY, Forger, heartbeat, read_tlog
from tests.test_sim_fleetfile import free_udp_ports


def wait_until(cond, timeout_s: float, what: str) -> float:
    """Seconds until ``cond()`` held; fails naming ``what`` after ``timeout_s``."""
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout_s, f"not within {timeout_s} s: {what}"
        time.sleep(0.02)
    return time.monotonic() - t0


class Bridge(UdpPeer):
    """A radio bridge (mavlink-router, a companion computer) between the vehicle and the GCS's
    udpin port: the vehicle's datagrams reach the GCS from the bridge's outward socket, the GCS's
    go back to the vehicle. ``restart`` gives the outward socket a new port, as a restarted
    bridge gets; ``paused`` drops everything (the vehicle falls silent). ``heard`` keeps the
    datagrams it carried to the GCS (as anyone on the radio's network can)."""

    def __init__(self, vehicle_port: int, gcs: tuple[str, int]):
        super().__init__()  # self.sock faces the vehicle
        self.vehicle, self.gcs, self.paused = ("127.0.0.1", vehicle_port), gcs, False
        self.out = self._outward()
        self.heard: list[bytes] = []

    @staticmethod
    def _outward() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        return s

    @property
    def address(self) -> tuple[str, int]:
        return self.out.getsockname()

    def restart(self) -> None:
        old, self.out = self.out, self._outward()
        old.close()

    def _run(self):
        while not self._stop.is_set():
            out = self.out
            try:
                ready, _, _ = select.select([self.sock, out], [], [], 0.05)
                if self.sock in ready:
                    data = self.sock.recv(65535)
                    if not self.paused:
                        out.sendto(data, self.gcs)
                        self.heard.append(data)
                if out in ready:
                    data = out.recv(65535)
                    if not self.paused:
                        self.sock.sendto(data, self.vehicle)
            except (OSError, ValueError):
                continue  # the outward socket was replaced under us

    def __exit__(self, *exc):
        super().__exit__(*exc)
        self.out.close()


class Replayer(UdpPeer):
    """Sends captured packets (raw bytes) to ``target`` every 10 ms, from an address of its own."""

    def __init__(self, target, packets: list[bytes]):
        super().__init__()
        self.target, self.packets, self.sent = target, packets, 0

    def _run(self):
        while not self._stop.is_set():
            for p in self.packets:
                self.sock.sendto(p, self.target)
                self.sent += 1
            self._stop.wait(0.01)


def bridged(key):
    """A simulated vehicle (system 1) behind a Bridge to a GCS udpin link, connected."""
    port = free_udp_ports(1)[0]
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=key)
    link = VehicleLink("uav1", f"udpin:127.0.0.1:{port}", 1, signing_key=key)
    bridge = Bridge(server.ports[0], ("127.0.0.1", port)).__enter__()
    server.links[0].peer = bridge.sock.getsockname()  # the vehicle sends to the bridge
    link.wait_heartbeat(5.0)
    assert link.peer == bridge.address
    return server, link, bridge


@pytest.fixture
def signed_bridge():
    server, link, bridge = bridged(KEY)
    try:
        yield server, link, bridge
    finally:
        bridge.__exit__()
        link.close()
        server.stop()


def test_a_signed_vehicle_back_from_a_new_port_is_admitted_and_answered_there(signed_bridge):
    server, link, bridge = signed_bridge
    old = link.peer
    bridge.restart()
    took = wait_until(lambda: link.peer == bridge.address, REPEER_SILENT_S + 3.0, "the new address admitted")
    assert link.peer != old and link.peer_changes == 1
    assert took >= REPEER_SILENT_S - 0.1  # not before its old address fell silent
    link.wait_heartbeat(2.0)
    items = mission(20)  # our packets go to the new address: the vehicle answers through it
    protocol.upload(link, items)
    protocol.verify(link, items)
    assert link.state is LinkState.CONNECTED
    assert not any(server.vehicles[0].refused.values())


def test_an_unsigned_vehicle_back_from_a_new_port_stays_refused_and_is_told():
    server, link, bridge = bridged(None)
    try:
        old = link.peer
        link.lost_after_s = 1.0
        bridge.restart()
        time.sleep(REPEER_SILENT_S + 1.0)
        assert link.peer == old and link.peer_changes == 0 and link.state is LinkState.LOST
        assert link.dropped["address"] > 0
        why = link.describe_state()
        assert why.startswith("lost (") and f"from 127.0.0.1:{bridge.address[1]} refused" in why, why
        assert "without signing a new address is not believed" in why, why
    finally:
        bridge.__exit__()
        link.close()
        server.stop()


def test_forgers_and_replays_from_new_addresses_take_no_silent_vehicle_s_place():
    """The vehicle falls silent (its bridge pauses); from new addresses come unsigned packets,
    packets signed with another key and the vehicle's own packets captured earlier: none of them
    becomes the vehicle, and the vehicle is heard again from its own address."""
    port = free_udp_ports(1)[0]
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    link = VehicleLink("uav1", f"udpin:127.0.0.1:{port}", 1, signing_key=KEY, lost_after_s=1.0)
    target = ("127.0.0.1", port)
    try:
        with Bridge(server.ports[0], target) as bridge:
            server.links[0].peer = bridge.sock.getsockname()
            link.wait_heartbeat(5.0)
            time.sleep(0.3)
            old = link.peer
            captured = list(bridge.heard)
            assert len(captured) > 5
            bridge.paused = True
            with Forger(target, None), Forger(target, OTHER_KEY), Replayer(target, captured) as replayer:
                time.sleep(REPEER_SILENT_S + 1.0)
                assert replayer.sent > 100
                assert (link.peer, link.peer_changes, link.state) == (old, 0, LinkState.LOST)
                assert link.dropped["unsigned"] > 0 and link.dropped["signature"] > 0
                assert link.dropped["replayed"] > 0
            bridge.paused = False
            link.wait_heartbeat(3.0)
            assert link.peer == old and link.state is LinkState.CONNECTED
    finally:
        link.close()
        server.stop()


# --- replay protection across a restart of the ground station ------------------------------
def _captured_then_restarted(tmp_path, state: str):
    """Signed packets of a simulated vehicle, captured by a GCS link's tlog; the link closed (the
    ground station stops) and the vehicle gone; a socket at the vehicle's address to replay from."""
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    port = server.ports[0]
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{port}", 1, signing_key=KEY, tlog_path=tmp_path / "t.tlog",
                       state_dir=tmp_path / state)
    try:
        link.wait_heartbeat(5.0)
        time.sleep(0.5)
    finally:
        link.close()
        server.stop()
    captured = [m.get_msgbuf() for m in read_tlog(tmp_path / "t.tlog") if m.get_srcSystem() == 1]
    assert any(m.get_type() == "HEARTBEAT" for m in read_tlog(tmp_path / "t.tlog") if m.get_srcSystem() == 1)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", port))
    return captured, vehicle, f"udpout:127.0.0.1:{port}"


def _replay(link: VehicleLink, vehicle: socket.socket, packets: list[bytes]) -> None:
    target = ("127.0.0.1", link.conn.port.getsockname()[1])
    for p in packets:
        vehicle.sendto(p, target)
    time.sleep(0.3)


def test_packets_accepted_before_a_restart_are_refused_after_it(tmp_path):
    captured, vehicle, url = _captured_then_restarted(tmp_path, "state")
    try:
        link = VehicleLink("uav1", url, 1, signing_key=KEY, state_dir=tmp_path / "state")
        try:
            _replay(link, vehicle, captured)
            assert link.state is LinkState.WAITING and link.telemetry.last_heartbeat is None
            assert link.dropped["replayed"] == len(captured), link.dropped
            fresh = mav.MAVLink(None, srcSystem=1, srcComponent=1)
            setup_signing(fresh, KEY, {})  # the vehicle itself, signing on: a timestamp of now
            _replay(link, vehicle, [heartbeat().pack(fresh) for _ in range(3)])
            assert link.state is LinkState.CONNECTED
            assert link.dropped["replayed"] == len(captured)
        finally:
            link.close()
        # the control: a ground station without that state takes the same replay (MAVLink's minute)
        blank = VehicleLink("uav1", url, 1, signing_key=KEY, state_dir=tmp_path / "blank")
        try:
            _replay(blank, vehicle, captured)
            assert blank.state is LinkState.CONNECTED and blank.dropped["replayed"] == 0
        finally:
            blank.close()
    finally:
        vehicle.close()


def test_the_state_file_names_the_key_by_a_hash_and_holds_no_key(tmp_path):
    _captured_then_restarted(tmp_path, "state")[1].close()
    files = list((tmp_path / "state").rglob("*.json"))
    assert [f.name for f in files] == [f"{key_id(KEY)}.json"]
    data = files[0].read_bytes()
    assert KEY not in data and KEY.hex().encode() not in data
    streams, sent = SigningMemory(KEY, tmp_path / "state").load()
    assert any(system == 1 for _, system, _ in streams) and sent > 0


def test_a_running_link_saves_its_state_every_second_not_only_when_it_closes(tmp_path):
    """What a crash (no close) would lose is the last second."""
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1, signing_key=KEY, state_dir=tmp_path)
    try:
        link.wait_heartbeat(5.0)
        memory = SigningMemory(KEY, tmp_path)
        wait_until(lambda: memory.path.exists() and any(s == 1 for _, s, _ in memory.load()[0]), 3.0, "a first save")
        first = max(t for (_, s, _), t in memory.load()[0].items() if s == 1)
        wait_until(lambda: max(t for (_, s, _), t in memory.load()[0].items() if s == 1) > first, 3.0, "a later save")
    finally:
        link.close()
        server.stop()


def test_our_own_signing_timestamps_never_go_back_across_a_restart(tmp_path, monkeypatch):
    """The machine's clock is set back an hour between two runs: the second run still signs
    with timestamps newer than the first one's (else the vehicle refuses it as a replay)."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(3.0)
    url = f"udpout:127.0.0.1:{listener.getsockname()[1]}"

    def newest_sent(link) -> int:
        """The newest timestamp of what ``link`` sent in 1.5 s (its heartbeats, once a second)."""
        newest, mine = -1, link.conn.port.getsockname()[1]
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            data, addr = listener.recvfrom(65535)
            if addr[1] == mine:
                newest = max(newest, signing_timestamp_of(data))
        assert newest > 0, "the link sent nothing"
        return newest

    try:
        first = VehicleLink("uav1", url, 1, signing_key=KEY, state_dir=tmp_path)
        before = newest_sent(first)
        first.close()
        real_time = time.time
        monkeypatch.setattr(time, "time", lambda: real_time() - 3600.0)
        assert signing_timestamp_now() < before
        second = VehicleLink("uav1", url, 1, signing_key=KEY, state_dir=tmp_path)
        try:
            after = newest_sent(second)
        finally:
            second.close()
        assert after > before
    finally:
        listener.close()


def test_a_damaged_state_file_is_one_line_naming_it_and_the_vehicle(tmp_path):
    path = SigningMemory(KEY, tmp_path).path
    path.parent.mkdir(parents=True)
    path.write_text('{"version": 1, "sent": "soon", "streams": {}}')
    with pytest.raises(LinkError) as err:
        VehicleLink("uav1", f"udpout:127.0.0.1:{free_udp_ports(1)[0]}", 1, signing_key=KEY, state_dir=tmp_path)
    text = str(err.value)
    assert "\n" not in text and "uav1" in text and str(path) in text and "damaged" in text, text


def test_an_unwritable_state_folder_is_one_warning_and_the_link_works(tmp_path, caplog):
    blocked = tmp_path / "blocked"
    blocked.write_text("a file where the folder should be")
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=KEY)
    try:
        with caplog.at_level(logging.WARNING, logger="gcs.link"):
            link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1, signing_key=KEY,
                               state_dir=blocked)
            try:
                link.wait_heartbeat(5.0)
                time.sleep(2.2)  # two saves tried
            finally:
                link.close()
    finally:
        server.stop()
    warnings = [r.getMessage() for r in caplog.records if "signing state" in r.getMessage()]
    assert len(warnings) == 1 and "uav1" in warnings[0] and str(blocked) in warnings[0], warnings


def test_the_state_folder_follows_the_environment(tmp_path):
    assert state_dir({"LRCG_GCS_STATE_DIR": str(tmp_path)}) == tmp_path
    assert state_dir({"XDG_STATE_HOME": str(tmp_path)}) == tmp_path / "lrcg-gcs"
    assert state_dir({"XDG_STATE_HOME": "relative"}).parts[-3:] == (".local", "state", "lrcg-gcs")
    assert state_dir().is_relative_to(os.environ["LRCG_GCS_STATE_DIR"])  # the tests never write the real home


# --- a TCP vehicle that dies --------------------------------------------------------------
class TcpVehicle:
    """A TCP server on loopback that accepts one GCS and sends it HEARTBEATs of system 1 every
    0.1 s until ``die`` closes the connection and stops listening."""

    def __init__(self, port: int = 0):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", port))
        self.listener.listen(1)
        self.listener.settimeout(5.0)
        self.port = self.listener.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        try:
            conn, _ = self.listener.accept()
        except OSError:
            return
        codec = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        with conn:
            conn.settimeout(0.05)
            while not self._stop.is_set():
                try:
                    conn.sendall(heartbeat().pack(codec))
                    conn.recv(4096)  # what the GCS says is read away
                except socket.timeout:
                    pass
                except OSError:
                    return
                self._stop.wait(0.1)

    def die(self):
        self._stop.set()
        try:
            self.listener.shutdown(socket.SHUT_RDWR)  # wakes an accept() waiting in the thread (close alone does not)
        except OSError:
            pass
        self.listener.close()
        self._thread.join(2.0)


PYMAVLINK_NOISE = ("Connection refused", "Attempting reconnect", "EOF on TCP", "sleeping", "Traceback")


def test_a_dead_tcp_vehicle_is_lost_quietly_and_the_link_closes(capfd, caplog):
    vehicle = TcpVehicle()
    hooked = []
    old_hook, threading.excepthook = threading.excepthook, hooked.append
    try:
        with caplog.at_level(logging.INFO, logger="gcs.link"):
            link = VehicleLink("uav1", f"tcp:127.0.0.1:{vehicle.port}", 1, lost_after_s=1.0)
            link.wait_heartbeat(5.0)
            vehicle.die()
            wait_until(lambda: link.state is LinkState.LOST, 3.0, "the link lost")
            time.sleep(2.0)  # it dials again meanwhile, and is refused
            assert link.describe_state().startswith("lost (no HEARTBEAT for")
            t0 = time.monotonic()
            link.close()
            assert time.monotonic() - t0 < 2.5
    finally:
        threading.excepthook = old_hook
    out, err = capfd.readouterr()
    assert not [w for w in PYMAVLINK_NOISE if w in out + err], (out, err)
    assert hooked == []
    ended = [r for r in caplog.records if "ended" in r.getMessage()]
    assert len(ended) == 1, [r.getMessage() for r in caplog.records]  # one line, not one per try


def test_a_tcp_vehicle_that_comes_back_is_connected_again(capfd):
    vehicle = TcpVehicle()
    link = VehicleLink("uav1", f"tcp:127.0.0.1:{vehicle.port}", 1, lost_after_s=1.0)
    try:
        link.wait_heartbeat(5.0)
        vehicle.die()
        wait_until(lambda: link.state is LinkState.LOST, 3.0, "the link lost")
        again = TcpVehicle(vehicle.port)
        try:
            link.wait_heartbeat(6.0)  # the redial waits are at most TCP_REDIAL_S[1]
            assert link.state is LinkState.CONNECTED
        finally:
            again.die()
    finally:
        link.close()
    out, err = capfd.readouterr()
    assert not [w for w in PYMAVLINK_NOISE if w in out + err], (out, err)


def test_a_tcp_vehicle_that_is_not_there_fails_at_once_without_noise(capfd):
    gone = TcpVehicle()  # a free port, then closed: nobody listens
    gone.die()
    port = gone.port
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=r"vehicle 'uav1' \(tcp:.*\): cannot open the link"):
        VehicleLink("uav1", f"tcp:127.0.0.1:{port}", 1)
    assert time.monotonic() - t0 < 1.0
    out, err = capfd.readouterr()
    assert not [w for w in PYMAVLINK_NOISE if w in out + err], (out, err)


# --- reader loops back off ----------------------------------------------------------------
def test_a_serial_device_unplugged_is_retried_backing_off_not_spinning(caplog):
    server = start_sim(1, speedup=10.0, readiness_s=1e6)
    try:
        bridge = PtyBridge(server.ports[0]).__enter__()
        link = VehicleLink("uav1", f"serial:{bridge.device}:57600", 1)
        try:
            link.wait_heartbeat(5.0)
            with caplog.at_level(logging.DEBUG, logger="gcs.link"):
                bridge.__exit__()  # the radio is unplugged: every read fails
                time.sleep(2.0)
                errors = [r for r in caplog.records if "read error" in r.getMessage()]
        finally:
            link.close()
    finally:
        server.stop()
    assert 1 <= len(errors) <= 12, len(errors)  # 0.05, 0.1, 0.2 ... 1 s apart; a spinning loop logs thousands
