"""Planning a fleet: map and task, the planner, the flyable trajectories, the missions, and the
verifier's verdict on each of them.

Three things are judged by ``planner.verify``, each against what it must keep:

* the plan, against the task it was planned for (obstacles inflated by the UAV radius r plus the
  obstacle margin m_o, separation d_min + 2 m with m the tracking margin, the planning speed);
* the flyable trajectories the vehicles follow on the fleet clock (``planner.flyable``), against
  r + m_o, d_min + 2 m and the vehicles' speed limit: a vehicle that stays within m of its
  trajectory, and within m_o of it sideways, then keeps d_min from every other and r from every
  obstacle (obstacles stand still, so only the cross-track error brings a vehicle closer to
  them; ArduCopter's was <= 0.10 m, its whole error <= 0.14 m). Smoothing cuts corners by a few
  centimetres; where that eats into a margin the plan is made again with the obstacles (or the
  separation) inflated by the shortfall, a few rounds at most;
* the missions as encoded (``trajectories_of``, each from its own start), against r, d_min and
  the speed limit: an upload of missions that fail is refused.

A vehicle whose end action is ``rtl`` flies a *planned* return: once every vehicle has arrived,
a second plan takes the returning ones from their goals back to their starts (the others stay
at their goals) and its paths are appended; their missions end in a landing at home.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission_io.build import EndAction, trajectories_of
from mission_io.convert import fleet_missions
from mission_io.fleet import Fleet, fleet_task
from mission_io.items import Mission
from planner.api import PlannerConfig, compile_line, plan, warm_up
from planner.flyable import FlyablePlan, MotionLimits, flyable_plan
from planner.maps.grid import OccupancyGrid
from planner.maps.mapio import load_map
from planner.solution import SOLVED, Solution, TimedPath
from planner.task import Task, UavTask
from planner.verify import VerifyReport, verify
from planner.verify_kinds import ViolationKind

from .errors import GcsError

log = logging.getLogger(__name__)
CONFIG_KEYS = ("lam", "seed", "wait_s", "shortcut_embedding", "post_processing", "max_ct_nodes")
#: how far a vehicle may be off its flyable trajectory; ArduCopter tracked acceleration-limited
#: GUIDED targets within 0.14 m (shared/ARDUCOPTER.md)
TRACKING_MARGIN_M = 0.2
OBSTACLE_MARGIN_M = 0.1  # sideways only: the measured cross-track error
STRAIGHT_TOL_M = 0.05
FLYABLE_ROUNDS = 6
ENCODED_TOL_M = 0.02  # missions are quantised to 1e-7 degrees (about 1 cm)


@dataclass
class FleetPlan:
    grid: OccupancyGrid
    task: Task  # what must hold in flight: d_min, the UAV radius (goals are the returns' for rtl)
    margin_m: float
    solution: Solution
    report: VerifyReport  # the plan, against the inflated task it was planned for
    flyable: FlyablePlan
    flyable_report: VerifyReport  # the flown trajectories, against r + m_o and d_min + 2 m
    missions: dict[str, Mission]
    mission_report: VerifyReport  # the missions as encoded, against r and d_min
    rounds: int = 1
    start_utc_s: float | None = None  # the missions' start NAV_DELAY: until this UTC time of day,
    start_delay_s: float | None = None  # or this long after take-off; neither: no common start
    obstacle_margin_m: float = OBSTACLE_MARGIN_M  # kept from obstacles beyond the UAV radius

    @property
    def encoded_min_separation_m(self) -> float:
        return self.mission_report.min_separation_m

    def missions_refusal(self) -> str | None:
        """Why these missions must not be uploaded, or None."""
        if self.mission_report.ok:
            return None
        return f"the missions as encoded do not keep the task: {self.mission_report.summary()}"


def margin_of(fleet: Fleet) -> float:
    return float(fleet.planner.get("tracking_margin_m", TRACKING_MARGIN_M))


def obstacle_margin_of(fleet: Fleet) -> float:
    return float(fleet.planner.get("obstacle_margin_m", OBSTACLE_MARGIN_M))


def plan_fleet(fleet: Fleet, map_path: Path | None = None, starts=None, start_utc_s: float | None = None,
               map_resolution_m: float = 0.5, start_delay_s: float | None = None,
               progress=None, grid: OccupancyGrid | None = None) -> FleetPlan:
    """Plan, make flyable, encode and judge one mission per vehicle (NAV_DELAY until ``start_utc_s``,
    or of ``start_delay_s`` after take-off; with neither, no start NAV_DELAY: nothing hidden waits
    in a mission that is flown in AUTO by hand, and the supervised flight flies GUIDED on the fleet
    clock, whatever the missions' start). ``progress`` goes to every ``plan()``. ``grid``: plan on
    this map instead of the fleet's (a replan in flight marks lost vehicles on it)."""
    grid = grid if grid is not None else load_map(map_path or fleet.map_path, map_resolution_m)
    warm_up(compile_line())  # the planner's kernels (compiled once on a first run, said on stderr): before any deadline
    required = dataclasses.replace(fleet_task(fleet, starts), speed_m_s=fleet.speed_m_s)
    m, m_o = margin_of(fleet), obstacle_margin_of(fleet)
    share = min(1.0, fleet.flight.trajectory_share)
    hard = MotionLimits(fleet.flight.accel_m_s2, fleet.flight.jerk_m_s3)
    limits = MotionLimits(hard.accel_m_s2 * share, hard.jerk_m_s3 * share)
    cfg = PlannerConfig(**{k: fleet.planner[k] for k in CONFIG_KEYS if k in fleet.planner})
    deadline = float(fleet.planner.get("time_limit_s", 30.0))
    sampling = hard.sampling_error_m()
    extra_obstacle, extra_separation = 0.0, 0.0
    # more room around obstacles only as far as every start and goal can still be planned from
    room = endpoint_room(grid, required) - (required.uav_radius_m + m_o)
    for rounds in range(1, FLYABLE_ROUNDS + 1):
        planning = dataclasses.replace(required, d_min_m=required.d_min_m + 2 * m + extra_separation,
                                       uav_radius_m=required.uav_radius_m + m_o + extra_obstacle,
                                       radius_parts=_radius_parts(required, m_o, extra_obstacle))
        sol, report, whole = _plan_with_returns(grid, planning, cfg, deadline, fleet, progress)
        flyable = flyable_plan(sol, limits, hard_limits=hard)
        judge = dataclasses.replace(whole, d_min_m=required.d_min_m + 2 * m + sampling,
                                    uav_radius_m=required.uav_radius_m + m_o + sampling, speed_m_s=fleet.max_speed_m_s,
                                    radius_parts=_radius_parts(required, m_o) + (("sampling error", sampling),))
        flyable_report = _judge_tightening(grid, judge, flyable)
        if flyable_report.ok:
            break
        short = {k: max([v.shortfall_m for v in flyable_report.violations if v.kind == k], default=0.0)
                 for k in (ViolationKind.OBSTACLE, ViolationKind.SEPARATION)}
        if not any(short.values()):
            raise GcsError(f"the flyable trajectories fail: {flyable_report.summary()}")
        if short[ViolationKind.OBSTACLE] and extra_obstacle >= room:
            raise GcsError(f"the flyable trajectories come closer to obstacles than the obstacle margin {m_o} m "
                           f"({flyable_report.summary()}), and a start or goal is too close to an obstacle to plan "
                           f"with more room: lower [planner] obstacle_margin_m or move it")
        extra_obstacle = min(room, extra_obstacle + short[ViolationKind.OBSTACLE] + 0.02) if short[ViolationKind.OBSTACLE] else extra_obstacle
        extra_separation += short["separation"] + 0.02 if short["separation"] else 0.0
        log.info("flyable trajectories miss the margins by %.4f m (obstacles) / %.4f m (separation): planning "
                 "again with more room", short[ViolationKind.OBSTACLE], short["separation"])
    else:
        raise GcsError(f"after {FLYABLE_ROUNDS} rounds the flyable trajectories still miss the tracking margin "
                       f"{m} m: {flyable_report.summary()}")
    ends = {v.name: EndAction.LAND for v in fleet.vehicles if v.end == EndAction.RTL}  # a return lands at home
    missions = fleet_missions(sol, fleet, start_utc_s=start_utc_s, start_delay_s=start_delay_s,
                              straight_tol_m=STRAIGHT_TOL_M, ends=ends)
    required_whole = dataclasses.replace(whole, d_min_m=required.d_min_m, uav_radius_m=required.uav_radius_m,
                                         speed_m_s=fleet.max_speed_m_s, radius_parts=())
    mission_report = judge_missions(grid, required_whole, missions, fleet)
    return FleetPlan(grid, required_whole, m, sol, report, flyable, flyable_report, missions, mission_report, rounds,
                     start_utc_s, start_delay_s, m_o)


def _radius_parts(required: Task, m_o: float, extra_m: float = 0.0) -> tuple[tuple[str, float], ...]:
    """What the planning radius is made of, named as the fleet file names them (``Task.radius_parts``):
    a start in an obstacle then says the UAV radius and the margin apart."""
    parts = (("UAV radius", required.uav_radius_m), ("obstacle margin", m_o))
    return parts + ((("room for the flyable trajectories' corners", extra_m),) if extra_m > 0 else ())


def endpoint_room(grid, task: Task) -> float:
    """The largest UAV radius every start and goal stays plannable with (the planner needs about
    1.5 cells of certified clearance around a point to join it to its graph)."""
    from planner.maps.freespace import FreeSpaceChecker

    pts = np.array([p for u in task.uavs for p in (u.start, u.goal)], dtype=float)
    return float(FreeSpaceChecker(grid, 0.0).point_clearance(pts).min()) - 1.6 * grid.resolution_m


def _judge_tightening(grid, judge: Task, flyable: FlyablePlan, rounds: int = 6) -> VerifyReport:
    """The verdict on the flyable trajectories; where a blended corner cuts into the obstacle
    margin, its windows are first narrowed (up to the vehicle's full limits) and judged again."""
    report = verify(grid, judge, flyable.sampled())
    for _ in range(rounds):
        where: dict[str, list[float]] = {}
        for v in report.violations:
            if v.kind == ViolationKind.OBSTACLE and v.t_s is not None:
                where.setdefault(v.uav, []).append(v.t_s)
        if report.ok or not where or not flyable.tighten(where):
            return report
        report = verify(grid, judge, flyable.sampled())
    return report


def judge_missions(grid: OccupancyGrid, task: Task, missions: dict[str, Mission], fleet: Fleet) -> VerifyReport:
    """``planner.verify`` on the trajectories the missions encode (exact over continuous time),
    each from its own start: a start delay or time of day is part of the timing."""
    timed = trajectories_of({u.name: missions[u.name] for u in task.uavs}, fleet.geo)
    paths = [timed[u.name] for u in task.uavs]
    return verify(grid, task, Solution(SOLVED, paths, planner="missions"), endpoint_tol_m=ENCODED_TOL_M)


def whole_flight_task(task: Task, fleet: Fleet) -> Task:
    """The task of the whole flight: a vehicle ending with ``rtl`` ends at its start (its planned
    return), the others at their goals."""
    returning = {v.name for v in fleet.vehicles if v.end == EndAction.RTL}
    return dataclasses.replace(task, uavs=tuple(UavTask(u.name, u.start, u.start if u.name in returning else u.goal)
                                                for u in task.uavs))


def _plan_with_returns(grid, task: Task, cfg, deadline: float, fleet: Fleet, progress=None):
    """The plan (verified against ``task``) and, for vehicles ending with ``rtl``, the planned
    return appended; returns (solution, report, the task the whole flight keeps)."""
    sol = _solve(grid, task, cfg, deadline, "the plan", progress)
    report = verify(grid, task, sol)
    if not report.ok:
        raise GcsError(f"planning failed: the plan does not verify: {report.summary()}")
    returning = {v.name for v in fleet.vehicles if v.end == EndAction.RTL}
    if not returning:
        return sol, report, task
    back = dataclasses.replace(task, uavs=tuple(UavTask(u.name, u.goal, u.start if u.name in returning else u.goal)
                                                for u in task.uavs))
    sol_back = _solve(grid, back, cfg, deadline, "the return", progress)
    if not verify(grid, back, sol_back).ok:
        raise GcsError("planning failed: the return plan does not verify")
    t_back = max(p.arrival_s for p in sol.paths)  # the return starts when everybody has arrived
    by_name = {p.name: p for p in sol_back.paths}
    paths = []
    for p in sol.paths:
        r = by_name[p.name]
        t = np.concatenate([p.t_s, [t_back] if t_back > p.arrival_s else [], r.t_s[1:] + t_back])
        xy = np.vstack([p.xy_m, p.xy_m[-1:] if t_back > p.arrival_s else np.zeros((0, 2)), r.xy_m[1:]])
        paths.append(TimedPath(p.name, t, xy))
    whole = whole_flight_task(task, fleet)
    combined = Solution(SOLVED, paths, sol.planning_time_s + sol_back.planning_time_s,
                        {"outbound": sol.stats, "return": sol_back.stats})
    report = verify(grid, whole, combined)
    if not report.ok:
        raise GcsError(f"planning failed: the flight with its return does not verify: {report.summary()}")
    return combined, report, whole


def _solve(grid, task, cfg, deadline, what: str, progress=None) -> Solution:
    sol = plan(grid, task, cfg, deadline_s=deadline, progress=progress)
    if sol.status != SOLVED:
        raise GcsError(f"planning failed ({what}): {sol.status}" + (f" ({sol.message})" if sol.message else ""))
    return sol
