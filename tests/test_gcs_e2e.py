"""The ground station end to end over loopback: plan -> upload -> verify -> checks -> fly on one
fleet clock, against the built-in simulator; every flight's logs are judged by planner.verify."""
from __future__ import annotations

import dataclasses
import re
import sys
import threading
import time

import numpy as np
import pytest

from gcs import pace
from gcs.cli import SWITCH_INTERVAL_S
from gcs.demo import DEMO_FLEET, judge_flight, sim_for_fleet
from gcs.errors import GcsError
from gcs.flight import Flight, FlightFailed, FlightState
from gcs.link import COPTER_MODES
from gcs.operations import FleetLinks
from gcs.planning import plan_fleet
from gcs.supervisor import HoldReason
from mission_io.fleet import load_fleet
from sim.flightlog import read_log
from sim.link import Faults

from .test_mavsdk_crosscheck import free_udp_port as free_port

# flights of seconds each whose control loops run in real time at 5x: `.ci/run` flies them alone
pytestmark = [pytest.mark.slow, pytest.mark.flight, pytest.mark.xdist_group("flights")]

SPEEDUP = 5.0  # the supervisor closes its loop over real sockets and threads on 2 cores
# threads take turns as often as in the `gcs` command itself (the supervisor shares the process
# with the links and, here, the simulator)
sys.setswitchinterval(SWITCH_INTERVAL_S)


@pytest.fixture(scope="module")
def fleet():
    return load_fleet(DEMO_FLEET)


@pytest.fixture(scope="module")
def plan(fleet):
    return plan_fleet(fleet)


def first(fleet, n: int):
    """The fleet's first n vehicles (smaller flights for the fault tests)."""
    return dataclasses.replace(fleet, vehicles=fleet.vehicles[:n])


@pytest.fixture(scope="module")
def fleet4(fleet):
    return first(fleet, 4)


@pytest.fixture(scope="module")
def plan4(fleet4):
    return plan_fleet(fleet4)


@pytest.fixture(scope="module")
def fleet2(fleet):
    return first(fleet, 2)


@pytest.fixture(scope="module")
def plan2(fleet2):
    return plan_fleet(fleet2)


def affordable_speedup(fleet, requested: float = SPEEDUP) -> float:
    """The speed-up this machine keeps now (``gcs.pace``), measured beside the fleet's simulator
    running in this process as the flight's will: a busy machine flies slower, not late."""
    probe = sim_for_fleet(fleet, speedup=requested).start()
    try:
        speedup, late = pace.affordable(requested, lateness_s=None)
    finally:
        probe.stop()
    if speedup < requested:
        print(f"busy machine (the loop wakes {late * 1e3:.0f} ms late): flying at {speedup:g}x, not {requested:g}x")
    return speedup


def fly_in_sim(fleet, plan, tmp_path, during=None, speedup=SPEEDUP, pace_it=True, say=None, **sim_kw):
    """Simulate the fleet, upload, fly; ``during(flight, server)`` runs beside the flight.
    Returns (flight, error or None, logs, the verifier's report on the logs, the server). The
    flight is at ``speedup`` or at what the machine keeps now, if less (``affordable_speedup``)."""
    speedup = affordable_speedup(fleet, speedup) if pace_it else speedup
    server = sim_for_fleet(fleet, speedup=speedup, **sim_kw).start()
    error = None
    try:
        with FleetLinks(server.fleet) as fl:
            assert all(r.ok for r in fl.connect(10.0).values())
            up = fl.upload_plan(plan)
            assert all(r.ok for r in up.values()), [r.error for r in up.values() if not r.ok]
            flight = Flight(fl, plan, say=say)
            side = threading.Thread(target=during, args=(flight, server), daemon=True) if during else None
            if side:
                side.start()
            try:
                flight.run()
            except FlightFailed as exc:
                error = str(exc)
            if side:
                side.join(30)
        logs = [read_log(p) for p in server.write_logs(tmp_path / "logs")]
    finally:
        server.stop()
    names = [v.name for v in fleet.vehicles]
    return flight, error, logs, judge_flight(plan, logs, names), server


def moved_m(log) -> float:
    """How far a vehicle ever got from where it stood (horizontally)."""
    return float(np.hypot(*(log.xy_m - log.xy_m[0]).T).max())


