"""LNS [11]: an initial solution improved by destroy-and-repair (MAPF-LNS, Li et al., 2021).

Initial solution: prioritised planning in a random order (SIPP on the lattice, each UAV
against the UAVs before it and the starts of those after it), restarted with a new order
when a UAV finds no path. Then ``lns_iterations`` (10, as in the paper) rounds: choose a
neighbourhood of ``lns_neighbourhood`` UAVs, remove their paths, replan them one by one in a
random order against all the others, and keep the result if the sum of arrival times fell.
Neighbourhoods alternate between the two rules of the paper [11] that need no map analysis:
agent-based (the UAV delayed most against its own shortest time, with the UAVs whose paths
come nearest its shortest path -- a spatial stand-in for the random walk that finds the
UAVs blocking it) and random.

Left out: the intersection-based neighbourhood and the adaptive choice between rules.
"""
from __future__ import annotations

import time

import numpy as np

from ..maps.field import ClearanceField
from ..maps.grid import OccupancyGrid
from ..solution import NO_SOLUTION, TIMEOUT, Solution, TimedPath
from ..task import Task
from .common import (
    BaselineConfig,
    PrioritisedPlanner,
    failed,
    low_level,
    on_grid,
    out_of_time,
    solved,
)

NAME = "lns"
MAX_RESTARTS = 50


def prioritised(pp: PrioritisedPlanner, order: list[int], fixed: dict[int, TimedPath]) -> dict[int, TimedPath] | None:
    """Plan the UAVs of ``order`` one after another against ``fixed`` and those planned before."""
    done = dict(fixed)
    for k, i in enumerate(order):
        p = pp.plan(i, list(done.values()), waiting=order[k + 1:])
        if p is None:
            return None
        done[i] = p
    return done


def neighbourhood(it: int, paths: dict[int, TimedPath], solo: dict[int, TimedPath], size: int,
                  rng: np.random.Generator) -> list[int]:
    n = len(paths)
    if it % 2 == 1:
        return sorted(rng.choice(n, size=size, replace=False).tolist())
    delayed = max(range(n), key=lambda i: paths[i].arrival_s - solo[i].arrival_s)
    ref = solo[delayed].xy_m

    def nearness(j: int) -> float:
        d = np.hypot(*(paths[j].xy_m[:, None, :] - ref[None, :, :]).transpose(2, 0, 1))
        return float(d.min())

    others = sorted((j for j in range(n) if j != delayed), key=nearness)
    return sorted([delayed] + others[: size - 1])


def plan_lns(grid: OccupancyGrid, task: Task, config: BaselineConfig | None = None, deadline_s: float = 60.0,
             field: ClearanceField | None = None) -> Solution:
    config = config or BaselineConfig()
    t_begin = time.perf_counter()
    deadline = t_begin + deadline_s
    roadmap, starts, goals, stats = on_grid(grid, task, config, field, t_begin)
    stats.update(restarts=0, improvements=0)
    pp = PrioritisedPlanner(roadmap, starts, goals, task, low_level(task, config, deadline))
    rng = np.random.default_rng(config.seed)
    n = len(task.uavs)
    solo = {}
    for i in range(n):
        p = pp.plan(i, [])
        if p is None:
            return failed(NAME, pp.failure(deadline), t_begin, stats,
                          f"no path for UAV {task.uavs[i].name!r}")
        solo[i] = p
    paths = None
    while paths is None:
        if out_of_time(deadline) or stats["restarts"] >= MAX_RESTARTS:
            status = TIMEOUT if out_of_time(deadline) else NO_SOLUTION
            return failed(NAME, status, t_begin, {**stats, "low_level_calls": pp.calls}, "no initial solution")
        paths = prioritised(pp, rng.permutation(n).tolist(), {})
        stats["restarts"] += paths is None
    stats["initial_cost_s"] = sum(p.arrival_s for p in paths.values())
    size = min(config.lns_neighbourhood, n)
    for it in range(config.lns_iterations):
        if out_of_time(deadline):
            break  # anytime: the current solution stands
        chosen = neighbourhood(it, paths, solo, size, rng)
        rest = {i: p for i, p in paths.items() if i not in chosen}
        new = prioritised(pp, rng.permutation(chosen).tolist(), rest)
        if new is not None and sum(p.arrival_s for p in new.values()) < sum(p.arrival_s for p in paths.values()) - 1e-9:
            paths = new
            stats["improvements"] += 1
    stats["low_level_calls"] = pp.calls
    return solved(NAME, [paths[i] for i in range(n)], t_begin, stats)
