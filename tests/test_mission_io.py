"""mission_io: geodesy, timed path <-> mission items, .plan and .waypoints files, fleet files."""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission_io.build import (
    STRAIGHT_TOL_M,
    HoldEncoding,
    MissionOptions,
    build_mission,
    legs_of,
    trajectory_of,
)
from mission_io.errors import MissionFormatError
from mission_io.fleet import load_fleet
from mission_io.geo import GeoFrame
from mission_io.items import (
    DO_CHANGE_SPEED,
    NAV_DELAY,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
)
from mission_io.plan_file import plan_json, read_plan, write_plan
from mission_io.wpl import read_waypoints, write_waypoints
from planner.solution import TimedPath

from .strategies import timed_paths

FRAME = GeoFrame(47.397742, 8.545594, 488.0, 30.0)


def path(ts, pts, name="uav1"):
    return TimedPath(name, np.array(ts, float), np.array(pts, float))


# --- geodetic frame -----------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-85, 85), lon=st.floats(-180, 180), yaw=st.floats(-360, 360),
       r=st.floats(0, 10_000), a=st.floats(0, 2 * math.pi))
def test_map_wgs84_round_trip_under_a_millimetre(lat, lon, yaw, r, a):
    fr = GeoFrame(lat, lon, 100.0, yaw)
    xy = np.array([r * math.cos(a), r * math.sin(a)])
    la, lo, _ = fr.to_wgs84(xy)
    back = fr.to_map(la, lo)
    assert np.hypot(*(back - xy)) < 1e-3


def test_yaw_turns_the_map_x_axis_counter_clockwise_from_east():
    fr = GeoFrame(0.0, 0.0, 0.0, 90.0)
    lat, lon, _ = fr.to_wgs84(np.array([100.0, 0.0]))
    assert lat > 8e-4 and abs(lon) < 1e-9  # +x points north


@pytest.mark.parametrize("kw,key", [({"lat_deg": 91.0}, "lat_deg"), ({"lon_deg": float("nan")}, "lon_deg"),
                                    ({"yaw_deg": float("inf")}, "yaw_deg")])
def test_bad_origins_are_rejected(kw, key):
    args = {"lat_deg": 10.0, "lon_deg": 10.0, **kw}
    with pytest.raises(MissionFormatError, match=key):
        GeoFrame(**args)


# --- timed path -> mission items ------------------------------------------------------------
def test_mission_layout_time_of_day_start_and_land():
    p = path([0, 1, 2.5, 3.5], [[0, 0], [1, 0], [1, 0], [1, 1]])
    start = 1_700_000_007.0
    m = build_mission(p, FRAME, MissionOptions(alt_rel_m=3.0, start_utc_s=start, end="land"))
    cmds = [it.command for it in m.items]
    # the 1.5 s wait is a NAV_DELAY of exactly 1.5 s after the waypoint (one speed throughout)
    assert cmds == [NAV_WAYPOINT, NAV_TAKEOFF, NAV_DELAY, DO_CHANGE_SPEED, NAV_WAYPOINT, NAV_DELAY, NAV_WAYPOINT,
                    NAV_LAND]
    delay = m.items[2]
    tm = time.gmtime(start)
    assert (delay.param1, delay.param2, delay.param3, delay.param4) == (-1.0, tm.tm_hour, tm.tm_min, tm.tm_sec)
    assert m.items[4].param1 == 0.0 and m.items[5].param1 == pytest.approx(1.5)
    assert m.items[1].z == 3.0 and m.items[4].z == 3.0 and m.items[0].z == 488.0
    assert m.items[0].frame == 0 and m.items[4].frame == 3
    assert [it.seq for it in m.items] == list(range(len(m.items)))


