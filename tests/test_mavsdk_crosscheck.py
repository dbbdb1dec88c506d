"""MAVSDK, an independent MAVLink stack, imports our .plan files and yields the same items."""
from __future__ import annotations

import socket
import threading
import time

import pytest

from mission_io.plan_file import write_plan

from .test_mission_io import sample_mission

mavsdk = pytest.importorskip("mavsdk")


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class HeartbeatSource:
    """A minimal ArduCopter-looking heartbeat on loopback, so that MAVSDK discovers a system."""

    def __init__(self, port: int):
        from pymavlink.dialects.v20 import ardupilotmega as mav

        self.port, self.mav = port, mav
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        mav = self.mav
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        while not self.stop.is_set():
            msg = link.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                        mav.MAV_STATE_STANDBY)
            sock.sendto(msg.pack(link), ("127.0.0.1", self.port))
            time.sleep(0.1)
        sock.close()

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2)


def test_mavsdk_imports_our_plan_with_the_same_items(tmp_path):
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw

    mission = sample_mission()
    write_plan(tmp_path / "a.plan", mission)
    port = free_udp_port()
    with HeartbeatSource(port):
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS
            system = sdk.first_autopilot(10.0)
            assert system is not None, "MAVSDK did not discover the heartbeat source"
            data = MissionRaw(system).import_qgroundcontrol_mission(str(tmp_path / "a.plan"))
        finally:
            sdk.destroy()
    items = data.mission_items
    assert len(items) == len(mission.items)
    # item 0: MAVSDK rebuilds home from plannedHomePosition
    assert (items[0].x, items[0].y) == (mission.items[0].x, mission.items[0].y)
    assert items[0].z == pytest.approx(mission.items[0].z)
    for ours, theirs in zip(mission.items[1:], items[1:]):
        assert (theirs.seq, theirs.command, theirs.frame, theirs.autocontinue) == \
            (ours.seq, ours.command, ours.frame, ours.autocontinue)
        assert (theirs.x, theirs.y) == (ours.x, ours.y)
        for a, b in zip((theirs.param1, theirs.param2, theirs.param3, theirs.param4, theirs.z),
                        (ours.param1, ours.param2, ours.param3, ours.param4, ours.z)):
            assert (a != a and b != b) or a == pytest.approx(b, rel=1e-6, abs=1e-6)
