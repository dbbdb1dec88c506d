"""``gcs daemon``: keeps the links to a fleet and serves a JSON HTTP API (FastAPI + uvicorn).

Endpoints (bodies and answers typed in ``gcs.daemon_models``, documented at ``/docs``):
``GET /vehicles`` and ``/vehicles/{name}`` (each vehicle's link as it is now, and telemetry);
``POST /plan``, ``POST /upload`` (upload and verify the planned missions, refused unless the
verifier accepted them as encoded), ``POST /start`` (the flight of ``gcs.flight``: checks,
arming, take-off, the supervisor on one fleet clock) answer 202 with a job at once and run in
the background, one at a time: ``GET /jobs/{id}`` gives its state (queued, running, done,
failed), progress, result or error, ``GET /jobs`` all of them; ``GET /flight`` (state, fleet
clock, holds, report); ``POST /hold``, ``/resume`` and ``/abort`` act at once (abort: hold,
then land in place; it cancels a start in progress); ``GET /mission`` (which vehicles hold
their mission), ``GET /files/{vehicle}.plan`` or ``.waypoints``.

Errors are ``{"detail": "..."}`` naming the vehicle where there is one: 422 bad input (the
request, the task or map the planner refused), 409 a conflicting operation (one already
running, no plan yet, hold without a flight), 502 a vehicle failed (lost, refused), 404 an
unknown vehicle or job; a failed job keeps the same code in its ``error``.

The state of a link is never remembered: every answer reads the live link, so a vehicle that
comes up after the daemon started is admitted, and one that falls silent is shown lost with the
age of its last heartbeat.

Bound to loopback by default; any other address needs a token (from ``GCS_DAEMON_TOKEN`` or a
``--token-file``, never the command line, where ``ps`` shows it), which every request, the
documentation routes included, then carries as ``Authorization: Bearer TOKEN``. In front of every
route the guard of ``gcs.web.access`` answers only requests whose ``Host`` is one of the
daemon's names (on loopback 127.0.0.1, localhost, [::1]; else its address; plus ``--allow-host``
names), refuses writes from other sites' pages, checks the token before any body is read and
caps bodies (421, 403, 401, 413).
"""
from __future__ import annotations

import ipaddress
import json
import logging
import os
import time
from pathlib import Path

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse

from mission_io.fleet import Fleet
from planner.files import UnreadableFile, read_capped

from . import daemon_models as M
from .errors import GcsError
from .timeouts import HEARTBEAT_TIMEOUT_S
from .jobs import JobState
from .web.server import DaemonThread  # noqa: F401 (gcs.daemon.DaemonThread: where tests and users find it)
from .station import DaemonError, GroundStation, NotFound

log = logging.getLogger(__name__)
TOKEN_ENV = "GCS_DAEMON_TOKEN"
TOKEN_FILE_CAP_BYTES = 4096  # a token is a line of printable ASCII


# --- the token ------------------------------------------------------------------------------
def read_token(token_file: Path | None = None, environ=None) -> str | None:
    """The daemon's token: what ``token_file`` holds (surrounding white space dropped) if given,
    else ``$GCS_DAEMON_TOKEN`` (None when neither is set). A token is printable ASCII without
    spaces (a header carries it). A file others may read is used, with a warning."""
    environ = os.environ if environ is None else environ
    if token_file is not None:
        try:
            token = read_capped(token_file, TOKEN_FILE_CAP_BYTES, "the token file").decode("utf-8").strip()
            if os.name == "posix" and Path(token_file).stat().st_mode & 0o077:
                log.warning("--token-file %s: other users may read it (chmod 600 %s)", token_file, token_file)
        except UnreadableFile as exc:
            raise GcsError(f"--token-file {token_file}: cannot read it ({exc.why})") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise GcsError(f"--token-file {token_file}: cannot read it ({getattr(exc, 'strerror', None) or exc})") \
                from None
        where = f"--token-file {token_file}"
    else:
        token = environ.get(TOKEN_ENV, "").strip()
        where = f"${TOKEN_ENV}"
        if not token:
            return None
    if not token:
        raise GcsError(f"{where}: the file is empty")
    if not (token.isascii() and token.isprintable()) or any(c.isspace() for c in token):
        raise GcsError(f"{where}: a token is printable ASCII without spaces")
    return token


