"""Every link can be recorded as a .tlog (MAVProxy's format: an 8-byte big-endian microsecond
UNIX time before each raw packet) that pymavlink reads back, both directions in it."""
from __future__ import annotations

import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs import protocol
from gcs.link import DROP_REASONS, VehicleLink
from gcs.operations import FleetLinks
from tests.simtools import start_sim
from tests.test_link_security import mission


def read_tlog(path):
    log = mavutil.mavlink_connection(str(path))
    out = []
    while True:
        m = log.recv_match()
        if m is None:
            return out
        out.append(m)


def test_a_recorded_tlog_holds_heartbeats_and_the_mission_both_ways(tmp_path):
    server = start_sim(1, speedup=10.0, readiness_s=1.0)
    items = mission(30)
    t0 = time.time()
    try:
        link = VehicleLink("uav1", f"udpout:127.0.0.1:{server.ports[0]}", 1, tlog_path=tmp_path / "uav1.tlog")
        try:
            link.wait_heartbeat(10.0)
            protocol.upload(link, items)
            protocol.verify(link, items)
        finally:
            link.close()
    finally:
        server.stop()
    path = tmp_path / "uav1.tlog"
    raw = path.read_bytes()
    (first_usec,) = struct.unpack(">Q", raw[:8])
    assert t0 - 1 < first_usec / 1e6 < time.time() + 1
    msgs = read_tlog(path)
    assert not [m for m in msgs if m.get_type() == "BAD_DATA"]
    kinds = {(m.get_srcSystem(), m.get_type()) for m in msgs}
    assert (1, "HEARTBEAT") in kinds and (255, "HEARTBEAT") in kinds  # the vehicle's and ours
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and t0 - 1 < stamps[0] <= stamps[-1] < time.time() + 1
    sent = {m.seq for m in msgs if m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == 255}
    read_back = {m.seq: m for m in msgs if m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == 1}
    assert sent == set(range(len(items))) and set(read_back) == set(range(len(items)))
    assert all(read_back[k].x == items[k].x and read_back[k].y == items[k].y for k in range(1, len(items)))
    assert any(m.get_type() == "MISSION_ACK" and m.get_srcSystem() == 1 and m.type == mav.MAV_MISSION_ACCEPTED
               for m in msgs)


def test_fleet_links_record_a_tlog_per_vehicle(tmp_path):
    import dataclasses

    from gcs.demo import DEMO_FLEET, sim_for_fleet
    from mission_io.fleet import load_fleet

    fleet = load_fleet(DEMO_FLEET)
    server = sim_for_fleet(dataclasses.replace(fleet, vehicles=fleet.vehicles[:2]), speedup=10.0).start()
    try:
        with FleetLinks(server.fleet, tmp_path / "tlogs") as fl:
            assert all(r.ok for r in fl.connect(10.0).values())
        with FleetLinks(server.fleet) as fl:  # no directory: no tlog
            fl.connect(10.0)
    finally:
        server.stop()
    assert sorted(p.name for p in (tmp_path / "tlogs").iterdir()) == ["uav1.tlog", "uav2.tlog"]
    for k in (1, 2):
        assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == k for m in read_tlog(tmp_path / "tlogs" /
                                                                                           f"uav{k}.tlog"))


@pytest.mark.slow
def test_cli_records_tlogs_and_status_shows_dropped_packets(tmp_path, capsys):
    import json

    from gcs.cli import main
    from gcs.demo import DEMO_FLEET, sim_for_fleet
    from mission_io.fleet import load_fleet
    from tests.test_gcs_e2e import _fleet_file

    server = sim_for_fleet(load_fleet(DEMO_FLEET), speedup=20.0).start()
    try:
        fleet_file = _fleet_file(tmp_path, server, keep=2)
        code = main(["plan-and-upload", "--fleet", fleet_file, "--tlog-dir", str(tmp_path / "tlogs")])
        out = capsys.readouterr().out
        assert code == 0, out
        assert "start: none in the missions (no start NAV_DELAY)" in out  # no hidden start, and it says so
        assert main(["status", "--fleet", fleet_file, "--json"]) == 0
        rows = json.loads(capsys.readouterr().out)
    finally:
        server.stop()
    assert sorted(p.name for p in (tmp_path / "tlogs").iterdir()) == ["uav1.tlog", "uav2.tlog"]
    for k in (1, 2):
        msgs = read_tlog(tmp_path / "tlogs" / f"uav{k}.tlog")
        assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == k for m in msgs)
        assert any(m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == k for m in msgs)
    for row, port in zip(rows, server.ports):
        assert row["dropped_packets"] == dict.fromkeys(DROP_REASONS, 0)
        assert row["peer"] == f"127.0.0.1:{port}"


@pytest.mark.slow
def test_status_json_of_a_vehicle_never_heard_is_strict_json(tmp_path, capsys):
    import json

    from gcs.cli import main
    from gcs.demo import DEMO_FLEET, sim_for_fleet
    from mission_io.fleet import load_fleet
    from tests.test_gcs_e2e import _fleet_file

    server = sim_for_fleet(load_fleet(DEMO_FLEET), speedup=20.0)  # never started: nobody answers
    fleet_file = _fleet_file(tmp_path, server, keep=1)
    assert main(["status", "--fleet", fleet_file, "--json", "--heartbeat-timeout", "0.2"]) == 3

    def no_infinity(name):
        raise AssertionError(f"{name} is not JSON")
    (row,) = json.loads(capsys.readouterr().out, parse_constant=no_infinity)
    assert not row["connected"] and row["heartbeat_age_s"] is None and row["state"] == "waiting"
