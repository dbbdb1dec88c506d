"""CBS-MP [3]: conflict-based search over one probabilistic roadmap per UAV (Solis et al., 2021).

Each UAV samples its own PRM: ``prm_vertices`` (N_V, 500 by default as in the paper) points
uniform in the certified free space plus its start and goal, each joined to its k nearest
where the straight segment is certified (k-nearest PRM*: k = ceil(2 e ln n), 34 at N_V = 500,
unless ``prm_neighbours`` fixes it). The high level is the same constraint
tree as CBS (``cbs.search`` over the disjoint union of the roadmaps, so each UAV searches only
its own); the low level is SIPP with the exact reverse-Dijkstra heuristic on the roadmap.
Building the roadmaps is part of the planning time (they depend on the seed and the task).

Left out: roadmap densification when a UAV finds no path (the PRM is built once; a roadmap
that does not join start and goal gives ``no_solution``) and path smoothing.
"""
from __future__ import annotations

import time

import numpy as np

from ..maps.field import ClearanceField
from ..maps.grid import OccupancyGrid
from ..solution import Solution
from ..task import Task
from .cbs import search
from .common import BaselineConfig, failed, prepare
from ..graph.roadmap import prm_roadmap, union

NAME = "cbs-mp"


def plan_cbs_mp(grid: OccupancyGrid, task: Task, config: BaselineConfig | None = None, deadline_s: float = 60.0,
                field: ClearanceField | None = None) -> Solution:
    config = config or BaselineConfig()
    t_begin = time.perf_counter()
    field = prepare(grid, task, config, field)
    maps, starts, goals = [], [], []
    for i, u in enumerate(task.uavs):
        own = Task((u,), task.d_min_m, task.speed_m_s, task.uav_radius_m, task.land_at_goal, task.source)
        rng = np.random.default_rng([config.seed, i])
        r, s, g = prm_roadmap(field, own, config.prm_vertices, rng, config.prm_neighbours, key=f"prm{i}")
        maps.append(r)
        starts.append(s[0])
        goals.append(g[0])
    roadmap, offsets = union(maps, "cbs-mp")
    starts = [s + o for s, o in zip(starts, offsets)]
    goals = [g + o for g, o in zip(goals, offsets)]
    stats = {"roadmap_s": time.perf_counter() - t_begin, "roadmap_vertices": roadmap.n_vertices}
    comp = roadmap.components()
    for u, s, g in zip(task.uavs, starts, goals):
        if comp[s] != comp[g]:
            return failed(NAME, "no_solution", t_begin, stats,
                          f"the roadmap of UAV {u.name!r} does not join its start and goal (N_V = {config.prm_vertices})")
    return search(roadmap, starts, goals, task, config, t_begin + deadline_s, t_begin, stats, NAME)
