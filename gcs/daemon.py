"""``gcs daemon``: keeps the links to a fleet and serves a JSON HTTP API (FastAPI + uvicorn).

Endpoints: ``GET /vehicles`` (links and telemetry), ``POST /plan``, ``POST /upload`` (upload
and verify the planned missions; refused unless the verifier accepted them as encoded),
``POST /start`` (the flight of ``gcs.flight`` in the background: checks, arming, take-off, the
supervisor on one fleet clock), ``GET /flight`` (its state, fleet clock, errors, holds, report),
``POST /hold``, ``POST /resume``, ``POST /abort`` (hold, then land in place; cancels a start in
progress), ``GET /mission`` (which vehicles hold their mission), ``GET /files/{vehicle}.plan``
or ``.waypoints``. It binds to 127.0.0.1; binding to
any other address requires a token, which every request must then carry as
``Authorization: Bearer TOKEN``.
"""
from __future__ import annotations

import ipaddress
import json
import threading
import time
from dataclasses import asdict

from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.responses import PlainTextResponse

from mission_io.fleet import Fleet
from mission_io.plan_file import plan_json
from mission_io.wpl import wpl_text

from .errors import GcsError
from .flight import Flight, FlightFailed, FlightState
from .operations import FleetLinks
from .planning import plan_fleet


class GroundStation:
    """What the daemon holds: the fleet's links, the last plan, the missions in flight."""

    def __init__(self, fleet: Fleet, heartbeat_timeout_s: float = 10.0):
        self.fleet = fleet
        self.links = FleetLinks(fleet)
        self.connected = self.links.connect(heartbeat_timeout_s)
        self.plan = None
        self.flight: Flight | None = None
        self.flight_thread: threading.Thread | None = None
        self.lock = threading.Lock()  # one operation at a time

    def vehicles(self) -> list[dict]:
        out = []
        for v in self.fleet.vehicles:
            link = self.links.links.get(v.name)
            t = link.telemetry if link else None
            out.append({"name": v.name, "url": v.url, "sysid": v.sysid, "connected": bool(link and not link.lost),
                        "error": None if self.connected[v.name].ok else self.connected[v.name].error,
                        "telemetry": None if t is None else {
                            "lat_deg": t.lat_deg, "lon_deg": t.lon_deg, "alt_rel_m": t.alt_rel_m, "mode": t.mode,
                            "armed": t.armed, "mission_seq": t.mission_seq, "gps_fix": t.gps_fix,
                            "battery_pct": t.battery_pct, "vehicle_utc_s": link.vehicle_utc_now()}})
        return out

    def do_plan(self) -> dict:
        with self.lock:
            self._not_flying()
            self.plan = plan_fleet(self.fleet)
            s = self.plan.solution
            return {"status": s.status, "planning_time_s": s.planning_time_s,
                    "sum_of_arrival_times_s": s.sum_of_arrival_times_s,
                    "min_separation_m": self.plan.report.min_separation_m,
                    "flyable_min_separation_m": self.plan.flyable_report.min_separation_m,
                    "encoded_min_separation_m": self.plan.encoded_min_separation_m,
                    "missions_verified": self.plan.mission_report.ok}

    def _need_plan(self):
        if self.plan is None:
            raise GcsError("no plan yet: POST /plan first")
        return self.plan

    def _not_flying(self) -> None:
        if self.flight_thread is not None and self.flight_thread.is_alive():
            raise GcsError(f"a flight is {self.flight.state.value}: no new plan or upload until it ends")

    def do_upload(self) -> dict:
        with self.lock:
            self._not_flying()
            plan = self._need_plan()
            names = [n for n, r in self.connected.items() if r.ok]
            res = self.links.upload_plan(plan, names)
            return {n: asdict(r) for n, r in res.items()}

    def do_start(self) -> dict:
        """Start the flight in the background; GET /flight follows it."""
        with self.lock:
            self._not_flying()
            plan = self._need_plan()
            self.flight = Flight(self.links, plan)

            def work():
                try:
                    self.flight.run()
                except FlightFailed:
                    pass  # the flight keeps its state and error for GET /flight
            self.flight_thread = threading.Thread(target=work, name="flight", daemon=True)
            self.flight_thread.start()
            return {"state": self.flight.state.value}

    def flight_status(self) -> dict:
        f = self.flight
        if f is None:
            return {"state": FlightState.IDLE.value}
        snap = f.snapshot
        return {"state": f.state.value, "error": f.error,
                "tau_s": None if snap is None else snap.tau_s, "rate": None if snap is None else snap.rate,
                "holds": [] if snap is None else snap.holds,
                "errors_m": {} if snap is None else snap.errors_m,
                "parameters_changed": [asdict(p) for p in f.params],
                "report": None if f.report is None else asdict(f.report)}

    def do_hold(self) -> dict:
        if self.flight is None or self.flight.supervisor is None:
            raise GcsError("no flight is running: nothing to hold")
        self.flight.hold()
        return self.flight_status()

    def do_resume(self) -> dict:
        if self.flight is None or self.flight.supervisor is None:
            raise GcsError("no flight is running: nothing to resume")
        self.flight.resume()
        return self.flight_status()

    def do_abort(self) -> dict:
        """Cancel the flight (or its start) in progress: hold, then land in place; with no flight,
        every vehicle stops and lands where it is."""
        if self.flight_thread is not None and self.flight_thread.is_alive():
            self.flight.abort()
            self.flight_thread.join(60.0)
            return self.flight_status()
        res = self.links.abort()
        return {n: asdict(r) for n, r in res.items()}

    def mission_status(self) -> dict:
        plan = self._need_plan()
        out = {}
        for n, m in plan.missions.items():
            why = self.links.holds_mission(n, m) if self.connected[n].ok else self.connected[n].error
            out[n] = {"holds_mission": why is None, "detail": why}
        return out

    def file(self, name: str, fmt: str) -> str:
        plan = self._need_plan()
        if name not in plan.missions:
            raise KeyError(name)
        m = plan.missions[name]
        return json.dumps(plan_json(m), indent=4) if fmt == "plan" else wpl_text(m)

    def close(self) -> None:
        if self.flight_thread is not None and self.flight_thread.is_alive():
            self.flight.abort()
            self.flight_thread.join(30.0)
        self.links.close()


