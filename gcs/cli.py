"""``gcs``: plan-and-upload, export, start, status, abort, demo.

Every error is one line naming what was wrong (vehicle and endpoint, the mission result, the
fleet file and key, why planning failed) and a non-zero exit code; no tracebacks for bad input.
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from mission_io.convert import map_fence, write_files
from mission_io.errors import MissionFormatError
from mission_io.fleet import load_fleet
from planner.errors import PlannerError

from .errors import GcsError
from .operations import LOITER, RTL, FleetLinks


def _print_results(results, what: str) -> bool:
    ok = True
    for name, r in results.items():
        if r.ok:
            print(f"  {name}: {what} ({r.seconds:.2f} s)")
        else:
            ok = False
            print(f"  {name}: FAILED: {r.error}")
    return ok


def _progress(name: str, k: int, n: int) -> None:
    if k == n:
        print(f"  {name}: {n}/{n} items sent", flush=True)


def cmd_daemon(args) -> int:
    from .daemon import serve

    return serve(load_fleet(args.fleet), args.host, args.port, args.token)


def _via_daemon(args, steps) -> int:
    """Run CLI steps against a daemon: steps are (method, path, label)."""
    from .daemon import call

    code = 0
    for method, path, label in steps:
        result = call(args.daemon, method, path, args.token)
        print(f"{label}:")
        items = result.items() if isinstance(result, dict) else enumerate(result)
        for k, v in items:
            print(f"  {k}: {v}")
            if isinstance(v, dict) and v.get("ok") is False:
                code = 4
    return code


def cmd_plan_and_upload(args) -> int:
    if args.daemon:
        steps = [("POST", "/plan", "plan"), ("POST", "/upload", "upload")]
        return _via_daemon(args, steps + ([("POST", "/start", "start")] if args.start else []))
    fleet = load_fleet(args.fleet)
    with FleetLinks(fleet) as fl:
        print(f"connecting to {len(fleet.vehicles)} vehicle(s)")
        if not _print_results(fl.connect(args.heartbeat_timeout), "heartbeat"):
            return 3
        starts = _telemetry_starts(fl)
        from .planning import plan_fleet

        fp = plan_fleet(fleet, args.map, starts)
        _print_plan(fp)
        if args.export:
            for p in write_files(fp.missions, args.export, "plan", map_fence(fleet)):
                print(f"wrote {p}")
        print("uploading and verifying")
        t0 = time.monotonic()
        results = fl.upload_and_verify(fp.missions, progress=_progress)
        ok = _print_results(results, "holds the verified mission")
        print(f"upload and verify: {time.monotonic() - t0:.2f} s")
        if not ok:
            return 4
        if args.start:
            t_start, res = fl.start(fp.missions)
            ok = _print_results(res, "started")
            print(f"common start time (vehicle clock, UTC): {time.strftime('%H:%M:%S', time.gmtime(t_start))}")
            return 0 if ok else 5
    return 0


def _telemetry_starts(fl: FleetLinks) -> dict:
    starts = {}
    for v in fl.fleet.vehicles:
        if v.start is None:
            tel = fl.links[v.name].telemetry
            deadline = time.monotonic() + 5.0
            while tel.lat_deg is None and time.monotonic() < deadline:
                time.sleep(0.05)
            if tel.lat_deg is None:
                raise GcsError(f"vehicle {v.name!r} ({v.url}): start is 'telemetry' but no position arrived")
            starts[v.name] = tuple(float(c) for c in fl.fleet.geo.to_map(tel.lat_deg, tel.lon_deg))
    return starts


def _print_plan(fp) -> None:
    s = fp.solution
    print(f"plan: {s.status}, {len(s.paths)} UAVs, planning time {s.planning_time_s:.3f} s, "
          f"sum of arrival times {s.sum_of_arrival_times_s:.2f} s")
    print(f"verifier: minimum separation {fp.report.min_separation_m:.3f} m (d_min {fp.task.d_min_m} m); "
          f"as encoded in the missions {fp.encoded_min_separation_m:.3f} m")


def cmd_export(args) -> int:
    fleet = load_fleet(args.fleet)
    from .planning import plan_fleet

    fp = plan_fleet(fleet, args.map)
    _print_plan(fp)
    for p in write_files(fp.missions, args.out, args.format, map_fence(fleet) if args.format == "plan" else None):
        print(f"wrote {p}")
    return 0


def cmd_status(args) -> int:
    if args.daemon:
        return _via_daemon(args, [("GET", "/vehicles", "vehicles")])
    fleet = load_fleet(args.fleet)
    with FleetLinks(fleet) as fl:
        results = fl.connect(args.heartbeat_timeout)
        for v in fleet.vehicles:
            r = results[v.name]
            if not r.ok:
                print(f"  {v.name}: LOST: {r.error}")
                continue
            t = fl.links[v.name].telemetry
            time.sleep(0.3)
            mode = {0: "STABILIZE", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND"}.get(t.mode, t.mode)
            print(f"  {v.name}: mode {mode}, {'armed' if t.armed else 'disarmed'}, "
                  f"alt {t.alt_rel_m if t.alt_rel_m is not None else float('nan'):.2f} m, mission item {t.mission_seq}")
        return 0 if all(r.ok for r in results.values()) else 3


def cmd_abort(args) -> int:
    if args.daemon:
        return _via_daemon(args, [("POST", f"/abort?mode={'rtl' if args.rtl else 'loiter'}", "abort")])
    fleet = load_fleet(args.fleet)
    with FleetLinks(fleet) as fl:
        fl.connect(args.heartbeat_timeout)
        ok = _print_results(fl.abort(RTL if args.rtl else LOITER), "RTL" if args.rtl else "LOITER")
        return 0 if ok else 5


def cmd_start(args) -> int:
    """Start vehicles that already hold their missions (read back, T0 refreshed)."""
    if args.daemon:
        return _via_daemon(args, [("POST", "/start", "start")])
    fleet = load_fleet(args.fleet)
    from mission_io.items import Mission

    from . import protocol

    with FleetLinks(fleet) as fl:
        if not _print_results(fl.connect(args.heartbeat_timeout), "heartbeat"):
            return 3
        missions = {}
        for v in fleet.vehicles:
            items = protocol.download(fl.links[v.name])
            if len(items) < 2:
                print(f"  {v.name}: FAILED: holds no mission (upload first: gcs plan-and-upload)")
                return 4
            home = items[0]
            missions[v.name] = Mission(v.name, items, home.lat_deg, home.lon_deg, home.z)
        t0, res = fl.start(missions)
        ok = _print_results(res, "started")
        return 0 if ok else 5


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gcs", description="LRCG ground station")
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="command", required=True)

    def fleet_cmd(name, help_, func):
        c = sub.add_parser(name, help=help_)
        c.add_argument("--fleet", type=Path, required=True)
        c.add_argument("--heartbeat-timeout", type=float, default=10.0)
        c.set_defaults(func=func)
        return c

    c = fleet_cmd("plan-and-upload", "plan, upload and verify every mission; optionally start", cmd_plan_and_upload)
    c.add_argument("--map", type=Path, default=None, help="use this map instead of the fleet file's")
    c.add_argument("--export", type=Path, default=None, help="also write the .plan files here")
    c.add_argument("--start", action="store_true", help="take off and start all vehicles on one clock")
    c = sub.add_parser("export", help="plan and write mission files, no vehicles needed")
    c.add_argument("--fleet", type=Path, required=True)
    c.add_argument("--map", type=Path, default=None)
    c.add_argument("--format", choices=("plan", "waypoints"), default="plan")
    c.add_argument("--out", type=Path, required=True)
    c.set_defaults(func=cmd_export)
    fleet_cmd("status", "mode, arming, altitude and mission item of every vehicle", cmd_status)
    fleet_cmd("start", "start vehicles that hold their missions, together", cmd_start)
    c = fleet_cmd("abort", "every vehicle to LOITER (or RTL) at once", cmd_abort)
    c.add_argument("--rtl", action="store_true")
    c = fleet_cmd("daemon", "keep the links and serve the JSON HTTP API", cmd_daemon)
    c.add_argument("--host", default="127.0.0.1")
    c.add_argument("--port", type=int, default=8765)
    c.add_argument("--token", default=None, help="required when binding to a non-loopback address")
    for name in ("status", "start", "abort", "plan-and-upload"):
        sub.choices[name].add_argument("--daemon", default=None, metavar="URL",
                                       help="talk to a running gcs daemon instead of the vehicles")
        sub.choices[name].add_argument("--token", default=None)
    c = sub.add_parser("demo", help="the whole loop against the built-in simulator, on the bundled defaults")
    c.add_argument("--out", type=Path, default=Path("gcs-demo"))
    c.add_argument("--speedup", type=float, default=5.0)
    c.set_defaults(func=lambda a: __import__("gcs.demo", fromlist=["run"]).run(a))
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        return args.func(args)
    except (GcsError, MissionFormatError, PlannerError, OSError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