def check_bind(host: str, token: str | None) -> None:
    """Only loopback without a token."""
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback and not token:
        raise GcsError(f"binding to {host} exposes the fleet to the network: set ${TOKEN_ENV} or give "
                       "--token-file FILE")


# --- the app ------------------------------------------------------------------------------------
ERRORS = {code: {"model": M.ErrorBody, "description": what} for code, what in (
    (401, "missing or wrong token"), (404, "unknown vehicle or job"), (409, "conflicts with an operation or state"),
    (413, "request body over the daemon's cap (gcs.web.access.MAX_BODY_BYTES)"),
    (421, "Host is not one of the daemon's names (gcs daemon --allow-host NAME)"),
    (422, "bad input"), (502, "a vehicle failed"))}


def _errors(*codes: int) -> dict:
    return {c: ERRORS[c] for c in (401, 421, *codes)}  # the guard's (gcs.web.access), then the route's


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for e in exc.errors():
        where = ".".join(str(p) for p in e.get("loc", ()))
        parts.append(f"{where}: {e.get('msg', 'invalid')}")
    return "bad request: " + "; ".join(parts)


def create_app(station: GroundStation, token: str | None = None, allow_hosts=()) -> FastAPI:
    """The API of ``station``; with a token every route (the documentation too) needs it.
    ``allow_hosts``: (name, port or None) pairs (``gcs.web.access.parse_allowed_host``) the
    daemon answers to besides its own address."""
    guarded = token is not None
    app = FastAPI(title="LRCG ground station",
                  docs_url=None if guarded else "/docs", redoc_url=None if guarded else "/redoc",
                  openapi_url=None if guarded else "/openapi.json")
    app.state.station = station
    from .web.access import Guard  # hosts, other sites, the token and the body's size, before any route

    app.add_middleware(Guard, token=token, allow_hosts=allow_hosts)

    @app.exception_handler(DaemonError)
    def daemon_error(_request, exc: DaemonError):
        return JSONResponse(status_code=exc.status_code, content={"detail": str(exc)})

    @app.exception_handler(RequestValidationError)
    def bad_request(_request, exc: RequestValidationError):
        return JSONResponse(status_code=422, content={"detail": _validation_detail(exc)})

    @app.exception_handler(Exception)
    def internal(_request, exc: Exception):  # never a bare 500: say what broke (the log has the traceback)
        failure = station.failure_of(exc)  # the service's refusals (no flight, a vehicle busy) have theirs
        if failure.status_code == 500:
            log.error("request failed", exc_info=exc)
        return JSONResponse(status_code=failure.status_code, content={"detail": failure.detail})

    if guarded:  # the documentation behind the token as well
        @app.get("/openapi.json", include_in_schema=False)
        def openapi():
            return JSONResponse(app.openapi())

        @app.get("/docs", include_in_schema=False, response_class=HTMLResponse)
        def docs():
            return get_swagger_ui_html(openapi_url="/openapi.json", title=app.title)

        @app.get("/redoc", include_in_schema=False, response_class=HTMLResponse)
        def redoc():
            return get_redoc_html(openapi_url="/openapi.json", title=app.title)

    @app.get("/vehicles", response_model=list[M.VehicleOut], responses=_errors())
    def vehicles():
        """Every vehicle's link as it is now, and its telemetry."""
        return station.vehicles()

    @app.get("/vehicles/{name}", response_model=M.VehicleOut, responses=_errors(404))
    def vehicle(name: str):
        return station.vehicle(name)

    @app.post("/plan", status_code=202, response_model=M.JobOut, responses=_errors(409, 413, 422, 502))
    def plan(req: M.PlanRequest | None = None):
        """Plan the fleet in the background: follow the job."""
        return M.job_out(station.do_plan(req or M.PlanRequest()))

    @app.post("/upload", status_code=202, response_model=M.JobOut, responses=_errors(404, 409, 413, 422, 502))
    def upload(req: M.UploadRequest | None = None):
        """Upload and verify the plan's missions in the background (every vehicle must be connected)."""
        return M.job_out(station.do_upload(req or M.UploadRequest()))

    @app.post("/start", status_code=202, response_model=M.JobOut, responses=_errors(409, 413, 502))
    def start(req: M.StartRequest | None = None):
        """Fly the plan: checks, arming, take-off, the fleet clock; the job lasts the flight."""
        return M.job_out(station.do_start(req or M.StartRequest()))

    @app.get("/jobs", response_model=list[M.JobOut], responses=_errors())
    def jobs():
        return [M.job_out(j) for j in station.jobs.all()]

    @app.get("/jobs/{job_id}", response_model=M.JobOut, responses=_errors(404))
    def job(job_id: str):
        return M.job_out(station.job(job_id))

    @app.post("/abort", response_model=M.AbortOut, responses=_errors(502))
    def abort():
        return station.do_abort()

    @app.post("/hold", response_model=M.FlightStatus, responses=_errors(409))
    def hold():
        return station.do_hold()

    @app.post("/resume", response_model=M.FlightStatus, responses=_errors(409))
    def resume():
        return station.do_resume()

    @app.get("/flight", response_model=M.FlightStatus, responses=_errors())
    def flight():
        return station.flight_status()

    @app.get("/mission", response_model=dict[str, M.MissionHeld], responses=_errors(409))
    def mission():
        """Whether each vehicle holds the plan's mission, read back from it now."""
        return station.mission_status()

    @app.get("/files/{filename}", response_class=PlainTextResponse, responses=_errors(404, 409))
    def files(filename: str):
        """A vehicle's mission as a QGroundControl .plan or a .waypoints file."""
        name, _, ext = filename.rpartition(".")
        if ext not in ("plan", "waypoints"):
            raise NotFound("files are NAME.plan or NAME.waypoints")
        return station.file(name, ext)

    from .web import install as install_live_view  # the operator's page at / (gcs/web)
    install_live_view(app, station)
    return app


