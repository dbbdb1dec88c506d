"""``python -m planner.bench maze``: Moving AI maze-32-32-4 at 1 m per cell (issue 12: 32 UAVs < 10 s).

The map is the Moving AI MAPF benchmark's ``maze-32-32-4`` (``planner/data/movingai/``): 32 x 32
cells, corridors 4 cells wide between 1-cell walls, read at 1 m per cell (a 32 m maze of 4 m
corridors). Its random ``.scen`` files are not on this machine, so the tasks are the fleet-scale
family's seeded random start/goal pairs (``scale.scale_task``: starts pairwise >= 1 m apart, goals
too, every start >= 5 m from its goal) with its UAVs (radius 0.25 m, d_min 0.5 m, 1 m/s).
Instance k uses task seed 1000 M + k. Every plan is judged by ``verify``; the bound is the sum
of each UAV's own shortest path time (``reference.ReferencePlanner``).
"""
from __future__ import annotations

import time
from pathlib import Path

from ..graph.environment import Environment
from ..maps.mapio import load_movingai_map
from ..reference import ReferencePlanner
from .common import write_json
from .scale import UAV_RADIUS_M, Family, print_row, print_summary, run_one

MAZE_PATH = Path(__file__).resolve().parents[1] / "data" / "movingai" / "maze-32-32-4.map"
MAZE_CELL_M = 1.0


class MazeFamily(Family):
    """One map: maze-32-32-4 at 1 m per cell."""

    maps = 1
    prep_s: float | None = None  # loading the map and building its environment (once)

    def get(self, map_seed: int):
        if map_seed not in self._maps:
            t0 = time.perf_counter()
            grid = load_movingai_map(MAZE_PATH, MAZE_CELL_M)
            env = Environment.build(grid, UAV_RADIUS_M)
            self.prep_s = time.perf_counter() - t0
            self._maps[map_seed] = (grid, env, ReferencePlanner(grid, UAV_RADIUS_M))
        return self._maps[map_seed]


def add_parser(sub) -> None:
    p = sub.add_parser("maze", help="Moving AI maze-32-32-4 at 1 m per cell, random start/goal pairs")
    p.add_argument("--counts", default="16,32", help="UAV counts")
    p.add_argument("--instances", type=int, default=8, help="instances (task seeds) per UAV count")
    p.add_argument("--deadline", type=float, default=20.0, help="planning deadline per instance (s)")
    p.add_argument("--anytime", action="store_true", help="plan in anytime mode up to the deadline")
    p.add_argument("--json", type=Path, default=None)
    p.set_defaults(func=run)


def run(args) -> int:
    counts = [int(c) for c in args.counts.split(",") if c]
    family = MazeFamily()
    kw = {"anytime": True} if args.anytime else {}
    rows = []
    for n in counts:
        for k in range(args.instances):
            r = run_one(family, n, k, args.deadline, **kw)
            r["prep_s"] = family.prep_s
            rows.append(r)
            print_row(r)
    print()
    print(f"map load + distance field, GVD, LRCG (once, not in the times below): {family.prep_s:.3f} s")
    print_summary(rows)
    write_json(args.json, "maze", rows)
    return 0
