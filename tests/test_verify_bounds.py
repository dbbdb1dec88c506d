"""The judge's short cuts (issue 26): ``verify`` computes exact clearances and separations only
where a lower bound says they can matter. Its verdict, violations (in order), minimum separation
and minimum clearance must be those of judging every segment and every pair, which this file
keeps as the reference (the judge as it was before the short cuts)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.errors import TaskError
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid
from planner.solution import SOLVED, Solution, TimedPath
from planner.task import Task
from planner.verify import POS_TOL_M, VerifyReport, Violation, _check_one, verify
from planner.verify.separation import min_separation, pair_lower_bounds


def reference_verify(grid, task, solution) -> VerifyReport:
    """Every segment of every UAV and every pair judged exactly, UAV by UAV, pair by pair."""
    rep = VerifyReport()
    checker = FreeSpaceChecker(grid, task.uav_radius_m)
    by_name = {p.name: p for p in solution.paths}
    paths = [by_name[u.name] for u in task.uavs]
    for u, p in zip(task.uavs, paths):
        rep.violations.extend(_check_one(rep, checker, task, u, p, POS_TOL_M))
        xy, t = p.xy_m, p.t_s
        step = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        found = []
        for k in range(len(xy) - 1):
            if step[k] == 0 and k > 0:
                continue
            c = checker.segment_clearance(xy[k], xy[k + 1])
            if c < rep.min_clearance_m:
                rep.min_clearance_m, rep.min_clearance_uav = float(c), u.name
            if c < -1e-9:
                found.append(Violation("obstacle", u.name, f"segment {k} comes {-c:.4f} m inside the inflated obstacles",
                                       float(t[k]), tuple(map(float, xy[k])), None, -c))
        rep.violations.extend(sorted(found, key=lambda x: x.t_s))
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            a, b = paths[i], paths[j]
            t_to = min(a.arrival_s, b.arrival_s) if task.land_at_goal else None
            d, t, pa, pb = min_separation(a.t_s, a.xy_m, b.t_s, b.xy_m, 0.0, t_to)
            if d < rep.min_separation_m:
                rep.min_separation_m, rep.min_separation_pair = d, (a.name, b.name)
            if d < task.d_min_m - POS_TOL_M:
                rep.violations.append(Violation("separation", a.name, f"{d:.4f} m apart, d_min is {task.d_min_m} m",
                                                t, (float(pa[0]), float(pa[1])), b.name, task.d_min_m - d))
    return rep


def _grid(seed: int) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    occ = np.zeros((60, 60), dtype=bool)
    for _ in range(6):
        r, c = rng.integers(0, 55, size=2)
        occ[r:r + rng.integers(2, 8), c:c + rng.integers(2, 8)] = True
    return OccupancyGrid(occ, 0.1)


GRIDS = {s: _grid(s) for s in range(3)}


@st.composite
def fleets(draw):
    """A few UAVs on a 6 m map, each a random polyline (in obstacles or not) at legal speeds,
    close enough to each other that some pairs come within d_min."""
    n = draw(st.integers(1, 6))
    paths = []
    for k in range(n):
        m = draw(st.integers(1, 6))
        pts = [np.array([draw(st.floats(0.2, 5.8)), draw(st.floats(0.2, 5.8))]) for _ in range(m)]
        ts = [0.0]
        for p, q in zip(pts, pts[1:]):
            ts.append(ts[-1] + float(np.hypot(*(q - p))) / draw(st.floats(0.3, 1.0)) + draw(st.sampled_from([0.0, 0.0, 1.5])))
        paths.append(TimedPath(f"u{k}", np.array(ts), np.array(pts)))
    return paths


@settings(max_examples=150, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), paths=fleets(), d_min=st.sampled_from([0.3, 0.5, 1.5]),
       land=st.booleans())
def test_the_verdict_is_that_of_judging_everything(seed, paths, d_min, land):
    grid = GRIDS[seed]
    try:  # a task's starts (and goals) are d_min apart: draws that are not say nothing here
        task = Task.from_points([p.xy_m[0] for p in paths], [p.xy_m[-1] for p in paths], d_min_m=d_min,
                                uav_radius_m=0.1, speed_m_s=1.0, land_at_goal=land)
    except TaskError:
        assume(False)
    renamed = [TimedPath(u.name, p.t_s, p.xy_m) for u, p in zip(task.uavs, paths)]
    sol = Solution(SOLVED, renamed, 0.0, {})
    fast, ref = verify(grid, task, sol), reference_verify(grid, task, sol)
    assert [str(v) for v in fast.violations] == [str(v) for v in ref.violations]
    assert fast.min_separation_m == ref.min_separation_m
    assert fast.min_clearance_m == ref.min_clearance_m
    if math.isfinite(ref.min_separation_m):
        assert fast.min_separation_pair == ref.min_separation_pair
    assert fast.min_clearance_uav == ref.min_clearance_uav


@settings(max_examples=200, deadline=None)
@given(paths=fleets(), land=st.booleans())
def test_pair_bounds_never_exceed_the_exact_distance(paths, land):
    lb = pair_lower_bounds([(p.t_s, p.xy_m) for p in paths], land)
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            a, b = paths[i], paths[j]
            t_to = min(a.arrival_s, b.arrival_s) if land else None
            assert lb[i, j] <= min_separation(a.t_s, a.xy_m, b.t_s, b.xy_m, 0.0, t_to)[0]
            assert lb[i, j] == lb[j, i]


@settings(max_examples=200, deadline=None)
@given(seed=st.sampled_from(sorted(GRIDS)), a=st.tuples(st.floats(-0.5, 6.5), st.floats(-0.5, 6.5)),
       b=st.tuples(st.floats(-0.5, 6.5), st.floats(-0.5, 6.5)), radius=st.sampled_from([0.0, 0.1, 0.3]))
def test_segment_piece_bounds_never_exceed_the_exact_clearance(seed, a, b, radius):
    checker = FreeSpaceChecker(GRIDS[seed], radius)
    a, b = np.array(a), np.array(b)
    bound = checker.segment_clearance_piece_bounds(a[None, :], b[None, :])[0]
    assert bound <= checker.segment_clearance(a, b)


def test_piece_bounds_are_tight_far_from_walls():
    """A long segment through open space gets a bound near its clearance (the half-length bound
    of ``segment_clearance_lower_bounds`` is below zero there), so it is not judged exactly."""
    occ = np.zeros((100, 100), dtype=bool)
    occ[:, :5] = True
    checker = FreeSpaceChecker(OccupancyGrid(occ, 0.1), 0.1)
    a, b = np.array([[3.0, 0.5]]), np.array([[3.0, 9.5]])
    exact = checker.segment_clearance(a[0], b[0])
    assert checker.segment_clearance_lower_bounds(a, b)[0] < 0 < exact
    assert checker.segment_clearance_piece_bounds(a, b)[0] == pytest.approx(exact, abs=0.3)
