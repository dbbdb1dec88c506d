"""AUTO on S-curves, as ArduCopter flies a mission (shared/ARDUCOPTER.md, "Motion in AUTO").

Every stop and restart costs more than a second against a constant-speed plan: WPNAV_JERK
1 m/s^3 makes a start from rest to 1 m/s take 2 s (and a stop as long); the hold of a waypoint
counts from the vehicle's own "reached". Times come from the flight log (true positions,
mission_seq), 0.1 s apart.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from .simtools import (
    client,
    latlon_e7,
    read_log_rows,
    start_mission,
    start_sim,
    upload_with_retries,
    wait_disarmed,
)

M = mav
NAN = math.nan


def home():
    return (M.MAV_FRAME_GLOBAL, 16, 0, 0, 0, 0, *latlon_e7(0, 0), 488.0)


def takeoff(alt_m=3.0):
    return (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 22, 0, 0, 0, NAN, *latlon_e7(0, 0), alt_m)


def speed(speed_m_s):
    return (M.MAV_FRAME_MISSION, 178, 1, speed_m_s, -1, 0, 0, 0, 0.0)


def waypoint(east_m, north_m, hold_s=0.0, alt_m=3.0):
    return (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, hold_s, 0, 0, NAN, *latlon_e7(east_m, north_m), alt_m)


def delay(seconds):
    return (M.MAV_FRAME_MISSION, 93, seconds, -1, -1, -1, 0, 0, 0.0)


def land(east_m, north_m):
    return (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 21, 0, 0, 0, 0, *latlon_e7(east_m, north_m), 0.0)


def fly(items, tmp_path, timeout_s=10.0, **vehicle):
    """Upload, start, wait for the disarm after the final LAND; the flight log's rows."""
    s = start_sim(1, speedup=20.0, readiness_s=0.5, **vehicle)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.05)
        assert upload_with_retries(c, items) == M.MAV_MISSION_ACCEPTED
        start_mission(c)
        assert wait_disarmed(c, timeout_s), "the mission did not end in a landing"
        time.sleep(0.02)
        return read_log_rows(s.write_logs(tmp_path)[0])
    finally:
        s.stop()


def first_t(rows, cond):
    return next(r["t_s"] for r in rows if cond(r))


def xy(rows):
    return np.array([complex(r["x_m"], r["y_m"]) for r in rows])


@pytest.mark.slow
def test_a_stop_costs_what_it_costs_an_arducopter(tmp_path):
    # ARDUCOPTER.md: planned at a 2 s-hold waypoint at 5.66 s, within 0.10 m at 7.16 s; the
    # hold counts from its own "reached"; it left the 0.10 m circle at 11.36 s, planned 7.66 s
    rows = fly([home(), takeoff(), speed(1.0), waypoint(4, 4, hold_s=2), waypoint(8, 4), land(8, 4)], tmp_path,
               params={"WPNAV_RADIUS": 10})
    t0 = first_t(rows, lambda r: r["mission_seq"] == 3)  # the leg starts when TAKEOFF (and the DO) complete
    near = [abs(complex(r["x_m"], r["y_m"]) - (4 + 4j)) <= 0.10 for r in rows]
    k_in = near.index(True)
    k_out = k_in + near[k_in:].index(False)
    t_in, t_out = rows[k_in]["t_s"] - t0, rows[k_out]["t_s"] - t0
    print(f"within 0.10 m at {t_in:.2f} s (planned 5.66 s), left at {t_out:.2f} s (planned 7.66 s)")
    assert 5.66 + 1.0 <= t_in <= 5.66 + 2.0  # ArduCopter: 1.5 s late
    assert 7.66 + 2.5 <= t_out <= 7.66 + 4.2  # ArduCopter: 3.7 s late
    t_done = first_t(rows, lambda r: r["mission_seq"] == 4) - t0
    assert t_in + 2.0 <= t_done <= t_out  # the hold counts from reached, at the end of the S-curve


