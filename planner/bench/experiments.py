"""The runs of the paper report: which planner on which map and task, and running one.

A ``Job`` names everything a run depends on (planner, map, task, parameters, deadline), so the
report is a list of jobs and their result rows; the rows are what the JSON holds. Every
solution is judged by ``verify``: a plan that fails it is counted as ``invalid``, never as
solved, and failures, timeouts and errors stay in the rows.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..api import PlannerConfig, plan
from ..baselines import PLANNERS, BaselineConfig
from ..errors import PlannerError
from ..graph.environment import Environment
from ..maps.mapgen import bundled_map_path
from ..maps.mapio import load_map
from ..scenarios import edge_task, random_task, swap_task
from ..solution import Solution
from ..task import Task
from ..verify import verify
from .common import SHARED, movingai_pairs

ALL_PLANNERS = ("pbs", "lns", "cbs", "cbs-mp", "lrcg")
GRID_PLANNERS = ("pbs", "lns", "cbs")
UAV_RADIUS_M = 0.15
MOVINGAI_CELL_M = 0.5


@dataclass(frozen=True)
class Job:
    section: str  # which table or figure the run belongs to
    planner: str
    map: str  # a bundled map name, "movingai/<name>" or "ros/<name>"
    task: tuple  # ("swap", pairs) | ("edge", n) | ("random", n, seed) | ("scen", n)
    deadline_s: float
    params: tuple = ()  # sorted (key, value) pairs: lam, seed, shortcut_embedding, post_processing, ...

    @property
    def uavs(self) -> int:
        kind = self.task[0]
        return 2 * self.task[1] if kind == "swap" else self.task[1]

    @property
    def task_label(self) -> str:
        kind = self.task[0]
        if kind == "swap":
            return f"{self.uavs}-UAV"
        if kind == "edge":
            return f"{self.uavs}-UAV edge"
        if kind == "random":
            return f"random M={self.uavs} #{self.task[2]}"
        return f"scen M={self.uavs}"

    def param(self, key, default=None):
        return dict(self.params).get(key, default)


def movingai_path(name: str) -> Path:
    """The ``.map`` file of a report map name ``movingai/<stem>``."""
    stem = name.split("/", 1)[1]
    return SHARED / "movingai" / stem / f"{stem}.map"


def params(**kw) -> tuple:
    return tuple(sorted(kw.items()))


@dataclass
class Maps:
    """Grids and LRCG environments, built once per (map, lambda) and reused by every run."""

    grids: dict = field(default_factory=dict)
    envs: dict = field(default_factory=dict)

    def grid(self, name: str):
        if name not in self.grids:
            if name.startswith("movingai/"):
                self.grids[name] = load_map(movingai_path(name), MOVINGAI_CELL_M)
            elif name.startswith("ros/"):
                self.grids[name] = load_map(SHARED / "ros" / f"{name.split('/', 1)[1]}.yaml")
            else:
                self.grids[name] = load_map(bundled_map_path(name))
        return self.grids[name]

    def env(self, name: str, lam: float = 0.6) -> Environment:
        key = (name, lam)
        if key not in self.envs:
            self.envs[key] = Environment.build(self.grid(name), UAV_RADIUS_M, lam)
        return self.envs[key]

    def task(self, job: Job) -> Task:
        env = self.env(job.map)
        kind = job.task[0]
        if kind == "swap":
            return swap_task(env, job.task[1])
        if kind == "edge":
            return edge_task(env, job.task[1])
        if kind == "random":
            return random_task(env, job.task[1], job.task[2])
        if kind == "scen":
            pairs = movingai_pairs(movingai_path(job.map), self.grid(job.map), job.task[1], 0.5)
            return Task.from_points([p[0] for p in pairs], [p[1] for p in pairs])
        raise ValueError(f"unknown task kind {kind!r}")


def solve(job: Job, maps: Maps) -> tuple[Solution, Task]:
    grid = maps.grid(job.map)
    task = maps.task(job)
    if job.planner == "lrcg":
        lam = job.param("lam", 0.6)
        config = PlannerConfig(lam=lam, seed=job.param("seed", 0),
                               shortcut_embedding=job.param("shortcut_embedding", True),
                               post_processing=job.param("post_processing", True))
        return plan(grid, task, config, deadline_s=job.deadline_s, env=maps.env(job.map, lam)), task
    config = BaselineConfig(grid_spacing_m=job.param("grid_spacing_m", 0.0), seed=job.param("seed", 0),
                            prm_vertices=job.param("prm_vertices", 500))
    return PLANNERS[job.planner](grid, task, config, deadline_s=job.deadline_s, field=maps.env(job.map).field), task


def run_job(job: Job, maps: Maps) -> dict:
    """One run as a result row: status, planning time, total path time, separation, verdict."""
    row = {"section": job.section, "planner": job.planner, "map": job.map, "task": job.task_label,
           "uavs": job.uavs, "deadline_s": job.deadline_s, **dict(job.params)}
    t0 = time.perf_counter()
    try:
        sol, task = solve(job, maps)
    except (PlannerError, ValueError) as exc:  # the map cannot hold the task, or a planner refused it
        row.update(status="error", message=str(exc), planning_time_s=time.perf_counter() - t0)
        return row
    except Exception as exc:  # a bug must not lose the rest of a long report: keep it in the row
        row.update(status="error", message=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=4), planning_time_s=time.perf_counter() - t0)
        return row
    row.update(status=sol.status, planning_time_s=sol.planning_time_s, message=sol.message)
    if sol.paths:
        rep = verify(maps.grid(job.map), task, sol)
        row.update(verified=rep.ok, total_path_time_s=sol.sum_of_arrival_times_s,
                   min_separation_m=rep.min_separation_m)
        if not rep.ok:
            row.update(status="invalid", message=rep.summary())
    if job.section == "table":  # kept for the pictures of the planned paths
        row["paths"] = [{"name": p.name, "t_s": np.round(p.t_s, 4).tolist(), "xy_m": np.round(p.xy_m, 4).tolist()}
                        for p in sol.paths]
    return row


def public_maps() -> list[str]:
    """The public maps found in ../shared/maps, as report map names."""
    if not SHARED.exists():
        return []
    out = [f"movingai/{p.stem}" for p in sorted((SHARED / "movingai").glob("*/*.map"))]
    out += [f"ros/{p.stem}" for p in sorted((SHARED / "ros").glob("*.yaml"))]
    return out
