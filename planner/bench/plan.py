"""``python -m planner.bench plan``: the paper's tasks, seeded random tasks and the public maps.

Every plan is judged by ``verify``; the lower bound is the sum of each UAV's own shortest path
time (``reference.ReferencePlanner``), ignoring the others.
"""
from __future__ import annotations

import statistics
from pathlib import Path

from ..api import plan
from ..graph.environment import Environment
from ..maps.mapgen import bundled_map_path
from ..maps.mapio import load_map
from ..reference import ReferencePlanner
from ..scenarios import edge_task, random_task, swap_task
from ..task import Task
from ..verify import verify
from .common import SHARED, movingai_pairs, print_table, write_json


def add_parser(sub) -> None:
    p = sub.add_parser("plan", help="plan the paper's and random tasks, verify, compare with the lower bound")
    p.add_argument("--instances", type=int, default=16, help="random instances per UAV count")
    p.add_argument("--counts", default="2,4,8,16,32", help="UAV counts of the random instances")
    p.add_argument("--large", default="32,64", help="UAV counts on the large bundled map")
    p.add_argument("--public", type=int, default=8, help="UAVs per public map (0: skip them)")
    p.add_argument("--deadline", type=float, default=60.0, help="planning deadline per instance (s)")
    p.add_argument("--quick", action="store_true", help="a small subset: 2 instances, M <= 8, no large or public maps")
    p.add_argument("--json", type=Path, default=None)
    p.set_defaults(func=run)


class Bench:
    def __init__(self, deadline: float):
        self.deadline = deadline
        self.rows: list[dict] = []
        self._refs: dict[str, ReferencePlanner] = {}

    def run(self, group: str, name: str, grid, env: Environment, task: Task, config=None) -> dict:
        ref = self._refs.setdefault(group.split("/")[0] + name, ReferencePlanner(grid, task.uav_radius_m))
        sol = plan(grid, task, config, deadline_s=self.deadline, env=env)
        row = {"group": group, "map": name, "uavs": len(task.uavs), "status": sol.status,
               "planning_time_s": sol.planning_time_s}
        if sol.paths:
            rep = verify(grid, task, sol)
            lb = sum(ref.length(u.start, u.goal) for u in task.uavs) / task.speed_m_s
            row.update(verified=rep.ok, sum_of_arrival_times_s=sol.sum_of_arrival_times_s,
                       min_separation_m=rep.min_separation_m, lower_bound_s=lb,
                       ratio=sol.sum_of_arrival_times_s / lb, ct_nodes=sol.stats.get("ct_nodes"))
        else:
            row.update(verified=False)
        self.rows.append(row)
        print(f"  {group:<22} {name:<24} M={len(task.uavs):<3} {sol.status:<11} {sol.planning_time_s:7.3f} s"
              + (f"  cost {row['sum_of_arrival_times_s']:8.2f} s  ratio {row['ratio']:.3f}  "
                 f"min sep {row['min_separation_m']:.3f} m  verified {row['verified']}" if sol.paths else ""),
              flush=True)
        return row


def run(args) -> int:
    if args.quick:
        args.instances, args.counts, args.large, args.public = 2, "2,4,8", "", 0
    bench = Bench(args.deadline)
    counts = [int(c) for c in args.counts.split(",") if c]
    print("paper tasks and random instances on the bundled maps")
    for name in ("scenario1", "scenario2"):
        grid = load_map(bundled_map_path(name))
        env = Environment.build(grid, 0.15)
        for label, task in (("paper 2-UAV", swap_task(env, 1)), ("paper 4-UAV", swap_task(env, 2)),
                            ("paper 8-UAV", edge_task(env, 8))):
            bench.run(label, name, grid, env, task)
        for m in counts:
            for seed in range(args.instances):
                bench.run(f"random M={m}", name, grid, env, random_task(env, m, seed))
    large = [int(c) for c in args.large.split(",") if c]
    if large:
        print("large bundled map (60 m)")
        grid = load_map(bundled_map_path("large"))
        env = Environment.build(grid, 0.15)
        for m in large:
            for seed in range(2):
                bench.run(f"large M={m}", "large", grid, env, random_task(env, m, seed))
    if args.public and SHARED.exists():
        print(f"public maps ({SHARED})")
        for path in sorted((SHARED / "movingai").glob("*/*.map")):
            grid = load_map(path, 0.5)
            env = Environment.build(grid, 0.15)
            pairs = movingai_pairs(path, grid, args.public, 0.5)
            task = Task.from_points([p[0] for p in pairs], [p[1] for p in pairs])
            try:
                bench.run("movingai", path.stem, grid, env, task)
            except Exception as exc:  # a pair the map cannot hold (e.g. start on a one-cell spur): report it
                print(f"  movingai {path.stem}: {exc}")
                bench.rows.append({"group": "movingai", "map": path.stem, "status": f"error: {exc}"})
        for path in sorted((SHARED / "ros").glob("*.yaml")):
            grid = load_map(path)
            env = Environment.build(grid, 0.15)
            try:
                bench.run("ros", path.stem, grid, env, random_task(env, args.public, 0))
            except Exception as exc:
                print(f"  ros {path.stem}: {exc}")
                bench.rows.append({"group": "ros", "map": path.stem, "status": f"error: {exc}"})
    print()
    print_summary(bench.rows)
    write_json(args.json, "plan", bench.rows)
    return 0


def print_summary(rows: list[dict]) -> None:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["group"], r["map"]), []).append(r)
    out = []
    for (group, name), rs in groups.items():
        ok = [r for r in rs if r.get("verified")]
        times = [r["planning_time_s"] for r in rs if "planning_time_s" in r]
        out.append({"group": group, "map": name, "n": len(rs), "solved": f"{len(ok)}/{len(rs)}",
                    "median_s": statistics.median(times) if times else None, "max_s": max(times) if times else None,
                    "ratio": statistics.median([r["ratio"] for r in ok]) if ok else None,
                    "min_sep": min(r["min_separation_m"] for r in ok) if ok else None})
    print_table(out, [("group", "task", "s"), ("map", "map", "s"), ("solved", "solved+verified", "s"),
                      ("median_s", "median time s", ".3f"), ("max_s", "max time s", ".3f"),
                      ("ratio", "median cost / lower bound", ".3f"), ("min_sep", "min separation m", ".3f")])
