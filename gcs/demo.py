"""``gcs demo``: the whole loop on the bundled defaults against the built-in simulator.

Eight simulated ArduCopters (in a process of their own, ``sim.process``) stand at the starts of
the bundled 8-UAV task; the GCS plans, makes the plan flyable, judges plan, trajectories and
missions with the verifier, uploads and verifies the missions, checks every vehicle, arms, takes
off and flies the fleet on one clock, and reports planning and upload times, the separation and
obstacle clearance actually flown (the flight logs judged by ``planner.verify``), each vehicle's
arrival error, how long the fleet clock ran slow or stood still, and the whole flight time
against the plan's. It writes the .plan
files, the flight logs, a .tlog per vehicle (OUT/tlogs) and a PNG of planned and flown paths.
With ``--view`` the live map of ``gcs.web`` is served on a free loopback port while it flies.
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from mission_io.convert import map_fence, write_files
from mission_io.mission_set import plan_identity
from mission_io.fleet import Fleet, load_fleet
from planner.maps.mapgen import DATA_DIR
from planner.solution import TimedPath
from planner.verify import VerifyReport
from sim.clock import SimClock
from sim.flightlog import FlightLog, read_log
from sim.process import SimProcess
from sim.server import SimServer
from sim.vehicle import VehicleConfig

from . import pace
from .flight import Flight
from .planning import FleetPlan
from .service import FleetService
from .verdict import describe_judged, flight_verdict, hold_positions, judge_tracks, picture, print_verdict

DEMO_FLEET = DATA_DIR / "scenario1_fleet.toml"


def sim_configs(fleet: Fleet, readiness_s: float = 3.0, request_int=False, options: dict[str, dict] | None = None,
                offsets_m: dict[str, tuple[float, float]] | None = None) -> list[VehicleConfig]:
    """Simulated vehicles standing at the fleet's starts (moved by ``offsets_m``, with per-vehicle
    ``options`` of ``VehicleConfig``), on free ports."""
    configs = []
    for v in fleet.vehicles:
        at = np.array(v.start) + np.array((offsets_m or {}).get(v.name, (0.0, 0.0)))
        lat, lon, _ = fleet.geo.to_wgs84(at)
        configs.append(VehicleConfig(v.sysid, 0, float(lat), float(lon), fleet.geo.alt_amsl_m,
                                     readiness_s=readiness_s, upload_grace_s=min(1.0, readiness_s),
                                     request_int=request_int, signing_key=v.signing_key,
                                     **(options or {}).get(v.name, {})))
    return configs


def _log_origin(fleet: Fleet) -> tuple[float, float, float, float]:
    geo = fleet.geo
    return geo.lat_deg, geo.lon_deg, geo.alt_amsl_m, geo.yaw_deg


def pointed_at(fleet: Fleet, ports: list[int]) -> Fleet:
    """The fleet with each vehicle's url on its simulated vehicle's port."""
    return dataclasses.replace(fleet, vehicles=[
        dataclasses.replace(v, url=f"udpout:127.0.0.1:{port}") for v, port in zip(fleet.vehicles, ports)])


def sim_for_fleet(fleet: Fleet, speedup: float, readiness_s: float = 3.0, faults=None, request_int=False,
                  options: dict[str, dict] | None = None, offsets_m: dict[str, tuple[float, float]] | None = None,
                  ) -> SimServer:
    """The fleet's simulated vehicles (``sim_configs``) in this process; the returned server's
    ``fleet`` has its urls pointed at them."""
    configs = sim_configs(fleet, readiness_s, request_int, options, offsets_m)
    server = SimServer(configs, SimClock(speedup), faults, log_origin=_log_origin(fleet))
    server.fleet = pointed_at(fleet, server.ports)
    return server


def log_paths(logs: list[FlightLog], names: list[str]) -> list[TimedPath]:
    """The logged true positions as timed paths on the logs' one time axis (seconds from the
    first sample of any log)."""
    t0 = min(float(lg.t_s[0]) for lg in logs) if logs else 0.0
    return [TimedPath(n, lg.t_s - t0, lg.xy_m) for n, lg in zip(names, logs)]


def judge_flight(plan: FleetPlan, logs: list[FlightLog], names: list[str]) -> VerifyReport:
    """``planner.verify`` on what was flown: separation (d_min) and obstacle clearance (the UAV
    radius) of the logged true positions, exact between the simulator's common samples
    (``gcs.verdict.judge_tracks``)."""
    return judge_tracks(plan.grid, plan.task, log_paths(logs, names))


def print_report(flight: Flight, plan: FleetPlan, flown: VerifyReport | None = None, say=print) -> None:
    rep = flight.report
    if rep is not None:
        say(f"fleet clock: flight {rep.vehicle_seconds:.1f} s for a {plan.flyable.end_s:.1f} s plan; below full rate "
            f"{rep.slow_s:.1f} s, stood still {rep.stopped_s:.1f} s, "
            f"{rep.lost_s:.1f} s behind the plan")
        for when, why in rep.holds:
            say(f"  hold at tau {when:.1f} s: {why}")
        say(f"minimum separation seen in telemetry: {rep.min_separation_m:.3f} m (d_min {plan.task.d_min_m} m)")
        for n in flight.names:
            arr = rep.arrival_error_s.get(n)
            say(f"  {n}: arrival error {arr:+.2f} s, largest tracking error {rep.max_error_m.get(n, 0):.3f} m"
                if arr is not None else
                f"  {n}: did not arrive (largest tracking error {rep.max_error_m.get(n, 0):.3f} m)")
    if flown is not None:
        say(describe_judged(flown, "flown (flight logs, judged by planner.verify)"))


def run(args) -> int:
    out = Path(args.out)
    fleet = load_fleet(getattr(args, "fleet", None) or DEMO_FLEET)
    # in a process of its own, as real vehicles are (``sim.process``)
    # a busy machine flies the simulation slower rather than late (``gcs.pace``); say so
    speedup, late = pace.affordable(args.speedup, 1.0 / fleet.flight.target_rate_hz)
    if speedup < args.speedup:
        print(f"busy machine: this process wakes up to {late * 1e3:.0f} ms late (95th percentile), too late for "
              f"{args.speedup:g}x: the simulation runs at {speedup:g}x", flush=True)
    server = SimProcess(sim_configs(fleet), speedup, log_origin=_log_origin(fleet))
    view = None
    try:
        try:
            fleet = pointed_at(fleet, server.ports)
            with FleetService(fleet, out / "tlogs") as service:
                print(f"simulator: {len(fleet.vehicles)} vehicles on 127.0.0.1 ports {server.ports[0]}-"
                      f"{server.ports[-1]}, speed-up {speedup:g}x")
                if getattr(args, "view", False):
                    from .web import LiveView

                    view = LiveView(service).start()  # the page reads the service as the daemon's
                    print(f"live view: {view.url} (the flight waits up to {args.view_wait:g} s for a browser to open "
                          "it)", flush=True)
                code = _plan_upload_fly(service, view, args.view_wait)
                if code:
                    return code
                flight, fp = service.flight, service.plan
            names = [v.name for v in fleet.vehicles]
            logs = [read_log(p) for p in server.write_logs(out / "logs")]
        finally:
            server.stop()
        files = write_files(fp.missions, out, "plan", map_fence(fleet),
                            plan_identity(fp.solution, fleet, fp.start_utc_s, fp.start_delay_s))
        code = finish(flight, fp, logs, names, out, f"wrote {len(files)} .plan files, flight logs, tlogs and "
                                                     f"{out / 'paths.png'} to {out}/", view)
        if view is not None and view.state.streams_ever:
            # the page now shows the flight's summary and whole tracks: leave it up to be read
            print(f"live view: the flight's summary stays on {view.url} for {args.view_wait:g} s (Ctrl-C ends it)",
                  flush=True)
            try:
                time.sleep(args.view_wait)
            except KeyboardInterrupt:
                pass
        return code
    finally:
        if view is not None:
            view.stop()


def _failed(results) -> bool:
    """Print the vehicles that failed; True if any did."""
    bad = [r for r in results.values() if not r.ok]
    for r in bad:
        print(f"  {r.name}: {r.error}")
    return bool(bad)


def _plan_upload_fly(service: FleetService, view, view_wait_s: float) -> int:
    """The demo's fleet workflow, run by the service: connect, plan, upload and verify, fly.
    Returns 3 (a vehicle did not answer) or 4 (an upload failed) before the flight, else 0
    (the flight's verdict comes from its logs, ``finish``)."""
    if _failed(service.connect(10.0)):
        return 3
    fp = service.make_plan()
    s = fp.solution
    print(f"planning: {s.planning_time_s:.3f} s, sum of arrival times {s.sum_of_arrival_times_s:.2f} s; "
          f"verified: plan {fp.report.min_separation_m:.3f} m, flyable trajectories "
          f"{fp.flyable_report.min_separation_m:.3f} m, missions as encoded "
          f"{fp.encoded_min_separation_m:.3f} m (d_min {fp.task.d_min_m} m, tracking margin {fp.margin_m} m)")
    t = time.monotonic()
    up = service.upload()
    print(f"upload + verify of {len(up)} missions: {time.monotonic() - t:.2f} s, "
          f"{sum(r.ok for r in up.values())}/{len(up)} verified")
    if _failed(up):
        return 4
    flight = service.new_flight(say=print)
    if view is not None and not view.wait_for_browser(view_wait_s):
        print(f"live view: no browser within {view_wait_s:g} s, flying anyway")
    failed = service.fly(progress=lambda snap: print(progress_line(snap), flush=True))
    if failed is not None:
        print(f"flight {flight.state.value}: {failed}")
    return 0


def flown_xy(logs: list[FlightLog]) -> list[np.ndarray]:
    """The map positions of every log while its vehicle was off the ground (what the pictures draw)."""
    return [lg.xy_m[lg.alt_rel_m > 0.3] for lg in logs]


def finish(flight: Flight, fp: FleetPlan, logs: list[FlightLog], names: list[str], out: Path, wrote: str = "",
           view=None) -> int:
    """The end of the demo: the flight logs judged by ``planner.verify``, the report, paths.png
    (planned and flown, the violations and holds marked, the verdict as its title), and the
    verdict line last; returns its exit code (``gcs.verdict``). A live view (``gcs.web.LiveView``)
    is given the verdict and the logs' tracks: its page shows the flight's summary."""
    paths = log_paths(logs, names)
    flown = judge_tracks(fp.grid, fp.task, paths)
    print_report(flight, fp, flown)
    verdict = flight_verdict(flight, fp.task, flown, paths, "flight logs")
    out.mkdir(parents=True, exist_ok=True)
    tracks = flown_xy(logs)
    if view is not None:
        view.source.flown_tracks = dict(zip(names, tracks))
        view.source.verdict = verdict
    picture(fp, verdict, tracks, hold_positions(flight, fp)).save(out / "paths.png")
    if wrote:
        print(wrote)
    print_verdict(verdict)
    return verdict.exit_code


def progress_line(snap) -> str:
    """tau, the clock's rate, every vehicle's tracking error, the closest two vehicles so far."""
    errors = " ".join(f"{n} {'-' if math.isnan(e) else f'{e:.2f}'}" for n, e in snap.errors_m.items())
    held = f" for {snap.held_s:.0f} s" if snap.held_s >= 1.0 else ""
    holds = f" | HOLD{held}: {', '.join(snap.holds)}" if snap.holds else ""
    return (f"  tau {snap.tau_s:6.1f} s rate {snap.rate:4.2f} | error (m) {errors} | "
            f"min separation so far {snap.min_separation_m:.2f} m{holds}")
