"""The daemon's front door (gcs.web.access.Guard) against a real daemon on loopback: a DNS
rebinding page is refused, every route answers only its own host names (and the operator's),
the token is checked before a body is read, and bodies are capped."""
from __future__ import annotations

import dataclasses
import http.client
import json
import socket
import time

import pytest

from gcs.cli import build_parser
from gcs.daemon import DaemonThread, GroundStation, create_app
from gcs.demo import DEMO_FLEET, sim_for_fleet
from gcs.web.access import MAX_BODY_BYTES, bind_names, parse_allowed_host
from mission_io.fleet import load_fleet

TOKEN = "s3cret"


def two_vehicles():
    fleet = load_fleet(DEMO_FLEET)
    return dataclasses.replace(fleet, vehicles=fleet.vehicles[:2])


def ask(api: DaemonThread, method: str, path: str, headers: dict, body: bytes | None = None):
    """(status, decoded JSON) of one request with exactly these headers (Host included)."""
    host, port = api.server.config.host, api.server.config.port
    conn = http.client.HTTPConnection(host, port, timeout=10)
    try:
        conn.request(method, path, body=body, headers=headers)
        resp = conn.getresponse()
        text = resp.read().decode()
        return resp.status, json.loads(text) if "json" in resp.getheader("content-type", "") else text
    finally:
        conn.close()


def port_of(api: DaemonThread) -> int:
    return api.server.config.port


@pytest.fixture(scope="module")
def fleet_daemon():
    """The default daemon: loopback, no token, in front of two simulated vehicles."""
    sim = sim_for_fleet(two_vehicles(), speedup=10.0).start()
    station = GroundStation(sim.fleet)
    api = DaemonThread(create_app(station, allow_hosts=[("gcs.lan", None), ("tunnel.lan", 9000)])).start()
    yield api, station, sim
    api.stop()
    station.close()
    sim.stop()


@pytest.fixture(scope="module")
def guarded():
    """A daemon with a token (its vehicles never answer: only the front door matters here)."""
    station = GroundStation(dataclasses.replace(two_vehicles(), vehicles=[]), heartbeat_timeout_s=0.1)
    api = DaemonThread(create_app(station, token=TOKEN)).start()
    yield api
    api.stop()
    station.close()


# --- DNS rebinding ------------------------------------------------------------------------------
def test_a_rebinding_page_can_neither_fly_the_fleet_nor_read_its_telemetry(fleet_daemon):
    api, station, sim = fleet_daemon
    port = port_of(api)
    evil = {"Host": f"attacker.example:{port}", "Origin": f"http://attacker.example:{port}",
            "Content-Type": "application/json"}
    for method, path, body in (("POST", "/plan", b"{}"), ("POST", "/upload", b"{}"), ("POST", "/start", b"{}"),
                               ("POST", "/abort", None), ("GET", "/vehicles", None), ("GET", "/jobs", None),
                               ("GET", "/view/stream", None), ("GET", "/", None)):
        status, answer = ask(api, method, path, evil, body)
        assert status == 421, (method, path, status, answer)
        detail = answer["detail"]
        assert "'attacker.example:" in detail and "--allow-host attacker.example" in detail, detail
        assert "\n" not in detail
    # nothing was started: no job, no plan, no flight, and the vehicles on the ground disarmed
    assert station.jobs.all() == [] and station.plan is None and station.flight is None
    assert not any(sim.vehicle(v.sysid).armed for v in sim.fleet.vehicles)
    # the same daemon answers its own name (the refusals were the host check, not a dead daemon)
    status, jobs = ask(api, "GET", "/jobs", {"Host": f"127.0.0.1:{port}"})
    assert (status, jobs) == (200, [])


