"""What the live view shows, read from a ground station's public attributes.

A *station* is anything with ``fleet`` (``mission_io.fleet.Fleet``), ``links``
(``gcs.operations.FleetLinks``), ``plan`` (``gcs.planning.FleetPlan`` or None) and ``flight``
(``gcs.flight.Flight`` or None), and optionally ``connected`` (name -> result with ``ok`` and
``error``): the fleet service (``gcs.service.FleetService``, what ``gcs demo`` shows), the daemon's
``GroundStation`` over it, and ``ViewSource`` (for tests) all are. Nothing here
changes the station. Positions are put in the map frame with ``fleet.geo.to_map``; the
separations shown are for people to read, the judge of safety stays ``planner.verify`` and the
supervisor.
"""
from __future__ import annotations

import enum
import inspect
import math
import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from planner.draw import palette
from planner.maps.grid import OccupancyGrid
from planner.maps.mapio import load_map

from ..flight import FINISHED, FLYING, FlightState
from ..link import FlightMode, gps_fix_name, mode_name
from ..planning import plan_fleet
from ..supervisor import SupervisorState

PATH_SAMPLE_S = 0.2  # the planned trajectories are drawn from samples this far apart in fleet time
TIME_MARK_S = 5.0  # a mark along every planned path each time this much fleet time has passed
#: a flown track is sent to the page with points at least this far apart, and at most this many
TRACK_STEP_M = 0.05
TRACK_MAX_POINTS = 2000
STOPPED_M_S = 0.15  # as gcs.flight: a vehicle slower than this counts as stopped
LOW_BATTERY_PCT = 25
GUIDED = FlightMode.GUIDED.name
#: modes in which a vehicle hovers where it is
HOVERING_MODES = frozenset(m.name for m in (FlightMode.LOITER, FlightMode.BRAKE, FlightMode.POSHOLD))
#: flight states in which the fleet is in the air on its paths (the service's hold and resume act on them)
FLYING_STATES = FLYING
#: a flight in one of these is under way (no plan, upload or start meanwhile)
UNDER_WAY_STATES = frozenset({FlightState.CHECKING, FlightState.ARMING, FlightState.TAKING_OFF, FlightState.RUNNING,
                              FlightState.HOLDING, FlightState.ENDING})
#: a flight in one of these has ended: the page shows its summary
ENDED_STATES = FINISHED


def _finite(x) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 3)


@dataclass
class ViewCache:
    """The map, its PNG and the LRCG, worked out once per station (the map never changes)."""

    grid: OccupancyGrid | None = None
    png: bytes | None = None
    lrcg: dict | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)


def station_grid(station, cache: ViewCache) -> OccupancyGrid:
    plan = getattr(station, "plan", None)
    if plan is not None:
        return plan.grid
    with cache.lock:
        if cache.grid is None:
            # a Moving AI map has no scale: the resolution plan_fleet reads it with by default
            default = inspect.signature(plan_fleet).parameters["map_resolution_m"].default
            cache.grid = load_map(station.fleet.map_path, default)
        return cache.grid


def map_png(station, cache: ViewCache) -> bytes:
    """The occupancy grid as a PNG, one pixel per cell: obstacles dark, free space light."""
    with cache.lock:
        if cache.png is not None:
            return cache.png
    grid = station_grid(station, cache)
    img = np.where(grid.occupied, 58, 236).astype(np.uint8)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("the map could not be encoded as PNG")
    with cache.lock:
        cache.png = buf.tobytes()
        return cache.png


def lrcg_json(station, cache: ViewCache) -> dict:
    """The map's channel graph (paper section 4.1) for the fleet's UAV radius: every channel's
    disc centres and radii, and the vertices."""
    with cache.lock:
        if cache.lrcg is not None:
            return cache.lrcg
    from planner.graph.environment import Environment

    fleet = station.fleet
    env = Environment.build(station_grid(station, cache), fleet.uav_radius_m, float(fleet.planner.get("lam", 0.6)))
    g = env.lrcg
    out = {"vertices": [[round(float(c), 3) for c in p] for p in g.points],
           "channels": [{"centres": np.round(e.centres, 3).tolist(), "radii": np.round(e.radii, 3).tolist()}
                        for e in g.edges]}
    with cache.lock:
        cache.lrcg = out
        return out


