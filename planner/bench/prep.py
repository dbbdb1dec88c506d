"""``python -m planner.bench.prep``: map preparation time per stage, on large maps.

The maps of issue 12's target (preparation under 2 s): the 256 x 256 Moving AI maps read at
0.5 m per cell (split into 0.05 m cells, 2560 x 2560) and the generated 2000 x 2000 city map of
``planner.bench.build``. Stages: distance field, GVD (of which the thinning), LRCG, and attaching
a set of random free start and goal points (what ``plan`` does per task). The first build in a
process also touches its memory for the first time (``cold s``; the compiled kernels are loaded
before, by ``warm_up``); the table gives the best of ``--repeat``. ``stop overrun s`` is the
longest a build took to return after its ``should_stop`` turned True (a quarter, half and three
quarters of the way through).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..errors import PreparationStopped
from ..graph.attach import CentreIndex, attach_point
from ..graph.environment import Environment, warm_up
from ..maps.mapgen import generate
from ..maps.mapio import load_map
from .build import BIG
from .common import SHARED, print_table, write_json

MOVINGAI_256 = ("Berlin_1_256", "den520d", "Paris_1_256", "brc202d")


def free_points(env: Environment, n: int, seed: int, margin_m: float = 0.1) -> np.ndarray:
    """n seeded points the planner can start from (certified clearance of at least margin_m)."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = env.grid.bounds_m
    out = np.zeros((0, 2))
    while len(out) < n:
        p = rng.uniform((x0, y0), (x1, y1), size=(4 * n, 2))
        out = np.vstack([out, p[env.field.radius_at(p) >= margin_m]])
    return out[:n]


def measure(name: str, grid, radius_m: float, points: int) -> dict:
    t0 = time.perf_counter()
    env = Environment.build(grid, radius_m)
    t1 = time.perf_counter()
    pts = free_points(env, points, seed=0)
    t2 = time.perf_counter()
    base = env.lrcg.copy()
    index = CentreIndex(env.lrcg)
    for p in pts:
        attach_point(base, p, "start", index)
    t3 = time.perf_counter()
    tm = env.timings_s
    return {"map": name, "cells": f"{grid.width}x{grid.height}", "fine": "x".join(map(str, env.field.shape[::-1])),
            "field_s": tm["distance_field_s"], "thinning_s": tm["gvd_thinning_s"],
            "gvd_s": tm["gvd_graph_s"], "lrcg_s": tm["lrcg_s"], "prep_s": t1 - t0,
            "attach_s": t3 - t2, "points": points, **env.sizes()}


def stop_overrun(grid, radius_m: float, after_s: float) -> float:
    """Seconds a build asked to stop ``after_s`` into it takes past that moment."""
    t0 = time.perf_counter()
    try:
        Environment.build(grid, radius_m, should_stop=lambda: time.perf_counter() > t0 + after_s)
    except PreparationStopped:
        pass
    return max(0.0, time.perf_counter() - t0 - after_s)


def maps(movingai_dir: Path, resolution_m: float):
    for name in MOVINGAI_256:
        path = movingai_dir / name / f"{name}.map"
        if path.is_file():
            yield name, lambda p=path: load_map(p, resolution_m)
    yield BIG.name, lambda: generate(BIG)


def run(args) -> int:
    warm_s = warm_up()
    rows = []
    for name, load in maps(args.movingai, args.resolution):
        grid = load()
        best = None
        cold = None
        for _ in range(args.repeat):
            row = measure(name, grid, args.radius, args.points)
            cold = row["prep_s"] if cold is None else cold
            if best is None or row["prep_s"] < best["prep_s"]:
                best = row
        best["cold_s"] = cold
        # stopped at a quarter, half and three quarters of the way: the worst wait past the stop
        best["overrun_s"] = max(stop_overrun(grid, args.radius, f * best["prep_s"]) for f in (0.25, 0.5, 0.75))
        rows.append(best)
    print(f"Map preparation, best of {args.repeat} (UAV radius {args.radius} m, Moving AI maps at "
          f"{args.resolution} m per cell, {args.points} start/goal points attached; loading the compiled "
          f"kernels took {warm_s:.2f} s before)\n")
    print_table(rows, [("map", "map", "s"), ("cells", "cells", "s"), ("fine", "fine grid", "s"),
                       ("field_s", "r_M s", ".3f"), ("thinning_s", "thinning s", ".3f"), ("gvd_s", "GVD s", ".3f"),
                       ("lrcg_s", "LRCG s", ".3f"), ("prep_s", "prep s", ".3f"), ("cold_s", "cold s", ".3f"),
                       ("overrun_s", "stop overrun s", ".3f"),
                       ("attach_s", "attach s", ".3f"), ("vertices", "vertices", "d"), ("edges", "edges", "d"),
                       ("circles", "circles", "d")])
    write_json(args.json, "prep", rows)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m planner.bench.prep", description=__doc__.splitlines()[0])
    parser.add_argument("--movingai", type=Path, default=SHARED / "movingai", help="folder of Moving AI maps")
    parser.add_argument("--resolution", type=float, default=0.5, help="metres per Moving AI cell")
    parser.add_argument("--radius", type=float, default=0.15, help="UAV radius, metres")
    parser.add_argument("--points", type=int, default=100, help="start and goal points attached per map")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None, help="also write the raw rows here")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