def wait_for(cond, timeout_s=30.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_eight_vehicles_fly_the_plan_on_one_clock(fleet, plan, tmp_path):
    flight, error, logs, flown, server = fly_in_sim(fleet, plan, tmp_path)
    assert error is None, error
    assert flown.ok, flown.summary()  # separation >= d_min and clearance >= 0, as flown
    assert flown.min_separation_m >= fleet.d_min_m
    rep = flight.report
    assert set(rep.arrival_error_s) == {v.name for v in fleet.vehicles}
    assert all(not lg.armed[-1] for lg in logs), "every vehicle landed and disarmed"
    # one clock: every vehicle arrives when the fleet clock reaches its trajectory's end, however
    # the clock was slowed (stop-safe speeds, holds): nobody is late on its own
    assert max(rep.arrival_tau_late_s.values()) <= 1.0, rep.arrival_tau_late_s
    # GUID_TIMEOUT shortened, the ground-station-loss failsafe set to land and the geofence on,
    # for the flight only; the fence polygon (the map's corners) read back on every vehicle
    changed = sorted((p.vehicle, p.name) for p in flight.params)
    assert changed == sorted((v.name, k) for v in fleet.vehicles for k in (
        "GUID_TIMEOUT", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_ENABLE"))
    assert all(len(server.vehicle(v.sysid).fence.polygon()) == 4 for v in fleet.vehicles)
    sysid = {v.name: v.sysid for v in fleet.vehicles}
    assert all(server.vehicle(sysid[p.vehicle]).params[p.name] == pytest.approx(p.old) for p in flight.params)


def test_a_vehicle_off_its_start_is_refused_and_nobody_arms(fleet4, plan4, tmp_path):
    flight, error, logs, _, _ = fly_in_sim(fleet4, plan4, tmp_path, offsets_m={"uav3": (1.5, 0.0)})
    assert error is not None and flight.state is FlightState.FAILED
    assert re.search(r"nobody armed: .*uav3: position at its planned start: FAILED \(1\.50 m from its start", error)
    assert not any(lg.armed.any() for lg in logs)


def test_one_vehicle_failing_take_off_means_nobody_starts(fleet4, plan4, tmp_path):
    impatient = dataclasses.replace(fleet4, flight=dataclasses.replace(fleet4.flight, takeoff_timeout_s=10.0))
    flight, error, logs, flown, _ = fly_in_sim(impatient, plan4, tmp_path, options={"uav2": {"fail_takeoff": True}})
    assert error is not None and "take-off failed, nobody starts" in error and "'uav2'" in error
    assert all(moved_m(lg) < 0.3 for lg in logs), "nobody left its start"
    assert flown.ok


def test_abort_during_the_start_cancels_it_and_lands_everyone_in_place(fleet4, plan4, tmp_path):
    def abort_when_climbing(flight, server):
        wait_for(lambda: flight.state is FlightState.TAKING_OFF, what="take-off")
        time.sleep(0.2)
        flight.abort()

    flight, error, logs, _, _ = fly_in_sim(fleet4, plan4, tmp_path, during=abort_when_climbing)
    assert error == "aborted by the operator" and flight.state is FlightState.ABORTED
    assert all(moved_m(lg) < 0.3 for lg in logs)
    assert flight.supervisor is None  # the fleet clock never started


def test_a_vehicle_30_percent_slower_slows_the_fleet_clock_and_separation_holds(fleet2, plan2, tmp_path):
    flight, error, logs, flown, _ = fly_in_sim(fleet2, plan2, tmp_path, options={"uav1": {"speed_factor": 0.7}})
    assert error is None, error
    assert flight.report.slow_s > 1.0, "the clock ran slow for the whole fleet"
    assert flown.ok, flown.summary()
    # the others are kept where the plan has them at the fleet's time: the clock waits for uav1
    assert all(e <= plan2.margin_m * 1.25 for n, e in flight.report.max_error_m.items() if n != "uav1"), \
        flight.report.max_error_m


def test_a_link_that_goes_silent_mid_flight_holds_the_fleet(fleet2, plan2, tmp_path):
    def silence_uav2(flight, server):
        wait_for(lambda: flight.snapshot is not None and flight.snapshot.tau_s > 4.0, 60, "tau > 4 s")
        server.silence(2, seconds=2.0 / server.clock.speedup)  # 2 s of vehicle time: not lost

    flight, error, logs, flown, _ = fly_in_sim(fleet2, plan2, tmp_path, during=silence_uav2)
    assert error is None, error
    reasons = {why for _, why in flight.report.holds}
    # it stops by its GUID_TIMEOUT, and the fleet stops where it does (gcs/supervisor.py)
    assert reasons & {"link lost", "no position", HoldReason.SILENT.value}, flight.report.holds
    assert flight.report.stopped_s > 0
    assert not flight.lost and set(flight.report.arrival_error_s) == {"uav1", "uav2"}, "it came back: on together"
    assert flown.ok, flown.summary()


def test_a_hold_that_does_not_clear_lands_everyone_in_place_and_says_why(fleet2, plan2, tmp_path):
    """uav2 switched to LOITER mid-flight (a pilot took it, a failsafe): the fleet holds, and when
    it has not come back by ``[flight] hold_limit_s`` every vehicle lands in place and the flight
    fails naming it (before, the others hovered until someone pressed Ctrl-C: 7 minutes)."""
    # (lost_after_s past the hold limit: the trouble is not taken for a lost vehicle first)
    patient = dataclasses.replace(fleet2, flight=dataclasses.replace(fleet2.flight, hold_limit_s=6.0, lost_after_s=60.0))

    def take_uav2(flight, server):
        wait_for(lambda: flight.snapshot is not None and flight.snapshot.tau_s > 4.0, 60, "tau > 4 s")
        server.vehicle(2).set_mode(COPTER_MODES["LOITER"])
        wait_for(lambda: flight.error is not None, 60, "the flight to fail")
        wait_for(lambda: all(not v.armed for v in server.vehicles), 25, "everyone landed")

    flight, error, logs, flown, _ = fly_in_sim(patient, plan2, tmp_path, during=take_uav2)
    assert error is not None and re.search(r"the fleet held for \d+ s without the trouble clearing", error), error
    assert HoldReason.NOT_GUIDED.value in error and "uav2" in error
    assert flight.report.hold_expired is not None and flight.report.hold_expired[0] >= 6.0
    assert all(not lg.armed[-1] for lg in logs), "every vehicle landed and disarmed"
    assert flown.ok, flown.summary()


def flown_round_or_landed(flight, error, lost: str, flown) -> bool:
    """What losing ``lost`` leaves: the others replanned round it and arrived (True); or, where the
    planner could not plan them from where they stopped (how far each overshoots depends on the
    machine's load), the replan refused, saying why, and everyone landed in place (False). Never
    a violation. That replanning works is shown where the stops are known
    (tests/test_replan.py); here, that a real flight loses a vehicle safely either way."""
    assert set(flight.lost) == {lost}, flight.lost
    others = {n for n in flight.names if n != lost}
    if error is None:
        assert len(flight.replans) == 1 and set(flight.report.arrival_error_s) == others, flight.report
    else:
        assert re.search(r"lost at tau [\d.]+ s, and replanning the others failed \(.+\): every vehicle lands "
                         r"in place", error), error
    assert flown.ok, flown.summary()
    return error is None


def test_a_vehicle_lost_mid_flight_is_flown_round_or_everyone_lands(fleet4, plan4, tmp_path):
    """uav2's link dies for good at tau 4 s: the fleet stops where it stops, holds, and after
    ``lost_after_s`` of it being lost the other three are replanned from where they stand round
    its last position and fly on to their goals on a new clock (or, where they cannot be planned
    from where they stopped, everyone lands: ``flown_round_or_landed``); uav2 (its ground station
    silent) lands by its own failsafe. Every vehicle's true positions judged by planner.verify."""
    def kill_uav2(flight, server):
        wait_for(lambda: flight.snapshot is not None and flight.snapshot.tau_s > 4.0, 60, "tau > 4 s")
        server.silence(2)  # for ever
        wait_for(lambda: flight.state in (FlightState.DONE, FlightState.FAILED), 120, "the flight to end")
        wait_for(lambda: not server.vehicle(2).armed, 30, "uav2 landed by its ground-station-loss failsafe")

    said = []
    flight, error, logs, flown, _ = fly_in_sim(fleet4, plan4, tmp_path, during=kill_uav2, say=said.append)
    text = "\n".join(said)
    assert re.search(r"LOST at tau [\d.]+ s: uav2 \(", text), text
    if flown_round_or_landed(flight, error, "uav2", flown):
        assert re.search(r"replanned 3 vehicle\(s\) in [\d.]+ s, verified", text), text
    assert all(not lg.armed[-1] for lg in logs), "every vehicle landed, uav2 by its failsafe"
    print(f"lost uav2: {flight.replans or error}; flown separation {flown.min_separation_m:.3f} m, "
          f"clearance {flown.min_clearance_m:.3f} m")


def test_a_vehicle_that_stops_moving_is_lost_and_flown_round_or_everyone_lands(fleet4, plan4, tmp_path):
    """uav3 stops moving at tau 4 s (its motors can no longer push it: the simulator caps it at
    0 m/s) but still answers: the clock slows and holds for it, it is lost after ``lost_after_s``
    off its path, is commanded to land (its telemetry shows it landing), and the others are
    replanned round it and arrive."""
    def stall_uav3(flight, server):
        wait_for(lambda: flight.snapshot is not None and flight.snapshot.tau_s > 4.0, 60, "tau > 4 s")
        v = server.vehicle(3)
        v.cfg = dataclasses.replace(v.cfg, speed_factor=0.0)
        wait_for(lambda: flight.state in (FlightState.DONE, FlightState.FAILED), 120, "the flight to end")

    said = []
    flight, error, logs, flown, _ = fly_in_sim(fleet4, plan4, tmp_path, during=stall_uav3, say=said.append)
    if flown_round_or_landed(flight, error, "uav3", flown):
        assert any(re.match(r"lost uav3: (landing|disarmed)", s) for s in said), said


def test_a_vehicle_whose_battery_failsafe_lands_it_is_lost_and_flown_round_or_everyone_lands(fleet4, plan4, tmp_path):
    """uav4's battery failsafe is set as its owner would (BATT_LOW_VOLT 14 V on its 4S pack,
    BATT_FS_LOW_ACT 1: land) and its pack runs down at tau 4 s: after BATT_LOW_TIMER it lands by
    itself, the fleet holds for it (out of GUIDED), it is lost, and the others are replanned and
    arrive."""
    def drain_uav4(flight, server):
        v = server.vehicle(4)
        v.params.set("BATT_LOW_VOLT", 14.0)
        v.params.set("BATT_LOW_TIMER", 2.0)
        v.params.set("BATT_FS_LOW_ACT", 1)
        wait_for(lambda: flight.snapshot is not None and flight.snapshot.tau_s > 4.0, 60, "tau > 4 s")
        v.battery.remaining_pct = 5.0
        wait_for(lambda: flight.state in (FlightState.DONE, FlightState.FAILED), 120, "the flight to end")

    flight, error, logs, flown, server = fly_in_sim(fleet4, plan4, tmp_path, during=drain_uav4)
    assert server.vehicle(4).battery_failsafe
    assert "Battery Failsafe" in flight.links.links["uav4"].telemetry.status_texts  # said as ArduCopter says it
    assert HoldReason.NOT_GUIDED.value in flight.lost["uav4"][1], flight.lost
    flown_round_or_landed(flight, error, "uav4", flown)


def test_missions_that_fail_the_verifier_are_not_uploaded(fleet4, plan4):
    verdict = dataclasses.replace(plan4.mission_report, violations=[_separation_violation()])
    bad = dataclasses.replace(plan4, mission_report=verdict)
    with pytest.raises(GcsError, match="upload refused: the missions as encoded do not keep the task: 1 violation"):
        FleetLinks(fleet4).upload_plan(bad)


def _separation_violation():
    from planner.verify import Violation, ViolationKind

    return Violation(ViolationKind.SEPARATION, "uav1", "0.4000 m apart, d_min is 0.5 m", 3.0, (1.0, 1.0), "uav2", 0.1)


def test_uploads_verify_through_lossy_duplicating_links(fleet, plan):
    faults = {v.sysid: Faults(loss=0.2, duplicate=0.2) for v in fleet.vehicles}
    server = sim_for_fleet(fleet, speedup=20.0, faults=faults).start()
    try:
        with FleetLinks(server.fleet) as fl:
            assert all(r.ok for r in fl.connect(15.0).values())
            up = fl.upload_and_verify(plan.missions)
            assert all(r.ok for r in up.values()), [r.error for r in up.values() if not r.ok]
    finally:
        server.stop()


def test_a_vehicle_that_never_answers_is_named_and_the_others_carry_on(fleet, plan):
    import dataclasses

    server = sim_for_fleet(fleet, speedup=20.0).start()
    try:
        silent = free_port()
        vehicles = [dataclasses.replace(v, url=f"udpout:127.0.0.1:{silent}") if v.name == "uav3" else v
                    for v in server.fleet.vehicles]
        with FleetLinks(dataclasses.replace(server.fleet, vehicles=vehicles)) as fl:
            res = fl.connect(2.0)
            assert not res["uav3"].ok
            assert re.search(rf"vehicle 'uav3' \(udpout:127.0.0.1:{silent}\): no HEARTBEAT", res["uav3"].error)
            others = {n: m for n, m in plan.missions.items() if n != "uav3"}
            up = fl.upload_and_verify(others)
            assert all(r.ok for r in up.values())
    finally:
        server.stop()


def test_a_rebooted_vehicle_is_detected_and_reuploaded(fleet, plan):
    server = sim_for_fleet(fleet, speedup=20.0).start()
    try:
        with FleetLinks(server.fleet) as fl:
            fl.connect(10.0)
            assert all(r.ok for r in fl.upload_and_verify(plan.missions).values())
            server.reboot(3)
            time.sleep(0.3)
            name = server.fleet.vehicles[2].name
            why = fl.holds_mission(name, plan.missions[name])
            assert why is not None and "items on the vehicle" in why
            assert fl.holds_mission("uav1", plan.missions["uav1"]) is None
            assert fl.upload_and_verify({name: plan.missions[name]})[name].ok
            assert fl.holds_mission(name, plan.missions[name]) is None
    finally:
        server.stop()


def _fleet_file(tmp_path, server, keep: int | None = None) -> str:
    """The demo fleet file pointed at the simulator's ports (its first ``keep`` vehicles)."""
    text = DEMO_FLEET.read_text()
    text = text.replace('map = "scenario1.yaml"', f'map = "{DEMO_FLEET.with_name("scenario1.yaml")}"')
    for v, port in zip(server.fleet.vehicles, server.ports):
        text = re.sub(rf'url = "udpout:127.0.0.1:{14560 + v.sysid - 1}"', f'url = "udpout:127.0.0.1:{port}"', text)
    if keep is not None:
        head, *uavs = text.split("[[uav]]")
        text = "[[uav]]".join([head, *uavs[:keep]])
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    return str(path)


def test_cli_plan_and_upload_against_the_simulator(fleet, tmp_path, capsys):
    from gcs.cli import main

    server = sim_for_fleet(fleet, speedup=20.0).start()
    try:
        code = main(["plan-and-upload", "--fleet", _fleet_file(tmp_path, server, keep=4), "--export",
                     str(tmp_path / "plans")])
    finally:
        server.stop()
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.count("holds the verified mission") == 4
    assert "missions as encoded" in out and "planning time" in out
    assert len(list((tmp_path / "plans").glob("*.plan"))) == 4
    from mission_io.fleet import load_fleet
    from mission_io.mission_set import read_set  # written as one set, with its manifest

    assert len(read_set(tmp_path / "plans", load_fleet(tmp_path / "fleet.toml")).missions) == 4


def test_cli_bad_fleet_file_is_one_line(tmp_path, capsys):
    from gcs.cli import main

    bad = tmp_path / "fleet.toml"
    bad.write_text(DEMO_FLEET.read_text().replace("sysid = 3", "sysid = 0"))
    assert main(["export", "--fleet", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "fleet.toml" in err and "'uav3': sysid" in err and "Traceback" not in err


def test_cli_export_waypoints(tmp_path):
    from gcs.cli import main

    assert main(["export", "--fleet", str(DEMO_FLEET), "--format", "waypoints", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.waypoints")) == [f"uav{i}.waypoints" for i in range(1, 9)]


def test_a_start_from_telemetry_is_the_vehicles_position(fleet, tmp_path, capsys):
    from gcs.cli import main

    server = sim_for_fleet(fleet, speedup=10.0).start()
    try:
        path = _fleet_file(tmp_path, server, keep=4)
        text = open(path).read()
        first_start = re.search(r'start = \[[^\]]+\]', text).group(0)
        open(path, "w").write(text.replace(first_start, 'start = "telemetry"', 1))
        code = main(["plan-and-upload", "--fleet", path])
        out = capsys.readouterr().out
        assert code == 0, out
        assert out.count("holds the verified mission") == 4
    finally:
        server.stop()


def test_an_rtl_end_is_a_planned_return_that_lands_at_home(fleet4):
    """The autopilot's RTL climbs and flies a straight line through the clutter: a vehicle that
    ends with rtl gets a second, deconflicted plan back to its start and lands there."""
    vehicles = [dataclasses.replace(v, end="rtl") if v.name in ("uav1", "uav3") else v for v in fleet4.vehicles]
    fp = plan_fleet(dataclasses.replace(fleet4, vehicles=vehicles))
    by_name = {p.name: p for p in fp.solution.paths}
    for v in vehicles:
        path = by_name[v.name]
        end = v.start if v.end == "rtl" else v.goal
        assert np.allclose(path.xy_m[-1], end), v.name
        assert any(np.allclose(pt, v.goal) for pt in path.xy_m), f"{v.name} reached its goal on the way"
        last = fp.missions[v.name].items[-1]
        assert last.name == ("NAV_LAND" if v.end != "hover" else "NAV_WAYPOINT"), v.name
        assert all(it.name != "NAV_RETURN_TO_LAUNCH" for it in fp.missions[v.name].items)
    assert fp.report.ok and fp.flyable_report.ok and fp.mission_report.ok


def test_ctrl_c_holds_the_fleet_and_a_second_ctrl_c_lands_everyone(fleet, tmp_path):
    """The CLI stays attached while the fleet flies; Ctrl-C stops the fleet clock (every vehicle
    brakes on its path), a second Ctrl-C lands everyone in place. The CLI is started with
    SIGINT ignored, as a non-interactive shell starts a background job: the hold
    must still come."""
    import signal
    import subprocess
    import sys

    two = first(fleet, 2)
    server = sim_for_fleet(two, speedup=3.0).start()
    try:
        path = _fleet_file(tmp_path, server, keep=2)
        proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "plan-and-upload", "--fleet", path, "--start"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        lines = []

        def read_until(pattern, timeout_s=60.0):
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                line = proc.stdout.readline()
                if not line:
                    break
                lines.append(line)
                if re.search(pattern, line):
                    return line
            raise AssertionError(f"no line matching {pattern!r}; output:\n" + "".join(lines))

        read_until(r"tau +[3-9]\.\d s rate 1\.00")
        proc.send_signal(signal.SIGINT)
        read_until(r"^HOLD: the fleet clock stops")
        held = read_until(r"rate 0\.00 .*HOLD: operator hold")
        tau_held = float(re.search(r"tau +([\d.]+) s", held).group(1))
        again = read_until(r"rate 0\.00")
        assert float(re.search(r"tau +([\d.]+) s", again).group(1)) == tau_held  # the clock stands still
        proc.send_signal(signal.SIGINT)
        read_until(r"^ABORT: holding, then landing in place")
        out, _ = proc.communicate(timeout=60)
        lines.append(out)
        assert proc.returncode == 5, "".join(lines)
        assert "flight aborted: aborted by the operator" in out
        wait_for(lambda: all(not server.vehicle(v.sysid).armed for v in two.vehicles), 60, "everyone landed")
    finally:
        server.stop()


def test_flown_tracks_are_judged_exactly_between_log_samples(plan4):
    """Two vehicles that cross between two samples of their logs: the verifier finds it."""
    from sim.flightlog import FlightLog

    t = np.array([0.0, 1.0])
    a = FlightLog(1, t, np.array([[6.0, 7.0], [7.0, 8.0]]), np.full(2, 3.0), np.ones(2, bool))
    b = FlightLog(2, t, np.array([[7.0, 7.0], [6.0, 8.0]]), np.full(2, 3.0), np.ones(2, bool))
    flown = judge_flight(plan4, [a, b, a, b], ["uav1", "uav2", "uav3", "uav4"])
    crossing = [v for v in flown.violations if v.kind == "separation" and {v.uav, v.other} == {"uav1", "uav2"}]
    assert crossing and abs(crossing[0].t_s - 0.5) < 1e-9 and crossing[0].shortfall_m == pytest.approx(0.5)
