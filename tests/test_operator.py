"""What an operator reads is true (issue 28): `gcs status` says what each vehicle's telemetry
says (position in degrees and in the map, heading, speed, battery voltage, EKF, the mission on
board, how far from its start; never `nan`), one wording for the GPS fix, `gcs start` looks at the
missions on board before it plans, `gcs export` looks at its folder before it plans, a start in
an obstacle names the UAV radius and the margin apart, and a refused daemon job is one log line."""
from __future__ import annotations

import json
import logging
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.cli import _status_line, main, out_folder_problem
from gcs.link import gps_fix_name
from gcs.operations import mission_problem
from mission_io.build import MissionOptions, build_mission
from mission_io.fleet import load_fleet
from planner.solution import TimedPath

from .test_cli import FLEET4, _fleet_file, sim4  # noqa: F401 (sim4: the four simulated vehicles, a fixture)


@pytest.fixture(scope="module")
def fleet4():
    return load_fleet(FLEET4)


def _mission(fleet, name, goal=None):
    """A straight mission for ``name`` from its fleet start to ``goal`` (its fleet goal if None)."""
    v = next(v for v in fleet.vehicles if v.name == name)
    path = TimedPath(name, np.array([0.0, 30.0]), np.array([v.start, v.goal if goal is None else goal], float))
    return build_mission(path, fleet.geo, MissionOptions(alt_rel_m=v.alt_rel_m, end=v.end))


def test_the_gps_fix_has_one_wording_from_pymavlinks_names():
    assert gps_fix_name(mav.GPS_FIX_TYPE_3D_FIX) == "3D fix"
    assert [gps_fix_name(k) for k in range(9)] == ["no GPS", "no fix", "2D fix", "3D fix", "DGPS", "RTK float",
                                                   "RTK fixed", "static", "PPP"]
    assert gps_fix_name(None) is None and gps_fix_name(200) == "GPS_FIX_TYPE 200"


def _row(**kw):
    row = {"name": "uav1", "state": "connected", "connected": True, "error": None, "heartbeat_age_s": 0.2,
           "signing": None, "mode": "GUIDED", "armed": False, "system_status": "standby", "lat_deg": 47.39,
           "lon_deg": 8.54, "x_m": 1.0, "y_m": 2.0, "alt_rel_m": None, "heading_deg": 271.4, "ground_speed_m_s": 0.5,
           "start_distance_m": 0.02, "gps_fix": 3, "gps_fix_name": "3D fix", "satellites": 10, "battery_pct": 80,
           "battery_v": 16.2, "ekf_ok": True, "ekf_flags": 831, "ready_to_arm": False, "mission_item": 3,
           "mission_items": 12, "mission_on_board": None, "plan_mission_items": None, "schedule_error_m": None}
    return {**row, **kw}


def test_a_status_line_says_what_is_known_and_never_nan():
    line = _status_line(_row())
    assert "nan" not in line and "no altitude yet" in line
    for said in ("3D fix (10 sats)", "EKF ok", "NOT ready to arm", "battery 80 % 16.20 V", "heading 271 deg",
                 "0.50 m/s", "0.02 m from its start", "mission item 3 of 12", "standby"):
        assert said in line, (said, line)
    assert "GPS fix 3" not in line
    line = _status_line(_row(alt_rel_m=2.5, ekf_ok=False, ready_to_arm=None, mission_on_board="holds no mission"))
    assert "alt 2.50 m" in line and "EKF NOT ok" in line and "ready to arm" not in line
    assert ", holds no mission, " in line and "mission item" not in line
    line = _status_line(_row(mission_on_board="holds another mission: it ends 2.00 m from its goal (1, 2)"))
    assert "mission item 3 of 12 (holds another mission: it ends 2.00 m from its goal (1, 2))" in line


def test_a_mission_on_board_is_judged_against_the_fleet_without_planning(fleet4):
    v = fleet4.vehicles[0]
    assert mission_problem(_mission(fleet4, v.name).items, v, fleet4.geo) is None
    assert mission_problem(_mission(fleet4, v.name).items[:1], v, fleet4.geo) == "holds no mission: only its home"
    elsewhere = _mission(fleet4, v.name, goal=(v.goal[0] + 2.0, v.goal[1])).items
    assert mission_problem(elsewhere, v, fleet4.geo) == (f"holds another mission: it ends 2.00 m from its goal "
                                                         f"({v.goal[0]:g}, {v.goal[1]:g})")
    other = fleet4.vehicles[1]  # another vehicle's mission takes off elsewhere
    assert mission_problem(_mission(fleet4, other.name).items, v, fleet4.geo).startswith(
        "holds another mission: its take-off is ")


