"""``gcs demo``: the whole loop on the bundled defaults against the built-in simulator.

Eight simulated ArduCopters stand at the starts of the bundled 8-UAV task; the GCS plans,
uploads and verifies, starts them together, keeps them on schedule, and reports planning and
upload times, the separation actually flown (from the flight logs) and each vehicle's arrival
error; it writes the .plan files, the flight logs and a PNG of planned and flown paths.

Arrival error: the time a vehicle comes within 0.1 m of its goal and stays, minus its planned
arrival. A copter that accelerates at 2.5 m/s^2 loses about v / (2 a) = 0.2 s at every start
from rest and the schedule keeper wins most of it back, so a few tenths of a second are
expected; the bound the tests use is documented there.
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from mission_io.convert import map_fence, write_files
from mission_io.fleet import load_fleet
from planner.draw import draw_plan
from planner.mapgen import DATA_DIR
from sim.clock import SimClock
from sim.flightlog import arrival_time, min_separation, read_log
from sim.server import SimServer
from sim.vehicle import VehicleConfig

from .operations import FleetLinks, ScheduleKeeper
from .planning import plan_fleet

DEMO_FLEET = DATA_DIR / "scenario1_fleet.toml"


def sim_for_fleet(fleet, speedup: float, readiness_s: float = 3.0, faults=None, request_int=False) -> SimServer:
    """Simulated vehicles standing at the fleet's starts, on free ports; the fleet's urls are
    pointed at them (the returned server's ``fleet``)."""
    configs = []
    for v in fleet.vehicles:
        lat, lon, _ = fleet.geo.to_wgs84(np.array(v.start))
        configs.append(VehicleConfig(v.sysid, 0, float(lat), float(lon), fleet.geo.alt_amsl_m,
                                     readiness_s=readiness_s, upload_grace_s=min(1.0, readiness_s),
                                     request_int=request_int))
    geo = fleet.geo
    server = SimServer(configs, SimClock(speedup), faults, log_origin=(geo.lat_deg, geo.lon_deg, geo.alt_amsl_m,
                                                                        geo.yaw_deg))
    server.fleet = dataclasses.replace(fleet, vehicles=[
        dataclasses.replace(v, url=f"udpout:127.0.0.1:{port}") for v, port in zip(fleet.vehicles, server.ports)])
    return server


def fly(fl: FleetLinks, missions, server: SimServer, timeout_real_s: float = 120.0):
    """Start the fleet, keep the schedule, wait until every vehicle has finished its mission."""
    t0, results = fl.start(missions)
    keeper = ScheduleKeeper(fl, missions, t0).start()
    deadline = time.monotonic() + timeout_real_s
    planned_end = max(m_end for m_end in (_planned_arrival(fl, n, missions[n]) for n in missions))
    while time.monotonic() < deadline:
        utc = min(link.vehicle_utc_now() or 0 for link in fl.links.values())
        landed = all(not link.telemetry.armed for link in fl.links.values())
        if utc > t0 + planned_end + 5.0 and (landed or utc > t0 + planned_end + 30.0):
            break
        time.sleep(0.2)
    report = keeper.stop()
    return t0, results, report


def _planned_arrival(fl, name, mission) -> float:
    from mission_io.build import trajectory_of

    return trajectory_of(mission, fl.fleet.geo).arrival_s


def run(args) -> int:
    out = Path(args.out)
    fleet = load_fleet(DEMO_FLEET)
    server = sim_for_fleet(fleet, args.speedup).start()
    try:
        fleet = server.fleet
        with FleetLinks(fleet) as fl:
            print(f"simulator: {len(fleet.vehicles)} vehicles on 127.0.0.1 ports {server.ports[0]}-"
                  f"{server.ports[-1]}, speed-up {args.speedup:g}x")
            conn = fl.connect(10.0)
            if not all(r.ok for r in conn.values()):
                for r in conn.values():
                    if not r.ok:
                        print(f"  {r.name}: {r.error}")
                return 3
            fp = plan_fleet(fleet)
            s = fp.solution
            print(f"planning: {s.planning_time_s:.3f} s, sum of arrival times {s.sum_of_arrival_times_s:.2f} s, "
                  f"verified minimum separation {fp.report.min_separation_m:.3f} m (d_min {fp.task.d_min_m} m)")
            t = time.monotonic()
            up = fl.upload_and_verify(fp.missions)
            print(f"upload + verify of {len(up)} missions: {time.monotonic() - t:.2f} s, "
                  f"{sum(r.ok for r in up.values())}/{len(up)} verified")
            if not all(r.ok for r in up.values()):
                for r in up.values():
                    if not r.ok:
                        print(f"  {r.name}: {r.error}")
                return 4
            t0, started, report = fly(fl, fp.missions, server)
            if not all(r.ok for r in started.values()):
                for r in started.values():
                    if not r.ok:
                        print(f"  {r.name}: {r.error}")
                return 5
        logs = [read_log(p) for p in server.write_logs(out / "logs")]
    finally:
        server.stop()
    t0_sim = t0 - server.clock.start_utc_s
    d, t_min, a, b, where = min_separation(logs)
    print(f"flown minimum separation: {d:.3f} m (vehicles {a} and {b} at t = {t_min - t0_sim:.1f} s "
          f"after the start, near ({where[0]:.2f}, {where[1]:.2f}) m)")
    print("arrival-time error (flown - planned) and largest schedule error seen by the keeper:")
    errors = []
    flown = []
    for v, lg, p in zip(fleet.vehicles, logs, [fp.solution.paths[[u.name for u in fp.task.uavs].index(v.name)]
                                               for v in fleet.vehicles]):
        arr = arrival_time(lg, v.goal, 0.1)
        err = (arr - t0_sim - p.arrival_s) if arr is not None else math.nan
        errors.append(err)
        flown.append(lg.xy_m[lg.alt_rel_m > 0.3])
        print(f"  {v.name}: {err:+.2f} s (keeper max {report.max_error_s.get(v.name, 0):.2f} s, "
              f"{report.corrections.get(v.name, 0)} speed corrections)")
    files = write_files(fp.missions, out, "plan", map_fence(fleet))
    picture = out / "paths.png"
    draw_plan(fp.grid, fp.solution.paths, fp.task, flown).save(picture)
    print(f"wrote {len(files)} .plan files, flight logs and {picture} to {out}/")
    ok = d >= fp.task.d_min_m - 0.05 and all(math.isfinite(e) for e in errors)
    return 0 if ok else 6
