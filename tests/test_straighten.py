"""Straightening keeps a plan's times and safety and removes the turns it does not need."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.api import PlannerConfig, plan
from planner.maps.field import ClearanceField
from planner.maps.grid import OccupancyGrid
from planner.search.spacetime import FOREVER_S, SegmentSet
from planner.search.straighten import straighten, straightened
from planner.solution import TimedPath, merge_straight
from planner.verify import verify

D_MIN = 0.5


@pytest.fixture(scope="module")
def block_field() -> ClearanceField:
    """10 m x 10 m, one 2 m block in the middle (x and y from 4 to 6 m)."""
    occ = np.zeros((100, 100), dtype=bool)
    occ[40:60, 40:60] = True
    return ClearanceField(OccupancyGrid(occ, 0.1), 0.15)


def timed(points, times) -> TimedPath:
    return TimedPath("uav1", np.array(times, dtype=float), np.array(points, dtype=float))


def standing(*points) -> SegmentSet:
    return SegmentSet.from_trajectories([(k, [0.0], [p], 0.0, FOREVER_S) for k, p in enumerate(points)])


KINKED = [(1.0, 2.0), (2.0, 2.2), (3.0, 2.0)]
KINKED_T = [0.0, 1.1, 2.2]


def test_a_kinked_leg_in_open_space_becomes_one_leg_with_the_same_times(block_field):
    out = straightened(timed(KINKED, KINKED_T), block_field, SegmentSet.empty(), D_MIN)
    assert out.t_s.tolist() == [0.0, 2.2]
    assert out.xy_m.tolist() == [[1.0, 2.0], [3.0, 2.0]]


def test_a_leg_is_not_pulled_through_an_obstacle(block_field):
    around = timed([(3.0, 5.0), (5.0, 6.8), (7.0, 5.0)], [0.0, 2.8, 5.6])
    assert straightened(around, block_field, SegmentSet.empty(), D_MIN).t_s.tolist() == [0.0, 2.8, 5.6]


def test_a_leg_is_not_pulled_into_another_uav(block_field):
    # the kinked path passes 0.6 m from a UAV parked at (2, 1.6); the straight one would pass 0.4 m
    out = straightened(timed(KINKED, KINKED_T), block_field, standing((2.0, 1.6)), D_MIN)
    assert len(out.t_s) == 3


def test_waits_keep_both_ends(block_field):
    p = timed([(1.0, 2.0), (1.0, 2.0)] + KINKED[1:], [0.0, 2.0, 3.1, 4.2])
    out = straightened(p, block_field, SegmentSet.empty(), D_MIN)
    assert out.t_s.tolist() == [0.0, 2.0, 4.2]
    assert out.xy_m[1].tolist() == [1.0, 2.0]


def test_a_planned_fleet_keeps_its_arrivals_and_separation_with_fewer_waypoints():
    from planner.bench.scale import Family, scale_task

    grid, env, _ = Family().get(0)
    task = scale_task(env, 8, seed=8000)
    sol = plan(grid, task, PlannerConfig(straighten=False), env=env)
    assert sol.status == "solved"
    out = straighten(sol.paths, env.field, task, deadline=float("inf"))
    assert verify(grid, task, dataclasses.replace(sol, paths=out)).ok
    assert [p.arrival_s for p in out] == [p.arrival_s for p in sol.paths]
    before = [len(merge_straight(p).t_s) for p in sol.paths]
    after = [len(merge_straight(p).t_s) for p in out]
    assert all(a <= b for a, b in zip(after, before)) and sum(after) < sum(before)



@pytest.mark.slow
def test_an_anytime_plan_is_straightened_before_its_deadline():
    from planner.api import STRAIGHTEN_S_PER_UAV
    from planner.bench.scale import Family, scale_task
    from planner.search.anytime import MARGIN_S

    from .deadlines import kept

    grid, env, _ = Family().get(2)
    task = scale_task(env, 32, seed=32002)
    sol = plan(grid, task, deadline_s=2.0, env=env, anytime=True)
    if not kept(sol, 2.0, grid, task):
        return  # no first plan by the deadline (a busy machine): a timeout that says so is the promise
    s = sol.stats
    assert s["anytime_final_cost_s"] <= s["anytime_first_cost_s"] + 1e-6
    # it improved until near the deadline (anytime: no count of rounds stops it), leaving the
    # straightening its reserve ...
    reserve = min(STRAIGHTEN_S_PER_UAV * 32, 0.25 * 2.0)
    assert sol.planning_time_s - s["straighten_s"] >= 2.0 - reserve - MARGIN_S - 1e-3
    # ... and then straightened every path, unless the deadline came first (it stops there)
    assert s["straightened_uavs"] == 32 or sol.planning_time_s >= 2.0


@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.05, 3.0), st.integers(0, 3)),
                min_size=1, max_size=8))
def test_a_simplified_path_is_the_same_motion_without_its_needless_breakpoints(legs):
    # legs: (x, y, duration, extra points spliced into the leg at constant velocity)
    t, xy, spliced = [0.0], [(0.0, 0.0)], []
    for x, y, dur, extra in legs:
        (x0, y0), t0 = xy[-1], t[-1]
        for k in range(1, extra + 1):
            u = k / (extra + 1)
            t.append(t0 + u * dur)
            xy.append((x0 + u * (x - x0), y0 + u * (y - y0)))
            spliced.append(t[-1])
        t.append(t0 + dur)
        xy.append((x, y))
    p = TimedPath("uav1", np.array(t), np.array(xy))
    out = p.simplified()
    assert out.t_s[0] == 0.0 and out.arrival_s == p.arrival_s
    assert set(out.t_s.tolist()) <= set(p.t_s.tolist())
    assert np.allclose(out.position(p.t_s), p.xy_m, atol=1e-6)
    assert not set(spliced) & set(out.t_s.tolist())  # points on a steady leg are dropped