def test_status_carries_position_heading_speed_battery_ekf_mission_and_start_distance(tmp_path, capsys, sim4):
    fleet = _fleet_file(tmp_path, sim4)
    assert main(["status", "--fleet", fleet, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    for row, v in zip(rows, sim4.fleet.vehicles):
        lat, lon, _ = sim4.fleet.geo.to_wgs84(np.asarray(v.start))
        assert abs(row["lat_deg"] - lat) < 1e-6 and abs(row["lon_deg"] - lon) < 1e-6, row
        assert row["start_distance_m"] < 0.05 and row["heading_deg"] is not None and row["ground_speed_m_s"] < 0.2
        assert row["battery_v"] > 10 and row["ekf_ok"] is True and row["gps_fix_name"] == "3D fix"
        assert row["system_status"] == "standby" and row["mission_item"] == 0 and row["mission_items"] is not None
        assert row["mission_on_board"].startswith("holds no mission")
    assert main(["status", "--fleet", fleet]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and "GPS fix" not in out and out.count("3D fix") == 4 and out.count("EKF ok") == 4


def test_start_without_the_missions_says_so_before_planning(tmp_path, capsys, sim4, fleet4):
    from gcs import protocol
    from gcs.operations import FleetLinks

    fleet = _fleet_file(tmp_path, sim4)
    with FleetLinks(load_fleet(fleet)) as fl:  # uav1 holds a mission to somewhere else; the others none
        fl.connect(10.0)
        wrong = _mission(fleet4, "uav1", goal=(fleet4.vehicles[0].goal[0], fleet4.vehicles[0].goal[1] + 1.0))
        protocol.upload(fl.links["uav1"], wrong.items)
        for name in ("uav2", "uav3", "uav4"):
            protocol.clear(fl.links[name])
    assert main(["start", "--fleet", fleet]) == 4
    out = capsys.readouterr().out
    assert "  uav1: holds another mission: it ends 1.00 m from its goal" in out, out
    assert "  uav2: holds no mission" in out
    assert (f"start refused, nothing planned or armed: uav1, uav2, uav3, uav4 hold no mission of this fleet; "
            f"upload them first: gcs plan-and-upload --fleet {fleet}") in out
    assert "plan:" not in out and "items on the vehicle" not in out
    assert out.strip().splitlines()[-1] == "FLIGHT FAILED: nothing flew: the missions were not all uploaded and verified"


@pytest.mark.parametrize("make", ["file", "parent-file"])
def test_export_checks_its_folder_before_planning(tmp_path, capsys, make):
    (tmp_path / "f").write_text("x")
    out = tmp_path / "f" if make == "file" else tmp_path / "f" / "x"
    assert main(["export", "--fleet", str(FLEET4), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --out {out}: {tmp_path / 'f'} is not a folder"), lines
    assert "Errno" not in captured.err and "plan:" not in captured.out
    assert out_folder_problem(tmp_path / "new" / "deeper") is None  # made when written; nothing made now
    assert not (tmp_path / "new").exists()
    assert main(["demo", "--out", str(out)]) == 2  # the demo too: before its simulator starts or it plans
    captured = capsys.readouterr()
    assert f"--out {out}: {tmp_path / 'f'} is not a folder" in captured.err and "plan:" not in captured.out


def test_export_names_a_folder_it_may_not_write(tmp_path):
    import os

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as a user who may write anywhere (root)")
        assert out_folder_problem(locked / "out") == f"no permission to write in {locked} (to make {locked / 'out'})"
    finally:
        locked.chmod(0o700)


def test_a_start_in_an_obstacle_names_the_radius_and_the_margin_apart():
    from planner.api import plan
    from planner.errors import TaskError
    from planner.maps.mapgen import bundled_map_path
    from planner.maps.mapio import load_map
    from planner.task import Task, UavTask

    task = Task((UavTask("uav1", (0.05, 0.05), (7.5, 7.5)),), uav_radius_m=0.25,
                radius_parts=(("UAV radius", 0.15), ("obstacle margin", 0.1)))
    with pytest.raises(TaskError) as exc:
        plan(load_map(bundled_map_path("scenario1")), task)
    assert ("is in an obstacle once obstacles are inflated by 0.25 m (the UAV radius 0.15 m + obstacle margin 0.1 m): "
            "it is 0.050 m from the nearest obstacle") in str(exc.value)


def test_a_refused_job_is_one_log_line_and_a_bug_its_traceback(caplog):
    from gcs.jobs import Failure, JobBoard, JobKind, JobState

    class Refused(Exception):
        pass

    board = JobBoard(lambda exc, kind: Failure(502 if isinstance(exc, Refused) else 500, str(exc)))

    def run(exc):
        def work(job):
            raise exc
        job = board.submit(JobKind.START, work)
        deadline = time.monotonic() + 5
        while job.active and time.monotonic() < deadline:
            time.sleep(0.01)
        assert job.state is JobState.FAILED

    with caplog.at_level(logging.INFO, logger="gcs.jobs"):
        run(Refused("preflight failed: uav1: GPS fix: FAILED"))
        run(ZeroDivisionError("division by zero"))
    refused, bug = caplog.records
    assert refused.levelno == logging.WARNING and refused.exc_info is None
    assert refused.getMessage() == "job start-1 failed (502): preflight failed: uav1: GPS fix: FAILED"
    assert bug.levelno == logging.ERROR and bug.exc_info is not None
