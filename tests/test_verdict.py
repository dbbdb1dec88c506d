"""Verdicts are loud and true: ``FLIGHT OK`` / ``FLIGHT FAILED: <first violation>`` as the last
line, its exit code, and paths.png marking the violation and the holds (``gcs.verdict``)."""
from __future__ import annotations

import dataclasses
import re
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from gcs import verdict as V
from gcs.flight import FlightState
from gcs.supervisor import FlightReport
from planner.maps.grid import OccupancyGrid
from planner.solution import SOLVED, Solution, TimedPath
from planner.task import Task
from sim.flightlog import FlightLog

GRID = OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05)  # 10 m x 10 m, nothing in it
TASK = Task.from_points([(2.0, 5.0), (5.0, 2.0)], [(8.0, 5.0), (5.0, 8.0)], names=["uav1", "uav2"], d_min_m=0.5,
                        uav_radius_m=0.15)


def apart():
    """The crossing's tracks with uav2 three seconds later: it passes (5, 5) when uav1 is 3 m on."""
    a, b = crossing()
    return [a, TimedPath("uav2", b.t_s + 3.0, b.xy_m)]


def crossing():
    """uav1 flies east along y = 5, uav2 north along x = 5: both at (5, 5) at t = 3 s, between
    their samples (a second apart, uav2's starting 0.5 s later)."""
    a = TimedPath("uav1", np.arange(0.0, 7.0), np.stack([2.0 + np.arange(0.0, 7.0), np.full(7, 5.0)], 1))
    t = np.arange(0.5, 7.0)
    b = TimedPath("uav2", t, np.stack([np.full(len(t), 5.0), 2.0 + t], 1))
    return [a, b]


class Straight:
    """A stand-in for a flyable trajectory: ``state(tau)`` of a timed path."""

    def __init__(self, path: TimedPath):
        self.path = path

    def state(self, tau):
        return self.path.position(np.atleast_1d(tau)).reshape(-1, 2), None, None


def fake(paths, state=FlightState.DONE, error=None, holds=(), arrived=("uav1", "uav2")):
    """A flight and its plan as the verdict reads them (``Flight`` and ``FleetPlan``)."""
    report = FlightReport(arrival_error_s={n: 0.0 for n in arrived}, holds=list(holds))
    flight = SimpleNamespace(state=state, error=error, names=["uav1", "uav2"], report=report,
                             supervisor=SimpleNamespace(telemetry_paths=lambda: list(paths)))
    planned = [TimedPath(u.name, np.array([0.0, 6.0]), np.array([u.start, u.goal])) for u in TASK.uavs]
    plan = SimpleNamespace(grid=GRID, task=TASK, solution=Solution(SOLVED, planned),
                           flyable=SimpleNamespace(paths={p.name: Straight(p) for p in planned}, end_s=6.0))
    return flight, plan


def test_crossing_tracks_are_judged_between_their_samples_over_the_time_both_cover():
    rep = V.judge_tracks(GRID, TASK, crossing())
    assert not rep.ok and [v.kind for v in rep.violations] == ["separation"]
    v = rep.violations[0]
    assert {v.uav, v.other} == {"uav1", "uav2"} and v.t_s == pytest.approx(3.0) and v.shortfall_m == pytest.approx(0.5)
    assert V.describe(v, TASK) == "uav1 and uav2 0.000 m apart at t 3.0 s, d_min is 0.5 m"


def test_a_track_is_not_judged_before_its_first_sample():
    # uav2's first sample is at t 2 s where uav1 stood until t 1 s: holding uav2 there from t 0
    # would make up a violation that never was
    a = TimedPath("uav1", np.array([0.0, 1.0, 4.0]), np.array([[5.0, 5.0], [5.0, 5.0], [8.0, 5.0]]))
    b = TimedPath("uav2", np.array([2.0, 6.0]), np.array([[5.0, 5.1], [5.0, 8.0]]))
    rep = V.judge_tracks(GRID, TASK, [a, b])
    assert rep.ok, rep.violations
    assert rep.min_separation_m == pytest.approx(np.hypot(1.0, 0.1), abs=1e-9)


