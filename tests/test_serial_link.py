"""Serial links (``serial:DEVICE:BAUD``, pymavlink through pyserial), tested on a pseudo-terminal
pair whose other end is bridged to the simulator: no hardware."""
from __future__ import annotations

import os
import select
import tty

import pytest

from gcs import protocol
from gcs.errors import LinkError
from gcs.link import LinkState, VehicleLink
from tests.simtools import UdpPeer, start_sim
from tests.test_link_security import mission

KEY = bytes(range(1, 33))


class PtyBridge(UdpPeer):
    """The far end of a pseudo-terminal, as a telemetry radio would be: bytes from the terminal
    go to the vehicle's UDP port, datagrams from the vehicle go into the terminal."""

    def __init__(self, vehicle_port: int):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo or line editing (pyserial sets this too, once it opens the device)
        self.device = os.ttyname(self.slave)
        super().__init__()
        self.vehicle = ("127.0.0.1", vehicle_port)

    def _run(self):
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self.sock], [], [], 0.05)
            try:
                if self.master in ready:
                    self.sock.sendto(os.read(self.master, 4096), self.vehicle)
                if self.sock in ready:
                    os.write(self.master, self.sock.recv(65535))
            except OSError:
                return  # the terminal closed

    def __exit__(self, *exc):
        super().__exit__(*exc)
        os.close(self.master)
        os.close(self.slave)


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_a_mission_is_uploaded_and_verified_over_a_serial_link(key):
    server = start_sim(1, speedup=10.0, readiness_s=1e6, signing_key=key)
    try:
        with PtyBridge(server.ports[0]) as bridge:
            link = VehicleLink("uav1", f"serial:{bridge.device}:57600", 1, signing_key=key)
            try:
                assert link.state is LinkState.WAITING or link.state is LinkState.CONNECTED
                link.wait_heartbeat(5.0)
                items = mission(30)
                protocol.upload(link, items)
                protocol.verify(link, items)
                assert link.state is LinkState.CONNECTED and link.peer is None  # no addresses on a wire
                assert not any(link.dropped.values()), link.dropped
            finally:
                link.close()
    finally:
        server.stop()
    assert not any(server.vehicles[0].refused.values())


def test_a_serial_device_that_is_not_there_is_a_link_error(tmp_path):
    with pytest.raises(LinkError, match=r"vehicle 'uav1' \(serial:.*\): cannot open the link"):
        VehicleLink("uav1", f"serial:{tmp_path / 'ttyUSB9'}:57600", 1)


@pytest.mark.parametrize("url,what", [
    ("serial:ttyUSB0:57600", "absolute device path"),
    ("serial:/dev/ttyUSB0:12345", "not a standard rate"),
    ("compute:evil", "unknown scheme"),
    ("udpout:127.0.0.1:99999", "port 1-65535"),
])
def test_a_bad_url_is_a_link_error_before_anything_is_opened(url, what):
    with pytest.raises(LinkError, match=f"vehicle 'uav1' .*{what}"):
        VehicleLink("uav1", url, 1)
