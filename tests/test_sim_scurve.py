"""The motion models on their own: S-curve profiles, blending, the GUIDED shaper, BRAKE."""
from __future__ import annotations

import numpy as np
import pytest

from sim.legs import LegFlyer, blend_overlap_s, make_leg
from sim.poscontrol import Airframe, Setpoint, shape_to, shape_velocity
from sim.scurve import plan_leg, pulse_time_s

J, A = 1.0, 2.5  # WPNAV_JERK, WPNAV_ACCEL


def sampled(profile, dt=0.001):
    ts = np.arange(0.0, profile.duration_s + dt, dt)
    s, v, a = np.array([profile.at(t) for t in ts]).T
    return ts, s, v, a


@pytest.mark.parametrize("length,v0,cruise", [(5.66, 0, 1), (10, 0, 2), (0.3, 0, 1), (50, 0, 10), (5, 1, 1),
                                              (5, 2, 1), (0.2, 1, 1)])
def test_a_leg_ends_at_rest_at_its_end_within_the_limits(length, v0, cruise):
    p = plan_leg(length, v0, cruise, J, A)
    ts, s, v, a = sampled(p)
    assert s[-1] == pytest.approx(length, abs=1e-6) and v[-1] == pytest.approx(0, abs=1e-6)
    assert np.all(np.diff(s) >= -1e-9)  # never backwards
    assert v.max() <= max(cruise, v0) + 1e-6
    hard = 0.5 * v0 * pulse_time_s(v0, J, A) > length  # too short to stop gently: a harder stop
    if not hard:
        assert np.abs(a).max() <= A + 1e-6
        assert np.abs(np.diff(a) / np.diff(ts)).max() <= J + 1e-3


def test_a_start_and_a_stop_each_cost_sqrt_v_over_j():
    # 5.66 m at 1 m/s: 5.66 s at constant speed; ramps of 2 s each cost 1 s each
    assert plan_leg(5.66, 0, 1.0, J, A).duration_s == pytest.approx(7.66)
    # at 10 m/s the acceleration limit is reached: a pulse takes v / A + A / J
    assert pulse_time_s(10.0, J, A) == pytest.approx(4.0 + 2.5)


def test_collinear_legs_blend_fully_and_the_speed_carries_through():
    this = make_leg(0j, 10 + 0j, 0.0, 2.0, J, A)
    nxt = make_leg(10 + 0j, 20 + 0j, 0.0, 2.0, J, A)
    assert blend_overlap_s(this, nxt.profile, nxt.unit, 0.1) == pytest.approx(this.profile.last_pulse_s)
    flyer, sp = LegFlyer(), Setpoint()
    flyer.fly_to(0j, 10 + 0j, 2.0, J, A)
    flyer.plan_blend(20 + 0j, 2.0, 0.1, J, A)
    speeds = []
    while not flyer.finished():
        flyer.step(0.02, sp, sp.p, sp.v, 1.0, 2.5)  # a vehicle exactly on its setpoint
        if 6.0 < sp.p.real < 14.0:
            speeds.append(abs(sp.v))
    assert min(speeds) == pytest.approx(2.0, abs=1e-6)
    assert sp.p == pytest.approx(20 + 0j, abs=1e-6)


def test_a_corner_is_cut_by_at_most_the_radius():
    for radius in (0.1, 2.0):
        flyer, sp = LegFlyer(), Setpoint()
        flyer.fly_to(0j, 10 + 0j, 2.0, J, A)
        flyer.plan_blend(10 + 10j, 2.0, radius, J, A)
        closest = np.inf
        while not flyer.finished():
            flyer.step(0.01, sp, sp.p, sp.v, 1.0, 2.5)
            closest = min(closest, abs(sp.p - (10 + 0j)))
        assert closest <= 1.01 * radius  # the blend is sized at its midpoint
        if radius < 0.5:
            assert closest >= 0.5 * radius  # and uses what the radius allows


def test_the_guided_shaper_tracks_a_feasible_target_and_overshoots_a_sudden_stop():
    sp = Setpoint(0j, 1j, 0j)
    for k in range(300):  # a target moving north at 1 m/s, the setpoint already with it
        t = k * 0.02
        shape_to(sp, 1j * (t + 0.02), 1j, 0j, 2.5, 5.0, 0.02)
    assert abs(sp.p - 6j) < 1e-3
    for _ in range(300):  # it stops dead at 6 m: ArduCopter overshot by 0.53-0.56 m
        shape_to(sp, 6j, 0j, 0j, 2.5, 5.0, 0.02)
        peak = max(locals().get("peak", 0.0), sp.p.imag - 6.0)
    assert 0.45 <= peak <= 0.6 and abs(sp.p - 6j) < 0.01


def test_brake_decays_with_a_time_constant_of_a_second_and_a_half():
    sp = Setpoint(0j, 1.1j, 0j)
    for _ in range(500):
        shape_velocity(sp, 0j, 7.5, 5.0, 0.02)
    assert sp.p.imag == pytest.approx(1.1 * 1.5, abs=0.1)  # v0 * tau


def test_the_airframe_falls_behind_a_steady_setpoint_until_its_integrator_takes_over_the_drag():
    # ArduCopter SITL flew 0.09-0.11 m behind its desired path at 1 m/s: the frame's drag is
    # held by the P terms until the velocity integrator has grown
    af, sp = Airframe(), Setpoint(0j, 1 + 0j, 0j)
    p, v = 0j, 1 + 0j
    behind = []
    for _ in range(750):
        sp.p += sp.v * 0.02
        p, v = af.step(p, v, sp, 0.02, 5.7)
        behind.append((sp.p - p).real)
    assert 0.07 < max(behind) < 0.13
    assert abs(behind[-1]) < 0.005 and abs(p.imag) < 1e-9  # caught up, and never off the line
