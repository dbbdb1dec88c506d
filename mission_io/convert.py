"""Solutions to mission files: one ``.plan`` or ``.waypoints`` file per UAV, named after it."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from planner.maps.mapio import load_map
from planner.solution import SOLVED, Solution

from .build import MissionOptions, build_mission
from .errors import MissionFormatError
from .fleet import Fleet, fleet_task
from .items import Mission
from .mission_set import missions_identity, write_set
from .plan_file import write_plan
from .wpl import write_waypoints

SPEED_TOL = 1e-6  # relative: a leg planned at exactly the limit is not refused for rounding


def fleet_missions(solution: Solution, fleet: Fleet, start_utc_s: float | None = None,
                   start_delay_s: float | None = None, hold_resolution_s: float = 1.0,
                   straight_tol_m: float = 0.01, ends: dict[str, str] | None = None) -> dict[str, Mission]:
    """The mission of every vehicle of the fleet, from a solved plan (see ``MissionOptions``);
    ``ends`` overrides vehicles' end actions (a planned return ends in a landing)."""
    by_name = {p.name: p for p in solution.paths}
    out = {}
    for v in fleet.vehicles:
        if v.name not in by_name:
            raise KeyError(f"the solution has no path for vehicle {v.name!r}")
        opts = MissionOptions(alt_rel_m=v.alt_rel_m, end=(ends or {}).get(v.name, v.end), start_utc_s=start_utc_s, start_delay_s=start_delay_s,
                              max_speed_m_s=fleet.max_speed_m_s, hold_resolution_s=hold_resolution_s,
                              straight_tol_m=straight_tol_m)
        out[v.name] = build_mission(by_name[v.name], fleet.geo, opts)
    return out


def map_fence(fleet: Fleet, grow_m: float = 0.0) -> list[tuple[float, float]]:
    """The map's bounds (grown by ``grow_m`` on every side) as (lat, lon) corners: the geofence
    inclusion polygon."""
    grid = load_map(fleet.map_path, 0.5)
    x0, y0, x1, y1 = grid.bounds_m
    x0, y0, x1, y1 = x0 - grow_m, y0 - grow_m, x1 + grow_m, y1 + grow_m
    lat, lon, _ = fleet.geo.to_wgs84(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    return [(float(a), float(b)) for a, b in zip(lat, lon)]


def check_solution(solution: Solution, fleet: Fleet, source, grid=None) -> None:
    """Refuse a solution that must not become missions, naming ``source``, the UAV and the fault:
    not solved, names not exactly the fleet's, times not finite or not strictly increasing,
    positions not finite, a leg faster than the fleet's ``max_speed_m_s``; and, given the map's
    ``grid``, anything ``planner.verify`` finds (obstacles, separation, start and goal)."""
    src = str(source)
    if solution.status != SOLVED:
        raise MissionFormatError(src, "status", f"is {solution.status!r}; only a solved plan becomes missions")
    have = [p.name for p in solution.paths]
    want = [v.name for v in fleet.vehicles]
    missing, extra = [n for n in want if n not in have], [n for n in have if n not in want]
    if missing or extra:
        parts = ([f"no path for vehicle(s) {', '.join(missing)}"] if missing else []) + \
                ([f"path(s) for {', '.join(extra)} not in the fleet {fleet.source}"] if extra else [])
        raise MissionFormatError(src, "paths", "; ".join(parts))
    for p in solution.paths:
        where = f"UAV {p.name!r}"
        if not np.isfinite(p.t_s).all():
            raise MissionFormatError(src, where, f"t_s: times must be finite, got {p.t_s[~np.isfinite(p.t_s)][0]}")
        if not np.isfinite(p.xy_m).all():
            raise MissionFormatError(src, where, "xy_m: positions must be finite")
        dt = np.diff(p.t_s)
        if len(dt) and not (dt > 0).all():
            k = int(np.argmax(dt <= 0))
            raise MissionFormatError(src, where, f"t_s: times must strictly increase, t_s[{k + 1}] = {p.t_s[k + 1]} "
                                                 f"after t_s[{k}] = {p.t_s[k]}")
        if len(dt):
            speed = np.hypot(*np.diff(p.xy_m, axis=0).T) / dt
            k = int(np.argmax(speed))
            if speed[k] > fleet.max_speed_m_s * (1 + SPEED_TOL):
                raise MissionFormatError(src, where, f"leg {k + 1} at t = {p.t_s[k]:.2f} s is {speed[k]:.3f} m/s, "
                                                     f"faster than max_speed_m_s = {fleet.max_speed_m_s}")
    if grid is not None:
        from planner.verify import verify

        starts = {p.name: tuple(map(float, p.xy_m[0])) for p in solution.paths}
        task = dataclasses.replace(fleet_task(fleet, starts), speed_m_s=fleet.max_speed_m_s)
        report = verify(grid, task, solution)
        if not report.ok:
            v = report.violations[0]
            raise MissionFormatError(src, f"UAV {v.uav!r}", f"{v.kind}: {v.detail} (planner.verify on "
                                                            f"{fleet.map_path.name}; {len(report.violations)} violation(s))")


def write_files(missions: dict[str, Mission], out_dir, fmt: str, fence=None, identity: dict | None = None) -> list[Path]:
    """Write one file per vehicle and the set's manifest into ``out_dir`` as one set: a kill at
    any moment leaves the old set or the new one (``mission_io.mission_set``). ``identity``:
    the plan's (``plan_identity``); without it, one made of the missions' items. Returns the
    paths of the mission files."""
    def write_one(name: str, path: Path) -> None:
        (write_plan(path, missions[name], fence) if fmt == "plan" else write_waypoints(path, missions[name]))

    return write_set(out_dir, fmt, missions, write_one, identity or missions_identity(missions))