# --- serving and calling -------------------------------------------------------------------------
def serve(fleet: Fleet, host: str, port: int, token: str | None, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
          tlog_dir=None, allow_hosts=()) -> int:
    """Serve until Ctrl-C. ``allow_hosts``: the operator's ``--allow-host`` (name, port or None)
    pairs, the names the daemon answers to besides its own address."""
    import uvicorn

    from .web.access import bind_names, describe_bind

    check_bind(host, token)
    try:
        allow_hosts = bind_names(host, allow_hosts)
    except ValueError as exc:
        raise GcsError(f"--host {exc}") from None
    station = GroundStation(fleet, heartbeat_timeout_s, tlog_dir)
    for name, r in station.startup.items():
        print(f"  {name}: {'connected' if r.ok else r.error + ' (admitted when it speaks)'}")
    print(f"gcs daemon on http://{host}:{port}" + (" (token required)" if token else ""))
    print(f"live view: http://{host}:{port}/" + ("?token=TOKEN (once; then a cookie)" if token else ""))
    print(f"answers to Host: {describe_bind(host, port, allow_hosts)}; more with --allow-host NAME")
    try:
        uvicorn.run(create_app(station, token, allow_hosts), host=host, port=port, log_level="warning")
    finally:
        station.close()
    return 0


class DaemonRefused(GcsError):
    """The daemon answered with an error status."""

    def __init__(self, text: str, status_code: int):
        super().__init__(text)
        self.status_code = status_code


def call(url: str, method: str, path: str, token: str | None = None, body: dict | None = None,
         timeout_s: float = 30.0):
    """One API call to a running daemon; returns the decoded JSON (or text)."""
    import urllib.error
    import urllib.request

    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url.rstrip("/") + path, method=method, data=data)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            text = resp.read().decode()
            kind = resp.headers.get("content-type", "")
    except urllib.error.HTTPError as exc:
        detail = exc.read().decode()
        try:
            detail = json.loads(detail).get("detail", detail)
        except (ValueError, AttributeError):
            pass
        raise DaemonRefused(f"daemon {url}: {method} {path}: {exc.code}: {detail}", exc.code) from None
    except (urllib.error.URLError, OSError) as exc:
        raise GcsError(f"daemon {url}: not reachable ({getattr(exc, 'reason', exc)})") from None
    return json.loads(text) if "json" in kind else text


def follow_job(url: str, job: dict, token: str | None = None, on_progress=None, poll_s: float = 0.25) -> dict:
    """Poll ``GET /jobs/{id}`` until the job is done or failed; ``on_progress(job)`` sees every
    answer whose progress changed. Returns the last answer."""
    seen = None
    while True:
        if job["progress"] != seen:
            seen = job["progress"]
            if on_progress is not None:
                on_progress(job)
        if job["state"] in (JobState.DONE.value, JobState.FAILED.value):
            return job
        time.sleep(poll_s)
        job = call(url, "GET", f"/jobs/{job['job']}", token)
