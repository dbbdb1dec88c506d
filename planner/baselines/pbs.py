"""PBS [8]: priority-based search on the occupancy-grid lattice.

The high level is a depth-first search over partial priority orders (Ma et al., 2019). The
root plans every UAV alone. A node with a conflict between UAVs i and j gets two children,
one adding i before j and one j before i; in a child the lower UAV and every UAV below it
are replanned in topological order, each one (when it is the new lower UAV or collides with a
UAV above it) by SIPP against the paths of all UAVs above it as moving obstacles. A child
whose replanning fails is dropped; the child with the lower sum of arrival times is explored
first.

Left out: PBS's lazy conflict selection heuristics and the "PP with a fixed order first"
restart; a node limit and a deadline end the search with ``timeout``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from ..maps.field import ClearanceField
from ..maps.grid import OccupancyGrid
from ..solution import TIMEOUT, Solution, TimedPath
from ..task import Task
from .common import (
    BaselineConfig,
    PrioritisedPlanner,
    conflicting_pairs,
    failed,
    low_level,
    on_grid,
    out_of_time,
    solved,
)

NAME = "pbs"


@dataclass
class PriorityNode:
    above: dict[int, frozenset[int]]  # UAV -> the UAVs ranked above it (transitively closed)
    paths: list[TimedPath]
    conflicts: dict[tuple[int, int], tuple[float, float]]

    @property
    def cost(self) -> float:
        return sum(p.arrival_s for p in self.paths)


def with_priority(above: dict[int, frozenset[int]], hi: int, lo: int, n: int) -> dict[int, frozenset[int]]:
    """The transitive closure after adding ``hi`` before ``lo``."""
    new = dict(above)
    gained = above.get(hi, frozenset()) | {hi}
    for k in range(n):
        if k == lo or lo in above.get(k, ()):
            new[k] = new.get(k, frozenset()) | gained
    return new


def lower_in_order(above: dict[int, frozenset[int]], lo: int, n: int) -> list[int]:
    """``lo`` and every UAV below it, each after all the UAVs above it."""
    group = [k for k in range(n) if k == lo or lo in above.get(k, ())]
    return sorted(group, key=lambda k: len(above.get(k, ())))


class Pbs:
    def __init__(self, pp: PrioritisedPlanner, task: Task, config: BaselineConfig, deadline: float):
        self.pp, self.task, self.config, self.deadline = pp, task, config, deadline
        self.n = len(task.uavs)
        self.stats = {"pt_nodes": 0, "low_level_calls": 0}

    def _update(self, node: PriorityNode, above, lo: int) -> PriorityNode | None:
        paths = list(node.paths)
        d_min = self.task.d_min_m
        for k in lower_in_order(above, lo, self.n):
            higher = above.get(k, frozenset())
            if k != lo and not conflicting_pairs([paths[k]] + [paths[a] for a in higher], d_min,
                                                 self.task.land_at_goal, only={0}):
                continue
            p = self.pp.plan(k, [paths[a] for a in sorted(higher)])
            if p is None:
                return None
            paths[k] = p
        return PriorityNode(above, paths, conflicting_pairs(paths, d_min, self.task.land_at_goal))

    def run(self) -> tuple[str, list[TimedPath]]:
        paths = []
        for i in range(self.n):
            p = self.pp.plan(i, [])
            if p is None:
                return self.pp.failure(self.deadline), []
            paths.append(p)
        stack = [PriorityNode({}, paths, conflicting_pairs(paths, self.task.d_min_m, self.task.land_at_goal))]
        self.stats["pt_nodes"] = 1
        while stack:
            if out_of_time(self.deadline) or self.stats["pt_nodes"] >= self.config.max_nodes:
                return TIMEOUT, []
            node = stack.pop()
            if not node.conflicts:
                return "solved", node.paths
            (i, j), _ = min(node.conflicts.items(), key=lambda kv: kv[1][0])
            children = []
            for hi, lo in ((i, j), (j, i)):
                if lo in node.above.get(hi, ()):  # lo is already above hi: the order would cycle
                    continue
                child = self._update(node, with_priority(node.above, hi, lo, self.n), lo)
                self.stats["pt_nodes"] += 1
                if child is not None:
                    children.append(child)
            stack.extend(sorted(children, key=lambda c: -c.cost))  # the cheaper child is popped first
        # a child lost to the deadline or a search budget (``_update``) is no proof: timeout
        return self.pp.failure(self.deadline), []


def plan_pbs(grid: OccupancyGrid, task: Task, config: BaselineConfig | None = None, deadline_s: float = 60.0,
             field: ClearanceField | None = None) -> Solution:
    config = config or BaselineConfig()
    t_begin = time.perf_counter()
    deadline = t_begin + deadline_s
    roadmap, starts, goals, stats = on_grid(grid, task, config, field, t_begin)
    pp = PrioritisedPlanner(roadmap, starts, goals, task, low_level(task, config, deadline))
    search = Pbs(pp, task, config, deadline)
    status, paths = search.run()
    stats.update(search.stats, low_level_calls=pp.calls)
    if status != "solved":
        return failed(NAME, status, t_begin, stats, "out of time or nodes" if status == TIMEOUT
                      else "no priority order resolves the conflicts")
    return solved(NAME, paths, t_begin, stats)
