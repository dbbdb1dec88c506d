"""``gcs``: plan-and-upload, export, upload, start, status, abort, daemon, demo.

Every error is one line naming what was wrong (vehicle and endpoint, the mission result, the
fleet file and key, why planning failed) and a non-zero exit code; no tracebacks for bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from planner.cli import HelpFormatter, quiet_on_closed_pipe
from planner.errors import PlannerError

from .errors import GcsError
from .timeouts import HEARTBEAT_TIMEOUT_S


def _lazy(module: str, name: str):
    """``module.name`` (a function or class), imported at its first call: ``gcs --help``, a typo
    and a bad input file import no numba, scipy, OpenCV or MAVLink links (issue 24)."""
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    return call


map_fence = _lazy("mission_io.convert", "map_fence")
write_files = _lazy("mission_io.convert", "write_files")
load_fleet = _lazy("mission_io.fleet", "load_fleet")
describe_start = _lazy("mission_io.start", "describe_start")
parse_start_at = _lazy("mission_io.start", "parse_start_at")
start_delay_arg = _lazy("mission_io.start", "start_delay_arg")
plan_identity = _lazy("mission_io.mission_set", "plan_identity")
FleetService = _lazy("gcs.service", "FleetService")  # made by a call (annotations only name it)


def _print_results(results, what: str) -> bool:
    ok = True
    for name, r in results.items():
        if r.ok:
            print(f"  {name}: {what} ({r.seconds:.2f} s)")
        else:
            ok = False
            print(f"  {name}: FAILED: {r.error}")
    return ok


_printed: set[str] = set()


def _progress(name: str, k: int, n: int) -> None:
    """One line per vehicle when its last item has gone out (called from upload threads)."""
    if k == n and name not in _printed:
        _printed.add(name)
        print(f"  {name}: {n}/{n} items sent\n", end="", flush=True)


def cmd_daemon(args) -> int:
    from .daemon import read_token, serve

    return serve(load_fleet(args.fleet), args.host, args.port, read_token(args.token_file), args.heartbeat_timeout,
                 args.tlog_dir, args.allow_host or ())


def _allowed_host(text: str):
    """``--allow-host``'s value, checked (``gcs.web.access.parse_allowed_host``)."""
    from .web.access import parse_allowed_host

    try:
        return parse_allowed_host(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _NoTokenArgument(argparse.Action):
    """``--token`` is refused: a command line is visible to every user of the machine (``ps``)."""

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error("--token is not taken on the command line (ps shows it to every user): set GCS_DAEMON_TOKEN "
                     "or give --token-file FILE")


#: exit codes of a job or call that a vehicle failed (as without the daemon); bad input is 2
_DAEMON_FAILED = {"plan": 2, "upload": 4, "start": 5, "abort": 5, "vehicles": 3}


def _print_result(result) -> None:
    vehicles = result.get("vehicles") if isinstance(result, dict) else None
    for k, v in result.items():
        if k == "kind" or (k == "vehicles" and isinstance(vehicles, dict)):
            continue
        print(f"  {k}: {v}")
    if isinstance(vehicles, dict):
        for name, r in vehicles.items():
            print(f"  {name}: " + ("ok" if r.get("ok") else f"FAILED: {r.get('error')}") + f" ({r.get('seconds')} s)")


def _job_lines(job: dict, last: dict) -> list[str]:
    """What changed in a job's progress since ``last`` (updated), as lines to print."""
    from .jobs import JobKind

    p, kind = job["progress"], JobKind(job["kind"])
    if kind is JobKind.PLAN:  # every stage passed since the last answer, the newest with its detail
        stages = p.get("stages", [])
        new = stages[len(last.get("stages", [])):]
        last["stages"] = stages
        return [f"  planning: {s}" + (f" ({p['detail']})" if p.get("detail") and k == len(new) - 1 else "")
                for k, s in enumerate(new)]
    if kind is JobKind.UPLOAD:
        line = "  upload: " + ", ".join(f"{n} {v['items_sent']}/{v['items']} {v['state']}"
                                        for n, v in p.get("vehicles", {}).items())
        if line == last.get("line"):
            return []
        last["line"] = line
        return [line]
    messages = p.get("messages", [])  # a flight: what it said, its state, and its clock every 2 s
    lines = [f"  {text}" for text in messages[len(last.get("messages", [])):]]
    last["messages"] = messages
    f, now = p.get("flight") or {}, time.monotonic()
    line = f"  flight: {p['stage']}"
    clock = "" if f.get("tau_s") is None else f", fleet clock {f['tau_s']:.1f} s at rate {f['rate']:.2f}"
    if line != last.get("line") or (clock and now - last.get("at", 0.0) > 2.0):
        last.update(line=line, at=now)
        lines.append(line + clock)
    return lines


HOLD_SAID = "HOLD: the fleet clock stops, every vehicle brakes on its path; Ctrl-C again lands everyone in place"
ABORT_SAID = "ABORT: holding, then landing in place"


@contextlib.contextmanager
def _ctrl_c_holds():
    """SIGINT raises KeyboardInterrupt (the hold) while the CLI is attached to a flight, even
    when the process started with SIGINT ignored, as a shell starts a background job: a hold
    asked for by Ctrl-C or ``kill -INT`` must never be dropped."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _follow(args, job: dict, token, label: str) -> dict:
    """Follow a job until it ends, printing its progress; during a flight Ctrl-C holds the
    fleet and a second Ctrl-C aborts (lands everyone in place), as without the daemon."""
    from .daemon import call, follow_job

    last: dict = {}

    def show(j):
        for line in _job_lines(j, last):
            print(line, flush=True)
    with _ctrl_c_holds() if label == "start" else contextlib.nullcontext():
        interrupts = 0
        while True:
            try:
                return follow_job(args.daemon, job, token, show)
            except KeyboardInterrupt:
                if label != "start":
                    raise
                interrupts += 1
                try:
                    if interrupts == 1:
                        call(args.daemon, "POST", "/hold", token)
                        print(HOLD_SAID, flush=True)
                    else:
                        call(args.daemon, "POST", "/abort", token)
                        print(ABORT_SAID, flush=True)
                except GcsError as exc:
                    print(f"  {exc}", flush=True)
                    if interrupts == 1:
                        call(args.daemon, "POST", "/abort", token)
                        print(ABORT_SAID, flush=True)


def _via_daemon(args, steps) -> int:
    """Run CLI steps against a daemon: steps are (method, path, label). Plan, upload and start
    answer with a job, followed (``GET /jobs/{id}``) until it ends, its progress printed. The
    token comes from $GCS_DAEMON_TOKEN or --token-file, as for the daemon."""
    from .daemon import DaemonRefused, call, read_token
    from .jobs import JobState

    token = read_token(args.token_file)
    for method, path, label in steps:
        try:
            result = call(args.daemon, method, path, token)
        except DaemonRefused as exc:
            if exc.status_code != 502:
                raise  # bad input, conflict, unknown: one line, exit 2
            print(f"{label} FAILED: {exc}")
            return _DAEMON_FAILED.get(label, 4)
        if isinstance(result, dict) and "job" in result and "progress" in result:
            print(f"{label}: job {result['job']}", flush=True)
            job = _follow(args, result, token, label)
            if JobState(job["state"]) is JobState.FAILED:
                err = job["error"]
                print(f"{label} FAILED ({err['status_code']}): {err['detail']}")
                code = 2 if err["status_code"] in (400, 404, 409, 422) else _DAEMON_FAILED.get(label, 4)
                if label == "start":  # the daemon's verdict of its flight (``GroundStation.do_start``)
                    return _daemon_verdict(err["detail"], code)
                return code
            result = job["result"]
        print(f"{label}:")
        _print_result(result)
        if label == "start":
            return _daemon_verdict(None, 0)
    return 0


def _daemon_verdict(detail: str | None, code: int) -> int:
    """The verdict line of a flight the daemon flew: its start job's error (the daemon's verdict
    line, or why the flight failed), or FLIGHT OK."""
    from .verdict import exit_code_of, say_line

    line = "FLIGHT OK" if detail is None else "FLIGHT FAILED: " + detail.removeprefix("FLIGHT FAILED: ")
    say_line(line)
    return exit_code_of(line) if detail is None or detail.startswith("FLIGHT FAILED: ") else code


def cmd_plan_and_upload(args) -> int:
    if args.daemon:
        steps = [("POST", "/plan", "plan"), ("POST", "/upload", "upload")]
        return _via_daemon(args, steps + ([("POST", "/start", "start")] if args.start else []))
    fleet = load_fleet(args.fleet)
    with FleetService(fleet, args.tlog_dir) as service:
        print(f"connecting to {len(fleet.vehicles)} vehicle(s)")
        if not _print_results(service.connect(args.heartbeat_timeout), "heartbeat"):
            return 3
        fp = _plan_with_progress(service.make_plan, args.map, service.telemetry_starts())
        _print_plan(fp)
        # the fleet clock flies GUIDED (--start, gcs start): these missions carry no start NAV_DELAY
        print(NO_START_SAID)
        if args.export:
            identity = plan_identity(fp.solution, fleet, fp.start_utc_s, fp.start_delay_s)
            for p in write_files(fp.missions, args.export, "plan", map_fence(fleet), identity):
                print(f"wrote {p}")
        print("uploading and verifying")
        t0 = time.monotonic()
        results = service.upload(progress=_progress)
        ok = _print_results(results, "holds the verified mission")
        print(f"upload and verify: {time.monotonic() - t0:.2f} s")
        if not ok:
            return 4
        if args.start:
            return _fly(service)
    return 0


#: what plan-and-upload writes of a start (it takes none: ``plan_fleet`` writes none unless asked)
NO_START_SAID = ("start: none in the missions (no start NAV_DELAY): --start and gcs start fly them on the fleet "
                 "clock; flown in AUTO by hand each vehicle begins its path once it has taken off (for a common "
                 "start in AUTO, write files with gcs export --start-at HH:MM:SS or --start-delay S)")


def _fly(service) -> int:
    """Fly the service's plan and stay attached until every vehicle has landed or hovers at its
    goal. Ctrl-C holds the fleet (every vehicle stops on its path); a second Ctrl-C lands
    everyone in place."""
    from .demo import print_report, progress_line

    fp = service.plan
    flight = service.new_flight(say=lambda text: print(text, flush=True))
    outcome: dict = {}
    done = threading.Event()  # not Thread.join: a KeyboardInterrupt inside join() can leave is_alive() False

    def work():
        try:
            outcome["failed"] = service.fly(progress=lambda snap: print(progress_line(snap), flush=True))
        finally:
            done.set()

    with _ctrl_c_holds():
        threading.Thread(target=work, name="flight", daemon=True).start()
        interrupts = 0
        while not done.is_set():
            try:
                done.wait(0.2)
            except KeyboardInterrupt:
                interrupts += 1
                if interrupts == 1:
                    flight.hold()
                    print(HOLD_SAID, flush=True)
                else:
                    flight.abort()
                    print(ABORT_SAID, flush=True)
    failed = outcome.get("failed")
    if failed is not None:
        print(f"flight {flight.state.value}: {failed}")
        from .preflight import Check

        if Check.MISSION in failed.checks:  # on board, but not this plan's (another seed, map)
            print(f"the missions on board are not this plan's: upload it first: gcs plan-and-upload --fleet "
                  f"{service.fleet.source}")
    print_report(flight, fp)
    return _telemetry_verdict(service.judge())


def _telemetry_verdict(verdict) -> int:
    """What every vehicle's telemetry showed of the flight (``FleetService.judge``: judged by
    ``planner.verify``), and the verdict line, last (``gcs.verdict``); returns its exit code (0, 5
    not finished, 6 a violation)."""
    from .verdict import describe_judged, print_verdict

    if verdict.report is not None:
        print(describe_judged(verdict.report, "seen in telemetry (judged by planner.verify)"))
    print_verdict(verdict, lambda text: print(text, flush=True))
    return verdict.exit_code


def _flies(args) -> bool:
    return args.command in ("start", "demo") or (args.command == "plan-and-upload" and getattr(args, "start", False))


def _plan_with_progress(plan, *args, **kwargs):
    """``plan`` (``plan_fleet``, ``FleetService.make_plan``) with the planner's stage line on a
    terminal (stderr); silent off a terminal."""
    from planner.plan_cli import TerminalProgress

    progress = TerminalProgress()
    try:
        return plan(*args, progress=progress, **kwargs)
    finally:
        progress.close()


def _print_plan(fp) -> None:
    s = fp.solution
    print(f"plan: {s.status}, {len(s.paths)} UAVs, planning time {s.planning_time_s:.3f} s, "
          f"sum of arrival times {s.sum_of_arrival_times_s:.2f} s ({fp.rounds} round(s))")
    print(f"verifier: plan {fp.report.min_separation_m:.3f} m apart; flyable trajectories "
          f"{fp.flyable_report.min_separation_m:.3f} m (must keep d_min + 2 x {fp.margin_m} m); missions as encoded "
          f"{fp.encoded_min_separation_m:.3f} m, {'verified' if fp.mission_report.ok else fp.mission_report.summary()} "
          f"(d_min {fp.task.d_min_m} m)")


def cmd_export(args) -> int:
    fleet = load_fleet(args.fleet)
    from .planning import plan_fleet

    start_utc_s = parse_start_at(args.start_at) if args.start_at else None
    fp = _plan_with_progress(plan_fleet, fleet, args.map, start_utc_s=start_utc_s, start_delay_s=args.start_delay)
    _print_plan(fp)
    for p in write_files(fp.missions, args.out, args.format, map_fence(fleet) if args.format == "plan" else None,
                         plan_identity(fp.solution, fleet, fp.start_utc_s, fp.start_delay_s)):
        print(f"wrote {p}")
    print(describe_start(fp.start_utc_s, fp.start_delay_s))
    return 0


def cmd_upload(args) -> int:
    """Upload edited .plan files (one per vehicle, named after it) once the verifier has judged
    them, as encoded, against the fleet's task; refused with the reason when they fail it, and
    refused at once when the folder's files are not all of one exported set (its manifest)."""
    from mission_io.build import describe_starts
    from mission_io.mission_set import read_set
    from planner.maps.mapio import load_map

    fleet = load_fleet(args.fleet)
    mission_set = read_set(args.plan_dir, fleet, "plan", edited=args.edited)
    print(mission_set.describe())
    missions = mission_set.missions
    starts_differ = describe_starts(missions)
    if starts_differ:
        print(f"{starts_differ}; judged with these offsets (vehicles taking off together)")
    grid = load_map(args.map or fleet.map_path)
    with FleetService(fleet) as service:
        starts = None
        if any(v.start is None for v in fleet.vehicles):  # starts from telemetry: connect first
            if not _print_results(service.connect(args.heartbeat_timeout), "heartbeat"):
                return 3
            starts = service.telemetry_starts()
        task, report = service.judge_missions(missions, grid, starts)
        if not report.ok:
            print(f"upload refused: the missions in {args.plan_dir} do not keep the fleet's task "
                  f"(d_min {task.d_min_m} m, UAV radius {task.uav_radius_m} m, speed {task.speed_m_s} m/s): "
                  f"{report.summary()}")
            return 4
        print(f"verifier: the missions in {args.plan_dir} keep the task: {report.min_separation_m:.3f} m apart "
              f"at the closest (d_min {task.d_min_m} m)")
        if starts is None:
            print(f"connecting to {len(fleet.vehicles)} vehicle(s)")
            if not _print_results(service.connect(args.heartbeat_timeout), "heartbeat"):
                return 3
        print("uploading and verifying")
        t0 = time.monotonic()
        ok = _print_results(service.upload_missions(missions, progress=_progress), "holds the verified mission")
        print(f"upload and verify: {time.monotonic() - t0:.2f} s")
        return 0 if ok else 4


