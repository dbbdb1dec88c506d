"""The seeded generator of the bundled scenario maps (paper Table 1) and of larger test maps.

A map is a grid of rectangular blocks (obstacles) separated by streets (corridors) whose widths
are drawn, per street, from the scenario's corridor-width range (the extremes always occur);
a few street segments between neighbouring blocks are filled in, which makes T-junctions and
breaks the regularity. One street's width is then tuned cell by cell until the free-space ratio
is the scenario's. The same seed always gives the same map (``tests`` check the shipped files).

Corridor widths are measured as in the issue: 2 r_M along the GVD of the raw map, on edges that
join two junctions, leaving out the junction discs themselves (see ``corridor_width_range``).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..graph.environment import Environment
from ..graph.gvd import JOINT
from .freespace import FreeSpaceChecker
from .grid import OccupancyGrid

DATA_DIR = Path(__file__).parent.parent / "data"  # planner/data


@dataclass(frozen=True)
class CitySpec:
    """Parameters of one generated map."""

    name: str
    cells: int
    resolution_m: float
    streets: int  # per axis
    width_range_m: tuple[float, float]
    free_ratio: float
    merges: int
    seed: int


SCENARIOS = {
    "scenario1": CitySpec("scenario1", 300, 0.05, 4, (0.8, 2.8), 0.6417, 2, 1),
    "scenario2": CitySpec("scenario2", 300, 0.05, 3, (1.4, 4.9), 0.7514, 1, 2),
    "large": CitySpec("large", 1200, 0.05, 14, (0.8, 2.8), 0.6417, 20, 3),
}


def _street_widths(spec: CitySpec, rng: np.random.Generator, axis_share: float) -> list[int]:
    """Street widths in cells for one axis; the extremes of the range appear on axis 0 only."""
    lo, hi = (round(w / spec.resolution_m) for w in spec.width_range_m)
    n = spec.streets
    target_total = axis_share * spec.cells
    widths = list(rng.integers(lo, hi + 1, size=n))
    if axis_share > 0:
        widths[0], widths[1] = lo, hi
    # scale the free ones towards the axis total, staying inside the range
    free_idx = list(range(2, n)) if n > 2 else []
    for _ in range(200):
        total = sum(widths)
        if abs(total - target_total) < 1 or not free_idx:
            break
        i = free_idx[int(rng.integers(len(free_idx)))]
        step = 1 if total < target_total else -1
        if lo <= widths[i] + step <= hi:
            widths[i] += step
    order = rng.permutation(n)
    return [int(widths[i]) for i in order]


def _layout(spec: CitySpec, wx: list[int], wy: list[int], merges: list[tuple]) -> np.ndarray:
    """Blocks between streets; streets run along the borders too."""
    occ = np.zeros((spec.cells, spec.cells), dtype=bool)
    nb = spec.streets - 1
    bx = _block_sizes(spec.cells - sum(wx), nb)
    by = _block_sizes(spec.cells - sum(wy), nb)
    xs = _starts(wx, bx)
    ys = _starts(wy, by)
    for i in range(nb):
        for j in range(nb):
            occ[ys[j]:ys[j] + by[j], xs[i]:xs[i] + bx[i]] = True
    for axis, i, j in merges:  # fill the street between block (i, j) and its neighbour
        if axis == 0 and i + 1 < nb:
            occ[ys[j]:ys[j] + by[j], xs[i]:xs[i + 1] + 1] = True
        elif axis == 1 and j + 1 < nb:
            occ[ys[j]:ys[j + 1] + 1, xs[i]:xs[i] + bx[i]] = True
    return occ


def _block_sizes(total: int, n: int) -> list[int]:
    base = total // n
    sizes = [base] * n
    for k in range(total - base * n):
        sizes[k] += 1
    return sizes


def _starts(streets: list[int], blocks: list[int]) -> list[int]:
    out, pos = [], 0
    for k, b in enumerate(blocks):
        pos += streets[k]
        out.append(pos)
        pos += b
    return out


def generate(spec: CitySpec) -> OccupancyGrid:
    """The map of ``spec``: deterministic for its seed."""
    rng = np.random.default_rng(spec.seed)
    share = 1.0 - np.sqrt(1.0 - spec.free_ratio)  # street share of each axis without merges
    wx = _street_widths(spec, rng, share)
    wy = _street_widths(spec, rng, 0.0 if spec.streets < 3 else share)
    wy = [int(np.clip(w, *(round(v / spec.resolution_m) for v in spec.width_range_m))) for w in wy]
    nb = spec.streets - 1
    merges = [(int(rng.integers(2)), int(rng.integers(nb)), int(rng.integers(nb))) for _ in range(spec.merges)]
    lo, hi = (round(w / spec.resolution_m) for w in spec.width_range_m)
    tune_axis, tune_idx = _tunable(wx, wy, lo, hi)
    for _ in range(400):
        occ = _layout(spec, wx, wy, merges)
        ratio = 1.0 - occ.mean()
        if abs(ratio - spec.free_ratio) < 0.002:
            break
        widths = wx if tune_axis == 0 else wy
        step = 1 if ratio < spec.free_ratio else -1
        if not lo <= widths[tune_idx] + step <= hi:
            tune_axis, tune_idx = _tunable(wx, wy, lo, hi, exclude=(tune_axis, tune_idx))
            continue
        widths[tune_idx] += step
    return OccupancyGrid(occ, spec.resolution_m, (0.0, 0.0), f"<generated {spec.name}>")


def _tunable(wx, wy, lo, hi, exclude=None):
    """A street that is not one of the range's extremes, to tune the free ratio with."""
    for axis, widths in ((1, wy), (0, wx)):
        for i, w in enumerate(widths):
            if (axis, i) != exclude and lo < w < hi:
                return axis, i
    return 1, 0