def test_an_obstacle_violation_is_named_with_its_distance():
    occ = np.zeros((200, 200), dtype=bool)
    occ[:, 100:] = True  # x >= 5 m is a wall
    grid = OccupancyGrid(occ, 0.05)
    a = TimedPath("uav1", np.array([0.0, 2.0]), np.array([[2.0, 5.0], [4.9, 5.0]]))
    b = TimedPath("uav2", np.array([0.0, 2.0]), np.array([[2.0, 2.0], [3.0, 2.0]]))
    rep = V.judge_tracks(grid, TASK, [a, b])
    assert [v.kind for v in rep.violations] == ["obstacle"]
    text = V.describe(rep.violations[0], TASK)
    assert text.startswith("uav1 0.100 m from an obstacle at t 0.0 s") and text.endswith("its radius is 0.15 m")


def test_a_violation_seen_in_telemetry_is_the_last_line_and_exit_6(capsys):
    from gcs.cli import _telemetry_verdict

    flight, plan = fake(crossing())
    code = _telemetry_verdict(V.judge_telemetry(flight, plan))  # as FleetService.judge makes it
    lines = capsys.readouterr().out.strip().splitlines()
    assert code == V.EXIT_VIOLATION == 6
    assert lines[-1] == "FLIGHT FAILED: uav1 and uav2 0.000 m apart at t 3.0 s, d_min is 0.5 m (telemetry)"
    assert lines[-2].startswith("seen in telemetry (judged by planner.verify): minimum separation 0.000 m")
    assert V.exit_code_of(lines[-1]) == 6


def test_a_flight_that_did_not_finish_fails_with_its_reason_after_any_violation():
    flight, plan = fake(crossing(), FlightState.FAILED, "the ground station stalled for 3.1 s")
    v = V.judge_telemetry(flight, plan)
    assert v.exit_code == 6 and v.line.startswith("FLIGHT FAILED: uav1 and uav2 0.000 m apart")
    assert v.line.endswith("(and 1 more problem(s), above)")
    assert v.problems[1] == "the flight failed: the ground station stalled for 3.1 s"
    flight, plan = fake(apart(), FlightState.ABORTED, "aborted by the operator")
    v = V.judge_telemetry(flight, plan)
    assert (v.line, v.exit_code) == ("FLIGHT FAILED: the flight aborted: aborted by the operator", 5)
    assert V.exit_code_of(v.line) == 5


def test_a_vehicle_that_did_not_arrive_fails_the_flight():
    flight, plan = fake(apart(), arrived=("uav1",))
    v = V.judge_telemetry(flight, plan)
    assert (v.line, v.exit_code) == ("FLIGHT FAILED: uav2 did not arrive", 5)


def test_the_demo_ends_with_the_verdict_and_marks_the_violation_and_holds_in_its_picture(tmp_path, capsys):
    from gcs.demo import finish

    logs = [FlightLog(k + 1, p.t_s, p.xy_m, np.full(len(p.t_s), 3.0), np.ones(len(p.t_s), bool))
            for k, p in enumerate(crossing())]
    flight, plan = fake(crossing(), holds=[(1.0, "off its trajectory by more than the margin")])
    code = finish(flight, plan, logs, ["uav1", "uav2"], tmp_path)
    lines = capsys.readouterr().out.strip().splitlines()
    # the logs' axis begins at their first sample: uav1's, at 0
    assert lines[-1] == "FLIGHT FAILED: uav1 and uav2 0.000 m apart at t 3.0 s, d_min is 0.5 m (flight logs)"
    assert code == 6
    image = cv2.imread(str(tmp_path / "paths.png"))
    red = (image[:, :, 2] > 180) & (image[:, :, 1] < 60) & (image[:, :, 0] < 60)
    orange = (image[:, :, 2] > 200) & (abs(image[:, :, 1].astype(int) - 140) < 30) & (image[:, :, 0] < 50)
    canvas = V.picture(plan, V.flight_verdict(flight, TASK, V.judge_tracks(GRID, TASK, crossing()), crossing(), "x"))
    x, y = (int(c) for c in np.round(canvas.px([5.0, 5.0])))
    assert red[y - 10:y + 11, x - 10:x + 11].sum() > 20  # the marker where both were at t 3 s
    assert red[:canvas.offset.astype(int)[1]].sum() > 50  # the title, in red
    for tau in (1.0,):  # each vehicle's place at the hold (tau 1 s): a small orange marker
        for p in plan.solution.paths:
            hx, hy = (int(c) for c in np.round(canvas.px(p.position(tau))))
            assert orange[hy - 4:hy + 5, hx - 4:hx + 5].sum() > 3


