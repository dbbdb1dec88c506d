"""``python -m planner.bench build``: time and size of every stage that builds the LRCG."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..graph.environment import Environment
from ..maps.mapgen import SCENARIOS, CitySpec, bundled_map_path, generate
from ..maps.mapio import load_map, save_ros_map
from .common import print_table, write_json

BIG = CitySpec("city2000", 2000, 0.05, 24, (0.8, 2.8), 0.6417, 30, 4)


def measure(path: Path, repeat: int) -> dict:
    best: dict | None = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        grid = load_map(path)
        t1 = time.perf_counter()
        env = Environment.build(grid, 0.15)
        t2 = time.perf_counter()
        row = {"map": path.stem, "cells": f"{grid.width}x{grid.height}", "load_s": t1 - t0, **env.timings_s,
               "total_s": t2 - t0, **env.sizes()}
        if best is None or row["total_s"] < best["total_s"]:
            best = row
    return best


def run(args) -> int:
    paths = [bundled_map_path(n) for n in SCENARIOS]
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "city2000.yaml"
        save_ros_map(generate(BIG), big)
        rows = [measure(p, args.repeat) for p in paths] + [measure(big, max(1, args.repeat // 2))]
    print(f"LRCG build, best of {args.repeat} (UAV radius 0.15 m, lambda 0.6)\n")
    print_table(rows, [("map", "map", "s"), ("cells", "cells", "s"), ("load_s", "load s", ".4f"),
                       ("distance_field_s", "r_M s", ".4f"), ("gvd_graph_s", "GVD+graph s", ".4f"),
                       ("lrcg_s", "LRCG s", ".4f"), ("total_s", "total s", ".4f"), ("vertices", "vertices", "d"),
                       ("edges", "edges", "d"), ("circles", "circles", "d")])
    write_json(args.json, "build", rows)
    return 0
