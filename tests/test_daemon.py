"""The daemon's JSON HTTP API, on loopback, in front of simulated vehicles (and of absent ones)."""
from __future__ import annotations

import dataclasses
import json
import socket
import time
import urllib.error
import urllib.request
from types import SimpleNamespace

import pytest

import gcs.daemon
import gcs.web.access
import gcs.station
import gcs.planning
from gcs.cli import main
from gcs.daemon import (
    DaemonThread,
    GroundStation,
    call,
    check_bind,
    create_app,
    follow_job,
    read_token,
)
from gcs.demo import DEMO_FLEET, sim_for_fleet
from gcs.errors import GcsError
from mission_io.fleet import load_fleet
from sim.link import Faults

TOKEN = "s3cret"


def request(url: str, method: str, path: str, body=None, token: str | None = TOKEN):
    """(HTTP status, decoded body) of one request, errors included."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, method=method, data=data,
                                 headers={"Content-Type": "application/json"} if data else {})
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=30) as resp:
            status, text, kind = resp.status, resp.read().decode(), resp.headers.get("content-type", "")
    except urllib.error.HTTPError as exc:
        status, text, kind = exc.code, exc.read().decode(), exc.headers.get("content-type", "")
    return status, json.loads(text) if "json" in kind else text


def finished(url: str, job: dict) -> dict:
    return follow_job(url, job, TOKEN, poll_s=0.05)


def two_vehicles():
    fleet = load_fleet(DEMO_FLEET)
    return dataclasses.replace(fleet, vehicles=fleet.vehicles[:2])


@pytest.fixture(scope="module")
def sim():
    server = sim_for_fleet(two_vehicles(), speedup=10.0).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def daemon(sim):
    station = GroundStation(sim.fleet)
    api = DaemonThread(create_app(station, token=TOKEN)).start()
    yield api.url
    api.stop()
    station.close()


@pytest.fixture(scope="module")
def offline():
    """A daemon whose vehicles never answer (nobody listens on their ports)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    fleet = two_vehicles()
    fleet = dataclasses.replace(fleet, vehicles=[dataclasses.replace(v, url=f"udpout:127.0.0.1:{s.getsockname()[1]}")
                                                 for v, s in zip(fleet.vehicles, socks)])
    for s in socks:
        s.close()
    station = GroundStation(fleet, heartbeat_timeout_s=0.1)
    api = DaemonThread(create_app(station, token=TOKEN)).start()
    yield api.url, station
    api.stop()
    station.close()


# --- the token ---------------------------------------------------------------------------------
def test_the_token_is_compared_in_constant_time(daemon, monkeypatch):
    seen = []
    real = gcs.web.access.hmac.compare_digest
    monkeypatch.setattr(gcs.web.access.hmac, "compare_digest", lambda a, b: seen.append((a, b)) or real(a, b))
    assert request(daemon, "GET", "/vehicles", token="s3creT")[0] == 401
    assert request(daemon, "GET", "/vehicles", token=None)[0] == 401
    assert request(daemon, "GET", "/vehicles")[0] == 200
    assert [pair for pair in seen if pair[1] == b"s3cret"] == [(b"s3creT", b"s3cret"), (b"s3cret", b"s3cret")]


def test_the_token_comes_from_the_environment_or_a_file_never_the_command_line(tmp_path, capsys):
    assert read_token(environ={}) is None
    assert read_token(environ={"GCS_DAEMON_TOKEN": "abc"}) == "abc"
    (tmp_path / "token").write_text("from-file\n")
    assert read_token(tmp_path / "token", environ={"GCS_DAEMON_TOKEN": "abc"}) == "from-file"
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(GcsError, match="empty"):
        read_token(tmp_path / "empty")
    with pytest.raises(GcsError, match="cannot read"):
        read_token(tmp_path / "absent")
    for argv in (["daemon", "--fleet", str(DEMO_FLEET), "--token", "t"],
                 ["status", "--fleet", str(DEMO_FLEET), "--daemon", "http://127.0.0.1:1", "--token", "t"]):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2 and "GCS_DAEMON_TOKEN or give --token-file" in capsys.readouterr().err


def test_binding_beyond_loopback_needs_a_token():
    check_bind("127.0.0.1", None)
    check_bind("localhost", None)
    with pytest.raises(GcsError, match="GCS_DAEMON_TOKEN"):
        check_bind("0.0.0.0", None)
    check_bind("0.0.0.0", "t")