def _status_rows_from_links(fleet, args) -> list[dict]:
    with FleetService(fleet, hold=False) as service:  # not held: it only reads (``_status_rows_of_holder``)
        results = service.connect(args.heartbeat_timeout)
        time.sleep(1.5)  # the streams the links asked for
        on_board = service.missions_on_board() if any(r.ok for r in results.values()) else {}
        return [service.status_row(n, results[n], on_board) for n in service.names]


#: the keys of a status row the daemon's ``GET /vehicles`` does not give (null there)
_ROW_KEYS = ("system_status", "lat_deg", "lon_deg", "heading_deg", "ground_speed_m_s", "start_distance_m", "gps_fix_name",
             "battery_v", "ekf_ok", "ekf_flags", "ready_to_arm", "mission_items", "mission_on_board", "plan_mission_items")


def _status_rows_from_daemon(args) -> list[dict]:
    """The daemon's GET /vehicles as status rows: each vehicle's ``status`` (the row this command
    makes from its own links, made by the daemon's) with the daemon's link state and, during its
    flight, the schedule error."""
    from .daemon import call, read_token

    rows = []
    for v in call(args.daemon, "GET", "/vehicles", read_token(args.token_file)):
        row = {**dict.fromkeys(_ROW_KEYS), **(v.get("status") or {"name": v["name"]})}
        row.update(state=v["state"], connected=v["connected"], error=v["error"], heartbeat_age_s=v["heartbeat_age_s"],
                   schedule_error_m=v.get("schedule_error_m"))
        rows.append(row)
    return rows


