"""Optional: the ground station flies real ArduCopter SITL vehicles (not in CI).

Runs only when ``ARDUCOPTER_SITL`` names an ``arducopter`` SITL binary (``shared/ARDUCOPTER.md``
says how one is built here); its defaults are found beside it in the ArduPilot tree, or named
by ``ARDUCOPTER_DEFAULTS``. Two vehicles of the bundled fleet are spawned at their starts, the
plan is uploaded, checked and flown on one fleet clock, and the true simulated positions in
the vehicles' own dataflash logs (SIM messages) are judged by ``planner.verify``.

The logs are put on one time axis through the ground station's tlogs: each vehicle's boot time
(``time_boot_ms``, the clock of the log's TimeUS) against the wall time a message arrived, the
least delayed message giving the offset. Not through the logs' GPS time: each SITL instance
counts GPS time from its own start, and two instances started in different seconds were 0.99 s
apart, which put a 4-UAV flight's closest pass at 0.25 m where it was 0.90 m.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.demo import DEMO_FLEET, judge_flight
from gcs.flight import Flight
from gcs.operations import FleetLinks
from gcs.planning import plan_fleet
from mission_io.fleet import load_fleet
from sim.flightlog import FlightLog

from .simtools import read_until_tau

SITL = os.environ.get("ARDUCOPTER_SITL")
pytestmark = [pytest.mark.flight,
              pytest.mark.skipif(not SITL, reason="ARDUCOPTER_SITL does not name an ArduCopter SITL binary")]
SPEEDUP = float(os.environ.get("ARDUCOPTER_SPEEDUP", "1"))


def _defaults() -> Path:
    named = os.environ.get("ARDUCOPTER_DEFAULTS")
    if named:
        return Path(named)
    tree = Path(SITL).resolve().parents[3]  # <tree>/build/sitl/bin/arducopter
    return tree / "Tools" / "autotest" / "default_params" / "copter.parm"


def _free_instance(start: int = 30) -> int:
    """An instance number whose TCP ports 5760 + 10 I .. + 3 are free."""
    for i in range(start, start + 40):
        try:
            for k in range(4):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", 5760 + 10 * i + k))
            return i
        except OSError:
            continue
    raise RuntimeError("no free SITL instance ports")


def _spawn(tmp: Path, instance: int, sysid: int, lat: float, lon: float, alt: float) -> subprocess.Popen:
    home = tmp / f"sitl{instance}"
    home.mkdir()
    (home / "own.parm").write_text(f"MAV_SYSID {sysid}\n")
    cmd = [SITL, "--model", "+", "--speedup", str(SPEEDUP), "-I", str(instance), "--home",
           f"{lat:.8f},{lon:.8f},{alt},0", "-w", "--serial0", "tcp:0", "--defaults", f"{_defaults()},own.parm"]
    return subprocess.Popen(cmd, cwd=home, stdin=subprocess.DEVNULL, stdout=open(home / "out.log", "w"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def _boot_offset_s(tlog: Path, sysid: int) -> float:
    """Wall time at the vehicle's boot: the least of (arrival - time_boot_ms) over its messages."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    best = math.inf
    while (msg := conn.recv_match()) is not None:
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms and msg.get_srcSystem() == sysid:
            best = min(best, msg._timestamp - boot_ms / 1000.0)
    return best


