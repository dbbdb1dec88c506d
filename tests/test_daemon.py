"""The daemon's JSON HTTP API, on loopback, in front of simulated vehicles."""
from __future__ import annotations

import dataclasses
import json

import pytest

from gcs.daemon import DaemonThread, GroundStation, call, check_bind, create_app
from gcs.demo import DEMO_FLEET, sim_for_fleet
from gcs.errors import GcsError
from mission_io.fleet import load_fleet


@pytest.fixture(scope="module")
def daemon():
    fleet = load_fleet(DEMO_FLEET)
    server = sim_for_fleet(dataclasses.replace(fleet, vehicles=fleet.vehicles[:4]), speedup=10.0).start()
    station = GroundStation(server.fleet)
    api = DaemonThread(create_app(station, token="s3cret")).start()
    yield api.url
    api.stop()
    station.close()
    server.stop()


def test_requests_without_the_token_are_refused(daemon):
    with pytest.raises(GcsError, match="401"):
        call(daemon, "GET", "/vehicles")


def test_vehicles_plan_upload_mission_files(daemon):
    vehicles = call(daemon, "GET", "/vehicles", "s3cret")
    assert [v["name"] for v in vehicles] == [f"uav{i}" for i in range(1, 5)] and all(v["connected"] for v in vehicles)
    with pytest.raises(GcsError, match="409: no plan yet"):
        call(daemon, "POST", "/upload", "s3cret")
    plan = call(daemon, "POST", "/plan", "s3cret")
    assert plan["status"] == "solved" and plan["min_separation_m"] >= 0.5
    up = call(daemon, "POST", "/upload", "s3cret")
    assert all(r["ok"] for r in up.values())
    status = call(daemon, "GET", "/mission", "s3cret")
    assert all(status[f"uav{i}"]["holds_mission"] for i in range(1, 5))
    doc = json.loads(call(daemon, "GET", "/files/uav1.plan", "s3cret"))
    assert doc["fileType"] == "Plan"
    assert call(daemon, "GET", "/files/uav1.waypoints", "s3cret").startswith("QGC WPL 110")
    with pytest.raises(GcsError, match="404"):
        call(daemon, "GET", "/files/nobody.plan", "s3cret")
    with pytest.raises(GcsError, match="409: no flight is running"):
        call(daemon, "POST", "/hold", "s3cret")
    assert call(daemon, "GET", "/flight", "s3cret")["state"] == "idle"


def test_cli_talks_to_the_daemon(daemon, capsys):
    from gcs.cli import main

    assert main(["status", "--fleet", str(DEMO_FLEET), "--daemon", daemon, "--token", "s3cret"]) == 0
    assert "uav4" in capsys.readouterr().out


def test_binding_beyond_loopback_needs_a_token():
    check_bind("127.0.0.1", None)
    with pytest.raises(GcsError, match="give a --token"):
        check_bind("0.0.0.0", None)
    check_bind("0.0.0.0", "t")


def test_abort_through_the_api_cancels_a_start_in_progress():
    import time

    fleet = load_fleet(DEMO_FLEET)
    server = sim_for_fleet(dataclasses.replace(fleet, vehicles=fleet.vehicles[:2]), speedup=5.0).start()
    station = GroundStation(server.fleet)
    api = DaemonThread(create_app(station)).start()
    try:
        call(api.url, "POST", "/plan")
        call(api.url, "POST", "/upload")
        assert call(api.url, "POST", "/start")["state"] in ("idle", "checking")
        deadline = time.monotonic() + 30
        while call(api.url, "GET", "/flight")["state"] not in ("taking off", "running", "failed"):
            assert time.monotonic() < deadline, "the flight never took off"
            time.sleep(0.05)
        with pytest.raises(GcsError, match="409: a flight is"):
            call(api.url, "POST", "/upload")  # no mission re-upload while a flight runs
        status = call(api.url, "POST", "/abort")
        assert status["state"] == "aborted" and status["error"] == "aborted by the operator"
        # landing in place, or disarmed on the ground (asked of the simulated vehicles themselves:
        # the GCS hears a new mode only with the next once-a-second HEARTBEAT)
        deadline = time.monotonic() + 5
        vehicles = [server.vehicle(v.sysid) for v in server.fleet.vehicles]
        while not all(v.mode == 9 or not v.armed for v in vehicles):
            assert time.monotonic() < deadline, [(v.mode, v.armed) for v in vehicles]
            time.sleep(0.05)
    finally:
        api.stop()
        station.close()
        server.stop()
