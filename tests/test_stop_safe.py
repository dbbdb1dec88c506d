"""Stop-safe speeds (gcs/stop_safe.py): the fleet clock runs only as fast as lets every vehicle
whose targets stop (a stalled ground station, a silent link) stop clear of obstacles and of the
others. Judged with the verifier's own functions on the stop paths the clock actually flies."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs.fleet_clock import FleetClock
from gcs.stop_safe import braking_distance_m, stop_paths, stop_safe_rates
from planner.flyable import MotionLimits, flyable_plan
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid
from planner.solution import SOLVED, Solution, TimedPath
from planner.verify.separation import min_separation

LIMITS = MotionLimits(2.5, 5.0)
RADIUS, MARGIN_O, D_MIN, MARGIN = 0.15, 0.1, 0.5, 0.2
FLY_ON = 0.8


@given(st.floats(0.0, 5.0), st.floats(0.0, 5.0))
def test_braking_distance_grows_with_speed(v1, v2):
    lo, hi = sorted((v1, v2))
    assert braking_distance_m(lo, LIMITS) <= braking_distance_m(hi, LIMITS) + 1e-12


def test_braking_distance_from_1_m_s_is_what_arducopter_sitl_brakes():
    # SITL, GUID_TIMEOUT stop from 1 m/s: 0.59-0.60 m past where it brakes (shared/ARDUCOPTER.md)
    assert 0.59 <= float(braking_distance_m(1.0, LIMITS)) <= 0.62


def corner_grid():
    """10 m x 10 m at 5 cm, a wall 0.5 m east of a corner at (6, 1) where the path turns north."""
    occ = np.zeros((200, 200), dtype=bool)
    occ[:, int(6.5 / 0.05):] = True  # x >= 6.5 m
    return OccupancyGrid(occ, 0.05, (0.0, 0.0), "<corner>")


def corner_plan():
    # east at 1 m/s to the corner, then north: 0.35 m of room from the corner to the wall
    p = TimedPath("uav1", np.array([0.0, 5.0, 9.0]), np.array([[1.0, 1.0], [6.0, 1.0], [6.0, 5.0]]))
    return flyable_plan(Solution(SOLVED, [p]), MotionLimits(1.0, 2.0), hard_limits=LIMITS)


def clearance_of_stops(checker, fly, name, taus, rates):
    path = fly.paths[name]
    out = []
    for tau, rate in zip(taus, rates):
        p, v, a = path.state(tau)
        _, pts = stop_paths(p, v, a, rate, FLY_ON, LIMITS)
        out.append(min(checker.segment_clearance(pts[0, k], pts[0, k + 1]) for k in range(pts.shape[1] - 1)))
    return np.array(out)


def test_the_clock_slows_before_a_corner_so_that_a_stop_there_misses_the_wall():
    grid, fly = corner_grid(), corner_plan()
    rates = stop_safe_rates(fly, grid, RADIUS, MARGIN_O, D_MIN, MARGIN, FLY_ON, LIMITS)
    checker = FreeSpaceChecker(grid, RADIUS)
    taus = rates.taus_s
    full = clearance_of_stops(checker, fly, "uav1", taus, np.ones(len(taus)))
    assert full.min() < 0, "at full rate a stop before the corner runs into the wall"
    capped = clearance_of_stops(checker, fly, "uav1", taus, rates.safe)
    assert capped.min() >= MARGIN_O - 1e-9
    # slow only near the corner: the start of the straight leg flies at full rate
    assert rates.cap_at(0.5) == 1.0
    assert rates.cap_at(4.5) < 1.0


def test_two_vehicles_whose_stops_would_meet_slow_the_clock():
    """uav1 flies east and stops 1.0 m short of uav2, who waits: the plan keeps d_min + 2 m, but a
    stop of uav1 at full speed just before its end would run it to 0.1 m of uav2."""
    a = TimedPath("uav1", np.array([0.0, 4.0]), np.array([[1.0, 1.0], [5.0, 1.0]]))
    b = TimedPath("uav2", np.array([0.0, 4.0]), np.array([[6.0, 1.0], [6.0, 1.0]]))
    fly = flyable_plan(Solution(SOLVED, [a, b]), MotionLimits(1.0, 2.0), hard_limits=LIMITS)
    empty = OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05, (0.0, 0.0), "<empty>")
    rates = stop_safe_rates(fly, empty, RADIUS, MARGIN_O, D_MIN, MARGIN, FLY_ON, LIMITS)
    assert rates.cap.min() < 1.0
    for tau, rate in zip(rates.taus_s, rates.safe):
        sa = stop_paths(*fly.paths["uav1"].state(tau), rate, FLY_ON, LIMITS)
        sb = stop_paths(*fly.paths["uav2"].state(tau), rate, FLY_ON, LIMITS)
        assert min_separation(sa[0], sa[1][0], sb[0], sb[1][0])[0] >= D_MIN + MARGIN - 1e-9


@pytest.fixture(scope="module")
def plan4():
    from gcs.demo import DEMO_FLEET
    from gcs.planning import plan_fleet
    from mission_io.fleet import load_fleet

    from .test_gcs_e2e import first

    return plan_fleet(first(load_fleet(DEMO_FLEET), 4))


def test_the_fleet_clock_following_the_cap_is_stop_safe_at_every_step(plan4):
    """The demo's 4-UAV plan flown by the fleet clock with the cap as its target (as the
    supervisor does, steps of 0.1 s): at every step, at the rate the clock really has, every
    vehicle's stop path keeps its radius and every two stop paths keep d_min."""
    fly = plan4.flyable
    rates = stop_safe_rates(fly, plan4.grid, plan4.task.uav_radius_m, MARGIN_O, plan4.task.d_min_m,
                            plan4.margin_m, FLY_ON, LIMITS)
    checker = FreeSpaceChecker(plan4.grid, plan4.task.uav_radius_m)
    clock = FleetClock(rate=1.0)
    worst_clear, worst_apart, steps = np.inf, np.inf, 0
    while clock.tau_s < fly.end_s:
        clock.advance(0.1, rates.cap_at(clock.tau_s))
        stops = {n: stop_paths(*p.state(clock.tau_s), clock.rate, FLY_ON, LIMITS) for n, p in fly.paths.items()}
        for t, pts in stops.values():
            worst_clear = min(worst_clear, *(checker.segment_clearance(pts[0, k], pts[0, k + 1])
                                             for k in range(pts.shape[1] - 1)))
        names = list(stops)
        for i, m in enumerate(names):
            for n in names[i + 1:]:
                worst_apart = min(worst_apart, min_separation(stops[m][0], stops[m][1][0],
                                                              stops[n][0], stops[n][1][0])[0])
        steps += 1
    assert steps > 100
    assert worst_clear >= 0.0, worst_clear
    assert worst_apart >= plan4.task.d_min_m, worst_apart
    assert rates.flown_s > fly.end_s  # it costs time: some part is slower


def test_without_the_cap_some_stop_of_the_demo_plan_hits_a_wall(plan4):
    """What the cap is for: at full rate somewhere along the demo's plan a stop path leaves the
    free space (a stall there put a simulated vehicle 0.15 m inside its radius)."""
    fly = plan4.flyable
    checker = FreeSpaceChecker(plan4.grid, plan4.task.uav_radius_m)
    taus = np.arange(0.0, fly.end_s, 0.1)
    worst = min(clearance_of_stops(checker, fly, n, taus, np.ones(len(taus))).min() for n in fly.paths)
    assert worst < 0.0