@pytest.mark.parametrize("encoding", list(HoldEncoding))
def test_no_hold_ends_before_its_planned_time(encoding):
    """A vehicle that leaves a hold early runs into the UAV the plan made it wait for."""
    p = path([0, 1, 2.5, 3.5, 4.2, 5.2], [[0, 0], [1, 0], [1, 0], [1, 1], [1, 1], [2, 1]])
    m = build_mission(p, FRAME, MissionOptions(start_delay_s=5.0, hold_encoding=encoding))
    tr = trajectory_of(m, FRAME)
    for leave_planned in (2.5, 4.2):
        at = p.position(leave_planned)
        # the last time the encoded trajectory is still at the hold point
        still = [t for t in np.linspace(0, tr.arrival_s, 4001) if np.hypot(*(tr.position(t) - at)) < 0.015]
        assert max(still) >= leave_planned - 1e-3, encoding
    if encoding is HoldEncoding.WAYPOINT:
        assert [it.param1 for it in m.items if it.command == NAV_WAYPOINT][1:] == [2.0, 1.0, 0.0]


def test_collinear_legs_at_one_speed_become_one_waypoint():
    p = path([0, 1, 2, 3], [[0, 0], [1, 0], [2, 0], [3, 0]])
    m = build_mission(p, FRAME, MissionOptions())
    assert sum(it.command == NAV_WAYPOINT for it in m.items) == 2  # home + one waypoint


@pytest.mark.parametrize("end,last", [("hover", NAV_WAYPOINT), ("land", NAV_LAND), ("rtl", NAV_RETURN_TO_LAUNCH)])
def test_end_actions(end, last):
    m = build_mission(path([0, 2], [[0, 0], [2, 0]]), FRAME, MissionOptions(end=end))
    assert m.items[-1].command == last


def test_a_leg_faster_than_the_vehicle_is_refused_by_name():
    with pytest.raises(MissionFormatError, match=r"uav7: leg to \(2.000, 0.000\): needs 1.99\d m/s, faster than the vehicle.s 1.5 m/s"):
        build_mission(path([0, 1], [[0, 0], [2, 0]], "uav7"), FRAME, MissionOptions(max_speed_m_s=1.5))


# what the encoding may move a path by: merging near-straight breakpoints moves each point by
# at most STRAIGHT_TOL_M in space-time (time scaled by 1 m/s, the plans' speed here), so the
# position at the same time by up to sqrt(2) STRAIGHT_TOL_M and the arrival by STRAIGHT_TOL_M
# / speed; quantising positions to 1e-7 degrees adds up to 1.2 cm (and as much flown time)
QUANTUM_M = 0.012


def _check_reproduces(p, m, pos_tol=math.sqrt(2) * STRAIGHT_TOL_M + QUANTUM_M, t_tol=STRAIGHT_TOL_M + QUANTUM_M):
    tr = trajectory_of(m, FRAME)
    assert abs(tr.arrival_s - _last_move_end(p)) < t_tol
    ts = np.linspace(0, p.arrival_s, 200)
    # the same positions at the same times: compare the trajectories' positions at the planned
    # breakpoint times and on a grid (time error shows up as position error at speed <= 1 m/s)
    for t in np.concatenate([p.t_s, ts]):
        assert np.hypot(*(tr.position(t) - p.position(t))) < pos_tol


@settings(max_examples=80, deadline=None)
@given(p=timed_paths())
def test_path_to_items_to_trajectory_reproduces_hypothesis_paths(p):
    m = build_mission(p, FRAME, MissionOptions())
    _check_reproduces(p, m)


def test_path_to_items_to_trajectory_reproduces_planned_paths(scenario1_grid, scenario1_env):
    from planner.api import plan
    from planner.scenarios import edge_task

    sol = plan(scenario1_grid, edge_task(scenario1_env, 8), env=scenario1_env)
    for p in sol.paths:
        m = build_mission(p, FRAME, MissionOptions())
        _check_reproduces(p, m)
        assert all(it.param2 <= 1.05 for it in m.items if it.command == DO_CHANGE_SPEED)


@settings(max_examples=60, deadline=None)
@given(p=timed_paths())
def test_whole_second_holds_round_up_and_never_run_ahead(p):
    m = build_mission(p, FRAME, MissionOptions(hold_encoding=HoldEncoding.WAYPOINT, hold_resolution_s=1.0))
    assert all(float(it.param1).is_integer() for it in m.items if it.command == NAV_WAYPOINT)
    planned_speeds = [length / dt for (end, dt, hold), length in zip(legs_of(p, 0.0), _leg_lengths(p)) if dt > 0]
    flown = [it.param2 for it in m.items if it.command == DO_CHANGE_SPEED]
    assert max(flown, default=0) <= max(planned_speeds, default=1) + 1e-6 + 0.01 / 0.05
    # every waypoint is reached no earlier than planned (holds only ever get longer)
    assert trajectory_of(m, FRAME).arrival_s >= _last_move_end(p) - 0.01