def test_the_documentation_is_behind_the_token_and_documents_the_models(daemon, offline):
    for path in ("/docs", "/redoc", "/openapi.json"):
        assert request(daemon, "GET", path, token=None)[0] == 401
        assert request(daemon, "GET", path)[0] == 200
    schema = request(daemon, "GET", "/openapi.json")[1]
    assert {"JobOut", "JobProgress", "VehicleOut", "PlanRequest", "ErrorBody"} <= set(schema["components"]["schemas"])
    assert "202" in schema["paths"]["/plan"]["post"]["responses"]
    # on loopback without a token the documentation stays open
    open_api = DaemonThread(create_app(offline[1])).start()
    try:
        assert request(open_api.url, "GET", "/docs", token=None)[0] == 200
    finally:
        open_api.stop()


# --- status codes ----------------------------------------------------------------------------------
def test_conflicts_409_unknown_404_and_vehicles_that_are_down_502(offline, monkeypatch):
    url, station = offline
    monkeypatch.setattr(station, "plan", None)
    assert request(url, "POST", "/upload") == (409, {"detail": "no plan yet: POST /plan first"})
    assert request(url, "POST", "/start")[0] == 409
    assert request(url, "GET", "/mission")[0] == 409
    assert request(url, "POST", "/hold")[1]["detail"].startswith("no flight is running")
    assert request(url, "GET", "/jobs/plan-999")[0] == 404
    assert request(url, "GET", "/vehicles/nobody")[0] == 404
    status, job = request(url, "POST", "/plan", {"seed": 0})
    assert status == 202 and finished(url, job)["state"] == "done"
    assert request(url, "GET", "/files/nobody.plan")[0] == 404
    assert request(url, "POST", "/upload", {"vehicles": ["uav1", "nobody"]})[0] == 404
    for path in ("/upload", "/start"):
        status, body = request(url, "POST", path)
        assert status == 502 and "nothing sent" in body["detail"] and "vehicle 'uav1'" in body["detail"]
        assert "waiting (no HEARTBEAT yet" in body["detail"]


def test_bad_input_is_422_with_one_line(offline):
    url, _ = offline
    for body, says in (({"seed": "x"}, "body.seed: Input should be a valid integer"),
                       ({"sed": 1}, "body.sed: Extra inputs are not permitted"),
                       ({"time_limit_s": -1}, "body.time_limit_s: Input should be greater than 0")):
        status, answer = request(url, "POST", "/plan", body)
        assert status == 422 and isinstance(answer["detail"], str) and says in answer["detail"], answer


def test_a_task_the_planner_refuses_fails_the_job_with_422(offline, monkeypatch):
    url, station = offline
    fleet = station.fleet
    bad = dataclasses.replace(fleet, vehicles=[dataclasses.replace(fleet.vehicles[0], start=(0.05, 0.05)),
                                               *fleet.vehicles[1:]])
    monkeypatch.setattr(station, "fleet", bad)
    job = finished(url, request(url, "POST", "/plan")[1])
    assert job["state"] == "failed" and job["result"] is None
    assert job["error"]["status_code"] == 422 and job["error"]["vehicles"] == ["uav1"]
    assert "UAV 'uav1': start (0.050, 0.050) is in an obstacle" in job["error"]["detail"]


def test_a_planner_crash_is_a_failed_job_that_says_what_broke(offline, monkeypatch):
    url, station = offline

    def crash(*_args, **_kw):
        raise ZeroDivisionError("division by zero")
    monkeypatch.setattr(gcs.planning, "plan_fleet", crash)  # what the service plans with
    job = finished(url, request(url, "POST", "/plan")[1])
    assert job["error"] == {"status_code": 500, "vehicles": [],
                            "detail": "internal error in the plan job: ZeroDivisionError: division by zero"}
    monkeypatch.setattr(station, "vehicles", crash)  # and a request that breaks says so too
    assert request(url, "GET", "/vehicles") == (500, {"detail": "internal error in the request: ZeroDivisionError: "
                                                                "division by zero"})


# --- jobs ------------------------------------------------------------------------------------------
def test_plan_and_upload_are_jobs_with_progress_and_a_result(daemon):
    status, job = request(daemon, "POST", "/plan")
    assert status == 202 and job["job"].startswith("plan-") and job["state"] in ("queued", "running")
    job = finished(daemon, job)
    assert job["state"] == "done" and job["error"] is None
    stages = job["progress"]["stages"]
    assert stages[0] == "starting" and stages[-1] == "done"
    assert ["environment", "attach", "shortcuts", "hcbs", "cdps", "anytime", "straighten",
            "flyable and missions"] == stages[1:9]
    assert job["result"]["status"] == "solved" and job["result"]["missions_verified"]
    assert job["result"]["min_separation_m"] >= 0.5

    status, job = request(daemon, "POST", "/upload")
    assert status == 202 and job["kind"] == "upload"
    job = finished(daemon, job)
    assert job["state"] == "done", job["error"]
    progress = job["progress"]["vehicles"]
    assert set(progress) == {"uav1", "uav2"}
    assert all(p["state"] == "verified" and p["items_sent"] == p["items"] > 2 for p in progress.values())
    assert all(r["ok"] for r in job["result"]["vehicles"].values())
    assert job["job"] in [j["job"] for j in request(daemon, "GET", "/jobs")[1]]
    held = {n: {"holds_mission": True, "detail": None} for n in ("uav1", "uav2")}
    assert request(daemon, "GET", "/mission")[1] == held
    assert json.loads(request(daemon, "GET", "/files/uav1.plan")[1])["fileType"] == "Plan"
    assert request(daemon, "GET", "/files/uav1.waypoints")[1].startswith("QGC WPL 110")


