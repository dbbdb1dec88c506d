"""Replanning in flight round a lost vehicle (gcs/replan.py): the pieces on their own; the flight
that does it is tests/test_gcs_e2e.py::test_a_vehicle_lost_mid_flight_is_flown_round_or_everyone_lands."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from gcs.bench.stepped import FakeLink, SteppedClock
from gcs.link import COPTER_MODES
from gcs.replan import grid_with_discs, lost_zone, zone_radius_m
from gcs.supervisor import HoldReason, Supervisor, SupervisorState
from planner.flyable import MotionLimits
from planner.maps.grid import OccupancyGrid

from .test_supervisor import GEO, GRID, fly_steps, two_uav_plan

coord = st.floats(0.0, 10.0)


@given(coord, coord, st.floats(0.05, 3.0), st.integers(0, 2**31 - 1))
def test_a_disc_marks_every_cell_whose_centre_it_covers_and_frees_none(cx, cy, r, seed):
    occ = np.random.default_rng(seed).random((40, 40)) < 0.2
    grid = OccupancyGrid(occ, 0.25, (0.0, 0.0), "<random>")
    marked = grid_with_discs(grid, [((cx, cy), r)])
    assert (marked.occupied | ~grid.occupied).all(), "no obstacle removed"
    rows, cols = np.indices(occ.shape)
    centres = grid.cell_to_xy(rows, cols)
    inside = np.hypot(centres[..., 0] - cx, centres[..., 1] - cy) <= r
    assert marked.occupied[inside].all()
    assert (marked.occupied[~inside] == grid.occupied[~inside]).all()


@given(st.floats(0.0, 2.0), st.floats(0.0, 5.0))
def test_a_lost_zone_grows_with_speed_and_age(speed, age):
    z = lost_zone("uav3", (1.0, 2.0), speed, age, MotionLimits())
    assert z.uncertainty_m >= speed * age - 1e-12
    assert lost_zone("uav3", (1.0, 2.0), speed + 0.5, age, MotionLimits()).uncertainty_m >= z.uncertainty_m


@given(st.floats(0.3, 5.0), st.floats(0.0, 1.0))
def test_the_zone_keeps_d_min_where_there_is_room_and_leaves_a_survivor_room_to_leave(distance, uncertainty):
    z = lost_zone("uav3", (0.0, 0.0), 0.0, 0.0, MotionLimits())
    z = type(z)(z.name, z.xy, uncertainty)
    r_uav, m_o, d_min, m = 0.15, 0.1, 0.5, 0.2
    radius = zone_radius_m(z, d_min, m, r_uav, m_o, {"uav1": (distance, 0.0)})
    assert radius >= r_uav
    wanted = d_min + m + uncertainty - r_uav
    if distance - (r_uav + m_o) - 0.05 >= wanted:
        assert math.isclose(radius, wanted)  # room enough: a survivor's centre keeps d_min + m + uncertainty
    else:
        assume(distance - (r_uav + m_o) - 0.05 >= r_uav)
        assert radius <= distance - (r_uav + m_o) - 0.05 + 1e-9  # the survivor's start stays free


def two_uavs(lost_after_s: float):
    """The supervisor's two-UAV plan on a stepped clock, vehicles lost after ``lost_after_s``."""
    clock = SteppedClock()
    fly = two_uav_plan()
    links = {n: FakeLink(n, k + 1, clock, GEO) for k, n in enumerate(fly.paths)}
    sup = Supervisor(links, fly, GEO, {n: 3.0 for n in links}, GRID, 0.5, 0.15, 0.2, 10.0, clock=clock,
                     lost_after_s=lost_after_s)
    return clock, fly, links, sup


def test_a_vehicle_held_for_its_own_trouble_past_lost_after_s_is_lost_and_the_others_are_not():
    clock, fly, links, sup = two_uavs(lost_after_s=3.0)
    fly_steps(clock, fly, links, sup, 30)
    links["uav2"].telemetry.mode = COPTER_MODES["LOITER"]
    snap = fly_steps(clock, fly, links, sup, 25)
    assert snap.state is SupervisorState.HOLDING
    snap = fly_steps(clock, fly, links, sup, 10)
    assert snap.state is SupervisorState.VEHICLE_LOST
    assert sup.report.lost == {"uav2": HoldReason.NOT_GUIDED.value}


def test_a_vehicle_is_lost_for_its_own_trouble_not_for_a_long_hold_it_had_no_part_in():
    """The fleet held 8 s for uav1 (out of GUIDED), and uav2 only now out of GUIDED too: uav1 is
    lost, uav2 (in its own trouble for a moment) is not."""
    clock, fly, links, sup = two_uavs(lost_after_s=8.0)
    fly_steps(clock, fly, links, sup, 30)
    links["uav1"].telemetry.mode = COPTER_MODES["LOITER"]
    fly_steps(clock, fly, links, sup, 78)  # 7.8 s: not yet
    assert sup.state is SupervisorState.HOLDING and not sup.report.lost
    links["uav2"].telemetry.mode = COPTER_MODES["LOITER"]
    snap = fly_steps(clock, fly, links, sup, 5)
    assert snap.state is SupervisorState.VEHICLE_LOST
    assert sup.report.lost == {"uav1": HoldReason.NOT_GUIDED.value}


@pytest.fixture(scope="module")
def plan4():
    from gcs.demo import DEMO_FLEET
    from gcs.planning import plan_fleet
    from mission_io.fleet import load_fleet

    from .test_gcs_e2e import first

    fleet = first(load_fleet(DEMO_FLEET), 4)
    return fleet, plan_fleet(fleet)


@pytest.mark.parametrize("lost,tau_s", [("uav2", 4.4), ("uav3", 6.0), ("uav4", 9.0), ("uav1", 12.0)])
def test_the_survivors_are_replanned_from_where_they_stand_round_the_lost_one(plan4, lost, tau_s):
    """The demo's 4-UAV plan, frozen at tau with one vehicle lost there: the other three are
    planned from their trajectories' positions at tau, the plan verified as on the ground (plan,
    flyable trajectories, missions; ``plan_fleet`` raises otherwise), and no survivor's flyable
    trajectory comes within d_min of where the lost one stopped."""
    from gcs.replan import replan

    fleet, fp = plan4
    here = {n: p.state(tau_s)[0][0] for n, p in fp.flyable.paths.items()}
    survivors = {n: xy for n, xy in here.items() if n != lost}
    zone = lost_zone(lost, here[lost], 0.0, 0.2, MotionLimits(fleet.flight.accel_m_s2, fleet.flight.jerk_m_s3))
    new = replan(fleet, fp.grid, survivors, [zone], fp.margin_m, fp.obstacle_margin_m)
    assert set(new.flyable.paths) == set(survivors)
    assert new.report.ok and new.flyable_report.ok and new.mission_report.ok
    for n, path in new.flyable.paths.items():
        xy = path.sampled(0.05).xy_m
        assert np.allclose(xy[0], survivors[n], atol=1e-6), "it starts where it stands"
        assert float(np.hypot(*(xy - here[lost]).T).min()) >= fleet.d_min_m, n