@pytest.mark.slow
def test_with_a_10_cm_radius_corners_are_cut_only_by_the_s_curve_apex(tmp_path):
    corners = [0j, 4 + 4j, 8 + 4j, 8 + 8j, 4 + 10j]
    rows = fly([home(), takeoff(), speed(1.0)] + [waypoint(p.real, p.imag) for p in corners[1:]]
               + [land(4, 10)], tmp_path, timeout_s=15.0, params={"WPNAV_RADIUS": 10})
    t0 = first_t(rows, lambda r: r["mission_seq"] == 3)
    ps = xy([r for r in rows if r["t_s"] >= t0])
    poly = np.array(corners)
    a, b = poly[:-1], poly[1:]
    s = np.clip(((ps[:, None] - a[None]) * np.conj(b - a)[None]).real / abs(b - a)[None] ** 2, 0, 1)
    off = abs(ps[:, None] - (a[None] + s * (b - a)[None])).min(axis=1)
    print(f"off the polyline: max {off.max():.3f} m, 95th percentile {np.percentile(off, 95):.3f} m")
    assert off.max() <= 0.12  # ArduCopter: 0.09-0.12 m
    for corner in corners[1:-1]:
        assert abs(ps - corner).min() <= 0.11  # flown round within the radius


def test_a_waypoint_without_a_hold_in_a_straight_line_is_passed_at_speed(tmp_path):
    rows = fly([home(), takeoff(), speed(2.0), waypoint(10, 0), waypoint(20, 0), land(20, 0)], tmp_path)
    ps, ts = xy(rows), np.array([r["t_s"] for r in rows])
    speed_at_10 = np.interp(10.0, ps.real[:-1], np.abs(np.diff(ps)) / np.diff(ts))
    assert speed_at_10 >= 1.9  # blended into the next leg: no slow-down


def test_nav_delay_after_a_waypoint_stops_there_and_counts_from_its_start(tmp_path):
    rows = fly([home(), takeoff(), speed(2.0), waypoint(5, 0), delay(1.5), waypoint(10, 0), land(10, 0)], tmp_path)
    t_delay = first_t(rows, lambda r: r["mission_seq"] == 4)
    t_next = first_t(rows, lambda r: r["mission_seq"] == 5)
    assert abs((t_next - t_delay) - 1.5) <= 0.15  # fractional seconds honoured
    during = [r for r in rows if t_delay <= r["t_s"] < t_next]
    # stopped at the waypoint: ArduCopter held within 0.10 m of it (its hold counts from "reached")
    assert max(abs(complex(r["x_m"], r["y_m"]) - 5) for r in during) < 0.10


def test_do_change_speed_sets_the_cruise_speed(tmp_path):
    rows = fly([home(), takeoff(), speed(3.0), waypoint(30, 0), land(30, 0)], tmp_path)
    ps, ts = xy(rows), np.array([r["t_s"] for r in rows])
    v = np.abs(np.diff(ps)) / np.diff(ts)
    assert 2.9 <= v.max() <= 3.1


@pytest.mark.slow
def test_a_time_of_day_nav_delay_releases_on_the_vehicles_clock(tmp_path):
    s = start_sim(1, speedup=20.0, readiness_s=0.5)
    try:
        c = client(s.ports[0], streams_hz=None)
        time.sleep(0.05)
        release_utc = s.clock.utc() + 20.0  # after the upload, the start and the climb
        h, m, sec = time.gmtime(release_utc)[3:6]
        frac = release_utc % 1.0
        items = [home(), takeoff(), (M.MAV_FRAME_MISSION, 93, -1, h, m, sec + frac, 0, 0, 0.0), waypoint(2, 0),
                 land(2, 0)]
        assert upload_with_retries(c, items) == M.MAV_MISSION_ACCEPTED
        start_mission(c)
        assert wait_disarmed(c, 15.0)
        rows = read_log_rows(s.write_logs(tmp_path)[0])
        assert first_t(rows, lambda r: r["mission_seq"] == 2) + s.clock.start_utc_s < release_utc - 1.0
        released = first_t(rows, lambda r: r["mission_seq"] == 3) + s.clock.start_utc_s
        # NAV_DELAY stores whole seconds of the time of day: released at the second, within 0.5 s
        assert abs(released - math.floor(release_utc)) <= 0.5
    finally:
        s.stop()