def plan_version(station) -> int:
    """Changes whenever the station holds another plan (the page then asks for it again)."""
    plan = getattr(station, "plan", None)
    if plan is None:
        return 0
    s = plan.solution  # with the object's id: a new plan may be given the id of one collected
    return hash((id(plan), s.planning_time_s, s.sum_of_arrival_times_s)) % 1_000_000_007


def vehicle_colours(n: int) -> list[str]:
    """The page's colour of each of ``n`` vehicles, in fleet order: ``planner.draw.palette``, the
    colours of paths.png too, so that a vehicle is one colour wherever it is drawn."""
    return ["#{:02x}{:02x}{:02x}".format(*rgb) for rgb in palette(n)]


def time_marks(path, every_s: float = TIME_MARK_S) -> list[list[float]]:
    """[fleet time, x, y] on a planned trajectory every ``every_s`` after its start, up to its arrival."""
    taus = np.arange(every_s, float(path.arrival_s), every_s)
    if not len(taus):
        return []
    xy = path.state(taus)[0]
    return [[round(float(t), 1), round(float(x), 3), round(float(y), 3)] for t, (x, y) in zip(taus, xy)]


def scene(station, cache: ViewCache) -> dict:
    """The still part of the picture: map extent, vehicles with colours, starts, goals, planned
    paths with their time marks."""
    fleet = station.fleet
    grid = station_grid(station, cache)
    plan = getattr(station, "plan", None)
    colours = vehicle_colours(len(fleet.vehicles))
    paths = {}
    if plan is not None:
        for name, path in plan.flyable.paths.items():
            p = path.sampled(PATH_SAMPLE_S)
            paths[name] = {"xy_m": np.round(p.xy_m, 3).tolist(), "arrival_s": round(float(path.arrival_s), 2),
                           "marks": time_marks(path)}
    vehicles = []
    for v, colour in zip(fleet.vehicles, colours):
        planned = paths.get(v.name)
        start = planned["xy_m"][0] if planned else (list(v.start) if v.start is not None else None)
        vehicles.append({"name": v.name, "sysid": v.sysid, "colour": colour, "start_m": start,
                         "goal_m": list(v.goal), "alt_rel_m": v.alt_rel_m, "end": v.end})
    return {"map": {"bounds_m": list(grid.bounds_m), "resolution_m": grid.resolution_m,
                    "cells": [grid.width, grid.height], "source": str(grid.source)},
            "geo": {"lat_deg": fleet.geo.lat_deg, "lon_deg": fleet.geo.lon_deg, "yaw_deg": fleet.geo.yaw_deg},
            "d_min_m": fleet.d_min_m, "uav_radius_m": fleet.uav_radius_m, "time_mark_s": TIME_MARK_S,
            "vehicles": vehicles, "paths": paths, "plan_version": plan_version(station),
            "plan": None if plan is None else {
                "status": plan.solution.status, "sum_of_arrival_times_s": _finite(plan.solution.sum_of_arrival_times_s),
                "end_s": _finite(plan.flyable.end_s), "min_separation_m": _finite(plan.encoded_min_separation_m)}}


def _heading_map_deg(geo, tel) -> float | None:
    """The direction the vehicle points in the map frame (degrees counter-clockwise from +x):
    its reported heading, or else its course while it moves."""
    heading = getattr(tel, "heading_deg", None)  # a Telemetry of before the field still works
    if heading is not None:
        h = math.radians(heading)
        d = geo.enu_to_map(np.array([math.sin(h), math.cos(h)]))
    elif tel.vel_ne_m_s is not None and math.hypot(*tel.vel_ne_m_s) > STOPPED_M_S:
        vn, ve = tel.vel_ne_m_s
        d = geo.enu_to_map(np.array([ve, vn]))
    else:
        return None
    return round(math.degrees(math.atan2(d[1], d[0])), 1)


