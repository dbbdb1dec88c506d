"""The verifier: one tiny hand-made plan per way a plan can be wrong, and a correct one."""
from __future__ import annotations

import numpy as np
import pytest

from planner.maps.grid import OccupancyGrid
from planner.solution import Solution, TimedPath
from planner.task import Task
from planner.verify import verify


@pytest.fixture
def grid():
    occ = np.zeros((40, 40), dtype=bool)  # 4 m x 4 m at 0.1 m
    occ[10:30, 19:21] = True  # a wall from y = 1 m to 3 m at x = 1.9-2.1 m
    return OccupancyGrid(occ, 0.1)


def task(*uavs, **kw):
    return Task.from_points([u[0] for u in uavs], [u[1] for u in uavs], **kw)


def sol(*paths):
    return Solution("solved", [TimedPath(f"uav{i + 1}", np.array(t, float), np.array(xy, float))
                               for i, (t, xy) in enumerate(paths)])


def kinds(report):
    return [v.kind for v in report.violations]


def test_a_correct_plan_passes(grid):
    t = task(((0.5, 0.5), (3.5, 0.5)), ((0.5, 3.5), (3.5, 3.5)))
    s = sol(([0, 3], [(0.5, 0.5), (3.5, 0.5)]), ([0, 3], [(0.5, 3.5), (3.5, 3.5)]))
    rep = verify(grid, t, s)
    assert rep.ok, rep.summary()
    assert abs(rep.min_separation_m - 3.0) < 1e-9


def test_wrong_start(grid):
    rep = verify(grid, task(((0.5, 0.5), (3.5, 0.5))), sol(([0, 3], [(0.6, 0.5), (3.5, 0.5)])))
    assert kinds(rep) == ["start"]


def test_wrong_goal(grid):
    rep = verify(grid, task(((0.5, 0.5), (3.5, 0.5))), sol(([0, 3], [(0.5, 0.5), (3.4, 0.5)])))
    assert kinds(rep) == ["goal"]


def test_too_fast(grid):
    rep = verify(grid, task(((0.5, 0.5), (3.5, 0.5))), sol(([0, 2], [(0.5, 0.5), (3.5, 0.5)])))
    assert kinds(rep) == ["speed"] and "1.500 m/s" in str(rep.violations[0])


def test_through_a_wall(grid):
    rep = verify(grid, task(((0.5, 2.0), (3.5, 2.0))), sol(([0, 3], [(0.5, 2.0), (3.5, 2.0)])))
    assert kinds(rep) == ["obstacle"]


def test_grazing_a_wall_closer_than_the_radius(grid):
    # passes 0.1 m from the wall's end (y = 3 m) with a 0.15 m radius
    rep = verify(grid, task(((0.5, 3.1), (3.5, 3.1))), sol(([0, 3], [(0.5, 3.1), (3.5, 3.1)])))
    assert kinds(rep) == ["obstacle"]


def test_time_running_backwards(grid):
    rep = verify(grid, task(((0.5, 0.5), (3.5, 0.5))),
                 sol(([0, 2, 1.5, 4], [(0.5, 0.5), (1.5, 0.5), (2.0, 0.5), (3.5, 0.5)])))
    assert "time" in kinds(rep)


def test_collision_inside_a_segment_is_found(grid):
    # they cross at t = 1.5 s mid-segment; at the timestamps 0 and 3 s they are 3 m apart
    t = task(((0.5, 0.5), (3.5, 3.5)), ((3.5, 0.5), (0.5, 3.5)))
    s = sol(([0, 3.0 * np.sqrt(2)], [(0.5, 0.5), (3.5, 3.5)]), ([0, 3.0 * np.sqrt(2)], [(3.5, 0.5), (0.5, 3.5)]))
    # (the wall is in the way too; look at the separation violation only)
    rep = verify(grid, t, s)
    sep = [v for v in rep.violations if v.kind == "separation"]
    assert len(sep) == 1 and abs(sep[0].t_s - 1.5 * np.sqrt(2)) < 1e-6
    assert rep.min_separation_m < 1e-9


def test_standing_at_a_goal_counts(grid):
    # uav1 arrives and stays; uav2 later passes 0.3 m from it
    t = task(((0.5, 0.5), (1.0, 0.5)), ((0.5, 1.5), (3.5, 0.8)))
    s = sol(([0, 0.5], [(0.5, 0.5), (1.0, 0.5)]),
            ([0, 1.0, 1.5, 4.0], [(0.5, 1.5), (0.5, 0.8), (1.0, 0.8), (3.5, 0.8)]))
    rep = verify(grid, t, s)
    assert kinds(rep) == ["separation"]
    # unless the task lands UAVs at their goals
    t2 = task(((0.5, 0.5), (1.0, 0.5)), ((0.5, 1.5), (3.5, 0.8)), land_at_goal=True)
    s2 = sol(([0, 0.5], [(0.5, 0.5), (1.0, 0.5)]),
             ([0, 1.0, 1.5, 4.0], [(0.5, 1.5), (0.5, 0.8), (1.0, 0.8), (3.5, 0.8)]))
    assert verify(grid, t2, s2).ok


def test_missing_path(grid):
    t = task(((0.5, 0.5), (3.5, 0.5)), ((0.5, 3.5), (3.5, 3.5)))
    rep = verify(grid, t, sol(([0, 3], [(0.5, 0.5), (3.5, 0.5)])))
    assert kinds(rep) == ["paths"]


def test_unsolved_status_is_not_ok(grid):
    rep = verify(grid, task(((0.5, 0.5), (3.5, 0.5))), Solution("timeout"))
    assert kinds(rep) == ["status"]