def _known(value, text: str, unknown: str | None = None) -> str | None:
    """``text`` (formatted with the value) if the value is known, else ``unknown`` (None: left out)."""
    return unknown if value is None else text.format(value)


def _status_line(row: dict) -> str:
    """One vehicle on one line: what it is doing, where it is, whether it can fly, its mission."""
    if not row["connected"]:
        return f"  {row['name']}: {row['state'].upper()}: {row['error']}"
    get = row.get
    if row["x_m"] is None:
        pos = "no position"
        if row["gps_fix"] is None and row["signing"] is None:  # heartbeats, but none of the streams we asked for
            pos += " (no telemetry: the vehicle ignores our requests; with signing, are its key and clock ours?)"
    else:
        pos = f"at ({row['x_m']:.2f}, {row['y_m']:.2f}) m"
        pos += _known(get("start_distance_m"), ", {:.2f} m from its start", "")
    ready = {True: "ready to arm", False: "NOT ready to arm", None: None}[get("ready_to_arm")]
    mission = _known(row["mission_item"], "mission item {}", "no mission item yet")
    if get("mission_items") is not None:
        mission += f" of {get('mission_items')}"
    if (get("mission_on_board") or "").startswith("holds no mission"):
        mission = get("mission_on_board")  # not "item 0 of 0"
    elif get("plan_mission_items") is not None:
        mission += f" (holds the plan's {get('plan_mission_items')} items, verified)"
    elif get("mission_on_board"):
        mission += f" ({get('mission_on_board')})"
    battery = _known(row["battery_pct"], "battery {} %", "battery not reported")
    battery += _known(get("battery_v"), " {:.2f} V", "")
    parts = [row["state"], str(row["mode"]), "armed" if row["armed"] else "disarmed", get("system_status"), pos,
             _known(row["alt_rel_m"], "alt {:.2f} m", "no altitude yet"), _known(get("heading_deg"), "heading {:.0f} deg"),
             _known(get("ground_speed_m_s"), "{:.2f} m/s"),
             f"{get('gps_fix_name') or 'no GPS report'}" + _known(row["satellites"], " ({} sats)", ""),
             {True: "EKF ok", False: "EKF NOT ok", None: None}[get("ekf_ok")], ready, battery, mission,
             _known(row["heartbeat_age_s"], "heartbeat {} s ago", "no heartbeat")]
    sched = "" if row["schedule_error_m"] is None else f", {row['schedule_error_m']:.2f} m off its schedule"
    sched += "" if row["signing"] is None else f"; {row['signing']}"
    return f"  {row['name']}: " + ", ".join(p for p in parts if p) + sched