class LinkShown(enum.Enum):
    """A vehicle's link as the page shows it."""

    OK = "ok"
    LOST = "lost"
    NEVER = "never connected"
    #: the flight has ended and the vehicle's last HEARTBEAT said it was disarmed (landed): a
    #: vehicle that stops sending then was switched off or its link closed, it is not in the air;
    #: no alarm (an armed one that falls silent after the flight still is one)
    QUIET = "quiet after landing"
    #: this ground station has closed its links (``gcs demo`` after the flight): nothing is heard
    #: because nothing is listened to; the last telemetry is shown as it was
    CLOSED = "closed"


def _activity(flight_state: FlightState, mode: str | None, armed: bool, speed: float | None,
              alt: float | None) -> str:
    """One word for what the vehicle does now, as an operator would say it."""
    if not armed:
        return "on ground"
    if mode == FlightMode.LAND.name:
        return "landing"
    if flight_state is FlightState.HOLDING and mode == GUIDED:
        return "holding" if speed is not None and speed < STOPPED_M_S else "braking"
    if flight_state is FlightState.TAKING_OFF:
        return "taking off"
    if mode == GUIDED and flight_state is FlightState.RUNNING:
        return "flying"
    if mode in HOVERING_MODES:
        return "hovering"
    return "armed" if (alt or 0.0) < 0.3 else "airborne"


def _flight_state(station) -> FlightState:
    """The flight's state now; while it flies, as of the supervisor's last step (10 Hz: the
    flight's own snapshot comes once a vehicle second)."""
    f = getattr(station, "flight", None)
    if f is None:
        return FlightState.IDLE
    sup = getattr(f, "supervisor", None)
    sup_state = getattr(sup, "state", None)
    if f.state in FLYING_STATES and sup_state in (SupervisorState.RUNNING, SupervisorState.HOLDING):
        return FlightState.HOLDING if sup_state is SupervisorState.HOLDING else FlightState.RUNNING
    return f.state


def _flight_part(station, state: FlightState) -> dict:
    f = getattr(station, "flight", None)
    out = {"state": state.value, "ended": state in ENDED_STATES, "error": None, "tau_s": None, "rate": None,
           "holds": [], "errors_m": {}, "troubles": {}, "behind_s": None, "end_s": None, "lost": {}}
    if f is None:
        return out
    snap = f.snapshot
    sup = getattr(f, "supervisor", None)
    clock = getattr(sup, "fleet_clock", None)
    flying_plan = _flying_plan(f)
    out.update(error=f.error, end_s=None if flying_plan is None else _finite(flying_plan.flyable.end_s),
               lost={n: {"tau_s": _finite(t), "trouble": why} for n, (t, why) in getattr(f, "lost", {}).items()})
    if snap is not None:
        out.update(tau_s=_finite(snap.tau_s), rate=_finite(snap.rate), holds=list(snap.holds),
                   errors_m={n: _finite(e) for n, e in snap.errors_m.items()})
    if clock is not None and state in FLYING_STATES:
        views = getattr(sup, "views", {})
        out.update(tau_s=_finite(clock.tau_s), rate=_finite(clock.rate), behind_s=_finite(clock.lost_s),
                   holds=list(sup.holds), errors_m={n: _finite(v.error_m) for n, v in views.items()},
                   troubles={n: v.trouble.value for n, v in views.items() if v.trouble is not None})
    elif state in ENDED_STATES:
        # the clock as the flight left it: an abort's hold and landing are no more time behind the plan
        end = getattr(f, "clock_at_end", None)
        out.update(tau_s=None if end is None else _finite(end.tau_s), rate=None, holds=[],
                   behind_s=None if end is None else _finite(end.behind_s))
    return out


def _flying_plan(flight):
    """The plan a flight flies now: after a replan round a lost vehicle, the survivors' plan."""
    if flight is None:
        return None
    return getattr(flight, "flying_plan", None) or getattr(flight, "plan", None)