def test_the_cli_follows_the_jobs_of_a_daemon(daemon, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GCS_DAEMON_TOKEN", TOKEN)
    assert main(["plan-and-upload", "--fleet", str(DEMO_FLEET), "--daemon", daemon]) == 0
    out = capsys.readouterr().out
    assert "plan: job plan-" in out and "  planning: hcbs" in out and "upload: job upload-" in out
    assert "  uav2: ok" in out and "missions_verified: True" in out
    monkeypatch.delenv("GCS_DAEMON_TOKEN")
    (tmp_path / "token").write_text(TOKEN + "\n")
    token_file = str(tmp_path / "token")
    assert main(["status", "--fleet", str(DEMO_FLEET), "--daemon", daemon, "--token-file", token_file]) == 0
    assert "  uav2: connected, STABILIZE, disarmed" in capsys.readouterr().out
    assert main(["status", "--fleet", str(DEMO_FLEET), "--daemon", daemon]) == 2  # no token
    assert "401" in capsys.readouterr().err


def test_status_through_the_daemon_shows_where_each_vehicle_is(daemon, sim, monkeypatch, capsys):
    monkeypatch.setenv("GCS_DAEMON_TOKEN", TOKEN)
    wait_for("positions", lambda: all(v["x_m"] is not None for v in call(daemon, "GET", "/vehicles", TOKEN)), 10)
    assert main(["status", "--fleet", str(DEMO_FLEET), "--daemon", daemon, "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    for v in sim.fleet.vehicles:
        row = rows[v.name]
        assert abs(row["x_m"] - v.start[0]) < 0.5 and abs(row["y_m"] - v.start[1]) < 0.5, row
        assert row["gps_fix"] >= 3 and row["battery_pct"] > 0 and row["heartbeat_age_s"] < 2.0
        assert row["schedule_error_m"] is None  # no flight, no schedule
        # the fields of the command's own status, made by the daemon's links
        assert row["gps_fix_name"] == "3D fix" and row["battery_v"] > 10 and row["ekf_ok"] is True
        assert row["lat_deg"] is not None and row["heading_deg"] is not None and row["start_distance_m"] < 0.5


def test_during_a_flight_a_vehicle_shows_how_far_it_is_off_its_schedule(offline, monkeypatch):
    _, station = offline
    views = {"uav1": SimpleNamespace(error_m=0.07), "uav2": SimpleNamespace(error_m=float("nan"))}
    monkeypatch.setattr(station, "flight", SimpleNamespace(supervisor=SimpleNamespace(views=views)))
    assert station.vehicle("uav1").schedule_error_m == 0.07
    assert station.vehicle("uav2").schedule_error_m is None  # not yet seen by the supervisor


def test_the_cli_names_the_vehicle_a_daemon_could_not_use(offline, monkeypatch, capsys):
    monkeypatch.setenv("GCS_DAEMON_TOKEN", TOKEN)
    assert main(["plan-and-upload", "--fleet", str(DEMO_FLEET), "--daemon", offline[0], "--start"]) == 4
    out = capsys.readouterr().out
    assert "missions_verified: True" in out
    assert "upload FAILED: " in out and "vehicle 'uav1' (udpout:127.0.0.1:" in out
    assert "waiting (no HEARTBEAT yet)" in out


# --- links, live ---------------------------------------------------------------------------------
def vehicle(url, name):
    return request(url, "GET", f"/vehicles/{name}")[1]


def wait_for(what: str, cond, timeout_s: float = 15.0):
    deadline = time.monotonic() + timeout_s
    while not (seen := cond()):
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s} s"
        time.sleep(0.1)
    return seen


@pytest.mark.slow
def test_a_vehicle_that_comes_up_late_is_admitted_and_a_silent_one_is_lost_with_its_age():
    server = sim_for_fleet(two_vehicles(), speedup=10.0).start()
    server.silence(2)  # uav2 comes up after the daemon has started
    station = GroundStation(server.fleet, heartbeat_timeout_s=0.3)
    api = DaemonThread(create_app(station, token=TOKEN)).start()
    url = api.url
    try:
        assert not station.startup["uav2"].ok
        server.set_faults(2, Faults())
        wait_for("uav2 connected", lambda: vehicle(url, "uav2")["state"] == "connected")
        assert vehicle(url, "uav2")["error"] is None and vehicle(url, "uav2")["connected"]
        assert finished(url, request(url, "POST", "/plan")[1])["state"] == "done"
        upload = finished(url, request(url, "POST", "/upload")[1])
        assert upload["state"] == "done" and set(upload["result"]["vehicles"]) == {"uav1", "uav2"}
        assert all(m["holds_mission"] for m in request(url, "GET", "/mission")[1].values())

        server.silence(1)
        lost = wait_for("uav1 lost", lambda: (v := vehicle(url, "uav1"))["state"] == "lost" and v)
        assert not lost["connected"] and lost["heartbeat_age_s"] >= 3.0
        assert lost["error"].startswith(f"vehicle 'uav1' ({lost['url']}): lost (no HEARTBEAT for ")
        status, body = request(url, "POST", "/upload")
        assert status == 502 and "vehicle 'uav1'" in body["detail"] and "lost" in body["detail"]
        held = request(url, "GET", "/mission")[1]
        assert held["uav2"]["holds_mission"] and not held["uav1"]["holds_mission"]
        assert "lost" in held["uav1"]["detail"]
    finally:
        api.stop()
        station.close()
        server.stop()


def test_a_link_that_could_not_be_opened_is_opened_when_it_can(monkeypatch):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))  # as a serial radio not plugged in yet: the link cannot be opened
    fleet = two_vehicles()
    fleet = dataclasses.replace(fleet, vehicles=[dataclasses.replace(fleet.vehicles[0],
                                                                     url=f"udpin:127.0.0.1:{taken.getsockname()[1]}")])
    station = GroundStation(fleet, heartbeat_timeout_s=0.1)
    try:
        monkeypatch.setattr(gcs.station, "REOPEN_EVERY_S", 0.0)
        v = station.vehicle("uav1")
        assert v.state == "unavailable" and "cannot open the link" in v.error, v.error
        taken.close()
        v = station.vehicle("uav1")
        assert v.state == "waiting" and v.error == f"vehicle 'uav1' ({v.url}): waiting (no HEARTBEAT yet)"
    finally:
        taken.close()
        station.close()