def _last_move_end(p):
    """When the path last reaches a new point (a wait at the goal is dropped when holds are
    whole seconds: the UAV stays at its goal anyway)."""
    q = p.simplified()
    moved = np.nonzero(np.hypot(*np.diff(q.xy_m, axis=0).T) > 1e-9)[0]
    return float(q.t_s[moved[-1] + 1]) if len(moved) else 0.0


def _leg_lengths(p):
    out, prev = [], p.xy_m[0]
    for end, _, _ in legs_of(p, 0.0):
        out.append(float(np.hypot(*(end - prev))))
        prev = end
    return out


# --- files ----------------------------------------------------------------------------------
def sample_mission():
    p = path([0, 1, 2.7, 4.2, 5.7], [[1, 1], [2, 1], [2, 1], [3, 2], [3.5, 2]])
    return build_mission(p, FRAME, MissionOptions(alt_rel_m=3, start_utc_s=1_700_000_000, end="land"))


def test_plan_file_has_qgc_fields(tmp_path):
    m = sample_mission()
    fence = [(47.0, 8.0), (47.0, 8.1), (47.1, 8.1), (47.1, 8.0)]
    write_plan(tmp_path / "a.plan", m, fence)
    doc = json.loads((tmp_path / "a.plan").read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mis = doc["mission"]
    assert mis["version"] == 2 and mis["firmwareType"] == 3 and mis["vehicleType"] == 2
    assert mis["plannedHomePosition"] == [m.home_lat_deg, m.home_lon_deg, 488.0]
    assert [i["doJumpId"] for i in mis["items"]] == list(range(1, len(m.items)))
    takeoff = mis["items"][0]
    assert takeoff["command"] == 22 and takeoff["params"][3] is None and takeoff["Altitude"] == 3.0
    assert takeoff["AltitudeMode"] == 1 and takeoff["AMSLAltAboveTerrain"] is None
    assert doc["geoFence"]["version"] == 2 and doc["geoFence"]["polygons"][0]["inclusion"] is True
    assert doc["rallyPoints"] == {"points": [], "version": 2}


def test_plan_file_round_trip(tmp_path):
    m = sample_mission()
    write_plan(tmp_path / "a.plan", m)
    back = read_plan(tmp_path / "a.plan")
    assert len(back.items) == len(m.items)
    assert all(a.same_as(b) for a, b in zip(m.items[1:], back.items[1:]))
    assert back.home_lat_deg == m.home_lat_deg


def test_plan_reader_rejects_complex_items_by_name(tmp_path):
    doc = plan_json(sample_mission())
    doc["mission"]["items"].insert(2, {"type": "ComplexItem", "complexItemType": "survey", "version": 5})
    (tmp_path / "s.plan").write_text(json.dumps(doc))
    with pytest.raises(MissionFormatError, match=r"s.plan: mission.items\[2\]: complex item 'survey'"):
        read_plan(tmp_path / "s.plan")


@pytest.mark.parametrize("mutate,where", [
    (lambda d: d.pop("fileType"), "fileType"),
    (lambda d: d["mission"].__setitem__("version", 3), "mission.version"),
    (lambda d: d["mission"]["items"][1].__setitem__("params", [0, 0]), r"mission.items\[1\].params"),
    (lambda d: d["mission"].pop("plannedHomePosition"), "plannedHomePosition"),
])
def test_plan_reader_names_what_is_wrong(tmp_path, mutate, where):
    doc = plan_json(sample_mission())
    mutate(doc)
    (tmp_path / "bad.plan").write_text(json.dumps(doc))
    with pytest.raises(MissionFormatError, match=where):
        read_plan(tmp_path / "bad.plan")


def test_plan_reader_names_the_line_of_broken_json(tmp_path):
    (tmp_path / "b.plan").write_text('{\n"fileType": "Plan",\n oops\n}')
    with pytest.raises(MissionFormatError, match="b.plan: line 3"):
        read_plan(tmp_path / "b.plan")


def test_waypoints_round_trip_and_pymavlink_loads_them(tmp_path):
    from pymavlink import mavwp

    m = sample_mission()
    write_waypoints(tmp_path / "a.waypoints", m)
    back = read_waypoints(tmp_path / "a.waypoints")
    assert all(a.same_as(b, tol=0) for a, b in zip(m.items, back.items))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(tmp_path / "a.waypoints")) == len(m.items)
    for it in m.items:
        w = loader.wp(it.seq)
        assert (w.command, w.frame) == (it.command, it.frame)
        if it.frame != 2:
            assert round(w.x * 1e7) == it.x and round(w.y * 1e7) == it.y


