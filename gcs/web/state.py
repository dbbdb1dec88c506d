"""What the live view shows, read from a ground station's public attributes.

A *station* is anything with ``fleet`` (``mission_io.fleet.Fleet``), ``links``
(``gcs.operations.FleetLinks``), ``plan`` (``gcs.planning.FleetPlan`` or None) and ``flight``
(``gcs.flight.Flight`` or None), and optionally ``connected`` (name -> result with ``ok`` and
``error``): the daemon's ``GroundStation`` and the demo's ``ViewSource`` both are. Nothing here
changes the station. Positions are put in the map frame with ``fleet.geo.to_map``; the
separations shown are for people to read, the judge of safety stays ``planner.verify`` and the
supervisor.
"""
from __future__ import annotations

import inspect
import math
import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from planner.draw import palette
from planner.maps.grid import OccupancyGrid
from planner.maps.mapio import load_map

from ..planning import plan_fleet

PATH_SAMPLE_S = 0.2  # the planned trajectories are drawn from samples this far apart in fleet time
STOPPED_M_S = 0.15  # as gcs.flight: a vehicle slower than this counts as stopped
LOW_BATTERY_PCT = 25
GUIDED = "GUIDED"
#: flight states in which the fleet is in the air on its paths (gcs.flight.FlightState values)
FLYING_STATES = {"running", "holding"}


#: GPS_FIX_TYPE as an operator reads it
GPS_FIX_NAMES = {mav.GPS_FIX_TYPE_NO_GPS: "no GPS", mav.GPS_FIX_TYPE_NO_FIX: "no fix", mav.GPS_FIX_TYPE_2D_FIX: "2D fix",
                 mav.GPS_FIX_TYPE_3D_FIX: "3D fix", mav.GPS_FIX_TYPE_DGPS: "DGPS", mav.GPS_FIX_TYPE_RTK_FLOAT: "RTK float",
                 mav.GPS_FIX_TYPE_RTK_FIXED: "RTK fixed", mav.GPS_FIX_TYPE_STATIC: "static", mav.GPS_FIX_TYPE_PPP: "PPP"}


def _gps_fix_name(fix: int | None) -> str | None:
    return None if fix is None else GPS_FIX_NAMES.get(fix, f"fix type {fix}")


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