# --- a flight ------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.flight
def test_a_flight_is_a_job_and_abort_cancels_its_start():
    server = sim_for_fleet(two_vehicles(), speedup=5.0).start()
    station = GroundStation(server.fleet)
    api = DaemonThread(create_app(station)).start()  # loopback without a token
    url = api.url
    try:
        assert finished(url, call(url, "POST", "/plan"))["state"] == "done"
        assert finished(url, call(url, "POST", "/upload"))["state"] == "done"
        status, start = request(url, "POST", "/start", token=None)
        assert status == 202 and start["kind"] == "start"
        wait_for("take-off", lambda: call(url, "GET", "/flight")["state"] in ("taking off", "running", "failed"), 30)
        for path in ("/start", "/upload", "/plan"):  # one operation at a time
            status, body = request(url, "POST", path, token=None)
            assert status == 409 and body["detail"].startswith("a flight is"), body
        abort = call(url, "POST", "/abort")
        assert abort["flight"]["state"] == "aborted" and abort["flight"]["error"] == "aborted by the operator"
        job = finished(url, start)
        assert job["state"] == "failed" and job["error"]["status_code"] == 409
        assert job["progress"]["stage"] == "aborted" and job["progress"]["messages"]
        # landing in place, or disarmed on the ground (asked of the simulated vehicles themselves:
        # the GCS hears a new mode only with the next once-a-second HEARTBEAT)
        vehicles = [server.vehicle(v.sysid) for v in server.fleet.vehicles]
        wait_for("landing", lambda: all(v.mode == 9 or not v.armed for v in vehicles), 5)
    finally:
        api.stop()
        station.close()
        server.stop()


def test_a_job_asked_for_before_its_thread_has_run_says_it_is_queued():
    """Under load the job's thread may not have run when the request that made it answers: its
    progress is 'queued', not a 500 (a loaded CI run answered POST /plan with a validation error)."""
    import threading

    from gcs.daemon_models import job_out
    from gcs.jobs import JobBoard, JobKind

    go = threading.Event()
    board = JobBoard(classify=lambda exc, kind: None)
    job = board.submit(JobKind.PLAN, lambda j: go.wait(5.0))
    try:
        out = job_out(job)
        assert out.progress.stage == "queued"
    finally:
        go.set()
