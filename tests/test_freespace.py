"""The distance field is a lower bound of the exact clearance; the exact checker is exact."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.maps.field import ClearanceField
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid
from planner.search.shortcut import GRID_MOVES, _grid_astar

from .conftest import random_blocks_grid

GRIDS = {seed: random_blocks_grid(seed, n=60, blocks=8, res=0.1) for seed in range(4)}
points = st.tuples(st.floats(0.0, 6.0), st.floats(0.0, 6.0))


@settings(max_examples=60, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), p=points, radius=st.sampled_from([0.0, 0.15, 0.3]))
def test_radius_never_exceeds_the_exact_clearance(seed, p, radius):
    grid = GRIDS[seed]
    field = ClearanceField(grid, radius, max_cell_m=0.05)
    exact = FreeSpaceChecker(grid, radius)
    r = float(field.radius_at(np.array(p)))
    true = exact.point_clearance(np.array(p))[0]
    assert r >= 0.0
    assert r == 0.0 or r <= true + 1e-9  # a certified disc never reaches an obstacle


def test_radius_is_tight_in_open_space():
    grid = OccupancyGrid(np.zeros((40, 40), dtype=bool), 0.05)  # 2 m square, border only
    field = ClearanceField(grid, 0.15)
    r = float(field.radius_at(np.array([1.0, 1.0])))
    assert 0.85 - 1.5 * 0.05 <= r <= 0.85  # 1 m to the border, minus the radius, minus < 1.5 cells


@settings(max_examples=60, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), a=points, b=points)
def test_segment_clearance_matches_dense_sampling(seed, a, b):
    grid = GRIDS[seed]
    exact = FreeSpaceChecker(grid, 0.0)
    a, b = np.array(a), np.array(b)
    seg = exact.segment_clearance(a, b)
    t = np.linspace(0, 1, 400)[:, None]
    sampled = exact.point_clearance(a + t * (b - a))
    assert seg <= sampled.min() + 1e-9  # never more optimistic than any point on it
    step = np.hypot(*(b - a)) / 399
    assert seg >= sampled.min() - step - 1e-9  # and no more pessimistic than the sample spacing


def test_segment_through_a_thin_wall_is_not_free():
    occ = np.zeros((20, 20), dtype=bool)
    occ[:, 10] = True
    exact = FreeSpaceChecker(OccupancyGrid(occ, 0.1), 0.05)
    assert not exact.segment_is_free([0.5, 1.0], [1.5, 1.0])
    assert exact.segment_is_free([0.5, 1.0], [0.5, 1.5])


def test_segment_leaving_the_map_is_not_free():
    exact = FreeSpaceChecker(OccupancyGrid(np.zeros((10, 10), dtype=bool), 0.1), 0.05)
    assert not exact.segment_is_free([0.5, 0.5], [1.5, 0.5])
    assert not exact.segment_is_free([0.5, 0.5], [0.5, 0.98])  # closer than the radius to the edge


def test_coarse_maps_keep_one_cell_corridors():
    # a Moving AI style corridor of one 0.5 m cell: passable for a 0.15 m UAV
    occ = np.ones((5, 9), dtype=bool)
    occ[2, :] = False
    field = ClearanceField(OccupancyGrid(occ, 0.5), 0.15)
    assert field.factor == 10
    assert field.radius_at(np.array([2.25, 1.25])) > 0.02
    assert field.mask[field.xy_to_pixel(np.array([2.25, 1.25]))]


@settings(max_examples=60, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), a=points, b=points, radius=st.sampled_from([0.0, 0.15]))
def test_certified_segments_are_free_and_clear_ones_are_certified(seed, a, b, radius):
    """Sphere tracing (from both ends) never certifies a segment the exact judge finds blocked,
    and certifies every segment that stays three distance-field cells clear of obstacles."""
    grid = GRIDS[seed]
    field = ClearanceField(grid, radius, max_cell_m=0.05)
    exact = FreeSpaceChecker(grid, radius)
    a, b = np.array(a), np.array(b)
    certified = bool(field.certify_segments(a[None], b[None])[0])
    clearance = exact.segment_clearance(a, b)
    if certified:
        assert clearance >= -1e-9, (a, b, clearance)
    if clearance >= 3 * field.cell_m:
        assert certified, (a, b, clearance)
    # one batch gives the answers of single calls, in order
    pts = np.array([a, b, (a + b) / 2])
    batch = field.certify_segments(pts, pts[::-1])
    singles = [bool(field.certify_segments(p[None], q[None])[0]) for p, q in zip(pts, pts[::-1])]
    assert batch.tolist() == singles


@settings(max_examples=80, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), a=points, b=points, radius=st.sampled_from([0.0, 0.15]))
def test_segment_lower_bounds_never_exceed_the_exact_clearance(seed, a, b, radius):
    """The verifier skips the exact test where this bound says it cannot matter."""
    exact = FreeSpaceChecker(GRIDS[seed], radius)
    bound = exact.segment_clearance_lower_bounds(np.array([a]), np.array([b]))[0]
    assert bound <= exact.segment_clearance(np.array(a), np.array(b)) + 1e-12


@given(st.sampled_from(sorted(GRIDS)), st.lists(st.tuples(st.floats(-1.0, 7.0), st.floats(-1.0, 7.0)), min_size=1,
                                                max_size=50), st.sampled_from([0.0, 0.15, 0.3]))
@settings(max_examples=60, deadline=None)
def test_compiled_radius_is_the_vectorised_formula(seed, points, radius):
    field = ClearanceField(GRIDS[seed], radius)
    pts = np.array(points)
    assert np.array_equal(field.radius_at(pts), field.radius_at_vectorised(pts))
    assert field.radius_at(pts[0]) == field.radius_at_vectorised(pts[0])


@given(st.sampled_from(sorted(GRIDS)), st.lists(st.tuples(points, points), min_size=1, max_size=20),
       st.sampled_from([0.0, 0.15, 0.3]))
@settings(max_examples=60, deadline=None)
def test_compiled_certify_is_the_vectorised_march(seed, segments, radius):
    field = ClearanceField(GRIDS[seed], radius, max_cell_m=0.05)
    a = np.array([s[0] for s in segments])
    b = np.array([s[1] for s in segments])
    assert field.certify_segments(a, b).tolist() == field.certify_segments_vectorised(a, b).tolist()


def _field_by_opencv(grid: OccupancyGrid, radius: float, factor: int):
    """The clearance as the planner first computed it: OpenCV's exact transform, then the bound."""
    import math

    import cv2

    fine = grid.upsampled(factor)
    s = fine.resolution_m
    padded = np.pad(fine.occupied, 1, constant_values=True)
    d = cv2.distanceTransform((~padded).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)
    return np.where(padded, -np.inf, np.maximum(d * s - s / math.sqrt(2.0), 0.5 * s) - 1e-6 - radius)


