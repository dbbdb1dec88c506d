"""What the baselines share: their parameters, input checks, conflict detection, prioritised planning.

Every baseline solves the problem of paper section 3 exactly as LRCG does -- discs of the UAV
radius, d_min between UAVs in continuous time, the speed limit, the sum of arrival times -- with
the same low level (``planner.search.lowlevel``, compiled on their roadmaps as on LRCG views:
SIPP over closed-form safe intervals, an exact reverse-Dijkstra heuristic) on its own search
space, and returns the same ``Solution`` so that ``planner.verify`` judges them all.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..api import validate_points
from ..errors import PlannerError
from ..maps.field import ClearanceField
from ..maps.freespace import FreeSpaceChecker
from ..maps.grid import OccupancyGrid
from ..search.lowlevel import LowLevel, SearchEnd, SearchLimits, to_timed_path
from ..search.spacetime import FOREVER_S, SegmentSet
from ..solution import NO_SOLUTION, SOLVED, TIMEOUT, Solution, TimedPath
from ..task import Task
from ..verify.separation import violation_intervals
from ..graph.roadmap import grid_roadmap


@dataclass(frozen=True)
class BaselineConfig:
    """Parameters of the baselines (defaults: the paper's where it gives them)."""

    # lattice of CBS, PBS and LNS: 0 = the map's own cells, as in the paper; never finer than them
    grid_spacing_m: float = 0.0
    wait_s: float = 0.5  # wait action of the low level, as LRCG's
    max_expansions: int = 40000  # per low-level search
    max_nodes: int = 2000  # constraint-tree (CBS, CBS-MP) or priority-tree (PBS) nodes
    lns_iterations: int = 10  # destroy-and-repair iterations (paper: 10)
    lns_neighbourhood: int = 4  # UAVs replanned per iteration
    prm_vertices: int = 500  # N_V of CBS-MP (paper: 500)
    prm_neighbours: int = 0  # k of the k-nearest PRM; 0 = PRM*'s k(n) = ceil(2 e ln n), which grows with N_V
    seed: int = 0  # LNS's orders and neighbourhoods, CBS-MP's samples (CBS and PBS are deterministic)
    max_cell_m: float = 0.05  # distance-field resolution, as LRCG's

    def __post_init__(self) -> None:
        if self.grid_spacing_m < 0 or self.wait_s <= 0:
            raise PlannerError("grid_spacing_m must be >= 0 and wait_s > 0")
        if self.prm_vertices < 2 or self.lns_neighbourhood < 1 or self.lns_iterations < 0:
            raise PlannerError("prm_vertices >= 2, lns_neighbourhood >= 1 and lns_iterations >= 0 are required")


def prepare(grid: OccupancyGrid, task: Task, config: BaselineConfig, field: ClearanceField | None) -> ClearanceField:
    """The distance field (built if not given) after checking every start and goal like LRCG does."""
    if field is None:
        field = ClearanceField(grid, task.uav_radius_m, config.max_cell_m)
    elif abs(field.uav_radius_m - task.uav_radius_m) > 1e-12:
        raise PlannerError(f"the distance field was built for a UAV radius of {field.uav_radius_m} m, "
                           f"the task has {task.uav_radius_m} m")
    validate_points(grid, field, task, FreeSpaceChecker(grid, task.uav_radius_m))
    return field


def on_grid(grid: OccupancyGrid, task: Task, config: BaselineConfig, field: ClearanceField | None, t_begin: float):
    """Checked input, then the lattice of the grid baselines: (roadmap, starts, goals, stats)."""
    field = prepare(grid, task, config, field)
    roadmap, starts, goals = grid_roadmap(field, task, spacing_for(grid, config))
    stats = {"roadmap_s": time.perf_counter() - t_begin, "roadmap_vertices": roadmap.n_vertices}
    return roadmap, starts, goals, stats


def low_level(task: Task, config: BaselineConfig, deadline: float) -> LowLevel:
    return LowLevel(task.speed_m_s, task.d_min_m, SearchLimits(config.max_expansions, deadline, config.wait_s))


def conflict_between(a: TimedPath, b: TimedPath, d_min: float, land_at_goal: bool = False) -> tuple[float, float] | None:
    """The first interval over which two paths are closer than d_min, or None."""
    t_to = min(a.arrival_s, b.arrival_s) if land_at_goal else None
    iv = violation_intervals(a.t_s, a.xy_m, b.t_s, b.xy_m, d_min, 0.0, t_to)
    return iv[0] if iv else None


def conflicting_pairs(paths: list[TimedPath | None], d_min: float, land_at_goal: bool = False,
                      only: set[int] | None = None) -> dict[tuple[int, int], tuple[float, float]]:
    """Every conflicting pair (i < j) and its first violation interval (pairs touching ``only``)."""
    out = {}
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            if only is not None and i not in only and j not in only:
                continue
            if paths[i] is None or paths[j] is None:
                continue
            c = conflict_between(paths[i], paths[j], d_min, land_at_goal)
            if c is not None:
                out[(i, j)] = c
    return out


def obstacles_of(task: Task, fixed: list[TimedPath], waiting_starts: list[np.ndarray] = ()) -> SegmentSet:
    """Moving obstacles for prioritised planning: the fixed UAVs over their whole flight (standing
    at the goal afterwards unless they land), and UAVs not planned yet standing at their starts at
    t = 0 (for as long as it takes to leave them: d_min at full speed)."""
    items = [(k, p.t_s, p.xy_m, 0.0, p.arrival_s if task.land_at_goal else FOREVER_S) for k, p in enumerate(fixed)]
    hold = task.d_min_m / task.speed_m_s
    for k, s in enumerate(waiting_starts):
        items.append((len(fixed) + k, np.array([0.0]), np.asarray(s, dtype=float)[None], 0.0, hold))
    return SegmentSet.from_trajectories(items)


class PrioritisedPlanner:
    """Plans one UAV at a time on a roadmap against the paths fixed before it (SIPP)."""

    def __init__(self, roadmap, starts: list[int], goals: list[int], task: Task, low: LowLevel):
        self.roadmap, self.starts, self.goals, self.task, self.low = roadmap, starts, goals, task, low
        self.calls = 0
        self.lost_to_budget = False  # a search failed on time or expansions, not by exhausting the roadmap

    def plan(self, i: int, fixed: list[TimedPath], waiting: list[int] = ()) -> TimedPath | None:
        """UAV i's earliest arrival avoiding ``fixed`` and the starts of the ``waiting`` UAVs."""
        self.calls += 1
        waiting_starts = [self.task.uavs[j].start for j in waiting if j != i]
        obstacles = obstacles_of(self.task, fixed, waiting_starts)
        gp = self.low.search(self.roadmap, self.starts[i], self.goals[i], obstacles)
        if gp is None:
            self.lost_to_budget |= self.low.last_reason is not SearchEnd.EXHAUSTED
            return None
        return to_timed_path(self.task.uavs[i].name, gp, self.roadmap, self.task.speed_m_s)

    def failure(self, deadline: float) -> str:
        """How a search that found nothing ended: ``timeout`` when the deadline passed or a
        low-level search ran out of a budget (no proof), else ``no_solution``."""
        return TIMEOUT if out_of_time(deadline) or self.lost_to_budget else NO_SOLUTION


def solved(planner: str, paths: list[TimedPath], t_begin: float, stats: dict) -> Solution:
    return Solution(SOLVED, paths, time.perf_counter() - t_begin, stats, planner=planner)


def failed(planner: str, status: str, t_begin: float, stats: dict, message: str) -> Solution:
    return Solution(status, [], time.perf_counter() - t_begin, stats, planner=planner, message=message)


def out_of_time(deadline: float) -> bool:
    return time.perf_counter() > deadline


def spacing_for(grid: OccupancyGrid, config: BaselineConfig) -> float:
    """The lattice spacing: the configured one, but never finer than the map's cells."""
    return max(config.grid_spacing_m, grid.resolution_m)