def _job_part(station) -> dict | None:
    """The daemon's operation in progress (plan, upload, start), if it keeps jobs."""
    jobs = getattr(station, "jobs", None)
    job = jobs.active() if jobs is not None and hasattr(jobs, "active") else None
    if job is None:
        return None
    progress = job.current_progress() if hasattr(job, "current_progress") else {}
    started = getattr(job, "started_utc_s", None)
    return {"id": job.id, "kind": getattr(job.kind, "value", str(job.kind)),
            "state": getattr(job.state, "value", str(job.state)), "stage": progress.get("stage"),
            "elapsed_s": None if started is None else _finite(time.time() - started)}


def actions_now(station, state: FlightState, job: dict | None, vehicles: list[dict]) -> dict[str, str | None]:
    """Each fleet action: None where it makes sense now, else why not (the page greys it out and
    says so). The daemon still judges every request itself; this only keeps the page from
    offering what would be refused or pointless."""
    f = getattr(station, "flight", None)
    plan = getattr(station, "plan", None)
    under_way = state in UNDER_WAY_STATES
    busy = None
    if job is not None and job.get("kind") != "start":
        busy = f"a {job['kind']} job is running"
    elif under_way:
        busy = f"the flight is {state.value}"
    start = busy or (None if plan is not None else "no plan yet: plan first")
    # a plan flown (from take-off on) starts where the fleet no longer stands: a start of it again
    # is refused by the preflight checks; a new plan from where they stand, uploaded, can start
    flown_it = getattr(f, "took_off", False) and any(plan is p for p in (getattr(f, "plan", None), _flying_plan(f)))
    if start is None and plan is not None and flown_it:
        start = "this plan has been flown and the fleet is no longer at its starts: plan again, then upload"
    elif start is None and getattr(station, "uploaded_plan", plan) is not plan:
        start = "upload this plan first"
    anyone_armed = any(v.get("armed") for v in vehicles)
    return {
        "plan": busy,
        "upload": busy or (None if plan is not None else "no plan yet: plan first"),
        "start": start,
        "hold": None if state is FlightState.RUNNING else f"nothing to hold: the flight is {state.value}",
        "resume": None if state is FlightState.HOLDING else "the fleet is not holding",
        # abort lands whatever is in the air: always, but for a fleet that stands disarmed after no
        # flight or an ended one
        "abort": None if under_way or anyone_armed else "nothing to abort: no flight under way, every vehicle disarmed",
    }


