"""The independent judge of plans: every test and benchmark trusts only this.

``verify(grid, task, solution)`` checks, for every UAV, that the path starts at its start at
t = 0 and ends at its goal, that time runs forward, that no segment is faster than the speed
limit, that every segment lies in the free space of the inflated grid (exact segment-to-cell
distances, ``FreeSpaceChecker``), and for every pair the exact minimum distance over continuous
time (``separation``). It uses nothing of the planner's graph, field or search.
"""
from __future__ import annotations


import math
from dataclasses import dataclass, field

import numpy as np

from ..maps.freespace import FreeSpaceChecker
from ..maps.grid import OccupancyGrid
from ..solution import SOLVED, Solution
from ..task import Task
from ..verify_kinds import ViolationKind
from .separation import min_separation, pair_lower_bounds

POS_TOL_M = 1e-6
SPEED_TOL = 1e-6


@dataclass(frozen=True)
class Violation:
    """One way the plan is wrong, with where and when."""

    kind: ViolationKind
    uav: str
    detail: str
    t_s: float | None = None
    xy_m: tuple[float, float] | None = None
    other: str | None = None
    shortfall_m: float = 0.0  # obstacle, separation: how far the plan falls short of the requirement

    def __str__(self) -> str:
        where = f" at t={self.t_s:.3f} s" if self.t_s is not None else ""
        if self.xy_m is not None:
            where += f" ({self.xy_m[0]:.3f}, {self.xy_m[1]:.3f})"
        who = f"{self.uav} and {self.other}" if self.other else self.uav
        return f"{self.kind}: {who}{where}: {self.detail}"


@dataclass
class VerifyReport:
    """The verdict: ok, every violation, and the closest approach of any two UAVs."""

    violations: list[Violation] = field(default_factory=list)
    min_separation_m: float = math.inf
    min_separation_pair: tuple[str, str] | None = None
    min_separation_t_s: float | None = None
    min_separation_xy_m: tuple[float, float] | None = None
    #: the smallest distance of any path beyond the UAV radius from the obstacles (negative: inside)
    min_clearance_m: float = math.inf
    min_clearance_uav: str | None = None

    @property
    def ok(self) -> bool:
        return not self.violations

    def summary(self) -> str:
        if self.ok:
            return f"verified: minimum separation {self.min_separation_m:.3f} m"
        return f"{len(self.violations)} violation(s); first: {self.violations[0]}"


def verify(grid: OccupancyGrid, task: Task, solution: Solution, checker: FreeSpaceChecker | None = None,
           endpoint_tol_m: float = POS_TOL_M) -> VerifyReport:
    """Judge ``solution`` against ``task`` on ``grid``. ``endpoint_tol_m``: how far from its start
    and goal a path may begin and end (missions as encoded are quantised to about 1 cm)."""
    rep = VerifyReport()
    if solution.status != SOLVED:
        rep.violations.append(Violation(ViolationKind.STATUS, "-", f"status is {solution.status!r}, not 'solved'"))
        return rep
    names = [u.name for u in task.uavs]
    by_name = {p.name: p for p in solution.paths}
    if sorted(by_name) != sorted(names) or len(solution.paths) != len(names):
        rep.violations.append(Violation(ViolationKind.PATHS, "-", f"paths for {sorted(by_name)}, task has {sorted(names)}"))
        return rep
    checker = checker or FreeSpaceChecker(grid, task.uav_radius_m)
    paths = [by_name[n] for n in names]
    own = [_check_one(rep, checker, task, u, p, endpoint_tol_m) for u, p in zip(task.uavs, paths)]
    hits = _check_obstacles(rep, checker, paths)
    for found, segs in zip(own, hits):
        rep.violations.extend(found + sorted(segs, key=lambda x: x.t_s))
    _check_separation(rep, task, paths)
    return rep


def _check_obstacles(rep: VerifyReport, checker: FreeSpaceChecker, paths) -> list[list[Violation]]:
    """Every segment's exact clearance where it can matter, per UAV the obstacle violations;
    sets ``rep.min_clearance_m``. A segment whose lower bound (``segment_clearance_piece_bounds``)
    is at least both 0 and the smallest clearance found so far can neither violate nor be the
    minimum: the segments of all UAVs are judged together, smallest bound first, so that the
    minimum is found early (judged UAV by UAV with the half-length bound, a 64-UAV plan took
    1.8 s here, most of it on long segments far from any wall)."""
    found: list[list[Violation]] = [[] for _ in paths]
    owner, first, a, b = [], [], [], []
    for u, p in enumerate(paths):
        xy = p.xy_m
        step = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        segs = [k for k in range(len(xy) - 1) if not (step[k] == 0 and k > 0)]
        owner += [u] * len(segs)
        first += segs
        a.append(xy[segs])
        b.append(xy[[k + 1 for k in segs]])
    if not owner:
        return found
    a, b = np.vstack(a), np.vstack(b)
    bounds = checker.segment_clearance_piece_bounds(a, b)
    best_u = None
    for j in np.lexsort((np.arange(len(bounds)), bounds)):
        if bounds[j] >= max(0.0, rep.min_clearance_m):
            break
        u, k = owner[j], first[j]
        c = checker.segment_clearance(a[j], b[j])
        # ties go to the UAV listed first, as when the UAVs were judged one after another
        if c < rep.min_clearance_m or (c == rep.min_clearance_m and best_u is not None and u < best_u):
            rep.min_clearance_m, rep.min_clearance_uav, best_u = float(c), paths[u].name, u
        if c < -1e-9:
            p = paths[u]
            found[u].append(Violation(ViolationKind.OBSTACLE, p.name, f"segment {k} comes {-c:.4f} m inside the inflated obstacles",
                                      float(p.t_s[k]), tuple(map(float, p.xy_m[k])), None, -c))
    return found