def _status_rows_of_holder(fleet) -> list[dict] | None:
    """While another ground station holds the fleet, its published view of the vehicles (opening
    links of our own would take its telemetry: a vehicle answers whoever spoke last)."""
    from .fleet_lock import holder_of, published_status

    holder = holder_of(fleet)
    if holder is None:
        return None
    published = published_status(holder)
    if published is None:
        raise GcsError(f"the fleet is held by another ground station: {holder.describe()}; it publishes no status "
                       f"(status would take its telemetry): ask it, or its daemon with --daemon URL")
    rows, age_s = published
    print(f"the fleet is held by {holder.describe()}: its view of the vehicles, {age_s:.1f} s old", file=sys.stderr)
    return rows


def cmd_status(args) -> int:
    import json

    if args.daemon:
        rows = _status_rows_from_daemon(args)
    else:
        fleet = load_fleet(args.fleet)
        rows = _status_rows_of_holder(fleet)
        if rows is None:
            rows = _status_rows_from_links(fleet, args)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for row in rows:
            print(_status_line(row))
    return 0 if all(r["connected"] for r in rows) else 3


def cmd_abort(args) -> int:
    """Every vehicle stops where it is and lands in place (the autopilot's RTL would fly a
    straight, unplanned line through the clutter: never used)."""
    if args.daemon:
        return _via_daemon(args, [("POST", "/abort", "abort")])
    fleet = load_fleet(args.fleet)
    from .fleet_lock import holder_of

    holder = holder_of(fleet)
    if holder is not None:  # an abort is never refused: landing in place is the safe end of any step
        print(f"note: the fleet is held by {holder.describe()}: landing every vehicle anyway (it will see "
              f"them land and end its flight)", flush=True)
    with FleetService(fleet, hold=False) as service:  # never refused: not held
        service.connect(args.heartbeat_timeout)
        time.sleep(1.0)  # the streams the links asked for (altitude, velocity)
        results = service.land(landed_timeout_s=args.land_timeout)
        for name, r in results.items():  # each confirmed by the vehicle's own HEARTBEAT, or why not
            print(f"  {name}: {r.detail if r.ok else r.error}", flush=True)
        bad = [n for n, r in results.items() if not r.ok]
        print(f"abort: {len(results) - len(bad)}/{len(results)} confirmed"
              + (f"; NOT CONFIRMED: {', '.join(bad)}" if bad else ""))
        return 5 if bad else 0