def corridor_width_range(grid: OccupancyGrid) -> tuple[float, float]:
    """(min, max) corridor width: 2 r_M on the GVD between junctions, outside junction discs.

    r_M is the exact clearance of the GVD pixels (``FreeSpaceChecker``). A one-cell-thin GVD
    cannot sit on the centre line of a corridor an even number of cells wide, so there the
    measure is one cell under the true width: compare with a tolerance of one cell.
    """
    env = Environment.build(grid, uav_radius_m=0.0)
    exact = FreeSpaceChecker(grid, 0.0)
    g = env.gvd
    widths = []
    for a, b, chain in g.edges.values():
        if g.kinds[a] != JOINT or g.kinds[b] != JOINT or len(chain) < 3:
            continue
        inner = chain[1:-1]
        ra, rb = exact.point_clearance(np.stack([g.points[a], g.points[b]]))
        away = (np.hypot(*(inner - g.points[a]).T) > ra) & (np.hypot(*(inner - g.points[b]).T) > rb)
        if away.any():
            widths.extend(2.0 * exact.point_clearance(inner[away]))
    if not widths:
        return 0.0, 0.0
    return float(min(widths)), float(max(widths))


@dataclass(frozen=True)
class ClutterSpec:
    """A square map of random axis-aligned rectangles (the fleet-scale bench family of issue 12)."""

    size_m: float = 15.0
    resolution_m: float = 0.05
    obstacle_share: float = 0.30
    side_range_m: tuple[float, float] = (0.5, 3.0)
    corridor_m: float = 1.0  # any two rectangles (and a rectangle and the border) overlap or are this far apart
    seed: int = 0


def _rect_gap(a, b) -> float:
    """Euclidean distance between two axis-aligned rectangles (x0, y0, x1, y1); 0 if they meet."""
    dx = max(b[0] - a[2], a[0] - b[2], 0.0)
    dy = max(b[1] - a[3], a[1] - b[3], 0.0)
    return float(np.hypot(dx, dy))


def clutter(spec: ClutterSpec) -> OccupancyGrid:
    """Rectangles drawn at random until ``obstacle_share`` of the map is covered. A rectangle is
    kept only if it overlaps or stays ``corridor_m`` away from every other one and from each
    border, so every passage is at least that wide; free pockets cut off from the largest free
    region are filled, so free space is connected. Deterministic for its seed."""
    rng = np.random.default_rng(spec.seed)
    n = round(spec.size_m / spec.resolution_m)
    size = n * spec.resolution_m
    occ = np.zeros((n, n), dtype=bool)
    rects: list[tuple[float, float, float, float]] = []
    lo, hi = spec.side_range_m
    c = spec.corridor_m
    for _ in range(20000):
        if occ.mean() >= spec.obstacle_share:
            break
        w, h = rng.uniform(lo, hi, size=2)
        x0, y0 = rng.uniform(-0.3 * w, size - 0.7 * w), rng.uniform(-0.3 * h, size - 0.7 * h)
        r = (max(x0, 0.0), max(y0, 0.0), min(x0 + w, size), min(y0 + h, size))
        if any(0 < g < c for g in (r[0], r[1], size - r[2], size - r[3])):
            continue  # a too-narrow passage along a border
        if any(0 < _rect_gap(r, q) < c for q in rects):
            continue
        rects.append(r)
        c0, c1 = int(round(r[0] / spec.resolution_m)), int(round(r[2] / spec.resolution_m))
        r0, r1 = n - int(round(r[3] / spec.resolution_m)), n - int(round(r[1] / spec.resolution_m))
        occ[r0:r1, c0:c1] = True
    import scipy.ndimage as ndi

    labels, count = ndi.label(~occ)
    if count > 1:
        main = np.bincount(labels.ravel())[1:].argmax() + 1
        occ |= (labels != main)
    return OccupancyGrid(occ, spec.resolution_m, (0.0, 0.0), f"<clutter seed {spec.seed}>")


def bundled_map_path(name: str) -> Path:
    """The YAML file of a bundled map (``scenario1``, ``scenario2``, ``large``)."""
    return DATA_DIR / f"{name}.yaml"


def main(argv=None) -> int:
    """Regenerate the bundled maps: ``python -m planner.maps.mapgen [--out DIR]``."""
    from .mapio import save_ros_map

    parser = argparse.ArgumentParser(prog="python -m planner.maps.mapgen", description=main.__doc__)
    parser.add_argument("--out", type=Path, default=DATA_DIR)
    args = parser.parse_args(argv)
    for spec in SCENARIOS.values():
        grid = generate(spec)
        save_ros_map(grid, args.out / f"{spec.name}.yaml")
        lo, hi = corridor_width_range(grid)
        print(f"{spec.name}: {grid.width}x{grid.height} cells, free ratio {grid.free_ratio():.4f}, "
              f"corridor widths {lo:.2f}-{hi:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
