"""CBS [4] on the occupancy-grid lattice, in continuous time with distance-based conflicts.

The high level is the constraint tree of ``planner.search.hcbs`` with its refinement stage switched
off (``Hcbs(refine=False)``): best-first on the sum of arrival times, the earliest conflict
split into two children, each forbidding one UAV the other's trajectory over the conflict's
moves. Using the same high level for CBS, CBS-MP and LRCG-HCBS keeps the comparison about
the search spaces and LRCG's stages, not about two implementations of a constraint tree.

The low level is SIPP on the 8-connected lattice (``roadmap.grid_roadmap``) with the exact
reverse-Dijkstra heuristic. Left out: the CCBS constraint form (unsafe intervals of one's own
action, which makes continuous-time CBS complete), and the usual CBS improvements (bypass,
prioritising cardinal conflicts, disjoint splitting); the tree has a node limit and a deadline.
"""
from __future__ import annotations

import time

from ..maps.field import ClearanceField
from ..maps.grid import OccupancyGrid
from ..search.hcbs import Hcbs
from ..solution import Solution
from ..task import Task
from .common import BaselineConfig, failed, low_level, on_grid, solved
from ..graph.roadmap import Roadmap

NAME = "cbs"


def search(roadmap: Roadmap, starts, goals, task: Task, config: BaselineConfig, deadline: float, t_begin: float,
           stats: dict, name: str) -> Solution:
    """Plain CBS over a roadmap (shared with CBS-MP)."""
    names = [u.name for u in task.uavs]
    tree = Hcbs(roadmap, starts, goals, names, task.speed_m_s, task.d_min_m, low_level(task, config, deadline),
                config.max_nodes, deadline, task.land_at_goal, refine=False)
    result = tree.run()
    stats.update(result.stats)
    if result.status != "solved":
        return failed(name, result.status, t_begin, stats, "out of time or nodes" if result.status == "timeout"
                      else "the search space is exhausted")
    return solved(name, result.timed, t_begin, stats)


def plan_cbs(grid: OccupancyGrid, task: Task, config: BaselineConfig | None = None, deadline_s: float = 60.0,
             field: ClearanceField | None = None) -> Solution:
    config = config or BaselineConfig()
    t_begin = time.perf_counter()
    roadmap, starts, goals, stats = on_grid(grid, task, config, field, t_begin)
    return search(roadmap, starts, goals, task, config, t_begin + deadline_s, t_begin, stats, NAME)