def cmd_start(args) -> int:
    """Fly vehicles that already hold the fleet's missions: the plan is made again (same seed,
    same plan) and each vehicle's mission is checked against it before anybody arms."""
    if args.daemon:
        return _via_daemon(args, [("POST", "/start", "start")])
    fleet = load_fleet(args.fleet)
    with FleetService(fleet, args.tlog_dir) as service:
        if not _print_results(service.connect(args.heartbeat_timeout), "heartbeat"):
            return 3
        starts = service.telemetry_starts()
        if not _missions_could_be_the_fleets(service, starts, args.fleet):
            return 4
        _print_plan(service.make_plan(args.map, starts))
        return _fly(service)


def _missions_could_be_the_fleets(service, starts: dict | None, fleet_path) -> bool:
    """Before the plan is made again (tens of seconds): every vehicle's mission, downloaded, could
    be this fleet's (``operations.mission_problem``); else the vehicles that hold none or another
    are named, with the command that uploads them, and nothing is planned or armed."""
    problems = {n: why for n, why in service.missions_on_board(starts).items() if why}
    if not problems:
        print(f"missions on board: each of the {len(service.names)} takes off at its start and ends at its goal (compared "
              "item by item with the plan before anybody arms)", flush=True)
        return True
    for name, why in problems.items():
        print(f"  {name}: {why}")
    print(f"start refused, nothing planned or armed: {', '.join(problems)} "
          f"{'holds' if len(problems) == 1 else 'hold'} no mission of this fleet; upload them first: "
          f"gcs plan-and-upload --fleet {fleet_path}")
    return False


