"""A busy or broken ground station and silent links in flight, on the built-in simulator, every
flight judged by ``planner.verify`` on the simulator's true positions (shared/DESIGN.md, "Flying
a plan": a hold is only as safe as its margin budget; gcs/supervisor.py writes the budget down).

- the ground-station *process* stopped (SIGSTOP ... SIGCONT) for 0.3 s at full speed, 1 s in a
  bend and 3 s later: each vehicle stops by its own GUID_TIMEOUT, the fleet clock stops where they
  did, the flight resumes after the short stalls, and the long one lands everyone in place;
- one vehicle's link silent both ways for 0.5, 1 and 3 s at several fleet times and vehicles: the
  fleet stops where the silent vehicle stops itself, and goes on when it is back;
- a constant latency of 0.3 s each way: not read as lateness.
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gcs.demo import judge_flight, sim_for_fleet
from gcs.supervisor import HoldReason
from sim.flightlog import read_log
from sim.link import Faults

from .simtools import read_until_tau
from .test_gcs_e2e import _fleet_file, affordable_speedup, first, fly_in_sim, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.flight, pytest.mark.xdist_group("flights")]

SPEEDUP = 3.0
COASTING = {HoldReason.SILENT.value, HoldReason.CUT_OFF.value, HoldReason.GCS_STALLED.value}


@pytest.fixture(scope="module")
def fleet4():
    from gcs.demo import DEMO_FLEET
    from mission_io.fleet import load_fleet

    return first(load_fleet(DEMO_FLEET), 4)


@pytest.fixture(scope="module")
def plan4(fleet4):
    from gcs.planning import plan_fleet

    return plan_fleet(fleet4)


def moments(plan) -> tuple[float, float]:
    """(a fleet time when some vehicle flies straight at full speed, one when a vehicle is deepest
    in a bend), from the flyable trajectories, after the first two seconds."""
    taus = np.arange(2.0, plan.flyable.end_s - 3.0, 0.1)
    speed = np.zeros_like(taus)
    accel = np.zeros_like(taus)
    for path in plan.flyable.paths.values():
        _, v, a = path.state(taus)
        speed = np.maximum(speed, np.hypot(*v.T) * (np.hypot(*a.T) < 0.05))
        accel = np.maximum(accel, np.hypot(*a.T))
    full = float(taus[np.argmax(speed >= 0.95 * plan.task.speed_m_s)])
    bend = float(taus[np.argmax(accel)])
    return full, bend


def fly_with_stops(fleet4, plan4, tmp_path, stalls, kill_at_tau: float | None = None):
    """The `gcs` CLI flies the fleet in a process of its own; at each (fleet time, seconds) of
    ``stalls`` it is stopped with SIGSTOP for that many real seconds; at ``kill_at_tau`` it is
    killed (SIGKILL: the ground station dies). Returns (its output, its exit code, the verifier's
    report on the simulator's true positions, vehicle seconds from the kill until every vehicle
    had landed and disarmed)."""
    server = sim_for_fleet(fleet4, speedup=affordable_speedup(fleet4, SPEEDUP)).start()
    lines: list[str] = []
    landed_after_s = None

    try:
        path = _fleet_file(tmp_path, server, keep=4)
        proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "plan-and-upload", "--fleet", path, "--start"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            for at_tau, seconds in sorted(stalls):
                read_until_tau(proc, lines, at_tau)
                proc.send_signal(signal.SIGSTOP)
                time.sleep(seconds)
                proc.send_signal(signal.SIGCONT)
            if kill_at_tau is not None:
                read_until_tau(proc, lines, kill_at_tau)
                proc.kill()
                killed = server.clock.now()
                wait_for(lambda: all(not server.vehicle(v.sysid).armed for v in fleet4.vehicles), 60,
                         "everyone landed by the ground-station-loss failsafe")
                landed_after_s = server.clock.now() - killed
            out, _ = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        lines.append(out)
        wait_for(lambda: all(not server.vehicle(v.sysid).armed for v in fleet4.vehicles), 60, "everyone landed")
        logs = [read_log(p) for p in server.write_logs(tmp_path / "logs")]
    finally:
        server.stop()
    flown = judge_flight(plan4, logs, [v.name for v in fleet4.vehicles])
    print(f"stalls {stalls}, killed at {kill_at_tau}: flown separation {flown.min_separation_m:.3f} m, "
          f"clearance {flown.min_clearance_m:.3f} m" + (f", landed {landed_after_s:.1f} s (vehicle) after the kill"
                                                        if landed_after_s is not None else ""))
    return "".join(lines), proc.returncode, flown, landed_after_s


def test_a_stopped_ground_station_never_costs_separation(fleet4, plan4, tmp_path):
    """SIGSTOP of the `gcs` process at full speed: nothing it does runs, its sockets fill. Each
    vehicle flies on for GUID_TIMEOUT and stops where its last target had moved on to; on SIGCONT
    the supervisor sees how long it stood still and stops the fleet clock there. 0.3 s and 1 s:
    the flight goes on; 3 s (past STALL_LAND_S) lands everyone in place and the command fails,
    saying why."""
    full, _ = moments(plan4)
    text, code, flown, _ = fly_with_stops(fleet4, plan4, tmp_path, [(full, 0.3), (full + 3.0, 1.0), (full + 6.0, 3.0)])
    assert code != 0 and re.search(r"ground station stalled for 3\.\d s", text), text
    # the clock stopped where the vehicles stopped themselves (which reason shows first is the threads' order)
    assert any(r.value in text for r in (HoldReason.GCS_STALLED, HoldReason.CUT_OFF, HoldReason.SILENT)), text
    assert "FLIGHT FAILED" in text.strip().splitlines()[-1], text
    assert not [v for v in flown.violations if v.kind == "separation"], flown.summary() + "\n" + text
    expect_clearance(flown)


def expect_clearance(flown) -> None:
    """Obstacle clearance after a stall: a vehicle that stops by GUID_TIMEOUT flies straight on
    and brakes (1.4 m from 1 m/s), so the clock runs only as fast as lets it stop clear
    (``gcs.stop_safe``; without it the 3 s stall ended 0.15 m inside the radius)."""
    assert flown.min_clearance_m >= 0.0, flown.summary()
    assert flown.ok, flown.summary()


def test_a_ground_station_stopped_in_a_bend_keeps_separation(fleet4, plan4, tmp_path):
    """1 s of SIGSTOP where a vehicle turns hardest: separation and clearance hold and the
    flight goes on to FLIGHT OK."""
    _, bend = moments(plan4)
    text, code, flown, _ = fly_with_stops(fleet4, plan4, tmp_path, [(bend, 1.0)])
    # a 1 s stall: the flight goes on to the end and is judged good
    assert code == 0 and text.strip().splitlines()[-1].startswith("FLIGHT OK"), text
    assert not [v for v in flown.violations if v.kind == "separation"], flown.summary() + "\n" + text
    expect_clearance(flown)


def test_a_killed_ground_station_leaves_every_vehicle_landing_in_place(fleet4, plan4, tmp_path):
    """SIGKILL of the `gcs` process at full speed: nothing restores anything, nobody lands the
    fleet. Each vehicle stops by its GUID_TIMEOUT (within the stop-safe speeds) and, with no
    heartbeat of its ground station for FS_GCS_TIMEOUT, lands in place by itself."""
    full, _ = moments(plan4)
    text, code, flown, landed_after_s = fly_with_stops(fleet4, plan4, tmp_path, [], kill_at_tau=full + 2.0)
    assert code == -signal.SIGKILL
    m = re.search(r"heartbeat of this ground station for ([\d.]+) s lands in place", text)
    assert m, text
    # FS_GCS_TIMEOUT, then a descent from 3 m at 0.5-1.5 m/s and ArduCopter's disarm delay
    assert landed_after_s <= float(m.group(1)) + 12.0, (landed_after_s, m.group(1))
    assert flown.ok, flown.summary()


# (vehicle, fleet time, seconds silent): every vehicle, short and long, at full speed and in bends
OUTAGE_SWEEPS = {
    "early": [("uav1", 2.5, 0.5), ("uav2", 5.5, 1.0), ("uav3", 9.0, 3.0)],
    "late": [("uav4", 3.5, 3.0), ("uav1", 8.0, 0.5), ("uav2", 10.5, 1.0), ("uav3", 13.0, 0.5)],
}


@pytest.mark.parametrize("sweep", list(OUTAGE_SWEEPS))
def test_a_silent_vehicle_stops_the_fleet_where_it_stops_and_separation_holds(fleet4, plan4, tmp_path, sweep):
    outages = OUTAGE_SWEEPS[sweep]
    sysid = {v.name: v.sysid for v in fleet4.vehicles}

    def silence(flight, server):
        for name, at_tau, seconds in outages:
            wait_for(lambda: flight.snapshot is not None and flight.snapshot.tau_s >= at_tau, 120, f"tau {at_tau}")
            server.silence(sysid[name], seconds=seconds / speedup)  # real seconds
            time.sleep(seconds / speedup)

    speedup = affordable_speedup(fleet4, SPEEDUP)
    flight, error, logs, flown, _ = fly_in_sim(fleet4, plan4, tmp_path, during=silence, speedup=speedup, pace_it=False)
    assert error is None, error
    reasons = {why for _, why in flight.report.holds}
    assert HoldReason.SILENT.value in reasons, flight.report.holds
    print(f"outages {outages}: flown separation {flown.min_separation_m:.3f} m, clearance "
          f"{flown.min_clearance_m:.3f} m, holds {flight.report.holds}")
    assert flown.ok, flown.summary()
    assert set(flight.report.arrival_error_s) == set(sysid), "the fleet went on and finished"


def test_a_constant_latency_is_not_lateness(fleet4, plan4, tmp_path):
    """0.3 s of vehicle time each way on every link: positions are stamped with when they were
    taken (TIMESYNC), targets are sent for when they arrive, GUID_TIMEOUT grows to cover the round
    trip: no vehicle reads as off its trajectory, and the flight is flown."""
    speedup = affordable_speedup(fleet4, SPEEDUP)
    faults = {v.sysid: Faults(latency_s=0.3 / speedup) for v in fleet4.vehicles}
    flight, error, logs, flown, _ = fly_in_sim(fleet4, plan4, tmp_path, faults=faults, speedup=speedup, pace_it=False)
    assert error is None, error
    assert flight.guid_timeout_s > fleet4.flight.guid_timeout_s  # the round trip made it longer
    print(f"latency 0.3 s each way at {speedup:g}x: GUID_TIMEOUT {flight.guid_timeout_s:g} s, flight "
          f"{flight.report.vehicle_seconds:.1f} s for {plan4.flyable.end_s:.1f} s, largest tracking errors "
          f"{flight.report.max_error_m}, holds {flight.report.holds}")
    assert flown.ok, flown.summary()
    assert set(flight.report.arrival_error_s) == {v.name for v in fleet4.vehicles}
    # latency is not lateness: nobody is judged off its trajectory for it
    assert HoldReason.TRACKING.value not in {why for _, why in flight.report.holds}, flight.report.holds
    assert max(flight.report.max_error_m.values()) < plan4.margin_m, flight.report.max_error_m
