"""Flyable trajectories: what a copter can follow, and still the plan (hypothesis properties)."""
from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings

from planner.flyable import MotionLimits, SmoothPath, flyable_plan
from planner.solution import SOLVED, Solution, TimedPath

from .strategies import timed_paths

LIMITS = MotionLimits(2.5, 5.0)


@settings(max_examples=60, deadline=None)
@given(p=timed_paths(10, 6.0, 4.0, 0.2))
def test_acceleration_and_speed_stay_within_the_limits(p):
    assume(len(p.t_s) > 1)  # a UAV that stands still has no limits to keep
    s = SmoothPath(p, LIMITS, straight_tol_m=0.0)
    ts = np.linspace(s.start_s - 0.5, s.arrival_s + 0.5, 3000)
    _, vel, acc = s.state(ts)
    assert np.hypot(*acc.T).max() <= LIMITS.accel_m_s2 * 1.03
    planned_max = max(np.hypot(*np.diff(p.xy_m, axis=0).T) / np.diff(p.t_s))
    assert np.hypot(*vel.T).max() <= planned_max * 1.03 + 1e-9


@settings(max_examples=60, deadline=None)
@given(p=timed_paths(10, 6.0, 4.0, 0.2))
def test_it_keeps_the_plan_outside_the_blend_windows_and_ends_at_the_goal(p):
    s = SmoothPath(p, LIMITS, straight_tol_m=0.0)
    q = s.planned
    lo, hi = s.t_k - s.half_windows, s.t_k + s.half_windows
    ts = np.linspace(-1.0, q.arrival_s + 3.0, 2000)
    outside = np.all((ts[:, None] < lo[None, :]) | (ts[:, None] > hi[None, :]), axis=1)
    pos = s.state(ts)[0]
    assert np.abs(pos[outside] - q.position(ts[outside])).max(initial=0.0) < 1e-6
    assert np.allclose(s.state(s.arrival_s)[0][0], p.xy_m[-1], atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(a=timed_paths(10, 6.0, 4.0, 0.2), b=timed_paths(10, 6.0, 4.0, 0.2))
def test_nobody_moves_before_fleet_time_zero_and_all_share_one_delay(a, b):
    b = TimedPath("v", b.t_s, b.xy_m + 20.0)
    fp = flyable_plan(Solution(SOLVED, [a, TimedPath("v", b.t_s, b.xy_m)]), LIMITS)
    assert {p.delay_s for p in fp.paths.values()} == {fp.delay_s}
    for p, orig in zip(fp.paths.values(), (a, b)):
        assert p.start_s >= -1e-9
        assert np.allclose(p.state(np.array([-1.0, 0.0]))[0], orig.xy_m[0], atol=1e-9)
    sampled = fp.sampled()
    assert all(abs(path.t_s[0]) < 1e-12 and abs(path.t_s[-1] - fp.end_s) < 1e-9 for path in sampled.paths)