def _vehicle_list(text: str) -> list[str]:
    """``uav3, uav5`` -> ["uav3", "uav5"] (names are checked against the fleet where used)."""
    return [n.strip() for n in text.split(",") if n.strip()]


def build_parser() -> argparse.ArgumentParser:
    fmt = HelpFormatter
    p = argparse.ArgumentParser(prog="gcs", description="LRCG ground station", formatter_class=fmt)
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="log what the GCS does (planning stages, links); -vv also every slowing of the fleet clock")
    sub = p.add_subparsers(dest="command", required=True)
    fleet_help = "fleet.toml: map, geodetic origin, planner parameters, vehicles and their endpoints"
    map_help = "use this map (ROS .yaml or Moving AI .map) instead of the fleet file's"
    tlog_help = "record every vehicle's MAVLink traffic (both directions) as DIR/VEHICLE.tlog; none unless given"

    def fleet_cmd(name, help_, func):
        c = sub.add_parser(name, help=help_, description=help_, formatter_class=fmt)
        c.add_argument("--fleet", type=Path, required=True, help=fleet_help)
        c.add_argument("--heartbeat-timeout", type=float, default=HEARTBEAT_TIMEOUT_S, metavar="S",
                       help="seconds to wait for every vehicle's first heartbeat")
        c.set_defaults(func=func)
        return c

    c = fleet_cmd("plan-and-upload", "plan, upload and verify every mission; optionally start", cmd_plan_and_upload)
    c.add_argument("--map", type=Path, default=None, help=map_help)
    c.add_argument("--tlog-dir", type=Path, default=None, metavar="DIR", help=tlog_help)
    c.add_argument("--export", type=Path, default=None, metavar="DIR", help="also write the .plan files here")
    c.add_argument("--start", action="store_true",
                   help="then check, arm, take off and fly every vehicle on one fleet clock (Ctrl-C holds)")
    c = sub.add_parser("export", help="plan and write mission files, no vehicles needed", formatter_class=fmt,
                       description="Plan and write one mission file per vehicle; no vehicles needed. Without "
                                   "--start-at or --start-delay the missions have no common start.")
    c.add_argument("--fleet", type=Path, required=True, help=fleet_help)
    c.add_argument("--map", type=Path, default=None, help=map_help)
    c.add_argument("--format", choices=("plan", "waypoints"), default="plan",
                   help="QGroundControl .plan (JSON, with the map's geofence) or MAVLink .waypoints (WPL 110)")
    c.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the files, one per vehicle")
    start = c.add_mutually_exclusive_group()
    start.add_argument("--start-at", default=None, metavar="HH:MM:SS",
                       help="common start: every mission waits after take-off until this UTC time of day (the next "
                            "one from now); none unless given")
    start.add_argument("--start-delay", type=start_delay_arg, default=None, metavar="S",
                       help="start: every mission waits S seconds after its own take-off; none unless given")
    c.set_defaults(func=cmd_export)
    c = fleet_cmd("upload", "check edited .plan files with the verifier against the fleet, then upload and verify "
                            "them", cmd_upload)
    c.add_argument("--plan-dir", type=Path, required=True, metavar="DIR",
                   help="folder with one VEHICLE.plan per vehicle of the fleet and the mission-set.json that gcs "
                        "export writes beside them")
    c.add_argument("--edited", type=_vehicle_list, default=[], metavar="V1,V2",
                   help="vehicles whose files were edited (or made) by hand after the export: uploaded although "
                        "their sha256 is not the manifest's (a warning names them); still judged by the verifier")
    c.add_argument("--map", type=Path, default=None, help=map_help)
    c = fleet_cmd("status", "mode, arming, position, GPS, battery, link age and mission item of every vehicle",
                  cmd_status)
    c.add_argument("--json", action="store_true", help="one JSON list instead of lines")
    c = fleet_cmd("start", "fly vehicles that hold the fleet's missions, on one fleet clock (Ctrl-C holds)", cmd_start)
    c.add_argument("--map", type=Path, default=None, help=map_help)
    c.add_argument("--tlog-dir", type=Path, default=None, metavar="DIR", help=tlog_help)
    c = fleet_cmd("abort", "every vehicle stops where it is and lands in place, each confirmed from its own "
                           "HEARTBEAT (LAND, then disarmed)", cmd_abort)
    c.add_argument("--land-timeout", type=float, default=60.0, metavar="S",
                   help="vehicle seconds to wait for each vehicle to land and disarm after its LAND was seen")
    c = fleet_cmd("daemon", "keep the links and serve the JSON HTTP API", cmd_daemon)
    c.description += (". It answers only requests whose Host header names it (a web page re-pointed at this "
                      "machine by DNS rebinding is refused, 421): on loopback 127.0.0.1, localhost and [::1], "
                      "else the address it listens on, with or without the port; add names with --allow-host.")
    c.add_argument("--host", default="127.0.0.1", help="address to listen on")
    c.add_argument("--allow-host", action="append", default=None, type=_allowed_host, metavar="NAME[:PORT]",
                   help="also answer requests whose Host is NAME (with or without the daemon's port; with :PORT only "
                        "that port, e.g. an ssh tunnel's local end); repeatable. A host name or IP address, no "
                        "wildcards")
    c.add_argument("--port", type=int, default=8765, help="TCP port to listen on")
    c.add_argument("--tlog-dir", type=Path, default=None, metavar="DIR", help=tlog_help)
    token_file_help = ("read the bearer token from this file (else $GCS_DAEMON_TOKEN); required when binding to a "
                       "non-loopback address")
    c.add_argument("--token-file", type=Path, default=None, metavar="FILE", help=token_file_help)
    c.add_argument("--token", action=_NoTokenArgument, help=argparse.SUPPRESS)
    for name in ("status", "start", "abort", "plan-and-upload"):
        sub.choices[name].add_argument("--daemon", default=None, metavar="URL",
                                       help="talk to a running gcs daemon (e.g. http://127.0.0.1:8765) instead of "
                                            "the vehicles")
        sub.choices[name].add_argument("--token-file", type=Path, default=None, metavar="FILE",
                                       help="the daemon's bearer token, read from this file (else $GCS_DAEMON_TOKEN)")
        sub.choices[name].add_argument("--token", action=_NoTokenArgument, help=argparse.SUPPRESS)
    c = sub.add_parser("demo", help="the whole loop against the built-in simulator, on the bundled defaults",
                       formatter_class=fmt)
    c.add_argument("--out", type=Path, default=Path("gcs-demo"), metavar="DIR",
                   help="folder for the .plan files, flight logs and paths.png")
    c.add_argument("--speedup", type=float, default=5.0,
                   help="simulated seconds per real second")
    c.add_argument("--fleet", type=Path, default=None,
                   help="fly this fleet file's task instead of the bundled 8-UAV one (its urls are ignored)")
    c.add_argument("--view", action="store_true",
                   help="serve the live map on a free loopback port and print its URL (open it in a browser)")
    c.add_argument("--view-wait", type=float, default=30.0, metavar="S",
                   help="with --view: seconds the flight waits for a browser to open the page")
    c.set_defaults(func=lambda a: __import__("gcs.demo", fromlist=["run"]).run(a))
    return p


