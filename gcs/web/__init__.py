"""The operator's live view: a web page served by the daemon's own FastAPI app.

``install(app, station)`` adds

* ``GET /``: the page (plain HTML, JS and CSS from ``gcs/web/static``, nothing fetched from
  elsewhere);
* ``GET /static/NAME``: its files;
* ``GET /view/plan``: map extent, vehicles with their colours (``planner.draw.palette``, as in the
  PNGs), starts, goals, the planned (flyable) trajectories, which fleet actions the app offers;
* ``GET /view/map.png``: the occupancy grid, one pixel per cell;
* ``GET /view/lrcg``: the map's channel graph (vertices; channels as disc centres and radii);
* ``GET /view/stream``: server-sent events, ``STREAM_HZ`` frames a second, each the flight (state,
  fleet clock, holds, tracking errors), every vehicle (link and its age, mode, armed, GPS, battery,
  mission item, map position, heading, nearest neighbour), the fleet's closest pair now and so far,
  the alerts, which actions make sense now, where holds and the first violation were, and once the
  flight has ended its summary (``gcs.web.state.summary_part``);
* ``GET /view/tracks``: every vehicle's whole flown track, decimated (the stream's positions are
  only the latest: a page opened late, or after the flight, draws the tracks from here).

Every route is behind the same guard as the API (``gcs.web.access.Guard``, which the app adds:
allowed hosts only, the token, a capped body). A browser brings the token as ``/?token=TOKEN``
once: the page's later requests carry it in an HttpOnly cookie.
"""
from __future__ import annotations

import asyncio
import json
import logging
import time
from dataclasses import dataclass, field
from importlib import resources

from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.responses import HTMLResponse, Response, StreamingResponse

from .access import Guard
from .state import ViewCache, frame, lrcg_json, map_png, scene, tracks_json

log = logging.getLogger(__name__)
STREAM_HZ = 10.0
#: a stream ends after this long and the browser opens the next one by itself (EventSource's
#: reconnect): a server shutting down waits for open responses, so none may last for ever
STREAM_LIFETIME_S = 5.0
RECONNECT_MS = 250
ACTIONS = ("plan", "upload", "start", "hold", "resume", "abort")
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".png": "image/png"}


def _static(name: str) -> bytes:
    here = resources.files(__package__) / "static"
    names = {p.name for p in here.iterdir() if p.is_file()}
    if name not in names:
        raise HTTPException(status_code=404, detail=f"no such file: {name}")
    return (here / name).read_bytes()


@dataclass
class ViewState:
    """What the view keeps per app: its caches and how many pages are watching."""

    cache: ViewCache = field(default_factory=ViewCache)
    streams: int = 0  # open event streams now
    streams_ever: int = 0


def install(app: FastAPI, station, auth=None) -> ViewState:
    """Add the live view's routes to ``app`` for ``station`` (see ``gcs.web.state`` for what a
    station must have). The app's ``Guard`` middleware (``gcs.web.access``) checks hosts and
    token for these routes as for all; ``auth``: a FastAPI dependency to put on every route, for
    an app that wants one more check."""
    view = ViewState()
    deps = [Depends(auth)] if auth is not None else []

    def offered() -> list[str]:
        posts = {getattr(r, "path", None) for r in app.routes if "POST" in (getattr(r, "methods", None) or ())}
        return [a for a in ACTIONS if f"/{a}" in posts]

    @app.get("/", response_class=HTMLResponse, include_in_schema=False, dependencies=deps)
    def page():
        return HTMLResponse(_static("index.html"), headers={"Cache-Control": "no-store"})

    @app.get("/static/{name}", include_in_schema=False, dependencies=deps)
    def static(name: str):
        suffix = name[name.rfind("."):] if "." in name else ""
        return Response(_static(name), media_type=CONTENT_TYPES.get(suffix, "application/octet-stream"),
                        headers={"Cache-Control": "no-cache"})

    @app.get("/view/plan", dependencies=deps)
    def view_plan():
        return dict(scene(station, view.cache), actions=offered(), stream_hz=STREAM_HZ)

    @app.get("/view/map.png", include_in_schema=False, dependencies=deps)
    def view_map():
        return Response(map_png(station, view.cache), media_type="image/png")

    @app.get("/view/lrcg", dependencies=deps)
    def view_lrcg():
        return lrcg_json(station, view.cache)

    @app.get("/view/tracks", dependencies=deps)
    def view_tracks():
        return tracks_json(station)

    @app.get("/view/frame", dependencies=deps)
    def view_frame():
        """One frame of the stream, for clients that poll."""
        return frame(station)

    @app.get("/view/stream", include_in_schema=False, dependencies=deps)
    async def view_stream(request: Request):
        async def events():
            view.streams += 1
            view.streams_ever += 1
            try:
                yield f"retry: {RECONNECT_MS}\n\n"
                period, end = 1.0 / STREAM_HZ, time.monotonic() + STREAM_LIFETIME_S
                while time.monotonic() < end:
                    t0 = time.monotonic()
                    try:
                        yield f"data: {json.dumps(frame(station), allow_nan=False)}\n\n"
                    except (ValueError, AttributeError, KeyError) as exc:  # a station caught between two states
                        log.debug("live view: frame skipped: %s", exc)
                    await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))
            finally:
                view.streams -= 1
        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    return view


@dataclass
class ViewSource:
    """A station for the view made of parts (tests): fleet, links, plan and flight, set as they
    come; after the flight its verdict (``gcs.verdict``) and the flight logs' tracks (name: map
    xy, N x 2). ``gcs demo --view`` shows its ``gcs.service.FleetService``, which has the same
    attributes."""

    fleet: object
    links: object
    plan: object = None
    flight: object = None
    connected: dict | None = None
    verdict: object = None
    flown_tracks: dict | None = None
    links_closed: bool = False  # the demo has let go of its links (the flight is over)


def demo_app(source: ViewSource) -> tuple[FastAPI, ViewState]:
    """An app with the live view and the fleet actions a running flight takes (hold, resume,
    abort); planning, upload and start are the demo's own."""
    app = FastAPI(title="LRCG ground station: demo view")
    app.add_middleware(Guard)  # no token, on loopback: the host check keeps rebinding pages out

    def flight():
        if source.flight is None or getattr(source.flight, "supervisor", None) is None:
            raise HTTPException(status_code=409, detail="no flight is running yet")
        return source.flight

    @app.post("/hold")
    def hold():
        flight().hold()
        return {"state": source.flight.state.value}

    @app.post("/resume")
    def resume():
        flight().resume()
        return {"state": source.flight.state.value}

    @app.post("/abort")
    def abort():
        if source.flight is None:
            raise HTTPException(status_code=409, detail="no flight is running yet")
        source.flight.abort()
        return {"state": source.flight.state.value}

    return app, install(app, source)


class LiveView:
    """The view of a station (``gcs.service.FleetService``, ``ViewSource``) served on a free
    loopback port in a background thread."""

    def __init__(self, source: ViewSource):
        from .server import DaemonThread

        self.source = source
        app, self.state = demo_app(source)
        self.server = DaemonThread(app)
        self.url = self.server.url + "/"

    def start(self) -> LiveView:
        self.server.start()
        return self

    def wait_for_browser(self, timeout_s: float) -> bool:
        """Wait until a page has opened the live stream (True) or ``timeout_s`` has passed."""
        deadline = time.monotonic() + timeout_s
        while self.state.streams_ever == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        return self.state.streams_ever > 0

    def stop(self) -> None:
        self.server.stop()