def test_a_good_flight_has_a_green_ok_title(tmp_path):
    flight, plan = fake(apart())
    v = V.judge_telemetry(flight, plan)
    assert (v.line, v.exit_code, v.marks) == ("FLIGHT OK", 0, [])
    canvas = V.picture(plan, v)
    top = canvas.image[:canvas.offset.astype(int)[1]]
    assert ((top[:, :, 1] > 100) & (top[:, :, 2] < 60) & (top[:, :, 0] < 60)).sum() > 50  # green


def test_a_flying_command_that_never_flew_ends_with_flight_failed(tmp_path, capsys):
    from gcs.cli import main

    from .test_abort_confirm import fleet_file, free_udp_port

    code = main(["start", "--fleet", fleet_file(tmp_path, [free_udp_port(), free_udp_port()]),
                 "--heartbeat-timeout", "0.3"])
    out = capsys.readouterr().out.splitlines()
    assert code == 3
    assert out[-1] == "FLIGHT FAILED: nothing flew: a vehicle did not answer"
    assert re.match(r"  uav1: FAILED: vehicle 'uav1' .*no HEARTBEAT", out[0])


def test_a_flight_through_the_daemon_ends_with_its_verdict_line(capsys):
    from gcs.cli import _daemon_verdict

    seen = "FLIGHT FAILED: uav1 and uav2 0.412 m apart at t 12.3 s, d_min is 0.5 m (telemetry)"
    assert _daemon_verdict(seen, 5) == 6  # the start job failed with the daemon's verdict
    assert _daemon_verdict("preflight failed, nobody armed: uav1: GPS", 5) == 5
    assert _daemon_verdict(None, 0) == 0
    assert capsys.readouterr().out.splitlines() == [
        seen, "FLIGHT FAILED: preflight failed, nobody armed: uav1: GPS", "FLIGHT OK"]

@pytest.mark.slow
@pytest.mark.flight
def test_a_good_flight_ends_with_flight_ok_and_exit_0(tmp_path, capsys):
    """``plan-and-upload --start`` against two simulated vehicles: the telemetry's verdict is the
    last line, and what the simulator flew (its logs, judged by the same judge) agrees."""
    from gcs.cli import main
    from gcs.demo import DEMO_FLEET, judge_flight, sim_for_fleet
    from mission_io.fleet import load_fleet
    from sim.flightlog import read_log

    from .test_abort_confirm import fleet_file

    fleet = load_fleet(DEMO_FLEET)
    fleet = dataclasses.replace(fleet, vehicles=fleet.vehicles[:2])
    server = sim_for_fleet(fleet, speedup=5.0).start()
    try:
        code = main(["plan-and-upload", "--fleet", fleet_file(tmp_path, server.ports), "--start"])
        logs = [read_log(p) for p in server.write_logs(tmp_path / "logs")]
    finally:
        server.stop()
    lines = capsys.readouterr().out.splitlines()
    assert (lines[-1], code) == ("FLIGHT OK", 0), "\n".join(lines[-30:])
    seen = next(x for x in lines if x.startswith("seen in telemetry (judged by planner.verify)"))
    assert seen.endswith("no violation")
    from gcs.planning import plan_fleet

    assert judge_flight(plan_fleet(fleet), logs, ["uav1", "uav2"]).ok
