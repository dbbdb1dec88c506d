"""The ground station end to end over loopback: plan -> upload -> verify -> start -> fly."""
from __future__ import annotations

import re
import time

import pytest

from gcs.demo import DEMO_FLEET, fly, sim_for_fleet
from gcs.operations import FleetLinks
from gcs.planning import plan_fleet
from mission_io.fleet import load_fleet
from sim.flightlog import arrival_time, min_separation, read_log
from sim.link import Faults

from .test_mavsdk_crosscheck import free_udp_port as free_port

#: The arrival-time bound: a copter accelerating at 2.5 m/s^2 loses v / (2 a) = 0.2 s at each
#: start from rest and at each whole-second hold it starts inside the waypoint radius; the
#: schedule keeper wins most of it back at +-30 % speed. Paths with several waits and corners
#: end up within about a second; 2 s leaves room for a slow test machine.
ARRIVAL_BOUND_S = 2.0


@pytest.fixture(scope="module")
def fleet():
    return load_fleet(DEMO_FLEET)


@pytest.fixture(scope="module")
def plan(fleet):
    return plan_fleet(fleet)


def test_eight_vehicles_fly_the_plan_apart_and_on_time(fleet, plan, tmp_path):
    # 5x: the schedule keeper closes its loop over real sockets and threads; much faster than
    # that (on a loaded 2-core machine) and its latency, in vehicle seconds, grows larger than
    # the errors it corrects
    server = sim_for_fleet(fleet, speedup=5.0).start()
    try:
        sim_fleet = server.fleet
        with FleetLinks(sim_fleet) as fl:
            assert all(r.ok for r in fl.connect(10.0).values())
            up = fl.upload_and_verify(plan.missions)
            assert all(r.ok for r in up.values()), [r.error for r in up.values() if not r.ok]
            t0, started, _ = fly(fl, dict(plan.missions), server)
            assert all(r.ok for r in started.values()), [r.error for r in started.values() if not r.ok]
        logs = [read_log(p) for p in server.write_logs(tmp_path)]
    finally:
        server.stop()
    d, *_ = min_separation(logs)
    assert d >= fleet.d_min_m, f"flown separation {d:.3f} m is below d_min"
    t0_sim = t0 - server.clock.start_utc_s
    planned = {p.name: p for p in plan.solution.paths}
    for v, lg in zip(fleet.vehicles, logs):
        arr = arrival_time(lg, v.goal, 0.1)
        assert arr is not None, f"{v.name} did not reach its goal"
        assert abs(arr - t0_sim - planned[v.name].arrival_s) <= ARRIVAL_BOUND_S, v.name
        assert not lg.armed[-1], f"{v.name} landed and disarmed"


def test_uploads_verify_through_lossy_duplicating_links(fleet, plan):
    faults = {v.sysid: Faults(loss=0.2, duplicate=0.2) for v in fleet.vehicles}
    server = sim_for_fleet(fleet, speedup=20.0, faults=faults).start()
    try:
        with FleetLinks(server.fleet) as fl:
            assert all(r.ok for r in fl.connect(15.0).values())
            up = fl.upload_and_verify(plan.missions)
            assert all(r.ok for r in up.values()), [r.error for r in up.values() if not r.ok]
    finally:
        server.stop()


def test_a_vehicle_that_never_answers_is_named_and_the_others_carry_on(fleet, plan):
    import dataclasses

    server = sim_for_fleet(fleet, speedup=20.0).start()
    try:
        silent = free_port()
        vehicles = [dataclasses.replace(v, url=f"udpout:127.0.0.1:{silent}") if v.name == "uav3" else v
                    for v in server.fleet.vehicles]
        with FleetLinks(dataclasses.replace(server.fleet, vehicles=vehicles)) as fl:
            res = fl.connect(2.0)
            assert not res["uav3"].ok
            assert re.search(rf"vehicle 'uav3' \(udpout:127.0.0.1:{silent}\): no HEARTBEAT", res["uav3"].error)
            others = {n: m for n, m in plan.missions.items() if n != "uav3"}
            up = fl.upload_and_verify(others)
            assert all(r.ok for r in up.values())
    finally:
        server.stop()


def test_a_rebooted_vehicle_is_detected_and_reuploaded(fleet, plan):
    server = sim_for_fleet(fleet, speedup=20.0).start()
    try:
        with FleetLinks(server.fleet) as fl:
            fl.connect(10.0)
            assert all(r.ok for r in fl.upload_and_verify(plan.missions).values())
            server.reboot(3)
            time.sleep(0.3)
            name = server.fleet.vehicles[2].name
            why = fl.holds_mission(name, plan.missions[name])
            assert why is not None and "items on the vehicle" in why
            assert fl.holds_mission("uav1", plan.missions["uav1"]) is None
            assert fl.upload_and_verify({name: plan.missions[name]})[name].ok
            assert fl.holds_mission(name, plan.missions[name]) is None
    finally:
        server.stop()


def _fleet_file(tmp_path, server) -> str:
    text = DEMO_FLEET.read_text()
    text = text.replace('map = "scenario1.yaml"', f'map = "{DEMO_FLEET.with_name("scenario1.yaml")}"')
    for v, port in zip(server.fleet.vehicles, server.ports):
        text = re.sub(rf'url = "udpout:127.0.0.1:{14560 + v.sysid - 1}"', f'url = "udpout:127.0.0.1:{port}"', text)
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    return str(path)


def test_cli_plan_and_upload_against_the_simulator(fleet, tmp_path, capsys):
    from gcs.cli import main

    server = sim_for_fleet(fleet, speedup=20.0).start()
    try:
        code = main(["plan-and-upload", "--fleet", _fleet_file(tmp_path, server), "--export", str(tmp_path / "plans")])
    finally:
        server.stop()
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.count("holds the verified mission") == 8
    assert "minimum separation" in out and "planning time" in out
    assert len(list((tmp_path / "plans").glob("*.plan"))) == 8


def test_cli_bad_fleet_file_is_one_line(tmp_path, capsys):
    from gcs.cli import main

    bad = tmp_path / "fleet.toml"
    bad.write_text(DEMO_FLEET.read_text().replace("sysid = 3", "sysid = 0"))
    assert main(["export", "--fleet", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "fleet.toml" in err and "'uav3': sysid" in err and "Traceback" not in err


def test_cli_export_waypoints(tmp_path):
    from gcs.cli import main

    assert main(["export", "--fleet", str(DEMO_FLEET), "--format", "waypoints", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.waypoints")) == [f"uav{i}.waypoints" for i in range(1, 9)]


def test_a_start_from_telemetry_is_the_vehicles_position(fleet, tmp_path, capsys):
    from gcs.cli import main

    server = sim_for_fleet(fleet, speedup=10.0).start()
    try:
        path = _fleet_file(tmp_path, server)
        text = open(path).read()
        first_start = re.search(r'start = \[[^\]]+\]', text).group(0)
        open(path, "w").write(text.replace(first_start, 'start = "telemetry"', 1))
        code = main(["plan-and-upload", "--fleet", path])
        out = capsys.readouterr().out
        assert code == 0, out
        assert out.count("holds the verified mission") == 8
    finally:
        server.stop()