def create_app(station: GroundStation, token: str | None = None) -> FastAPI:
    def auth(request: Request):
        if token is not None and request.headers.get("authorization") != f"Bearer {token}":
            raise HTTPException(status_code=401, detail="missing or wrong token")

    app = FastAPI(title="LRCG ground station", dependencies=[Depends(auth)])

    def guard(fn, *args):
        try:
            return fn(*args)
        except GcsError as exc:
            raise HTTPException(status_code=409, detail=str(exc)) from None
        except KeyError as exc:
            raise HTTPException(status_code=404, detail=f"no such vehicle: {exc}") from None

    @app.get("/vehicles")
    def vehicles():
        return station.vehicles()

    @app.post("/plan")
    def plan():
        return guard(station.do_plan)

    @app.post("/upload")
    def upload():
        return guard(station.do_upload)

    @app.post("/start")
    def start():
        return guard(station.do_start)

    @app.post("/abort")
    def abort():
        return guard(station.do_abort)

    @app.post("/hold")
    def hold():
        return guard(station.do_hold)

    @app.post("/resume")
    def resume():
        return guard(station.do_resume)

    @app.get("/flight")
    def flight():
        return guard(station.flight_status)

    @app.get("/mission")
    def mission():
        return guard(station.mission_status)

    @app.get("/files/{filename}", response_class=PlainTextResponse)
    def files(filename: str):
        name, _, ext = filename.rpartition(".")
        if ext not in ("plan", "waypoints"):
            raise HTTPException(status_code=404, detail="files are NAME.plan or NAME.waypoints")
        return guard(station.file, name, ext)

    return app


def check_bind(host: str, token: str | None) -> None:
    """Only loopback without a token."""
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback and not token:
        raise GcsError(f"binding to {host} exposes the fleet to the network: give a --token")


class DaemonThread:
    """The API served by uvicorn in a background thread (for tests and ``gcs demo``)."""

    def __init__(self, app, host: str = "127.0.0.1", port: int = 0):
        import socket

        import uvicorn

        if port == 0:
            s = socket.socket()
            s.bind((host, 0))
            port = s.getsockname()[1]
            s.close()
        self.url = f"http://{host}:{port}"
        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def start(self) -> "DaemonThread":
        self.thread.start()
        deadline = time.monotonic() + 10
        while not self.server.started and time.monotonic() < deadline:
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(5)


def serve(fleet: Fleet, host: str, port: int, token: str | None) -> int:
    import uvicorn

    check_bind(host, token)
    station = GroundStation(fleet)
    for name, r in station.connected.items():
        print(f"  {name}: {'connected' if r.ok else r.error}")
    print(f"gcs daemon on http://{host}:{port}")
    try:
        uvicorn.run(create_app(station, token), host=host, port=port, log_level="warning")
    finally:
        station.close()
    return 0


def call(url: str, method: str, path: str, token: str | None = None, timeout_s: float = 120.0):
    """One API call to a running daemon; returns the decoded JSON (or text)."""
    import urllib.error
    import urllib.request

    req = urllib.request.Request(url.rstrip("/") + path, method=method)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            body = resp.read().decode()
            kind = resp.headers.get("content-type", "")
    except urllib.error.HTTPError as exc:
        detail = exc.read().decode()
        try:
            detail = json.loads(detail).get("detail", detail)
        except ValueError:
            pass
        raise GcsError(f"daemon {url}: {method} {path}: {exc.code}: {detail}") from None
    except urllib.error.URLError as exc:
        raise GcsError(f"daemon {url}: not reachable ({exc.reason})") from None
    return json.loads(body) if "json" in kind else body
