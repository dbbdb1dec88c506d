"""Closed-form separation between trajectories: the verifier's and the planner's implementations
agree with each other and with dense sampling."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.search.spacetime import (
    Pieces,
    SegmentSet,
    safe_intervals,
    unsafe_intervals,
)
from planner.verify.separation import min_separation, violation_intervals

coord = st.floats(-5, 5, allow_nan=False)


@st.composite
def trajectory(draw, n_max=5):
    n = draw(st.integers(1, n_max))
    dts = draw(st.lists(st.floats(0.1, 3.0), min_size=n - 1, max_size=n - 1))
    t = np.concatenate([[0.0], np.cumsum(dts)]) if n > 1 else np.array([0.0])
    xy = np.array([[draw(coord), draw(coord)] for _ in range(n)])
    return t, xy


def _max_speed(t, xy):
    if len(t) < 2:
        return 0.0
    return float((np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)).max())


def sampled_min(ta, xa, tb, xb, t_to):
    ts = np.linspace(0.0, t_to, 4001)
    pa = np.stack([np.interp(ts, ta, xa[:, 0]), np.interp(ts, ta, xa[:, 1])], 1)
    pb = np.stack([np.interp(ts, tb, xb[:, 0]), np.interp(ts, tb, xb[:, 1])], 1)
    return np.hypot(*(pa - pb).T).min()


@settings(max_examples=150, deadline=None)
@given(a=trajectory(), b=trajectory())
def test_min_separation_is_exact(a, b):
    (ta, xa), (tb, xb) = a, b
    t_to = max(ta[-1], tb[-1], 0.1)
    d, t, pa, pb = min_separation(ta, xa, tb, xb, 0.0, t_to)
    s = sampled_min(ta, xa, tb, xb, t_to)
    assert d <= s + 1e-9  # never misses a closer approach
    # and is no further below the samples than relative motion covers in half a sample spacing
    speed = max(_max_speed(ta, xa), 0.0) + max(_max_speed(tb, xb), 0.0)
    assert d >= s - speed * (t_to / 4000) / 2 - 1e-9
    assert abs(np.hypot(*(pa - pb)) - d) < 1e-9


@settings(max_examples=150, deadline=None)
@given(a=trajectory(), b=trajectory())
def test_segment_set_agrees_with_the_verifier(a, b):
    (ta, xa), (tb, xb) = a, b
    t_to = max(ta[-1], tb[-1], 0.1)
    d, *_ = min_separation(ta, xa, tb, xb, 0.0, t_to)
    seg = SegmentSet.from_trajectories([(0, tb, xb, 0.0, t_to)])
    # the motion a over [0, t_to], held at its end
    mt = np.concatenate([ta, [t_to]]) if t_to > ta[-1] else ta
    mx = np.vstack([xa, xa[-1:]]) if t_to > ta[-1] else xa
    assert abs(seg.min_distance_pieces(Pieces.of(mt, mx)) - d) < 1e-7


def test_crossing_mid_segment_is_caught():
    # two UAVs cross at t = 0.5 in the middle of one segment each: timestamps alone see 1.41 m
    ta, xa = np.array([0.0, 1.0]), np.array([[0.0, 0.0], [1.0, 1.0]])
    tb, xb = np.array([0.0, 1.0]), np.array([[1.0, 0.0], [0.0, 1.0]])
    d, t, *_ = min_separation(ta, xa, tb, xb)
    assert d < 1e-12 and abs(t - 0.5) < 1e-12
    (lo, hi), = violation_intervals(ta, xa, tb, xb, 0.5)
    assert abs(lo - 0.25) < 1e-9 and abs(hi - 0.75) < 1e-9


@settings(max_examples=100, deadline=None)
@given(b=trajectory(), p=st.tuples(coord, coord), d_min=st.floats(0.2, 2.0))
def test_safe_intervals_are_exactly_the_safe_times(b, p, d_min):
    tb, xb = b
    seg = SegmentSet.from_trajectories([(0, tb, xb, 0.0, tb[-1] + 5.0)])
    p = np.array(p)
    unsafe = unsafe_intervals(seg, p, d_min)
    safe = safe_intervals(seg, p, d_min)
    for t in np.linspace(0, tb[-1] + 5.0, 300):
        q = np.array([np.interp(t, tb, xb[:, 0]), np.interp(t, tb, xb[:, 1])])
        dist = np.hypot(*(q - p))
        inside_unsafe = any(s < t < e for s, e in unsafe)
        if dist < d_min - 1e-6:
            assert inside_unsafe or any(abs(t - s) < 1e-6 or abs(t - e) < 1e-6 for s, e in unsafe)
        if dist > d_min + 1e-6:
            assert not inside_unsafe
            assert any(s - 1e-9 <= t <= e + 1e-9 for s, e in safe)


@settings(max_examples=100, deadline=None)
@given(trajs=st.lists(trajectory(), min_size=1, max_size=6), p=st.tuples(coord, coord),
       d_min=st.floats(0.2, 2.0), cell=st.floats(0.3, 3.0), parked=st.booleans())
def test_safe_intervals_from_a_points_cell_are_those_from_every_segment(trajs, p, d_min, cell, parked):
    """The search bins the segments by grid cells and reads a vertex's safe intervals from the
    rows of its cell only: the same intervals as a scan of every segment."""
    from planner.search import stkernels as K
    from planner.search.spacetime import FOREVER_S

    seg = SegmentSet.from_trajectories([(k, t, xy, 0.0, FOREVER_S if parked else t[-1] + 5.0)
                                        for k, (t, xy) in enumerate(trajs)])
    x0, y0 = p[0] - 2.0 * cell, p[1] - 2.0 * cell  # p lies in cell (2, 2) of a 5 x 5 grid
    ptr, rows, _ = K.cell_index(seg.table, x0, y0, cell, 5, 5, d_min)
    c = int(np.floor((p[1] - y0) / cell)) * 5 + int(np.floor((p[0] - x0) / cell))
    near = K.safe_intervals_of_rows(seg.table, rows[ptr[c]:ptr[c + 1]], p[0], p[1], d_min, 1e-9, FOREVER_S)
    every = K.safe_intervals(seg.table, p[0], p[1], d_min, 1e-9, FOREVER_S)
    assert np.array_equal(near, every)


@settings(max_examples=100, deadline=None)
@given(mover=trajectory(), goal=st.tuples(coord, coord), t_arrive=st.floats(0.0, 10.0),
       d_min=st.floats(0.2, 2.0))
def test_a_motion_blocked_by_a_parked_uav_is_blocked_at_every_later_start(mover, goal, t_arrive, d_min):
    """``first_clear_shift`` gives up (-2) on a motion that a UAV standing at its goal for ever
    blocks: starting it later never clears, which a plain scan of later starts confirms."""
    from planner.search import stkernels as K
    from planner.search.spacetime import FOREVER_S

    t, xy = mover
    parked = SegmentSet.from_trajectories([(0, [0.0, t_arrive + 0.1], [goal, goal], t_arrive, FOREVER_S)])
    motion = Pieces.of(t, xy)
    k = K.first_clear_shift(parked.table, motion.table, motion.shift, 0.5, 40, *motion.lo, *motion.hi, d_min,
                            FOREVER_S)
    plain = K.first_clear_shift(parked.table, motion.table, motion.shift, 0.5, 40, *motion.lo, *motion.hi, d_min,
                                np.inf)
    if k == -2:
        assert plain == -1
    else:
        assert k == plain


@settings(max_examples=150, deadline=None)
@given(trajs=st.lists(trajectory(), min_size=1, max_size=6), mover=trajectory(), shift=st.floats(0.0, 5.0),
       d_min=st.floats(0.2, 2.0), cell=st.floats(0.3, 3.0), parked=st.booleans())
def test_closest_approach_from_the_cells_a_motion_crosses_is_that_over_every_segment(trajs, mover, shift, d_min,
                                                                                     cell, parked):
    """The search reads a move's closest approach from the segments of the cells its box meets
    (each cell scanned from the first row that can still overlap it in time): the same distance
    as the scan of the whole table, and the same answer to "closer than d_min?"."""
    from planner.search import stkernels as K
    from planner.search.spacetime import FOREVER_S

    seg = SegmentSet.from_trajectories([(k, t, xy, 0.0, FOREVER_S if parked else t[-1] + 5.0)
                                        for k, (t, xy) in enumerate(trajs)])
    m = Pieces.of(*mover)
    (lox, loy), (hix, hiy) = m.lo, m.hi
    grid = np.array([lox - cell, loy - cell, cell, int((hix - lox) / cell) + 3, int((hiy - loy) / cell) + 3])
    ptr, rows, run = K.cell_index(seg.table, grid[0], grid[1], cell, int(grid[3]), int(grid[4]), d_min)
    for stop_below in (0.0, d_min - 1e-9):
        every = K.closest(seg.table, m.table, shift, lox, loy, hix, hiy, d_min, stop_below)[0]
        cells = K.closest_in_cells(seg.table, ptr, rows, run, grid, m.table, shift, lox, loy, hix, hiy, d_min,
                                   stop_below)[0]
        if stop_below == 0.0:
            assert cells == every
        else:
            assert (cells < stop_below) == (every < stop_below)
