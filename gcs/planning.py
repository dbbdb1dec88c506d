"""Planning a fleet: its map and task, the planner, the verifier, and the missions."""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

from mission_io.build import trajectory_of
from mission_io.convert import fleet_missions
from mission_io.fleet import Fleet, fleet_task
from mission_io.items import Mission
from planner.api import PlannerConfig, plan
from planner.grid import OccupancyGrid
from planner.mapio import load_map
from planner.separation import min_separation
from planner.solution import Solution
from planner.task import Task
from planner.verify import VerifyReport, verify

from .errors import GcsError

CONFIG_KEYS = ("lam", "seed", "wait_s", "shortcut_embedding", "post_processing", "max_ct_nodes")
TRACKING_MARGIN_M = 0.35
STRAIGHT_TOL_M = 0.05


@dataclass
class FleetPlan:
    grid: OccupancyGrid
    task: Task
    solution: Solution
    report: VerifyReport
    missions: dict[str, Mission]
    encoded_min_separation_m: float


def plan_fleet(fleet: Fleet, map_path: Path | None = None, starts=None, start_utc_s: float | None = None,
               map_resolution_m: float = 0.5) -> FleetPlan:
    """Plan, verify, and encode one mission per vehicle (NAV_DELAY until ``start_utc_s``)."""
    grid = load_map(map_path or fleet.map_path, map_resolution_m)
    required = fleet_task(fleet, starts)
    # real vehicles do not fly the plan exactly (acceleration, corner blending, a few tenths of
    # a second of schedule error): plan with a margin so that the *flown* separation keeps d_min
    margin = float(fleet.planner.get("tracking_margin_m", TRACKING_MARGIN_M))
    task = dataclasses.replace(required, d_min_m=required.d_min_m + margin)
    cfg = PlannerConfig(**{k: fleet.planner[k] for k in CONFIG_KEYS if k in fleet.planner})
    sol = plan(grid, task, cfg, deadline_s=float(fleet.planner.get("time_limit_s", 30.0)))
    if sol.status != "solved":
        raise GcsError(f"planning failed: {sol.status}" + (f" ({sol.message})" if sol.message else ""))
    report = verify(grid, task, sol)
    task = required
    if not report.ok:
        raise GcsError(f"planning failed: the plan does not verify: {report.summary()}")
    # waypoints within 5 cm of a steady straight motion are merged: each one costs a real copter
    # time (blending, corner slow-down); 5 cm is well inside the tracking margin
    missions = fleet_missions(sol, fleet, start_utc_s=start_utc_s or float(int(time.time()) + 3600),
                              straight_tol_m=STRAIGHT_TOL_M)
    return FleetPlan(grid, task, sol, report, missions, encoded_min_separation(missions, fleet))


def encoded_min_separation(missions: dict[str, Mission], fleet: Fleet) -> float:
    """The closest any two vehicles come if they fly their missions as encoded (whole-second
    holds and 1e-7 degree positions shift the plan slightly); exact over continuous time."""
    paths = [trajectory_of(m, fleet.geo) for m in missions.values()]
    best = float("inf")
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            d, *_ = min_separation(paths[i].t_s, paths[i].xy_m, paths[j].t_s, paths[j].xy_m)
            best = min(best, d)
    return best