#: how long a thread may hold the GIL before a waiting one gets it (Python's default: 5 ms). The
#: supervisor shares the process with a link thread per vehicle; at 5 ms they waited for each
#: other in turn. Measured with `gcs demo`'s simulator still in the same process (8 UAVs, 5x): the
#: fleet held off its trajectory in 5 of 5 flights at 5 ms (21.5-27.6 s for the 18.9 s plan), in 1
#: of 13 at 1 ms (19.1-21.2 s)
SWITCH_INTERVAL_S = 0.001


def main(argv=None) -> int:
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(name)s: %(message)s")
    if args.verbose >= 2:
        logging.getLogger("gcs").setLevel(logging.DEBUG)  # the GCS's own detail, not its libraries'
    logging.getLogger("pymavlink").setLevel(logging.WARNING)  # its INFO is per packet ("new stream")
    return quiet_on_closed_pipe(lambda: _run(args))


#: commands that read the fleet's map (--map, else the fleet file's), with the Moving AI resolution
#: they read it with (``plan_fleet``'s default; ``upload`` gives none)
_MAP_COMMANDS = {"plan-and-upload": 0.5, "export": 0.5, "upload": None, "start": 0.5, "demo": 0.5}


#: output folders a command writes, by command: (attribute, option), checked before planning
_OUT_FOLDERS = {"export": ("out", "--out"), "plan-and-upload": ("export", "--export"), "demo": ("out", "--out")}