def scene(station, cache: ViewCache) -> dict:
    """The still part of the picture: map extent, vehicles with colours, starts, goals, planned paths."""
    fleet = station.fleet
    grid = station_grid(station, cache)
    plan = getattr(station, "plan", None)
    colours = palette(len(fleet.vehicles))
    paths = {}
    if plan is not None:
        for name, path in plan.flyable.paths.items():
            p = path.sampled(PATH_SAMPLE_S)
            paths[name] = {"xy_m": np.round(p.xy_m, 3).tolist(), "arrival_s": round(float(path.arrival_s), 2)}
    vehicles = []
    for v, rgb in zip(fleet.vehicles, colours):
        planned = paths.get(v.name)
        start = planned["xy_m"][0] if planned else (list(v.start) if v.start is not None else None)
        vehicles.append({"name": v.name, "sysid": v.sysid, "colour": "#{:02x}{:02x}{:02x}".format(*rgb), "start_m": start,
                         "goal_m": list(v.goal), "alt_rel_m": v.alt_rel_m, "end": v.end})
    return {"map": {"bounds_m": list(grid.bounds_m), "resolution_m": grid.resolution_m,
                    "cells": [grid.width, grid.height], "source": str(grid.source)},
            "geo": {"lat_deg": fleet.geo.lat_deg, "lon_deg": fleet.geo.lon_deg, "yaw_deg": fleet.geo.yaw_deg},
            "d_min_m": fleet.d_min_m, "uav_radius_m": fleet.uav_radius_m,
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


def _activity(flight_state: str, mode: str | None, armed: bool, speed: float | None, alt: float | None) -> str:
    """One word for what the vehicle does now, as an operator would say it."""
    if not armed:
        return "on ground"
    if mode == "LAND":
        return "landing"
    if flight_state == "holding" and mode == GUIDED:
        return "holding" if speed is not None and speed < STOPPED_M_S else "braking"
    if flight_state == "taking off":
        return "taking off"
    if mode == GUIDED and flight_state == "running":
        return "flying"
    if mode in ("LOITER", "BRAKE", "POSHOLD"):
        return "hovering"
    return "armed" if (alt or 0.0) < 0.3 else "airborne"


def _flight_part(station) -> dict:
    f = getattr(station, "flight", None)
    if f is None:
        return {"state": "idle", "error": None, "tau_s": None, "rate": None, "holds": [], "errors_m": {},
                "troubles": {}, "behind_s": None, "end_s": None, "lost": {}}
    snap = f.snapshot
    sup = getattr(f, "supervisor", None)
    clock = getattr(sup, "fleet_clock", None)
    out = {"state": f.state.value, "error": f.error,
           "tau_s": None if snap is None else _finite(snap.tau_s),
           "rate": None if snap is None else _finite(snap.rate),
           "holds": [] if snap is None else list(snap.holds),
           "errors_m": {} if snap is None else {n: _finite(e) for n, e in snap.errors_m.items()},
           "troubles": {}, "behind_s": None if clock is None else _finite(clock.lost_s),
           "end_s": _finite(_flying_plan(f).flyable.end_s) if _flying_plan(f) is not None else None,
           "lost": {n: {"tau_s": _finite(t), "trouble": why} for n, (t, why) in getattr(f, "lost", {}).items()}}
    # the flight's snapshot comes once a vehicle second; the supervisor's own clock and views are
    # as of its last step (10 Hz), which a live view wants
    if clock is not None and out["state"] in FLYING_STATES:
        out["tau_s"], out["rate"] = _finite(clock.tau_s), _finite(clock.rate)
        sup_state = getattr(getattr(sup, "state", None), "value", None)
        if sup_state in FLYING_STATES:
            out["state"] = sup_state
        out["holds"] = list(sup.holds)
        views = getattr(sup, "views", {})
        out["errors_m"] = {n: _finite(v.error_m) for n, v in views.items()}
        out["troubles"] = {n: v.trouble.value for n, v in views.items() if v.trouble is not None}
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


def frame(station) -> dict:
    """One moment of the fleet: the flight, every vehicle, the alerts."""
    fleet = station.fleet
    now = time.monotonic()
    flight = _flight_part(station)
    plan = getattr(station, "plan", None)
    flown = _flying_plan(getattr(station, "flight", None)) or plan  # the plan the flight flies (after a replan: the new one)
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
            entry.update(link="never connected", link_age_s=None)
            alerts.append({"level": "error", "text": f"{v.name}: {conn_error or 'no link'}"})
            vehicles.append(entry)
            continue
        hb_age = None if tel.last_heartbeat is None else now - tel.last_heartbeat
        lost = link.lost
        mode = mavutil.mode_mapping_acm.get(tel.mode) if tel.mode is not None else None
        speed = None if tel.vel_ne_m_s is None else math.hypot(*tel.vel_ne_m_s)
        xy = None
        if tel.position_deg() is not None:
            xy = fleet.geo.to_map(*tel.position_deg())
            xy_of[v.name] = xy
        target = None
        if tau is not None and flown is not None and v.name in flown.flyable.paths and flight["state"] in FLYING_STATES:
            target = np.round(flown.flyable.paths[v.name].state(tau)[0][0], 3).tolist()
        entry.update(
            link="lost" if lost else "ok", link_age_s=_finite(hb_age),
            position_age_s=None if tel.position_at is None else _finite(now - tel.position_at),
            mode=mode, armed=bool(tel.armed), gps_fix=_gps_fix_name(tel.gps_fix), satellites=tel.satellites,
            battery_pct=tel.battery_pct, battery_v=_finite(tel.battery_v), mission_seq=tel.mission_seq,
            xy_m=None if xy is None else [round(float(xy[0]), 3), round(float(xy[1]), 3)],
            alt_rel_m=_finite(tel.alt_rel_m), speed_m_s=_finite(speed), heading_deg=_heading_map_deg(fleet.geo, tel),
            schedule_error_m=flight["errors_m"].get(v.name), target_m=target,
            activity=_activity(flight["state"], mode, bool(tel.armed), speed, tel.alt_rel_m),
            status_text=tel.status_texts[-1] if tel.status_texts else None)
        trouble = flight["troubles"].get(v.name)
        entry["trouble"] = trouble
        if trouble is not None and not lost:
            alerts.append({"level": "warning", "text": f"{v.name}: {trouble}"})
        if lost:
            alerts.append({"level": "error", "text": f"{v.name}: link lost"
                           + (f" (no HEARTBEAT for {hb_age:.1f} s)" if hb_age is not None else "")})
        if tel.gps_fix is not None and tel.gps_fix < mav.GPS_FIX_TYPE_3D_FIX:
            alerts.append({"level": "warning", "text": f"{v.name}: GPS {_gps_fix_name(tel.gps_fix)}"})
        if tel.battery_pct is not None and 0 <= tel.battery_pct < LOW_BATTERY_PCT:
            alerts.append({"level": "warning", "text": f"{v.name}: battery {tel.battery_pct} %"})
        vehicles.append(entry)
    _nearest(vehicles, xy_of, fleet.d_min_m, alerts)
    return {"t_s": round(time.time(), 3), "flight": flight, "job": _job_part(station), "vehicles": vehicles,
            "alerts": alerts,
            "plan_version": plan_version(station), "d_min_m": fleet.d_min_m}


def _nearest(vehicles: list[dict], xy_of: dict, d_min_m: float, alerts: list) -> None:
    """Each vehicle's nearest neighbour and the distance to it (map frame, horizontal)."""
    names = list(xy_of)
    if len(names) < 2:
        return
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