def test_the_daemons_own_names_are_answered_with_or_without_its_port(fleet_daemon):
    api, _, _ = fleet_daemon
    port = port_of(api)
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}", f"[::1]:{port}", "127.0.0.1",
                 "localhost"):
        status, vehicles = ask(api, "GET", "/vehicles", {"Host": host})
        assert status == 200 and [v["name"] for v in vehicles] == ["uav1", "uav2"], host
    for host in (f"127.0.0.1:{port + 1}", f"localhost.:{port}", f"127.0.0.1.attacker.example:{port}", "",
                 f"gcs.lan:{port + 1}"):
        assert ask(api, "GET", "/vehicles", {"Host": host})[0] == 421, host


def test_a_request_without_a_host_is_refused(fleet_daemon):
    api, _, _ = fleet_daemon
    with socket.create_connection(("127.0.0.1", port_of(api)), timeout=10) as s:
        s.sendall(b"GET /vehicles HTTP/1.0\r\n\r\n")
        answer = b""
        while chunk := s.recv(65536):
            answer += chunk
    head, _, body = answer.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 421") and b"no Host header" in body


def test_the_names_an_operator_lists_are_answered_and_their_pages_may_act(fleet_daemon):
    api, _, _ = fleet_daemon
    port = port_of(api)
    assert ask(api, "GET", "/vehicles", {"Host": f"gcs.lan:{port}"})[0] == 200
    assert ask(api, "GET", "/vehicles", {"Host": "gcs.lan"})[0] == 200
    assert ask(api, "GET", "/vehicles", {"Host": "tunnel.lan:9000"})[0] == 200  # only its own port
    assert ask(api, "GET", "/vehicles", {"Host": f"tunnel.lan:{port}"})[0] == 421
    # a write from the operator's page reaches the route (409: no flight to hold)
    page = {"Host": f"gcs.lan:{port}", "Origin": f"http://gcs.lan:{port}"}
    status, answer = ask(api, "POST", "/hold", page)
    assert status == 409 and answer["detail"].startswith("no flight"), answer
    # an allowed host is not enough: a page of another site (or of no site) may not act
    for origin in ("http://attacker.example", "null", f"http://attacker.example:{port}", f"file://gcs.lan:{port}"):
        status, answer = ask(api, "POST", "/hold", {"Host": f"127.0.0.1:{port}", "Origin": origin})
        assert status == 403 and "another site" in answer["detail"], origin
    # the daemon's names are one site: a page opened at localhost may act on 127.0.0.1
    assert ask(api, "POST", "/hold", {"Host": f"127.0.0.1:{port}", "Origin": f"http://localhost:{port}"})[0] == 409


def test_allow_host_takes_names_and_addresses_and_refuses_patterns(capsys):
    args = build_parser().parse_args(["daemon", "--fleet", str(DEMO_FLEET), "--allow-host", "GCS.lan",
                                      "--allow-host", "[fd00::5]:9000", "--allow-host", "10.0.0.7"])
    assert args.allow_host == [("gcs.lan", None), ("[fd00::5]", 9000), ("10.0.0.7", None)]
    assert build_parser().parse_args(["daemon", "--fleet", str(DEMO_FLEET)]).allow_host is None
    for bad in ("*.lan", "gcs.lan:0", "gcs.lan:http", "[fd00::zz]", "", "a b"):
        with pytest.raises(SystemExit) as exit_:
            build_parser().parse_args(["daemon", "--fleet", str(DEMO_FLEET), "--allow-host", bad])
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert exit_.value.code == 2 and err.startswith("gcs daemon: error: argument --allow-host: "), err
    help_text = build_parser()._subparsers._group_actions[0].choices["daemon"].format_help()
    assert "127.0.0.1, localhost and [::1]" in help_text and "--allow-host NAME[:PORT]" in help_text
    # a daemon bound to a host name answers to it; to an address or all of them, to the address used
    assert bind_names("gcs.lan", [("x.lan", None)]) == (("x.lan", None), ("gcs.lan", None))
    assert bind_names("0.0.0.0") == () and bind_names("192.168.1.5") == ()
    assert parse_allowed_host("[0:0::1]") == ("[::1]", None)


# --- the token before the body; the body's size ------------------------------------------------
def raw_request(port: int, head: str):
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.sendall(head.encode("latin-1"))
    return s


