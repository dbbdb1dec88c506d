"""``python -m planner.bench packed`` and ``python -m planner.bench bigmap``: the two families of
issue 26.

**packed**: the fleet-scale family's maps (``scale``: 15 m, 30 % random rectangles, passages at
least 1 m, UAV radius 0.25 m, d_min 0.5 m, 1 m/s) and its spacing rules (starts pairwise >= 1 m
apart, goals too, every point certified 0.1 m clear of the inflated obstacles, every start >= 5 m
from its goal), but the starts and goals placed as densely as those rules allow: a greedy scan
over a 5 cm lattice, row by row from one corner of the map (the starts) and from the opposite
corner (the goals), takes every point that keeps the rules (in open space that is a hexagonal
packing at 1 m). The first n points of each scan are the n starts and n goals, so the fleet
leaves one side of the map packed and lands packed on the other; goals are matched to starts
by a seeded shuffle, repaired so that each trip is at least 5 m. Instance k uses map k % 4, the
starting corner k % 4 and shuffle seed 1000 n + k. 64, 96 and 128 UAVs: the scans find 136-147
points on these maps, so 128 is about as many as fit.

**bigmap**: 256 x 256 Moving AI maps (``/work/shared/maps/movingai``, those of
``BIG_MAPS`` that are there; a missing one is skipped with a line that says so) read at 0.5 and
1 m per cell, with the fleet-scale family's seeded random starts and goals (``scale.scale_task``)
for 2, 4, 8, 16 and 32 UAVs, in the largest connected part of the map (``largest_region``).

Every plan is judged by ``verify``. The bound is the sum of each UAV's own shortest path time
(``reference.ReferencePlanner``); on the big maps its grid is 0.25 m (the default 0.1 m grid of a
256 m map is 6.5 M cells, 100 M edges), so the bound is coarser there: an estimate, as on the
other families.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..graph.environment import Environment
from ..maps.mapio import load_map
from ..reference import ReferencePlanner
from ..task import Task
from .common import SHARED, write_json
from .scale import D_MIN_M, MIN_TRIP_M, SPACING_M, UAV_RADIUS_M, Family, print_row, print_summary, run_one, scale_task

PACKED_COUNTS = "64,96,128"
BIG_MAPS = ("Berlin_1_256", "den520d", "Paris_1_256", "brc202d")
BIG_CELLS_M = (0.5, 1.0)
BIG_COUNTS = "2,4,8,16,32"
LATTICE_M = 0.05
MARGIN_M = 0.1


def greedy_points(env: Environment, corner: int, spacing_m: float = SPACING_M, margin_m: float = MARGIN_M,
                  step_m: float = LATTICE_M) -> np.ndarray:
    """Every point of a ``step_m`` lattice, scanned row by row from ``corner`` (0-3: bottom-left,
    bottom-right, top-right, top-left), that is ``margin_m`` clear (``field.radius_at``) and at
    least ``spacing_m`` from every point taken before it, in scan order."""
    x0, y0, x1, y1 = env.grid.bounds_m
    xs = np.arange(x0 + step_m / 2, x1, step_m)
    ys = np.arange(y0 + step_m / 2, y1, step_m)
    if corner in (1, 2):
        xs = xs[::-1]
    if corner in (2, 3):
        ys = ys[::-1]
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    cand = np.stack([xx.ravel(), yy.ravel()], axis=1)
    cand = cand[np.asarray(env.field.radius_at(cand)) >= margin_m]
    # a bucket grid of the taken points, one spacing wide: a candidate looks at 3 x 3 buckets
    buckets: dict[tuple[int, int], list[np.ndarray]] = {}
    taken = []
    for p in cand:
        bx, by = int((p[0] - x0) // spacing_m), int((p[1] - y0) // spacing_m)
        near = [q for dx in (-1, 0, 1) for dy in (-1, 0, 1) for q in buckets.get((bx + dx, by + dy), ())]
        if near and float(np.min(np.hypot(*(np.array(near) - p).T))) < spacing_m:
            continue
        buckets.setdefault((bx, by), []).append(p)
        taken.append(p)
    return np.array(taken)


def packed_task(env: Environment, n: int, k: int, points: dict | None = None) -> Task:
    """Instance k of n UAVs (see the module docstring); ``points`` caches the scans."""
    points = points if points is not None else {}
    corner = k % 4

    def scan(c: int) -> np.ndarray:
        key = (id(env), c)
        if key not in points:
            points[key] = greedy_points(env, c)
        return points[key]

    starts, goals = scan(corner), scan((corner + 2) % 4)
    if min(len(starts), len(goals)) < n:
        raise ValueError(f"only {min(len(starts), len(goals))} points keep the spacing rules, {n} asked")
    starts, goals = starts[:n], goals[:n]
    rng = np.random.default_rng(1000 * n + k)
    order = rng.permutation(n)
    # repair trips under MIN_TRIP_M by swapping goals with a random partner while that helps
    for _ in range(50 * n):
        short = np.nonzero(np.hypot(*(starts - goals[order]).T) < MIN_TRIP_M)[0]
        if len(short) == 0:
            break
        i, j = int(short[0]), int(rng.integers(n))
        a = np.hypot(*(starts[[i, j]] - goals[order[[j, i]]]).T)
        if a.min() >= min(MIN_TRIP_M, float(np.hypot(*(starts[j] - goals[order[j]])))):
            order[i], order[j] = order[j], order[i]
    else:
        raise ValueError("cannot give every UAV a trip of at least 5 m")
    return Task.from_points(list(starts), list(goals[order]), d_min_m=D_MIN_M, uav_radius_m=UAV_RADIUS_M,
                            speed_m_s=1.0)


class PackedFamily(Family):
    """The fleet-scale maps with the packed tasks."""

    def __init__(self):
        super().__init__()
        self._points: dict = {}

    def task(self, env: Environment, n: int, k: int) -> Task:
        return packed_task(env, n, k, self._points)


class BigMapFamily(Family):
    """One 256 x 256 Moving AI map at one cell size; ``prep_s`` is its load and environment."""

    maps = 1
    prep_s: float | None = None

    def __init__(self, path: Path, cell_m: float):
        super().__init__()
        self.path, self.cell_m = path, cell_m

    def get(self, map_seed: int):
        if map_seed not in self._maps:
            t0 = time.perf_counter()
            grid = load_map(self.path, self.cell_m)
            env = Environment.build(grid, UAV_RADIUS_M)
            self.prep_s = time.perf_counter() - t0
            self._maps[map_seed] = (grid, env, ReferencePlanner(grid, UAV_RADIUS_M, max_cell_m=0.25))
        return self._maps[map_seed]

    def task(self, env: Environment, n: int, k: int) -> Task:
        return scale_task(env, n, seed=1000 * n + k, region=largest_region(env))


_REGIONS: dict = {}


def largest_region(env: Environment):
    """A point -> bool that accepts the points of the largest connected part of the field's
    certified cells (a Moving AI map has closed-off parts: a start there could not reach a goal
    elsewhere)."""
    if id(env) not in _REGIONS:
        from scipy import ndimage

        labels, count = ndimage.label(env.field.mask, structure=np.ones((3, 3), dtype=bool))
        biggest = int(np.argmax(np.bincount(labels.ravel())[1:]) + 1) if count else 0
        inside = labels == biggest
        _REGIONS.clear()
        _REGIONS[id(env)] = (env, inside)
    field, inside = env.field, _REGIONS[id(env)][1]

    def accept(p) -> bool:
        r, c = field.xy_to_pixel(np.asarray(p, dtype=float)[None, :])
        return bool(0 <= r[0] < inside.shape[0] and 0 <= c[0] < inside.shape[1] and inside[r[0], c[0]])

    return accept


def big_map_paths(root: Path = SHARED / "movingai") -> list[Path]:
    """The ``BIG_MAPS`` on this machine; says which are missing."""
    found = []
    for name in BIG_MAPS:
        p = root / name / f"{name}.map"
        if p.is_file():
            found.append(p)
        else:
            print(f"skipped {name}: {p} is not on this machine")
    return found


def add_parser(sub) -> None:
    p = sub.add_parser("packed", help="issue 26: the fleet-scale maps with starts and goals packed, 64-128 UAVs")
    p.add_argument("--counts", default=PACKED_COUNTS, help="UAV counts")
    p.add_argument("--instances", type=int, default=16, help="instances per UAV count")
    p.add_argument("--deadline", type=float, default=60.0, help="planning deadline per instance (s)")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--profile", type=Path, default=None,
                   help="profile every plan with cProfile into this file and print where the time went")
    p.set_defaults(func=run_packed)
    b = sub.add_parser("bigmap", help="issue 26: 256 x 256 Moving AI maps at 0.5 and 1 m per cell, 2-32 UAVs")
    b.add_argument("--counts", default=BIG_COUNTS, help="UAV counts")
    b.add_argument("--instances", type=int, default=2, help="instances (task seeds) per map, cell size and count")
    b.add_argument("--cells", default=",".join(f"{c:g}" for c in BIG_CELLS_M), help="metres per cell")
    b.add_argument("--deadline", type=float, default=30.0, help="planning deadline per instance (s)")
    b.add_argument("--json", type=Path, default=None)
    b.set_defaults(func=run_bigmap)


def run_packed(args) -> int:
    counts = [int(c) for c in args.counts.split(",") if c]
    family = PackedFamily()
    rows = []
    profiler = None
    if getattr(args, "profile", None) is not None:
        import cProfile

        profiler = cProfile.Profile()
    for n in counts:
        for k in range(args.instances):
            family.get(k % family.maps)  # the map's environment is not planning
            if profiler is not None:
                profiler.enable()
            r = run_one(family, n, k, args.deadline)
            if profiler is not None:
                profiler.disable()
            rows.append(r)
            print_row(r)
    print()
    print_summary(rows)
    write_json(args.json, "packed", rows)
    if profiler is not None:
        import pstats

        profiler.dump_stats(args.profile)
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(r"planner/(api|search|graph)", 30)
    return 0


def run_bigmap(args) -> int:
    counts = [int(c) for c in args.counts.split(",") if c]
    cells = [float(c) for c in args.cells.split(",") if c]
    rows = []
    for path in big_map_paths():
        for cell in cells:
            family = BigMapFamily(path, cell)
            for n in counts:
                for k in range(args.instances):
                    r = run_one(family, n, k, args.deadline)
                    r.update(map=path.stem, cell_m=cell, prep_s=family.prep_s)
                    rows.append(r)
                    print(f"{path.stem} {cell:g} m/cell", end="")
                    print_row(r)
            print(f"{path.stem} at {cell:g} m per cell: map load + distance field, GVD, LRCG {family.prep_s:.1f} s "
                  f"(once, not in the times)")
    print()
    for cell in cells:
        print(f"{cell:g} m per cell:")
        print_summary([r for r in rows if r["cell_m"] == cell])
    write_json(args.json, "bigmap", rows)
    return 0