def frame(station) -> dict:
    """One moment of the fleet: the flight, every vehicle, the closest pair, the alerts, what the
    operator can do now and, once the flight has ended, its summary."""
    fleet = station.fleet
    now = time.monotonic()
    state = _flight_state(station)
    flight = _flight_part(station, state)
    f = getattr(station, "flight", None)
    plan = getattr(station, "plan", None)
    flown = _flying_plan(f) or plan  # the plan the flight flies (after a replan: the new one)
    connected = getattr(station, "connected", None) or {}  # the daemon's live link states
    links = station.links.links
    tau = flight["tau_s"]
    vehicles, alerts = [], []
    if flight["error"]:
        alerts.append({"level": "error", "text": f"flight {flight['state']}: {flight['error']}"})
    for why in flight["holds"]:
        alerts.append({"level": "warning", "text": f"fleet hold: {why}"})
    for name, lost in flight["lost"].items():
        alerts.append({"level": "error", "text": f"{name} lost at tau {lost['tau_s']:.1f} s ({lost['trouble']}): "
                                                 "landing in place; the others were replanned round it"})
    xy_of: dict[str, np.ndarray] = {}
    for v in fleet.vehicles:
        link = links.get(v.name)
        tel = None if link is None else link.telemetry
        entry = {"name": v.name}
        conn = connected.get(v.name)
        conn_error = None if conn is None or getattr(conn, "ok", True) else getattr(conn, "error", None)
        if tel is None:
            entry.update(link=LinkShown.NEVER.value, link_age_s=None)
            alerts.append({"level": "error", "text": f"{v.name}: {conn_error or 'no link'}"})
            vehicles.append(entry)
            continue
        hb_age = None if tel.last_heartbeat is None else now - tel.last_heartbeat
        shown = LinkShown.LOST if link.lost else LinkShown.OK
        if shown is LinkShown.LOST and getattr(station, "links_closed", False):
            shown = LinkShown.CLOSED
        elif shown is LinkShown.LOST and state in ENDED_STATES and not tel.armed and tel.last_heartbeat is not None:
            shown = LinkShown.QUIET
        mode = mode_name(tel.mode, None)
        speed = None if tel.vel_ne_m_s is None else math.hypot(*tel.vel_ne_m_s)
        xy = None
        if tel.position_deg() is not None:
            xy = fleet.geo.to_map(*tel.position_deg())
            xy_of[v.name] = xy
        target = None
        if tau is not None and flown is not None and v.name in flown.flyable.paths and state in FLYING_STATES:
            target = np.round(flown.flyable.paths[v.name].state(tau)[0][0], 3).tolist()
        entry.update(
            link=shown.value, link_age_s=_finite(hb_age),
            position_age_s=None if tel.position_at is None else _finite(now - tel.position_at),
            mode=mode, armed=bool(tel.armed), gps_fix=gps_fix_name(tel.gps_fix), satellites=tel.satellites,
            battery_pct=tel.battery_pct, battery_v=_finite(tel.battery_v), mission_seq=tel.mission_seq,
            xy_m=None if xy is None else [round(float(xy[0]), 3), round(float(xy[1]), 3)],
            alt_rel_m=_finite(tel.alt_rel_m), speed_m_s=_finite(speed), heading_deg=_heading_map_deg(fleet.geo, tel),
            schedule_error_m=flight["errors_m"].get(v.name), target_m=target,
            activity=_activity(state, mode, bool(tel.armed), speed, tel.alt_rel_m),
            status_text=tel.status_texts[-1] if tel.status_texts else None)
        trouble = flight["troubles"].get(v.name)
        entry["trouble"] = trouble
        if trouble is not None and shown is LinkShown.OK:
            alerts.append({"level": "warning", "text": f"{v.name}: {trouble}"})
        if shown is LinkShown.LOST:
            alerts.append({"level": "error", "text": f"{v.name}: link lost"
                           + (f" (no HEARTBEAT for {hb_age:.1f} s)" if hb_age is not None else "")})
        if shown is LinkShown.OK or shown is LinkShown.LOST:  # a quiet or closed link's last word is old news
            if tel.gps_fix is not None and tel.gps_fix < mav.GPS_FIX_TYPE_3D_FIX:
                alerts.append({"level": "warning", "text": f"{v.name}: GPS {gps_fix_name(tel.gps_fix)}"})
            if tel.battery_pct is not None and 0 <= tel.battery_pct < LOW_BATTERY_PCT:
                alerts.append({"level": "warning", "text": f"{v.name}: battery {tel.battery_pct} %"})
        vehicles.append(entry)
    closest_now = _nearest(vehicles, xy_of, fleet.d_min_m, alerts)
    job = _job_part(station)
    return {"t_s": round(time.time(), 3), "flight": flight, "job": job, "vehicles": vehicles,
            "alerts": alerts, "actions": actions_now(station, state, job, vehicles),
            "separation": separation_part(station, closest_now, state),
            "marks": marks_part(station), "summary": summary_part(station, state),
            "plan_version": plan_version(station), "d_min_m": fleet.d_min_m}