def _true_track(directory: Path, geo, boot_wall_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(wall time s, map-frame xy) of the SIM messages in a vehicle's newest dataflash log."""
    from pymavlink import DFReader

    log = max((directory / "logs").glob("*.BIN"))
    df = DFReader.DFReader_binary(str(log))
    sim_us, sim_ll = [], []
    while (m := df.recv_match(type=["SIM"])) is not None:
        sim_us.append(m.TimeUS)
        sim_ll.append((m.Lat, m.Lng))
    ll = np.array(sim_ll)
    return boot_wall_s + np.array(sim_us) / 1e6, geo.to_map(ll[:, 0], ll[:, 1])


def test_two_arducopters_fly_the_plan_on_one_clock(tmp_path):
    full = load_fleet(DEMO_FLEET)
    instances = []
    vehicles = []
    for v in full.vehicles[:2]:
        # after the one before (nothing is spawned yet: a port still in TIME_WAIT from an earlier
        # flight made both searches skip to the same instance)
        i = _free_instance(instances[-1] + 1 if instances else 30)
        instances.append(i)
        vehicles.append(dataclasses.replace(v, url=f"tcp:127.0.0.1:{5760 + 10 * i}", sysid=len(instances)))
    fleet = dataclasses.replace(full, vehicles=vehicles)
    procs = []
    try:
        for i, v in zip(instances, vehicles):
            lat, lon, _ = fleet.geo.to_wgs84(np.array(v.start))
            procs.append(_spawn(tmp_path, i, v.sysid, float(lat), float(lon), fleet.geo.alt_amsl_m))
        time.sleep(2.0)
        plan = plan_fleet(fleet)
        with FleetLinks(fleet, tlog_dir=tmp_path / "tlogs") as fl:
            _connect_and_upload(fl, plan)
            flight = Flight(fl, plan)
            flight.run()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
    tracks = [_true_track(tmp_path / f"sitl{i}", fleet.geo, _boot_offset_s(tmp_path / "tlogs" / f"{v.name}.tlog", v.sysid))
              for i, v in zip(instances, vehicles)]
    t0 = max(t[0] for t, _ in tracks)
    t1 = min(t[-1] for t, _ in tracks)
    grid_t = np.arange(t0, t1, 0.1)
    logs = [FlightLog(v.sysid, grid_t, np.column_stack([np.interp(grid_t, t, xy[:, 0]), np.interp(grid_t, t, xy[:, 1])]),
                      np.zeros_like(grid_t), np.zeros_like(grid_t, dtype=bool)) for v, (t, xy) in zip(vehicles, tracks)]
    flown = judge_flight(plan, logs, [v.name for v in vehicles])
    arrivals = ", ".join(f"{n} {e:+.2f} s" for n, e in sorted(flight.report.arrival_error_s.items()))
    print(f"SITL: flown separation {flown.min_separation_m:.3f} m, obstacle clearance beyond the UAV radius "
          f"{flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), {flown.summary()}, flight "
          f"{flight.report.vehicle_seconds:.1f} s for a {plan.flyable.end_s:.1f} s plan, slow {flight.report.slow_s:.1f} s, "
          f"stopped {flight.report.stopped_s:.1f} s, arrival errors {arrivals or 'none recorded'}, "
          f"max errors {flight.report.max_error_m}")
    assert flown.ok, flown.summary()
    assert math.isfinite(flight.report.min_separation_m)



# --- stalls and a dead autopilot on ArduCopter SITL (issue 24, requirements 3 and 5) ----------

REPO = Path(__file__).resolve().parents[1]
FLEET4 = REPO / "planner" / "data" / "scenario1_4uav_fleet.toml"  # the paper's 4-UAV swap


def _fleet4():
    if FLEET4.exists():
        return load_fleet(FLEET4)
    full = load_fleet(DEMO_FLEET)
    return dataclasses.replace(full, vehicles=full.vehicles[:4])


class _Sitl:
    """One ArduCopter SITL instance at each start of a fleet (instances >= 30), the fleet pointed
    at their TCP ports (system ids as in the fleet). Every instance is ended on exit."""

    def __init__(self, tmp: Path, fleet):
        self.tmp = tmp
        self.instances: dict[str, int] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        vehicles = []
        nxt = 30
        for v in fleet.vehicles:
            i = _free_instance(nxt)
            nxt = i + 1
            self.instances[v.name] = i
            vehicles.append(dataclasses.replace(v, url=f"tcp:127.0.0.1:{5760 + 10 * i}"))
        self.fleet = dataclasses.replace(fleet, vehicles=vehicles)

    def __enter__(self):
        for v in self.fleet.vehicles:
            lat, lon, _ = self.fleet.geo.to_wgs84(np.array(v.start))
            self.procs[v.name] = _spawn(self.tmp, self.instances[v.name], v.sysid, float(lat), float(lon),
                                        self.fleet.geo.alt_amsl_m)
        time.sleep(2.0)
        return self

    def kill(self, name: str) -> None:
        """kill -9 of one autopilot (by its process id)."""
        os.kill(self.procs[name].pid, signal.SIGKILL)

    def port(self, name: str) -> int:
        return 5760 + 10 * self.instances[name]

    def wait_disarmed(self, names, timeout_s: float = 90.0) -> dict[str, bool]:
        """Connect anew (SITL takes a new TCP client once the last one has gone) and wait until
        each vehicle's HEARTBEAT says disarmed; {name: disarmed}."""
        from pymavlink import mavutil

        out = {}
        deadline = time.monotonic() + timeout_s
        for n in names:
            out[n] = False
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port(n)}", source_system=254)
            except Exception:
                continue
            try:
                while time.monotonic() < deadline:
                    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
                    if hb is not None and hb.get_srcComponent() == 1 and \
                            not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                        out[n] = True
                        break
            finally:
                conn.close()
        return out

    def __exit__(self, *exc):
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def _fleet_file(tmp: Path, fleet, source: Path = FLEET4) -> Path:
    """The fleet file with its map named absolutely and each vehicle's url pointed at its SITL
    instance (as tests/test_stalls.py points the demo fleet at the simulator)."""
    text = source.read_text()
    text = re.sub(r'^map = "([^"]+)"', lambda m: f'map = "{(source.parent / m.group(1)).resolve()}"', text,
                  flags=re.M)
    head, *uavs = text.split("[[uav]]")
    by_sysid = {v.sysid: v.url for v in fleet.vehicles}
    blocks = []
    for block in uavs:
        sysid = int(re.search(r"^sysid = (\d+)", block, flags=re.M).group(1))
        if sysid not in by_sysid:
            continue
        blocks.append(re.sub(r'^url = "[^"]*"', f'url = "{by_sysid[sysid]}"', block, flags=re.M))
    path = tmp / "fleet.toml"
    path.write_text("[[uav]]".join([head, *blocks]))
    return path


