"""``python -m planner.bench scale``: the fleet-scale family of issue 12.

15 m x 15 m maps at 0.05 m per cell, about 30 % covered by random axis-aligned rectangles of
0.5-3 m sides, free space connected, passages at least 1 m wide (``mapgen.clutter``); UAV radius
0.25 m, d_min 0.5 m, 1 m/s; starts pairwise >= 1 m apart, goals too, every start >= 5 m from its
goal. Instance k of a UAV count uses map seed k % MAPS and task seed k, so the counts share maps.

Every plan is judged by ``verify``; the bound is the sum of each UAV's own shortest path time
(``reference.ReferencePlanner``, ignoring the others). Per plan the waypoints after
``merge_straight`` (per UAV) say whether the paths are ones a copter would fly.
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from ..api import PlannerConfig, plan
from ..graph.environment import Environment
from ..maps.mapgen import ClutterSpec, clutter
from ..reference import ReferencePlanner
from ..solution import merge_straight
from ..task import Task
from ..verify import verify
from .common import print_table, write_json

MAPS = 4
UAV_RADIUS_M = 0.25
D_MIN_M = 0.5
SPACING_M = 1.0
MIN_TRIP_M = 5.0


def scale_task(env: Environment, n: int, seed: int, margin_m: float = 0.1, region=None) -> Task:
    """n UAVs with seeded random starts and goals (the family's spacing rules); with ``region``
    (a point -> bool), only points it accepts."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = env.grid.bounds_m
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []

    def ok(p, taken) -> bool:
        if env.field.radius_at(p) < margin_m or (region is not None and not region(p)):
            return False
        return not taken or float(np.min(np.hypot(*(np.array(taken) - p).T))) >= SPACING_M

    for _ in range(n):
        for _ in range(20000):
            s = rng.uniform([x0 + 0.3, y0 + 0.3], [x1 - 0.3, y1 - 0.3])
            g = rng.uniform([x0 + 0.3, y0 + 0.3], [x1 - 0.3, y1 - 0.3])
            if np.hypot(*(s - g)) >= MIN_TRIP_M and ok(s, starts) and ok(g, goals):
                starts.append(s)
                goals.append(g)
                break
        else:
            raise ValueError(f"cannot place {n} UAVs on this map")
    return Task.from_points(starts, goals, d_min_m=D_MIN_M, uav_radius_m=UAV_RADIUS_M, speed_m_s=1.0)


class Family:
    """The maps, environments and reference planners of the family, built once each."""

    maps = MAPS  # instance k plans on map k % maps

    def __init__(self):
        self._maps: dict[int, tuple] = {}
        self._bounds: dict[tuple, float] = {}

    def get(self, map_seed: int):
        if map_seed not in self._maps:
            grid = clutter(ClutterSpec(seed=map_seed))
            env = Environment.build(grid, UAV_RADIUS_M)
            self._maps[map_seed] = (grid, env, ReferencePlanner(grid, UAV_RADIUS_M))
        return self._maps[map_seed]

    def task(self, env: Environment, n: int, k: int) -> Task:
        """Instance k of n UAVs on ``env``."""
        return scale_task(env, n, seed=1000 * n + k)

    def bound_s(self, map_seed: int, task: Task) -> float:
        ref = self.get(map_seed)[2]
        total = 0.0
        for u in task.uavs:
            key = (map_seed, u.start, u.goal)
            if key not in self._bounds:
                self._bounds[key] = ref.length(u.start, u.goal)
            total += self._bounds[key]
        return total / task.speed_m_s


def run_one(family: Family, n: int, k: int, deadline_s: float, config: PlannerConfig | None = None,
            **plan_kw) -> dict:
    map_seed = k % family.maps
    grid, env, _ = family.get(map_seed)
    task = family.task(env, n, k)
    t0 = time.perf_counter()
    sol = plan(grid, task, config, deadline_s=deadline_s, env=env, **plan_kw)
    wall = time.perf_counter() - t0
    row = {"uavs": n, "instance": k, "map_seed": map_seed, "status": sol.status, "time_s": sol.planning_time_s,
           "wall_s": wall, "ct_nodes": sol.stats.get("ct_nodes"), "message": sol.message}
    for key in ("ran_out", "timeout_stage", "anytime_first_cost_s", "anytime_rounds", "anytime_improved_rounds",
                "fallback", "fallback_rounds", "shortcut_s", "hcbs_s", "cdps_s", "anytime_s", "straighten_s"):
        if key in sol.stats:
            row[key] = sol.stats[key]
    if sol.paths:
        t1 = time.perf_counter()
        rep = verify(grid, task, sol)
        row["verify_s"] = time.perf_counter() - t1
        lb = family.bound_s(map_seed, task)
        wps = [len(merge_straight(p, speed_m_s=task.speed_m_s).t_s) for p in sol.paths]
        row.update(verified=rep.ok, cost_s=sol.sum_of_arrival_times_s, bound_s=lb,
                   ratio=sol.sum_of_arrival_times_s / lb, min_sep_m=rep.min_separation_m,
                   waypoints=statistics.mean(wps), waypoints_max=max(wps))
    else:
        row["verified"] = False
    return row


def add_parser(sub) -> None:
    p = sub.add_parser("scale", help="the fleet-scale family of issue 12: 15 m cluttered maps, 1-64 UAVs")
    p.add_argument("--counts", default="1,2,8,16,32,48,64", help="UAV counts")
    p.add_argument("--instances", type=int, default=16, help="instances per UAV count")
    p.add_argument("--deadline", type=float, default=20.0, help="planning deadline per instance (s)")
    p.add_argument("--quick", action="store_true", help="4 instances per count, counts 1,2,8,16")
    p.add_argument("--anytime", action="store_true", help="plan in anytime mode up to the deadline")
    p.add_argument("--json", type=Path, default=None)
    p.set_defaults(func=run)


def run(args) -> int:
    if args.quick:
        args.instances = min(args.instances, 4)
        if args.counts == "1,2,8,16,32,48,64":
            args.counts = "1,2,8,16"
    counts = [int(c) for c in args.counts.split(",") if c]
    family = Family()
    rows = []
    kw = {"anytime": True} if args.anytime else {}
    for n in counts:
        for k in range(args.instances):
            r = run_one(family, n, k, args.deadline, **kw)
            rows.append(r)
            print_row(r)
    print()
    print_summary(rows)
    write_json(args.json, "scale", rows)
    return 0


def print_row(r: dict) -> None:
    print(f"  M={r['uavs']:<3} #{r['instance']:<2} map {r['map_seed']} {r['status']:<11} {r['time_s']:7.3f} s"
          + (f"  cost/bound {r['ratio']:.3f}  waypoints {r['waypoints']:.1f}  min sep {r['min_sep_m']:.3f} m"
             f"  verified {r['verified']}" if "ratio" in r else f"  {r['message']}"), flush=True)


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    for n in sorted({r["uavs"] for r in rows}):
        rs = [r for r in rows if r["uavs"] == n]
        ok = [r for r in rs if r.get("verified") and r["status"] == "solved"]
        times = [r["time_s"] for r in rs]
        ratios = [r["ratio"] for r in ok]
        gains = [1.0 - r["cost_s"] / r["anytime_first_cost_s"] for r in ok if r.get("anytime_first_cost_s")]
        firsts = [r["anytime_first_cost_s"] / r["bound_s"] for r in ok if r.get("anytime_first_cost_s")]
        out.append({"uavs": n, "solved": f"{len(ok)}/{len(rs)}", "median_s": statistics.median(times),
                    "worst_s": max(times), "ratio": statistics.median(ratios) if ratios else None,
                    "ratio_worst": max(ratios) if ratios else None,
                    "waypoints": statistics.median([r["waypoints"] for r in ok]) if ok else None,
                    "first_ratio": statistics.median(firsts) if firsts else None,
                    "gain": 100 * statistics.median(gains) if gains else None})
    return out


def print_summary(rows: list[dict]) -> None:
    summary = summarise(rows)
    columns = [("uavs", "UAVs", "d"), ("solved", "solved+verified", "s"),
               ("median_s", "median time s", ".3f"), ("worst_s", "worst time s", ".3f"),
               ("ratio", "median cost/bound", ".3f"), ("ratio_worst", "worst cost/bound", ".3f"),
               ("waypoints", "waypoints/UAV", ".1f")]
    if any(r["gain"] is not None for r in summary):
        columns += [("first_ratio", "first plan cost/bound", ".3f"), ("gain", "anytime gain %", ".1f")]
    print_table(summary, columns)