def test_waypoints_reader_names_the_line(tmp_path):
    (tmp_path / "w.waypoints").write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47\t8\t488\t1\n1\t0\t3\n")
    with pytest.raises(MissionFormatError, match="w.waypoints: line 3: expected 12"):
        read_waypoints(tmp_path / "w.waypoints")


def test_files_are_written_atomically(tmp_path, monkeypatch):
    import os

    m = sample_mission()
    target = tmp_path / "a.plan"
    target.write_text("old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_plan(target, m)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.plan"]


# --- fleet files ----------------------------------------------------------------------------
FLEET = """map = "m.yaml"
[geo]
lat_deg = 47.0
lon_deg = 8.0
[[uav]]
name = "a"
url = "udpout:127.0.0.1:14560"
sysid = 1
alt_rel_m = 3.0
start = [1.0, 1.0]
goal = [2.0, 2.0]
"""


def test_fleet_loads(tmp_path):
    (tmp_path / "f.toml").write_text(FLEET)
    f = load_fleet(tmp_path / "f.toml")
    assert f.vehicles[0].sysid == 1 and f.geo.lat_deg == 47.0 and f.map_path == (tmp_path / "m.yaml").resolve()


@pytest.mark.parametrize("old,new,msg", [
    ("sysid = 1", "sysid = 300", r"uav\[0\] 'a': sysid: must be a whole number 1-254"),
    ('url = "udpout:127.0.0.1:14560"', 'url = "http://x"', r"uav\[0\] 'a': url"),
    ("alt_rel_m = 3.0", "alt_rel_m = -1", r"uav\[0\] 'a': alt_rel_m: must be > 0"),
    ("goal = [2.0, 2.0]", 'goal = "up"', r"uav\[0\] 'a': goal: must be \[x, y\]"),
    ("lat_deg = 47.0", "lat_deg = 95.0", "geo.lat_deg"),
    ('map = "m.yaml"', "", "map: required key is missing"),
])
def test_fleet_errors_name_file_key_and_vehicle(tmp_path, old, new, msg):
    (tmp_path / "f.toml").write_text(FLEET.replace(old, new))
    with pytest.raises(MissionFormatError, match=msg) as err:
        load_fleet(tmp_path / "f.toml")
    assert "f.toml" in str(err.value)


def test_convert_cli_writes_one_file_per_uav(tmp_path, capsys):
    from mission_io.__main__ import main
    from planner.api import plan
    from planner.maps.mapgen import DATA_DIR
    from planner.maps.mapio import load_map
    from planner.task import load_task

    grid = load_map(DATA_DIR / "scenario1.yaml")
    sol = plan(grid, load_task(DATA_DIR / "scenario1_8uav.toml"))
    sol.save(tmp_path / "solution.json", load_task(DATA_DIR / "scenario1_8uav.toml"))
    code = main(["convert", str(tmp_path / "solution.json"), "--frame", str(DATA_DIR / "scenario1_fleet.toml"),
                 "--format", "plan", "--out", str(tmp_path / "out")])
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["mission-set.json"] + [f"uav{i}.plan" for i in range(1, 9)]
    from mission_io.mission_set import read_set  # the manifest names this plan and frame: the reader takes it

    got = read_set(tmp_path / "out", load_fleet(DATA_DIR / "scenario1_fleet.toml"))
    assert len(got.missions) == 8 and got.plan["start"] is None and not got.edited
    assert main(["convert", str(tmp_path / "solution.json"), "--frame", str(tmp_path / "nope.toml"),
                 "--out", str(tmp_path / "x")]) == 2
    assert "nope.toml" in capsys.readouterr().err