def read_answer(s: socket.socket) -> tuple[int, bytes]:
    """The status and body of the answer on ``s`` (read until the server closes)."""
    answer = b""
    try:
        while chunk := s.recv(65536):
            answer += chunk
    except ConnectionResetError:  # the server closed with our unread bytes in its buffer
        pass
    head, _, body = answer.partition(b"\r\n\r\n")
    return int(head.split()[1]), body


def test_an_unauthenticated_big_body_is_refused_before_it_is_read(guarded):
    port = port_of(guarded)
    big = 8 * 1024 * 1024
    s = raw_request(port, f"POST /plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                          f"Content-Length: {big}\r\n\r\n")
    with s:
        s.sendall(b" " * 65536)  # 1/128 of what it announced; the answer comes without the rest
        t0 = time.monotonic()
        status, body = read_answer(s)
        assert status == 401 and b"missing or wrong token" in body
        assert time.monotonic() - t0 < 5.0
    # chunked: no length to refuse by, refused by the token all the same, before a chunk is read
    s = raw_request(port, f"POST /plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nTransfer-Encoding: chunked\r\n\r\n"
                          "10000\r\n")
    with s:
        s.sendall(b" " * 65536)
        assert read_answer(s)[0] == 401


def test_a_body_over_the_cap_is_413_and_one_within_it_reaches_the_route(guarded):
    port = port_of(guarded)
    auth = f"Host: 127.0.0.1:{port}\r\nAuthorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
    # announced too long: refused before a byte of it is sent
    with raw_request(port, f"POST /plan HTTP/1.1\r\n{auth}Content-Length: {MAX_BODY_BYTES + 1}\r\n\r\n") as s:
        status, body = read_answer(s)
    assert status == 413 and f"over {MAX_BODY_BYTES} bytes".encode() in body
    # chunked: cut off once it passes the cap (the client would have sent 8 MB)
    with raw_request(port, f"POST /plan HTTP/1.1\r\n{auth}Transfer-Encoding: chunked\r\n\r\n") as s:
        chunk = b"%x\r\n%s\r\n" % (32768, b" " * 32768)
        with pytest.raises(OSError):  # the server closes after its 413: the rest cannot go
            for _ in range(256):
                s.sendall(chunk)
        status, body = read_answer(s)
    assert status == 413
    # within the cap the route gets the body, chunked or not (a 422 says it was decoded)
    assert ask(guarded, "POST", "/plan", {"Host": f"127.0.0.1:{port}", "Authorization": f"Bearer {TOKEN}",
                                          "Content-Type": "application/json"},
               json.dumps({"seed": "x"}).encode())[0] == 422
    with raw_request(port, f"POST /plan HTTP/1.1\r\n{auth}Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n"
                           '5\r\n{"sed\r\n5\r\n": 1}\r\n0\r\n\r\n') as s:
        status, body = read_answer(s)
    assert status == 422 and b"body.sed: Extra inputs are not permitted" in body


def test_the_demos_live_view_refuses_a_rebinding_page_too():
    from types import SimpleNamespace

    from gcs.web import LiveView, ViewSource

    view = LiveView(ViewSource(two_vehicles(), SimpleNamespace(links={}))).start()
    try:
        port = view.server.server.config.port
        status, answer = ask(view.server, "POST", "/abort", {"Host": f"attacker.example:{port}"})
        assert status == 421 and "attacker.example" in answer["detail"]
        assert ask(view.server, "POST", "/abort", {"Host": f"127.0.0.1:{port}"})[0] == 409  # no flight yet
    finally:
        view.stop()


def test_the_documentation_names_the_guards_refusals(guarded):
    port = port_of(guarded)
    status, schema = ask(guarded, "GET", "/openapi.json",
                         {"Host": f"localhost:{port}", "Authorization": f"Bearer {TOKEN}"})
    assert status == 200
    plan = schema["paths"]["/plan"]["post"]["responses"]
    assert {"401", "413", "421"} <= set(plan) and "--allow-host" in plan["421"]["description"]
    assert "421" in schema["paths"]["/vehicles"]["get"]["responses"]
