"""Solutions to mission files: one ``.plan`` or ``.waypoints`` file per UAV, named after it."""
from __future__ import annotations

from pathlib import Path

from planner.mapio import load_map
from planner.solution import Solution

from .build import MissionOptions, build_mission
from .fleet import Fleet
from .items import Mission
from .plan_file import write_plan
from .wpl import write_waypoints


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


def map_fence(fleet: Fleet) -> list[tuple[float, float]]:
    """The map's bounds as (lat, lon) corners: the geofence inclusion polygon."""
    grid = load_map(fleet.map_path, 0.5)
    x0, y0, x1, y1 = grid.bounds_m
    import numpy as np

    lat, lon, _ = fleet.geo.to_wgs84(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    return [(float(a), float(b)) for a, b in zip(lat, lon)]


def write_files(missions: dict[str, Mission], out_dir, fmt: str, fence=None) -> list[Path]:
    """Write one file per vehicle (atomic writes); returns the paths written."""
    out_dir = Path(out_dir)
    paths = []
    for name, mission in missions.items():
        if fmt == "plan":
            p = out_dir / f"{name}.plan"
            write_plan(p, mission, fence)
        elif fmt == "waypoints":
            p = out_dir / f"{name}.waypoints"
            write_waypoints(p, mission)
        else:
            raise ValueError(f"unknown format {fmt!r}: plan or waypoints")
        paths.append(p)
    return paths