@given(st.integers(0, 2**32 - 1), st.integers(2, 25), st.integers(2, 25), st.sampled_from([0.05, 0.1, 0.17, 0.5]),
       st.sampled_from([0.0, 0.15]))
@settings(max_examples=60, deadline=None)
def test_distance_field_is_the_exact_transform(seed, h, w, res, radius):
    grid = OccupancyGrid(np.random.default_rng(seed).random((h, w)) < 0.3, res)
    field = ClearanceField(grid, radius)
    reference = _field_by_opencv(grid, radius, field.factor)
    assert np.array_equal(np.isinf(field.clearance), np.isinf(reference))
    free = ~np.isinf(reference)
    # the same distance but for OpenCV's rounding to float32 (a relative 2**-23 at most)
    exact_part = reference[free] + 1e-6 + radius
    assert np.all(np.abs(field.clearance[free] - reference[free]) <= 2.0**-22 * exact_part)


_GRID_SEARCH_CASES: dict = {}


def _grid_search_case(seed: int, radius: float):
    """The field, exact checker and scipy graph of 16-connected mask moves (knight moves through
    mask cells) of one test grid: an independent reference for ``shortcut._grid_astar``."""
    key = (seed, radius)
    if key not in _GRID_SEARCH_CASES:
        from scipy.sparse import coo_matrix

        field = ClearanceField(GRIDS[seed], radius, max_cell_m=0.05)
        mask = np.ascontiguousarray(field.mask)
        h, w = mask.shape
        rows, cols = np.nonzero(mask)
        src, dst, cost = [], [], []
        for dr, dc in GRID_MOVES:
            rr, cc = rows + dr, cols + dc
            ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            ok[ok] = mask[rr[ok], cc[ok]]
            if abs(dc) == 2:  # the two cells a knight move passes through
                ok[ok] = mask[rows[ok], cols[ok] + dc // 2] & mask[rr[ok], cols[ok] + dc // 2]
            if abs(dr) == 2:
                ok[ok] = mask[rows[ok] + dr // 2, cols[ok]] & mask[rows[ok] + dr // 2, cc[ok]]
            src.append(rows[ok] * w + cols[ok])
            dst.append(rr[ok] * w + cc[ok])
            cost.append(np.full(int(ok.sum()), float(np.hypot(dr, dc))))
        graph = coo_matrix((np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))),
                           shape=(h * w, h * w)).tocsr()
        _GRID_SEARCH_CASES[key] = (field, FreeSpaceChecker(GRIDS[seed], radius), mask, graph, rows, cols)
    return _GRID_SEARCH_CASES[key]


@settings(max_examples=40, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), i=st.integers(0, 10**6), j=st.integers(0, 10**6),
       radius=st.sampled_from([0.0, 0.15]))
def test_the_grid_search_finds_a_shortest_free_cell_path(seed, i, j, radius):
    """The shortcut's grid search (16-connected A* on the field's mask) between two mask cells
    returns a path exactly as long as scipy's Dijkstra over the same moves, and every step of it,
    knight moves included, is free by the exact judge."""
    from scipy.sparse.csgraph import dijkstra

    field, exact, mask, graph, rows, cols = _grid_search_case(seed, radius)
    (r0, c0), (r1, c1) = (rows[i % len(rows)], cols[i % len(rows)]), (rows[j % len(rows)], cols[j % len(rows)])
    assume((r0, c0) != (r1, c1))
    w = mask.shape[1]
    cells = _grid_astar(mask, r0, c0, r1, c1, np.inf, GRID_MOVES)
    reference = dijkstra(graph, indices=r0 * w + c0)[r1 * w + c1]
    if not np.isfinite(reference):
        assert len(cells) == 0
        return
    assert tuple(cells[0]) == (r0, c0) and tuple(cells[-1]) == (r1, c1)
    steps = np.diff(cells, axis=0)
    assert np.abs(steps).max() <= 2 and (np.abs(steps).sum(axis=1) <= 3).all()
    assert float(np.hypot(*steps.T).sum()) == pytest.approx(reference, abs=1e-9)
    xy = field.pixel_to_xy(cells[:, 0], cells[:, 1])
    for p, q in itertools.pairwise(xy):
        assert exact.segment_clearance(p, q) >= -1e-9, (p, q)
    # a limit below the shortest length finds nothing
    assert len(_grid_astar(mask, r0, c0, r1, c1, reference - 1e-6, GRID_MOVES)) == 0
