"""The simulator's geofence (sim/fence.py) as ArduCopter keeps and enforces it, uploaded and read
back with the ground station's own mission protocol (mission_type FENCE)."""
from __future__ import annotations

import time

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs import protocol
from gcs.link import VehicleLink
from mission_io.items import fence_items
from sim.fence import inside

from .simtools import HOME, client, guided_takeoff, start_sim

FENCE = mav.MAV_MISSION_TYPE_FENCE
VELOCITY_ONLY = 0xDC7


@given(st.floats(-5, 15), st.floats(-5, 15))
def test_a_point_is_inside_a_square_exactly_when_its_coordinates_are(x, y):
    square = [0j, 10 + 0j, 10 + 10j, 10j]
    if min(abs(x), abs(x - 10), abs(y), abs(y - 10)) < 1e-9:
        return  # on the border either answer is right
    assert inside(complex(x, y), square) == (0 < x < 10 and 0 < y < 10)


def square_around_home(half_m: float):
    corners = [(-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)]
    return [tuple(map(float, pymap3d.enu2geodetic(e, n, 0.0, *HOME)[:2])) for e, n in corners]


def test_a_fence_uploaded_and_read_back_and_a_breach_brakes_the_vehicle():
    """A 10 m square fence round home, uploaded with the ground station's protocol (FENCE) and
    read back item by item; FENCE_ENABLE 1, ACTION 4 (brake): a vehicle flown out east at 2 m/s
    in GUIDED says 'Polygon fence breached' and is in BRAKE just past the fence; the mission is untouched."""
    sim = start_sim(1, speedup=10.0, readiness_s=0.5)
    link = VehicleLink("uav1", f"udpout:127.0.0.1:{sim.ports[0]}", 1)
    try:
        link.wait_heartbeat(10.0)
        items = fence_items(square_around_home(5.0))
        protocol.upload(link, items, mission_type=FENCE)
        protocol.verify(link, items, mission_type=FENCE)
        assert len(protocol.download(link)) == 1, "the mission (home only) is not the fence"
        for name, value in (("FENCE_TYPE", 5), ("FENCE_ACTION", 4), ("FENCE_ALT_MAX", 10), ("FENCE_ENABLE", 1)):
            protocol.set_param(link, name, value)
        c = client(sim.ports[0], streams_hz=None)
        guided_takeoff(c, 3.0)
        deadline = time.monotonic() + 10.0
        while sim.vehicle(1).mode.name == "GUIDED" and time.monotonic() < deadline:
            c.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0,
                                                     0, 2.0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.1 / sim.clock.speedup)
        v = sim.vehicle(1)
        assert v.mode.name == "BRAKE"
        texts, deadline = [], time.monotonic() + 3.0
        while "Polygon fence breached" not in texts and time.monotonic() < deadline:
            msg = c.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)  # the vehicle answers its last GCS
            if msg is not None:
                texts.append(msg.text)
        assert "Polygon fence breached" in texts, texts
        east = v.here().real
        assert 5.0 <= east <= 6.5, east  # caught at the fence, not further than a brake from it
        assert v.fence.breached
    finally:
        link.close()
        sim.stop()


def test_a_disabled_fence_does_nothing():
    sim = start_sim(1, speedup=10.0, readiness_s=0.5)
    try:
        v = sim.vehicle(1)
        v.fence.items = [(0, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, 0, 0, int(a * 1e7), int(b * 1e7), 0)
                         for a, b in square_around_home(1.0)]
        v.armed, v.landed = True, False
        v.state.pos[:] = np.array([50.0, 0.0, 3.0])
        v.fence.check()
        assert not v.fence.breached
        v.params.set("FENCE_ENABLE", 1)
        v.fence.check()
        assert v.fence.breached
    finally:
        sim.stop()


@pytest.mark.parametrize("n", [0, 1, 2])
def test_a_fence_needs_three_vertices(n):
    with pytest.raises(ValueError, match="at least 3 vertices"):
        fence_items([(47.0, 8.0)] * n)