def _nearest(vehicles: list[dict], xy_of: dict, d_min_m: float, alerts: list) -> dict | None:
    """Each vehicle's nearest neighbour and the distance to it (map frame, horizontal); returns
    the closest pair of all ({"pair", "distance_m"}), or None with fewer than two positions."""
    names = list(xy_of)
    if len(names) < 2:
        return None
    pts = np.array([xy_of[n] for n in names])
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    seen = set()
    for entry in vehicles:
        if entry["name"] not in xy_of:
            continue
        i = names.index(entry["name"])
        j = int(np.argmin(d[i]))
        entry["nearest"] = {"name": names[j], "distance_m": round(float(d[i, j]), 3)}
        pair = tuple(sorted((names[i], names[j])))
        if d[i, j] < d_min_m and pair not in seen and any(e.get("armed") for e in vehicles if e["name"] in pair):
            seen.add(pair)
            alerts.append({"level": "error", "text": f"{pair[0]} and {pair[1]} {d[i, j]:.2f} m apart "
                                                      f"(d_min {d_min_m} m)"})
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return {"pair": sorted((names[i], names[j])), "distance_m": round(float(d[i, j]), 3)}


def _report_of(flight):
    """The flight's report: the supervisor's own while it flies (it grows every step), the
    flight's once it has one."""
    sup = getattr(flight, "supervisor", None)
    return getattr(flight, "report", None) or getattr(sup, "report", None)


def _judged(station, state: FlightState):
    """What ``planner.verify`` judged of the flight that ended (``gcs.verdict.Verdict``), or None."""
    verdict = getattr(station, "verdict", None)
    return verdict if state in ENDED_STATES else None


def separation_part(station, closest_now: dict | None, state: FlightState) -> dict:
    """The fleet's closest pair now (telemetry positions, for people to read) and so far: while it
    flies, as the supervisor measured it; once the flight has ended and been judged, the flown
    minimum ``planner.verify`` found (the one judge)."""
    out = {"d_min_m": station.fleet.d_min_m, "now": closest_now, "so_far": None}
    verdict = _judged(station, state)
    rep = None if verdict is None else verdict.report
    if rep is not None and rep.min_separation_pair is not None:
        out["so_far"] = {"pair": list(rep.min_separation_pair), "distance_m": _finite(rep.min_separation_m),
                         "t_s": _finite(rep.min_separation_t_s), "time_axis": verdict.source,
                         "xy_m": None if rep.min_separation_xy_m is None else [_finite(c) for c in rep.min_separation_xy_m],
                         "source": f"flown, judged by planner.verify ({verdict.source})"}
        return out
    report = _report_of(getattr(station, "flight", None))
    pair = getattr(report, "min_separation_pair", None)
    if report is not None and math.isfinite(report.min_separation_m):
        out["so_far"] = {"pair": None if pair is None else list(pair), "distance_m": _finite(report.min_separation_m),
                         "t_s": _finite(getattr(report, "min_separation_tau_s", None)), "time_axis": "tau",
                         "xy_m": None, "source": "measured by the supervisor"}
    return out


def marks_part(station) -> dict:
    """What the map marks where it happened: each hold (every flying vehicle's planned position at
    the fleet time the hold began: the clock stopped them there, within the tracking margin) and
    the first violation the verdict found (the positions of the vehicles concerned)."""
    f = getattr(station, "flight", None)
    report = _report_of(f)
    sup = getattr(f, "supervisor", None)
    flyable = getattr(sup, "flyable", None) or getattr(_flying_plan(f), "flyable", None)
    began = list(getattr(report, "holds", None) or [])
    taus = np.array([tau for tau, _ in began], dtype=float)
    where = {} if flyable is None or not began else \
        {name: np.round(path.state(taus)[0], 3) for name, path in flyable.paths.items()}  # one call a vehicle
    holds = [{"tau_s": _finite(tau), "why": why, "points": {n: xy[k].tolist() for n, xy in where.items()}}
             for k, (tau, why) in enumerate(began)]
    verdict = getattr(station, "verdict", None)
    marks = [] if verdict is None else verdict.marks
    first = None if not marks else {"label": marks[0].label,
                                    "points": [[round(float(x), 3), round(float(y), 3)] for x, y in marks[0].points]}
    return {"holds": holds, "first_violation": first, "violations": len(marks)}