def _check_separation(rep: VerifyReport, task: Task, paths) -> None:
    """The exact closest approach of every pair where it can matter: pairs in the order of a
    lower bound of their distance (``separation.pair_lower_bounds``), until the bound is at least
    both d_min and the closest approach found so far. Sets ``rep.min_separation_*`` (ties go to
    the pair first in the task's order, as when every pair was judged in turn) and adds the
    separation violations in that order."""
    n = len(paths)
    if n < 2:
        return
    lb = pair_lower_bounds([(p.t_s, p.xy_m) for p in paths], task.land_at_goal)
    iu, ju = np.triu_indices(n, 1)
    bound = lb[iu, ju]
    found = []
    best = None
    for idx in np.lexsort((ju, iu, bound)):
        if bound[idx] >= task.d_min_m and bound[idx] > rep.min_separation_m:
            break
        i, j = int(iu[idx]), int(ju[idx])
        a, b = paths[i], paths[j]
        t_to = min(a.arrival_s, b.arrival_s) if task.land_at_goal else None
        d, t, pa, pb = min_separation(a.t_s, a.xy_m, b.t_s, b.xy_m, 0.0, t_to)
        if d < rep.min_separation_m or (d == rep.min_separation_m and best is not None and (i, j) < best):
            mid = (pa + pb) / 2
            best = (i, j)
            rep.min_separation_m, rep.min_separation_pair = d, (a.name, b.name)
            rep.min_separation_t_s, rep.min_separation_xy_m = t, (float(mid[0]), float(mid[1]))
        if d < task.d_min_m - POS_TOL_M:
            found.append(((i, j), Violation(ViolationKind.SEPARATION, a.name, f"{d:.4f} m apart, d_min is {task.d_min_m} m",
                                            t, (float(pa[0]), float(pa[1])), b.name, task.d_min_m - d)))
    rep.violations.extend(v for _, v in sorted(found, key=lambda x: x[0]))


def _check_one(rep: VerifyReport, checker: FreeSpaceChecker, task: Task, u, path, endpoint_tol_m: float) -> list[Violation]:
    """One UAV's start, goal, time, speed and (a path of one point) standing place; its
    segments are judged with every other UAV's (``_check_obstacles``)."""
    out: list[Violation] = []
    t, xy = path.t_s, path.xy_m
    if abs(t[0]) > 1e-9:
        out.append(Violation(ViolationKind.START, u.name, f"path starts at t={t[0]:.3f} s, not 0", float(t[0])))
    if math.dist(xy[0], u.start) > endpoint_tol_m:
        out.append(Violation(ViolationKind.START, u.name, f"starts {math.dist(xy[0], u.start):.4f} m from its start",
                           0.0, tuple(map(float, xy[0]))))
    if math.dist(xy[-1], u.goal) > endpoint_tol_m:
        out.append(Violation(ViolationKind.GOAL, u.name, f"ends {math.dist(xy[-1], u.goal):.4f} m from its goal",
                           float(t[-1]), tuple(map(float, xy[-1]))))
    dt = np.diff(t)
    step = np.hypot(*np.diff(xy, axis=0).T) if len(t) > 1 else np.zeros(0)
    for k in np.nonzero(dt <= 0)[0]:
        if dt[k] < 0 or step[k] > POS_TOL_M:
            out.append(Violation(ViolationKind.TIME, u.name, f"time does not run forward between points {k} and {k + 1}",
                                            float(t[k]), tuple(map(float, xy[k]))))
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, step / dt, 0.0)
    for k in np.nonzero(speed > task.speed_m_s * (1 + SPEED_TOL) + 1e-9)[0]:
        out.append(Violation(ViolationKind.SPEED, u.name, f"{speed[k]:.3f} m/s, limit {task.speed_m_s} m/s",
                           float(t[k]), tuple(map(float, xy[k]))))
    if len(xy) == 1 and checker.point_clearance(xy)[0] < -1e-9:
        out.append(Violation(ViolationKind.OBSTACLE, u.name, "stands in an obstacle", 0.0, tuple(map(float, xy[0]))))
    return out
