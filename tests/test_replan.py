"""Replanning in flight round a lost vehicle (gcs/replan.py): the pieces on their own; the flight
that does it is tests/test_gcs_e2e.py::test_a_vehicle_lost_mid_flight_is_flown_round_and_the_others_arrive."""
from __future__ import annotations

import math

import numpy as np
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