def summary_part(station, state: FlightState) -> dict | None:
    """The summary of a flight that has ended: its time against the plan, its holds and why,
    every vehicle's arrival error, what was flown (closest pair, clearance, as judged) and the
    verdict (``gcs.verdict``); None while no flight has ended."""
    if state not in ENDED_STATES:
        return None
    f = station.flight
    report = _report_of(f)
    end = getattr(f, "clock_at_end", None)
    plan = _flying_plan(f)
    verdict = _judged(station, state)
    judged = None if verdict is None else verdict.report
    names = list(getattr(f, "names", None) or [v.name for v in station.fleet.vehicles])
    arrivals = []
    for n in names:
        arr = None if report is None else report.arrival_error_s.get(n)
        arrivals.append({"name": n, "arrival_error_s": _finite(arr),
                         "max_error_m": None if report is None else _finite(report.max_error_m.get(n)),
                         "lost": n in getattr(f, "lost", {})})
    return {
        "state": state.value, "error": f.error,
        "verdict": None if verdict is None else {"line": verdict.line, "ok": verdict.ok, "problems": list(verdict.problems),
                                                 "source": verdict.source, "exit_code": verdict.exit_code},
        "plan_s": None if plan is None else _finite(plan.flyable.end_s),
        "flight_s": _finite(end.vehicle_seconds) if end is not None else (None if report is None else _finite(report.vehicle_seconds)),
        "behind_s": None if end is None else _finite(end.behind_s),
        "end_tau_s": None if end is None else _finite(end.tau_s),
        "slow_s": None if report is None else _finite(report.slow_s),
        "stopped_s": None if report is None else _finite(report.stopped_s),
        "holds": [{"tau_s": _finite(t), "why": why} for t, why in (getattr(report, "holds", None) or [])],
        "arrivals": arrivals,
        "flown": None if judged is None else {
            "min_separation_m": _finite(judged.min_separation_m),
            "pair": None if judged.min_separation_pair is None else list(judged.min_separation_pair),
            "t_s": _finite(judged.min_separation_t_s),
            "xy_m": None if judged.min_separation_xy_m is None else [_finite(c) for c in judged.min_separation_xy_m],
            "min_clearance_m": _finite(judged.min_clearance_m), "clearance_uav": judged.min_clearance_uav,
            "violations": len(judged.violations), "source": verdict.source},
        "d_min_m": station.fleet.d_min_m, "uav_radius_m": station.fleet.uav_radius_m,
    }


def decimate(xy, step_m: float = TRACK_STEP_M, max_points: int = TRACK_MAX_POINTS) -> list[list[float]]:
    """A track for drawing: a point each time it has gone ``step_m`` further along (the first and
    last always kept; a vehicle standing still adds none), then, if still more than
    ``max_points``, every k-th. Vectorised: a view's request must not hold up the flight's loop."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return []
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    bucket = np.floor(along / step_m)
    keep = np.nonzero(np.diff(bucket, prepend=-1.0) > 0)[0]
    if keep[-1] != len(xy) - 1:
        keep = np.append(keep, len(xy) - 1)
    if len(keep) > max_points:
        stride = math.ceil(len(keep) / max_points)
        keep = np.unique(np.append(keep[::stride], keep[-1]))
    return np.round(xy[keep], 3).tolist()


def tracks_json(station) -> dict:
    """Every vehicle's whole flown track, decimated (``decimate``): the flight logs' true
    positions where the station has them (``flown_tracks``: the demo, after the flight), else
    what telemetry reported to the supervisor over the whole flight (``Supervisor.tracks``)."""
    given = getattr(station, "flown_tracks", None)
    if given:
        return {"source": "flight logs", "tracks": {n: decimate(xy) for n, xy in given.items()}}
    sup = getattr(getattr(station, "flight", None), "supervisor", None)
    rows = {} if sup is None else {n: list(r) for n, r in sup.tracks.items()}  # copies: the supervisor appends
    return {"source": "telemetry",
            "tracks": {n: decimate([(x, y) for _, x, y in r]) for n, r in rows.items() if r}}
