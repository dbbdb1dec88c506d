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
import socket
import subprocess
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
        i = _free_instance(30 + 2 * len(instances))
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
            assert all(r.ok for r in fl.connect(30.0).values())
            deadline = time.monotonic() + 120.0 / SPEEDUP + 30
            while True:  # ArduCopter refuses missions until it is ready (NO_SPACE): upload retries
                up = fl.upload_plan(plan)
                if all(r.ok for r in up.values()) or time.monotonic() > deadline:
                    break
                time.sleep(2.0)
            assert all(r.ok for r in up.values()), [r.error for r in up.values() if not r.ok]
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