def out_folder_problem(path: Path) -> str | None:
    """Why ``path`` cannot be made or written as a folder (one phrase naming the path at fault), or
    None. Nothing is made: the nearest part that exists must be a folder this user may write in."""
    import os

    path = Path(path)
    if path.exists() and not path.is_dir():
        return f"{path} is not a folder"
    at = path
    while not at.exists():  # the nearest existing ancestor is where the folder would be made
        if at.parent == at:
            break
        at = at.parent
    if not at.is_dir():
        return f"{at} is not a folder (so {path} cannot be made)"
    if not os.access(at, os.W_OK | os.X_OK):
        return f"no permission to write in {at}" + ("" if at == path else f" (to make {path})")
    return None


def _check_out_folder(args) -> None:
    attr, option = _OUT_FOLDERS.get(args.command, (None, None))
    path = getattr(args, attr, None) if attr else None
    why = None if path is None else out_folder_problem(path)
    if why:
        raise GcsError(f"{option} {path}: {why}; nothing was planned")


def _check_inputs(args) -> None:
    """The fleet file and the map it plans on, read and checked before anything heavy is
    imported or any vehicle is connected to: a missing or malformed file is one line at once.
    (Through a daemon the daemon's own fleet counts: nothing to check here.)"""
    if getattr(args, "daemon", None):
        return
    _check_out_folder(args)
    if getattr(args, "fleet", None) is None:
        return
    from planner.maps.mapio import check_map_file

    fleet = load_fleet(args.fleet)
    if args.command in _MAP_COMMANDS:
        check_map_file(getattr(args, "map", None) or fleet.map_path, _MAP_COMMANDS[args.command])


def _run(args) -> int:
    from mission_io.errors import MissionFormatError

    why = None
    if _flies(args):
        _verdict_said(clear=True)
    try:
        _check_inputs(args)
        code = args.func(args)
    except BrokenPipeError:
        raise
    except (GcsError, MissionFormatError, PlannerError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code, why = 2, str(exc)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        code, why = 130, "interrupted"
    except Exception:  # a programming error: its traceback and exit 1, after the verdict a flight owes
        if _flies(args) and not _verdict_said():
            print("FLIGHT FAILED: the ground station failed (a bug: the traceback follows; not judged)", flush=True)
        raise
    if _flies(args) and not _verdict_said():
        # a flying command that ended before its flight: its verdict all the same, last
        sys.stderr.flush()
        why = why or _NOTHING_FLEW.get(code, f"exit code {code}")
        if code == 130:  # it may have flown: a Ctrl-C holds, a second lands in place; not judged
            print("FLIGHT FAILED: interrupted (not judged)", flush=True)
        else:
            print(f"FLIGHT FAILED: nothing flew: {why}" if code else "FLIGHT FAILED: nothing flew", flush=True)
        code = code or 5
    return code


def _verdict_said(clear: bool = False) -> bool:
    """Whether this command printed its verdict line (``clear``: forget an earlier command's)."""
    from . import verdict

    if clear:
        verdict.said.clear()
    return verdict.said.is_set()


#: why a flying command ended before its flight, by its exit code (the lines above say which vehicle)
_NOTHING_FLEW = {3: "a vehicle did not answer", 4: "the missions were not all uploaded and verified"}


if __name__ == "__main__":
    raise SystemExit(main())