def _sitl_tracks(tmp: Path, sitl: _Sitl, tlog_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{name: (wall time s, map xy)} of every vehicle's true (SIM) positions."""
    out = {}
    for v in sitl.fleet.vehicles:
        off = _boot_offset_s(tlog_dir / f"{v.name}.tlog", v.sysid)
        out[v.name] = _true_track(tmp / f"sitl{sitl.instances[v.name]}", sitl.fleet.geo, off)
    return out


def _judge_tracks(plan, tracks):
    """``planner.verify`` (gcs.verdict.judge_tracks) on the true tracks: each vehicle's clearance
    over its whole log, each pair's separation over the time both logs cover (a killed vehicle's
    log ends where it died)."""
    from gcs.verdict import judge_tracks
    from planner.solution import TimedPath

    t0 = min(float(t[0]) for t, _ in tracks.values())
    paths = []
    for n, (t, xy) in tracks.items():
        keep = np.concatenate([[True], np.diff(t) > 1e-6])
        paths.append(TimedPath(n, t[keep] - t0, xy[keep]))
    return judge_tracks(plan.grid, plan.task, paths), t0


def _sent_targets(tlog: Path) -> np.ndarray:
    """Wall times at which the ground station sent SET_POSITION_TARGET_LOCAL_NED (from its tlog)."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    out = []
    while (msg := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        out.append(msg._timestamp)
    return np.array(out)


def _clock_rates(tlog: Path) -> tuple[float, float]:
    """(least, largest) vehicle clock rate a link computes (gcs/link.py: SYSTEM_TIME's UTC over
    its arrival times, CLOCK_RATE_WINDOW_S) between the first and the last target, recomputed
    from the tlog: at speed-up 1 it should stay near 1; a burst of queued SYSTEM_TIME after a stall
    of this process throws it off (and the supervisor scales every age and step by it)."""
    from pymavlink import mavutil

    from gcs.link import CLOCK_RATE_WINDOW_S

    conn = mavutil.mavlink_connection(str(tlog))
    samples, rates, first, last = [], [], None, None
    while (m := conn.recv_match(type=["SYSTEM_TIME", "SET_POSITION_TARGET_LOCAL_NED"])) is not None:
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            first, last = first or m._timestamp, m._timestamp
            continue
        if not m.time_unix_usec:
            continue
        now = m._timestamp
        samples = [x for x in samples if now - x[0] <= CLOCK_RATE_WINDOW_S][-400:] + [(now, m.time_unix_usec / 1e6)]
        (a0, u0), (a1, u1) = samples[0], samples[-1]
        if a1 - a0 > 1.0:
            rates.append((now, (u1 - u0) / (a1 - a0)))
    inside = [r for t, r in rates if first is not None and first <= t <= last]
    return (min(inside), max(inside)) if inside else (math.nan, math.nan)


def test_a_stopped_ground_station_never_costs_separation_on_arducopter(tmp_path):
    """`gcs plan-and-upload --start` flies the 4-UAV swap on four ArduCopter SITL instances; the
    `gcs` process is stopped (SIGSTOP ... SIGCONT) for 0.3 s at full speed, 1 s three fleet seconds
    later and 3 s three more on. The short stalls: the flight goes on; the 3 s one lands everyone in
    place and the command fails, saying the ground station stalled. The true positions (dataflash
    logs) judged by planner.verify: separation >= d_min, clearance >= 0."""
    from tests.test_stalls import moments

    fleet = _fleet4()
    plan = plan_fleet(fleet)  # the CLI's plan (seeded): for the moments and the judge's map and task
    full, _ = moments(plan)
    stalls = [(full, 0.3), (full + 3.0, 1.0), (full + 6.0, 3.0)]
    tlogs = tmp_path / "tlogs"
    lines: list[str] = []
    stopped_at = []
    with _Sitl(tmp_path, fleet) as sitl:
        proc = _gcs_flies(tmp_path, sitl, tlogs)
        try:
            for at_tau, seconds in stalls:
                tau = read_until_tau(proc, lines, at_tau)
                proc.send_signal(signal.SIGSTOP)
                time.sleep(seconds)
                proc.send_signal(signal.SIGCONT)
                stopped_at.append((tau, seconds))
            out, _ = proc.communicate(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        lines.append(out)
        landed = sitl.wait_disarmed([v.name for v in fleet.vehicles])
    text = "".join(lines)
    (tmp_path / "gcs.out").write_text(text)
    tracks = _sitl_tracks(tmp_path, sitl, tlogs)
    flown, _ = _judge_tracks(plan, tracks)
    verdict = text.strip().splitlines()[-1]
    # where each vehicle landed: how far from its trajectory at the fleet time the long stall began
    # (it flies on for GUID_TIMEOUT, overshoots, and lands in place)
    tau_stall = stopped_at[-1][0]
    rates = {v.name: tuple(round(r, 2) for r in _clock_rates(tlogs / f"{v.name}.tlog")) for v in fleet.vehicles}
    landed_off = {n: round(float(np.hypot(*(xy[-1] - plan.flyable.paths[n].state(np.array([tau_stall]))[0][0]))), 3)
                  for n, (_, xy) in tracks.items()}
    summary = [ln.strip() for ln in text.splitlines() if re.match(r"\s*(fleet clock:|hold at tau|minimum separation"
                                                                   r"|uav\d: (arrival|did not)|the ground station "
                                                                   r"stalled|flight (failed|aborted))", ln)]
    print(f"\nSITL stalls {stopped_at} (tau s, s stopped), speed-up {SPEEDUP:g}: exit {proc.returncode}, flown "
          f"separation {flown.min_separation_m:.3f} m ({flown.min_separation_pair}), obstacle clearance beyond the "
          f"radius {flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), {flown.summary()}, landed {landed}, this far from their "
          f"trajectories at tau {tau_stall:.1f} s: {landed_off} m; links' clock rate (least, largest) {rates}\n  "
          + "\n  ".join(summary) + f"\n  verdict: {verdict}")
    assert proc.returncode != 0 and re.search(r"ground station stalled for 3\.\d s", text), text
    assert verdict.startswith("FLIGHT FAILED"), text
    assert all(landed.values()), landed
    assert not [v for v in flown.violations if v.kind == "separation"], flown.summary() + "\n" + text
    assert flown.ok, flown.summary()


def test_a_killed_ground_station_leaves_every_arducopter_landing_in_place(tmp_path):
    """kill -9 of the `gcs` process flying the 4-UAV swap on four ArduCopter SITL instances, at
    full speed: every vehicle flies on for GUID_TIMEOUT and brakes (inside the stop-safe speeds),
    then its ground-station-loss failsafe (FS_GCS_ENABLE 5, FS_GCS_TIMEOUT as the flight set it)
    lands it in place. The true positions judged by planner.verify: separation >= d_min,
    clearance >= 0; every vehicle disarmed on the ground."""
    from tests.test_stalls import moments

    fleet = _fleet4()
    plan = plan_fleet(fleet)
    full, _ = moments(plan)
    tlogs = tmp_path / "tlogs"
    lines: list[str] = []
    with _Sitl(tmp_path, fleet) as sitl:
        proc = _gcs_flies(tmp_path, sitl, tlogs)
        try:
            tau = read_until_tau(proc, lines, full + 2.0)
            proc.kill()
            killed = time.monotonic()
            proc.wait(10)
            landed = sitl.wait_disarmed([v.name for v in fleet.vehicles], timeout_s=120.0)
            landed_after_s = time.monotonic() - killed
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    text = "".join(lines)
    (tmp_path / "gcs.out").write_text(text)
    m = re.search(r"heartbeat of this ground station for ([\d.]+) s lands in place", text)
    tracks = _sitl_tracks(tmp_path, sitl, tlogs)
    flown, _ = _judge_tracks(plan, tracks)
    print(f"\nSITL ground station killed at tau {tau:.1f} s, speed-up {SPEEDUP:g}: FS_GCS_TIMEOUT "
          f"{m.group(1) if m else '?'} s, every vehicle disarmed {landed_after_s:.1f} s (real) after the kill "
          f"{landed}; flown separation {flown.min_separation_m:.3f} m ({flown.min_separation_pair}), obstacle "
          f"clearance beyond the radius {flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), {flown.summary()}")
    assert m, text
    assert all(landed.values()), landed
    assert flown.ok, flown.summary()


def _connect_and_upload(fl, plan) -> None:
    """Connect every link and upload the plan, retrying while a fresh SITL is not ready for a
    mission (NO_SPACE for its first seconds)."""
    assert all(r.ok for r in fl.connect(30.0).values())
    deadline = time.monotonic() + 120.0 / SPEEDUP + 30
    while True:
        up = fl.upload_plan(plan)
        if all(r.ok for r in up.values()) or time.monotonic() > deadline:
            break
        time.sleep(2.0)
    assert all(r.ok for r in up.values()), [r.error for r in up.values() if not r.ok]


def _gcs_flies(tmp_path, sitl, tlogs) -> subprocess.Popen:
    """`gcs plan-and-upload --start` of the SITL fleet in a process of its own (output piped)."""
    path = _fleet_file(tmp_path, sitl.fleet)
    return subprocess.Popen([sys.executable, "-m", "gcs.cli", "plan-and-upload", "--fleet", str(path), "--start",
                             "--tlog-dir", str(tlogs), "--heartbeat-timeout", "30"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _fly_in_thread(fl, plan, say, outcome: dict):
    """A Flight of ``plan`` run in a thread of its own: (flight, thread); ``outcome`` gets its
    "report" or its "error"."""
    from gcs.flight import FlightFailed

    flight = Flight(fl, plan, say=say)

    def work():
        try:
            outcome["report"] = flight.run()
        except FlightFailed as exc:
            outcome["error"] = str(exc)
    runner = threading.Thread(target=work, daemon=True)
    runner.start()
    return flight, runner


def _wait_tau(flight, runner, tau_s: float, limit_s: float = 200.0) -> None:
    """Until the flight's fleet clock reaches ``tau_s`` (or the flight ends)."""
    limit = time.monotonic() + limit_s
    while (flight.snapshot is None or flight.snapshot.tau_s < tau_s) and runner.is_alive():
        assert time.monotonic() < limit, f"the fleet clock never reached tau {tau_s} s"
        time.sleep(0.01)


KILL_TAU_S = 5.0
HOLD_WATCH_S = 8.0  # real seconds the fleet is watched after the kill before the operator aborts


def test_a_killed_arducopter_stops_the_fleet_and_delays_no_other_link(tmp_path):
    """kill -9 of one ArduCopter instance at fleet time 5 s while the ground station flies the
    4-UAV swap (in-process Flight). The survivors' targets keep flowing at the target rate (their
    tlogs: no gap), the fleet clock freezes where the dead vehicle stopped (a SILENT hold) and does
    not run on; the operator then aborts and the survivors land in place. The true positions
    judged by planner.verify; each survivor's distance from its commanded position at the end."""
    from gcs.supervisor import HoldReason

    # the hold is watched, not ended: no replan round the dead vehicle (the next test does that)
    fleet = _fleet4()
    fleet = dataclasses.replace(fleet, flight=dataclasses.replace(fleet.flight, lost_after_s=1e3))
    victim = os.environ.get("ARDUCOPTER_KILL", "uav3")
    survivors = [v.name for v in fleet.vehicles if v.name != victim]
    plan = plan_fleet(fleet)
    tlogs = tmp_path / "tlogs"
    samples = []  # (wall, tau, rate, holds, {name: targets_sent}, {name: map xy seen})
    outcome: dict = {}
    with _Sitl(tmp_path, fleet) as sitl, FleetLinks(sitl.fleet, tlog_dir=tlogs) as fl:
        _connect_and_upload(fl, plan)
        flight, runner = _fly_in_thread(fl, plan, lambda t: print(f"  [flight] {t}", flush=True), outcome)
        _wait_tau(flight, runner, KILL_TAU_S)
        assert runner.is_alive(), outcome
        tau_kill = flight.snapshot.tau_s
        t_kill = time.time()
        sitl.kill(victim)
        sup = flight.supervisor

        def sample():
            fixes = {}
            for n in fl.links:
                fix = fl.links[n].telemetry.fix
                if fix is not None:
                    fixes[n] = fleet.geo.to_map(fix[0], fix[1])
            samples.append((time.time(), sup.fleet_clock.tau_s, sup.fleet_clock.rate, list(sup.holds),
                            {n: fl.links[n].targets_sent for n in fl.links}, fixes))
        while time.time() < t_kill + HOLD_WATCH_S:
            sample()
            time.sleep(0.05)
        state_before_abort = flight.state.value
        t_abort = time.time()
        flight.abort()
        runner.join(120)
        t_land = time.monotonic() + 60
        while time.monotonic() < t_land and any(fl.links[n].telemetry.armed for n in survivors):
            time.sleep(0.2)
        landed = {n: not fl.links[n].telemetry.armed for n in survivors}
        time.sleep(1.0)
    tracks = _sitl_tracks(tmp_path, sitl, tlogs)
    flown, t0 = _judge_tracks(plan, tracks)
    rep = flight.report
    tau_end = samples[-1][1]
    # the clock after the kill: when it stopped, and whether it ran on later
    moving = [s for s in samples if s[2] > 0]
    stop_wall = moving[-1][0] - t_kill if moving else 0.0
    later = [s[1] for s in samples if s[0] >= t_kill + 4.0]
    # every survivor's targets (its tlog, wall times) from 2 s before the kill to the abort
    gaps, rates = {}, {}
    for n in [v.name for v in fleet.vehicles]:
        sent = _sent_targets(tlogs / f"{n}.tlog")
        w = sent[(sent >= t_kill - 2.0) & (sent <= t_abort)]
        gaps[n] = float(np.max(np.diff(np.concatenate([[t_kill - 2.0], w, [t_abort]]))))  # up to the abort
        after = sent[(sent > t_kill) & (sent <= t_abort)]
        rates[n] = len(after) / (t_abort - t_kill)
    first_sent = {n: samples[0][4][n] for n in fl.links}
    last_sent = {n: samples[-1][4][n] for n in fl.links}
    # where each survivor ended against its commanded position (its trajectory at the frozen tau)
    ended = {}
    for n in survivors:
        t, xy = tracks[n]
        k = np.searchsorted(t, t_abort - 0.2)
        cmd = plan.flyable.paths[n].state(np.array([tau_end]))[0][0]
        seen = samples[-1][5].get(n)
        after = (t >= t_kill + 3.0) & (t <= t_abort)
        worst = float(np.max(np.hypot(*(xy[after] - cmd).T))) if after.any() else math.nan
        ended[n] = (float(np.hypot(*(xy[min(k, len(t) - 1)] - cmd))),
                    math.nan if seen is None else float(np.hypot(*(seen - cmd))), worst)
    holds = [(round(tau, 2), why) for tau, why in rep.holds]
    # a dead autopilot does not fly on: how close each survivor came to where the victim's log ended
    t_dead, xy_dead = tracks[victim]
    to_dead = {}
    for n in survivors:
        t, xy = tracks[n]
        after = t >= t_dead[-1]
        to_dead[n] = float(np.min(np.hypot(*(xy[after] - xy_dead[-1]).T))) if after.any() else math.nan
    print(f"\nSITL kill -9 {victim} at tau {tau_kill:.2f} s, speed-up {SPEEDUP:g}: fleet clock stopped "
          f"{stop_wall:.2f} s after the kill at tau {tau_end:.2f} s ({tau_end - tau_kill:+.2f} s of plan; GUID_TIMEOUT "
          f"{flight.guid_timeout_s:g} s); tau from 4 s after the kill: {min(later):.2f}-{max(later):.2f} s; state "
          f"before the abort {state_before_abort!r}; holds {holds}\n"
          f"  targets (tlogs), 2 s before the kill to the abort: largest gap "
          + ", ".join(f"{n} {g:.3f} s" for n, g in gaps.items()) + "; sent per second after the kill "
          + ", ".join(f"{n} {r:.1f}/s" for n, r in rates.items())
          + f"; targets_sent during the watch {({n: last_sent[n] - first_sent[n] for n in last_sent})}\n"
          f"  survivors vs their commanded position at the frozen tau (true at the abort / seen in telemetry / "
          f"worst true from 3 s after the kill): "
          + ", ".join(f"{n} {a:.3f}/{b:.3f}/{c:.3f} m" for n, (a, b, c) in ended.items())
          + f"; closest to where {victim}'s log ended ({t_dead[-1] - t_kill:+.2f} s from the kill): "
          + ", ".join(f"{n} {d:.3f} m" for n, d in to_dead.items())
          + f"\n  supervisor: longest step gap {rep.max_step_gap_s:.3f} s, late steps {rep.late_steps}"
          + f"\n  flown separation {flown.min_separation_m:.3f} m ({flown.min_separation_pair}), obstacle clearance "
          f"beyond the radius {flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), {flown.summary()}; flight "
          f"{rep.vehicle_seconds:.1f} s for a {plan.flyable.end_s:.1f} s plan (slow {rep.slow_s:.1f} s, stopped "
          f"{rep.stopped_s:.1f} s), max errors { {n: round(e, 3) for n, e in rep.max_error_m.items()} }, "
          f"telemetry separation {rep.min_separation_m:.3f} m; outcome {outcome}; survivors landed {landed}")
    reasons = {why for _, why in rep.holds}
    assert HoldReason.SILENT.value in reasons or HoldReason.LINK_LOST.value in reasons, rep.holds
    assert state_before_abort == "holding", state_before_abort
    assert max(later) - min(later) < 0.05, "the fleet clock ran on after the kill"
    assert tau_end - tau_kill < flight.guid_timeout_s + 1.0, (tau_kill, tau_end)
    for n in survivors:  # no link stalls another: targets every period, no gap
        assert gaps[n] < 0.35, gaps
    assert rep.max_step_gap_s < 0.35, rep.max_step_gap_s  # nor the supervisor
    assert all(landed.values()), landed
    assert not [v for v in flown.violations if v.kind == "separation"], flown.summary()
    assert flown.ok, flown.summary()


def test_a_killed_arducopter_is_flown_round_and_the_others_arrive(tmp_path):
    """kill -9 of one ArduCopter instance at fleet time 5 s of the 4-UAV swap: the fleet stops
    where it stopped, holds, and ``lost_after_s`` later the three others are replanned from where
    they stand round its last position and fly to their goals. True positions judged by
    planner.verify (the dead vehicle's log ends where it died)."""
    fleet = _fleet4()
    victim = os.environ.get("ARDUCOPTER_KILL", "uav3")
    plan = plan_fleet(fleet)
    tlogs = tmp_path / "tlogs"
    said: list[str] = []
    outcome: dict = {}
    with _Sitl(tmp_path, fleet) as sitl, FleetLinks(sitl.fleet, tlog_dir=tlogs) as fl:
        _connect_and_upload(fl, plan)

        def say(text):
            said.append(text)
            print(f"  [flight] {text}", flush=True)
        flight, runner = _fly_in_thread(fl, plan, say, outcome)
        _wait_tau(flight, runner, KILL_TAU_S)
        t_kill = time.monotonic()
        sitl.kill(victim)
        runner.join(300)
        t_end = time.monotonic()
        survivors = [v.name for v in fleet.vehicles if v.name != victim]
    tracks = _sitl_tracks(tmp_path, sitl, tlogs)
    flown, _ = _judge_tracks(plan, tracks)
    rep = flight.report
    print(f"\nSITL kill -9 {victim} at tau {KILL_TAU_S:g} s: lost {flight.lost}, replans {flight.replans}, flight "
          f"ended {t_end - t_kill:.1f} s (real) after the kill; arrivals "
          + ", ".join(f"{n} {e:+.2f} s" for n, e in sorted(rep.arrival_error_s.items()))
          + f"; flown separation {flown.min_separation_m:.3f} m ({flown.min_separation_pair}), obstacle clearance "
          f"{flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), {flown.summary()}; outcome {outcome}")
    assert "error" not in outcome, outcome
    assert set(flight.lost) == {victim} and len(flight.replans) == 1
    assert set(rep.arrival_error_s) == set(survivors), "the others arrived"
    assert any(s.startswith("replanned 3 vehicle(s)") for s in said), said
    assert flown.ok, flown.summary()


class _DelayProxy:
    """A TCP proxy in front of one SITL port that delays every byte by ``delay_s`` each way (a
    constant link latency; no loss, order kept)."""

    def __init__(self, target_port: int, delay_s: float):
        import queue

        self._queue = queue.Queue
        self.target_port, self.delay_s = target_port, delay_s
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.listener.settimeout(0.5)
        self.port = self.listener.getsockname()[1]
        self._stop = threading.Event()
        self._mute_until = -math.inf
        self._socks: list[socket.socket] = []
        threading.Thread(target=self._serve, name=f"proxy-{target_port}", daemon=True).start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self.listener.accept()
            except (socket.timeout, OSError):
                continue
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            for s in (client, upstream):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._socks.append(s)
            for a, b in ((client, upstream), (upstream, client)):
                q = self._queue()
                threading.Thread(target=self._read, args=(a, q), daemon=True).start()
                threading.Thread(target=self._write, args=(b, q), daemon=True).start()

    def silence(self, seconds: float) -> None:
        """An outage from now: for ``seconds`` every byte either way is dropped (a radio out of
        range; the MAVLink parsers at both ends resynchronise on the next whole frame)."""
        self._mute_until = time.monotonic() + seconds

    def _read(self, s: socket.socket, q) -> None:
        while True:
            try:
                data = s.recv(65536)
            except OSError:
                data = b""
            if data and time.monotonic() < self._mute_until:
                continue
            q.put((time.monotonic() + self.delay_s, data))
            if not data:
                return

    def _write(self, s: socket.socket, q) -> None:
        while True:
            due, data = q.get()
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if not data:
                try:
                    s.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
                return
            try:
                s.sendall(data)
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self.listener.close()
        for s in self._socks:
            try:
                s.close()
            except OSError:
                pass


def test_the_geofence_is_held_and_a_breach_brakes_arducopter(tmp_path):
    """A square fence 4 m round one ArduCopter's start, uploaded with the ground station's mission
    protocol as mission_type FENCE and read back item by item; FENCE_TYPE 5, FENCE_ACTION 4,
    FENCE_ENABLE 1, as every flight sets them. Flown east in GUIDED at 1.5 m/s: ArduCopter's fence
    avoidance (AVOID_ENABLE's default) holds it FENCE_MARGIN (2 m) inside, in GUIDED (why the
    flights' fence lies 2.5 m outside the map); with avoidance off (AVOID_ENABLE 0) it breaches,
    says so and brakes (BRAKE), its own telemetry showing where."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from gcs import protocol
    from gcs.errors import GcsError
    from gcs.link import COPTER_MODES
    from mission_io.items import fence_items

    fleet = _fleet4()
    fleet = dataclasses.replace(fleet, vehicles=fleet.vehicles[:1])
    v = fleet.vehicles[0]
    corners = np.array(v.start) + np.array([[-4.0, -4.0], [4.0, -4.0], [4.0, 4.0], [-4.0, 4.0]])
    lat, lon, _ = fleet.geo.to_wgs84(corners)
    fence = fence_items([(float(a), float(b)) for a, b in zip(lat, lon)])
    names = {n: k for k, n in COPTER_MODES.items()}

    def fly_east(link, seconds):
        """1.5 m/s east in GUIDED until the mode changes or ``seconds``; (mode then, metres east)."""
        until = time.monotonic() + seconds
        while link.telemetry.mode == COPTER_MODES["GUIDED"] and time.monotonic() < until:
            link.send("set_position_target_local_ned", 0, link.sysid, 1, mav.MAV_FRAME_LOCAL_NED, 0xDC7,
                      0, 0, 0, 0.0, 1.5, 0, 0, 0, 0, 0, 0)
            time.sleep(0.1)
        mode = link.telemetry.mode
        time.sleep(3.0)  # let it stop
        return mode, float(fleet.geo.to_map(link.telemetry.lat_deg, link.telemetry.lon_deg)[0] - v.start[0])

    with _Sitl(tmp_path, fleet) as sitl, FleetLinks(sitl.fleet) as fl:
        assert all(r.ok for r in fl.connect(30.0).values())
        link = fl.links[v.name]
        protocol.upload(link, fence, mission_type=mav.MAV_MISSION_TYPE_FENCE)
        protocol.verify(link, fence, mission_type=mav.MAV_MISSION_TYPE_FENCE)
        for name, value in (("FENCE_TYPE", 5), ("FENCE_ACTION", 4), ("FENCE_ALT_MAX", 10), ("FENCE_ENABLE", 1)):
            protocol.set_param(link, name, value)
            assert protocol.get_param(link, name) == pytest.approx(value)
        protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"], name="set mode GUIDED")
        deadline = time.monotonic() + 120.0
        while True:  # a fresh SITL arms after about 40 s (GPS, EKF)
            try:
                protocol.command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, name="arm")
                break
            except GcsError:
                assert time.monotonic() < deadline, link.telemetry.status_texts[-5:]
                time.sleep(2.0)
        protocol.command(link, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0, name="takeoff")
        while (link.telemetry.alt_rel_m or 0.0) < 2.8:
            assert time.monotonic() < deadline + 60, "no take-off"
            time.sleep(0.2)
        held_mode, held_east = fly_east(link, 12.0)
        avoid = protocol.get_param(link, "AVOID_ENABLE")
        protocol.set_param(link, "AVOID_ENABLE", 0)
        breach_mode, breach_east = fly_east(link, 12.0)
        texts = list(link.telemetry.status_texts)
        protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["LAND"], name="set mode LAND")
    print(f"\nSITL geofence 4 m round the start: with avoidance (AVOID_ENABLE {avoid:g}) held in "
          f"{names.get(held_mode)} {held_east:.2f} m east; without it: {names.get(breach_mode)}, stopped "
          f"{breach_east:.2f} m east; texts {texts[-6:]}")
    assert held_mode == COPTER_MODES["GUIDED"] and 1.0 <= held_east <= 3.0, (held_mode, held_east)
    assert breach_mode == COPTER_MODES["BRAKE"], (breach_mode, texts)
    assert 4.0 <= breach_east <= 7.0, breach_east  # SITL: 6.15 m (the breach at 4 m, then a brake from 1.5 m/s)


#: (vehicle, fleet time, seconds silent): every link, short and long, on the 4-UAV swap
SITL_OUTAGES = [("uav1", 3.0, 0.5), ("uav2", 6.0, 1.0), ("uav3", 9.0, 3.0), ("uav4", 13.0, 1.0)]


def test_silent_links_stop_the_fleet_where_they_stop_on_arducopter(tmp_path):
    """Each vehicle's link silent both ways (a TCP proxy dropping every byte) for 0.5, 1 and 3 s
    at four fleet times: each time the fleet clock stops where the silent vehicle stops itself by
    GUID_TIMEOUT, and runs on when it is back; every vehicle arrives, and the true positions pass
    planner.verify (separation >= d_min, clearance >= 0)."""
    from gcs.supervisor import HoldReason

    fleet = _fleet4()
    plan = plan_fleet(fleet)
    tlogs = tmp_path / "tlogs"
    outcome: dict = {}
    with _Sitl(tmp_path, fleet) as sitl:
        proxies = {v.name: _DelayProxy(sitl.port(v.name), 0.0) for v in sitl.fleet.vehicles}
        try:
            proxied = dataclasses.replace(sitl.fleet, vehicles=[
                dataclasses.replace(v, url=f"tcp:127.0.0.1:{proxies[v.name].port}") for v in sitl.fleet.vehicles])
            with FleetLinks(proxied, tlog_dir=tlogs) as fl:
                _connect_and_upload(fl, plan)
                flight, runner = _fly_in_thread(fl, plan, lambda t: print(f"  [flight] {t}", flush=True), outcome)
                silenced = []
                for name, at_tau, seconds in SITL_OUTAGES:
                    _wait_tau(flight, runner, at_tau)
                    silenced.append((name, round(flight.snapshot.tau_s, 2), seconds))
                    proxies[name].silence(seconds / SPEEDUP)
                    time.sleep(seconds / SPEEDUP)
                runner.join(300)
        finally:
            for p in proxies.values():
                p.close()
    tracks = _sitl_tracks(tmp_path, sitl, tlogs)
    flown, _ = _judge_tracks(plan, tracks)
    rep = flight.report
    print(f"\nSITL outages {silenced} (vehicle, tau s, s silent), speed-up {SPEEDUP:g}: flight "
          f"{rep.vehicle_seconds:.1f} s for a {plan.flyable.end_s:.1f} s plan (stopped {rep.stopped_s:.1f} s), holds "
          f"{[(round(t, 2), w) for t, w in rep.holds]}, arrivals "
          + ", ".join(f"{n} {e:+.2f} s" for n, e in sorted(rep.arrival_error_s.items()))
          + f"; flown separation {flown.min_separation_m:.3f} m ({flown.min_separation_pair}), obstacle clearance "
          f"{flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), {flown.summary()}; outcome {outcome}")
    assert "error" not in outcome, outcome
    assert not flight.lost, flight.lost
    assert set(rep.arrival_error_s) == {v.name for v in fleet.vehicles}
    assert HoldReason.SILENT.value in {why for _, why in rep.holds}, rep.holds
    assert flown.ok, flown.summary()


def _targets_outrun(tlog: Path) -> float:
    """How much faster a target's velocity said it moved than its positions did (m/s, largest
    over the flight; a finite difference over 4 target periods, so about 0.1 m/s on a clean
    flight in the bends): a target whose position falls behind its own velocity makes the vehicle
    overshoot it."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    rows = []
    while (m := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        rows.append((m._timestamp, m.x, m.y, m.vx, m.vy))
    tg = np.array(rows)
    worst = 0.0
    for k in range(2, len(tg) - 2):
        v = tg[k, 3:5]
        speed = float(np.hypot(*v))
        if speed < 0.02:
            continue
        moved = (tg[k + 2, 1:3] - tg[k - 2, 1:3]) @ (v / speed) / (tg[k + 2, 0] - tg[k - 2, 0])
        worst = max(worst, speed - float(moved))
    return worst


LATENCY_S = float(os.environ.get("ARDUCOPTER_LATENCY", "0.3"))  # each way; 0: the proxy alone (a control)


def test_a_constant_latency_is_not_lateness_on_arducopter(tmp_path):
    """Every link 0.3 s late each way (a TCP proxy per vehicle): positions are dated by TIMESYNC,
    targets sent for when they arrive, GUID_TIMEOUT grows with the round trip. The flight keeps its
    rate (no 'off its trajectory' hold) and the true positions pass planner.verify."""
    from gcs.supervisor import HoldReason

    fleet = _fleet4()
    plan = plan_fleet(fleet)
    tlogs = tmp_path / "tlogs"
    with _Sitl(tmp_path, fleet) as sitl:
        proxies = {v.name: _DelayProxy(sitl.port(v.name), LATENCY_S) for v in sitl.fleet.vehicles}
        try:
            slow = dataclasses.replace(sitl.fleet, vehicles=[
                dataclasses.replace(v, url=f"tcp:127.0.0.1:{proxies[v.name].port}") for v in sitl.fleet.vehicles])
            with FleetLinks(slow, tlog_dir=tlogs) as fl:
                _connect_and_upload(fl, plan)
                flight = Flight(fl, plan, say=lambda t: print(f"  [flight] {t}", flush=True))
                flight.run()
                rtts = {n: fl.links[n].round_trips.least_s for n in fl.links}
        finally:
            for p in proxies.values():
                p.close()
    tracks = _sitl_tracks(tmp_path, sitl, tlogs)
    flown, _ = _judge_tracks(plan, tracks)
    outrun = {v.name: round(_targets_outrun(tlogs / f"{v.name}.tlog"), 3) for v in fleet.vehicles}
    rep = flight.report
    arrivals = ", ".join(f"{n} {e:+.2f} s" for n, e in sorted(rep.arrival_error_s.items()))
    print(f"\nSITL latency {LATENCY_S:g} s each way, speed-up {SPEEDUP:g}: least round trips "
          f"{ {n: round(r, 3) for n, r in rtts.items()} }, GUID_TIMEOUT {flight.guid_timeout_s:g} s; flight "
          f"{rep.vehicle_seconds:.1f} s for a {plan.flyable.end_s:.1f} s plan (slow {rep.slow_s:.1f} s, stopped "
          f"{rep.stopped_s:.1f} s), holds {[(round(t, 2), w) for t, w in rep.holds]}, arrival errors {arrivals}, "
          f"max errors { {n: round(e, 3) for n, e in rep.max_error_m.items()} }, longest step gap "
          f"{rep.max_step_gap_s:.3f} s, targets' velocity beyond their positions' rate {outrun} m/s; flown separation "
          f"{flown.min_separation_m:.3f} m ({flown.min_separation_pair}), "
          f"obstacle clearance beyond the radius {flown.min_clearance_m:.3f} m ({flown.min_clearance_uav}), "
          f"{flown.summary()}")
    assert LATENCY_S < 0.1 or flight.guid_timeout_s > fleet.flight.guid_timeout_s
    assert set(rep.arrival_error_s) == {v.name for v in fleet.vehicles}
    assert HoldReason.TRACKING.value not in {why for _, why in rep.holds}, rep.holds
    assert flown.ok, flown.summary()
