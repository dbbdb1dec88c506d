"""The daemon's ground station: the fleet's links read live, the plan, the flight, and the
long operations (plan, upload, start) as jobs, one at a time (``gcs.jobs``).

Every refusal is a ``DaemonError`` with the HTTP status it means: 422 bad input, 409 a
conflicting operation or state, 404 an unknown vehicle or job, 502 a vehicle that failed. The
state of a link is never remembered: every answer reads the live link (``VehicleLink.state``),
so a vehicle that comes up after the daemon started is admitted, and one that falls silent is
shown lost with the age of its last heartbeat.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import logging
import threading
import time

from mission_io.errors import MissionFormatError
from mission_io.fleet import Fleet
from mission_io.plan_file import plan_json
from mission_io.wpl import wpl_text
from planner.errors import PlannerError

from . import daemon_models as M
from .errors import GcsError
from .flight import Flight, FlightFailed, FlightState
from .jobs import Busy, Failure, Job, JobBoard, JobKind
from .link import COPTER_MODES, VehicleLink
from .timeouts import HEARTBEAT_TIMEOUT_S
from .operations import FleetLinks, VehicleResult
from .planning import plan_fleet
from .verdict import judge_telemetry

log = logging.getLogger(__name__)
REOPEN_EVERY_S = 2.0  # a link that could not be opened is tried again this often (when asked about)
ABORT_ACK_S = 3.0  # POST /abort waits this long for the flight to take the abort
MODE_NAMES = {number: name for name, number in COPTER_MODES.items()}
FINISHED_FLIGHT = (FlightState.DONE, FlightState.ABORTED, FlightState.FAILED)


class DaemonError(GcsError):
    """A request or job refused with an HTTP status, naming the vehicles concerned."""

    status_code = 500

    def __init__(self, detail: str, vehicles=()):
        super().__init__(detail, vehicles=vehicles)


class BadInput(DaemonError):
    status_code = 422


class Conflict(DaemonError):
    status_code = 409


class NotFound(DaemonError):
    status_code = 404


class VehicleFailed(DaemonError):
    status_code = 502


class GroundStation:
    """What the daemon holds: the fleet's links, the last plan, the flight, the jobs."""

    def __init__(self, fleet: Fleet, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S, tlog_dir=None):
        self.fleet = fleet
        self.names = [v.name for v in fleet.vehicles]
        self.links = FleetLinks(fleet, tlog_dir, hold=True)
        #: the first wait for heartbeats, for the daemon's start-up lines only: never shown as the state
        self.startup = self.links.connect(heartbeat_timeout_s)
        self.plan = None
        self.flight: Flight | None = None
        #: the plan whose missions every vehicle holds (uploaded and read back); the verdict of the
        #: last flight that ended (``gcs.verdict``): what the live view offers and shows
        self.uploaded_plan = None
        self.verdict = None
        self.jobs = JobBoard(self.failure_of)
        self._open_errors = {n: r.error for n, r in self.startup.items() if n not in self.links.links}
        self._open_tried = dict.fromkeys(self._open_errors, time.monotonic())
        self._open_lock = threading.Lock()
        #: the mission protocol is one transaction at a time per vehicle: an upload and a read-back
        #: (GET /mission) never interleave
        self._mission_lock = threading.Lock()

    # --- links, live ----------------------------------------------------------------------
    def link_of(self, name: str) -> VehicleLink | None:
        """The vehicle's link; one that could not be opened (a serial radio not plugged in yet, a
        port in use) is tried again, at most every REOPEN_EVERY_S, when asked for."""
        link = self.links.links.get(name)
        if link is not None or name not in self._open_errors:
            return link
        with self._open_lock:
            if name in self._open_errors and time.monotonic() - self._open_tried[name] > REOPEN_EVERY_S:
                self._open_tried[name] = time.monotonic()
                try:
                    self.links.open(name)
                    del self._open_errors[name]
                except GcsError as exc:
                    self._open_errors[name] = str(exc)
        return self.links.links.get(name)

    def link_state(self, name: str) -> tuple[M.VehicleState, float | None, str | None]:
        """(state, seconds since the last HEARTBEAT or None, why it cannot be used now or None),
        read from the live link."""
        link = self.link_of(name)
        if link is None:
            return M.VehicleState.UNAVAILABLE, None, self._open_errors.get(name)
        state = M.VehicleState(link.state.value)
        why = None if state in M.USABLE else f"vehicle {name!r} ({link.url}): {link.describe_state()}"
        return state, M.finite(link.age_s("HEARTBEAT")), why

    @property
    def connected(self) -> dict[str, VehicleResult]:
        """Each vehicle's link now, as a result with ``ok`` and ``error`` (what the live view reads)."""
        out = {}
        for n in self.names:
            state, _, why = self.link_state(n)
            out[n] = VehicleResult(n, state in M.USABLE, why)
        return out

    def vehicle(self, name: str) -> M.VehicleOut:
        if name not in self.links.specs:
            raise NotFound(f"no such vehicle: {name!r} (the fleet has {', '.join(self.names)})")
        spec = self.links.specs[name]
        state, age, why = self.link_state(name)
        link = self.link_of(name)
        t = None if link is None else link.telemetry
        at = None if t is None else t.position_deg()
        xy = None if at is None else self.fleet.geo.to_map(*at)
        return M.VehicleOut(
            x_m=None if xy is None else round(float(xy[0]), 3), y_m=None if xy is None else round(float(xy[1]), 3),
            schedule_error_m=self.schedule_error_m(name), signing=None if link is None else link.signing_problem(),
            status=self.links.status_row(name),
            name=name, url=spec.url, sysid=spec.sysid, state=state, connected=state in M.USABLE,
            heartbeat_age_s=None if age is None else round(age, 2), error=why, reboots=0 if t is None else t.reboots,
            dropped_packets={} if link is None else dict(link.dropped),
            peer=None if link is None or link.peer is None else f"{link.peer[0]}:{link.peer[1]}",
            telemetry=None if t is None else M.TelemetryOut(
                lat_deg=t.lat_deg, lon_deg=t.lon_deg, alt_rel_m=M.finite(t.alt_rel_m), mode=t.mode,
                mode_name=MODE_NAMES.get(t.mode), armed=t.armed, mission_seq=t.mission_seq, gps_fix=t.gps_fix,
                satellites=t.satellites, battery_pct=t.battery_pct, vehicle_utc_s=M.finite(link.vehicle_utc_now())))

    def schedule_error_m(self, name: str) -> float | None:
        """How far the vehicle is from its place on the plan at the fleet clock, as the
        supervisor saw it at its last step; None without a flight."""
        supervisor = None if self.flight is None else self.flight.supervisor
        view = None if supervisor is None else supervisor.views.get(name)
        return None if view is None else M.finite(view.error_m)

    def vehicles(self) -> list[M.VehicleOut]:
        return [self.vehicle(n) for n in self.names]

    def _admit(self, names, what: str) -> None:
        """Every named vehicle is connected now, else 502 naming those that are not."""
        down = {n: why for n in names for state, _, why in [self.link_state(n)] if state not in M.USABLE}
        if down:
            raise VehicleFailed(f"{what} refused, nothing sent: " + "; ".join(down.values()), down)

    # --- the jobs ---------------------------------------------------------------------------
    def failure_of(self, exc: BaseException, kind: JobKind | None = None) -> Failure:
        """The HTTP status and detail of an exception (of a request, or of a job of ``kind``)."""
        detail = str(exc) or type(exc).__name__
        # the error says whom it is about (GcsError.vehicles, the planner's TaskError.uavs)
        named = tuple(getattr(exc, "vehicles", ()) or getattr(exc, "uavs", ()))
        if isinstance(exc, DaemonError):
            return Failure(exc.status_code, detail, named)
        if isinstance(exc, Busy):
            return Failure(409, detail)
        if isinstance(exc, (PlannerError, MissionFormatError)):  # the task, map or fleet the planner refused
            return Failure(422, detail, named)
        if isinstance(exc, GcsError):  # planning found no plan (422); anything of vehicles: one failed (502)
            return Failure(422 if kind is JobKind.PLAN else 502, detail, named)
        what = f"the {kind.value} job" if kind else "the request"
        return Failure(500, f"internal error in {what}: {type(exc).__name__}: {exc}", named)

    def _submit(self, kind: JobKind, work, check=None) -> Job:
        try:
            return self.jobs.submit(kind, work, check)
        except Busy as exc:
            active = self.jobs.active()
            if active is not None and active.kind is JobKind.START and self.flight is not None:
                raise Conflict(f"a flight is {self.flight.state.value} (job {active.id}): no plan, upload or start "
                               "until it ends") from None
            raise Conflict(str(exc)) from None

    def _need_plan(self):
        if self.plan is None:
            raise Conflict("no plan yet: POST /plan first")
        return self.plan

    def do_plan(self, req: M.PlanRequest) -> Job:
        planner = dict(self.fleet.planner)
        if req.seed is not None:
            planner["seed"] = req.seed
        if req.time_limit_s is not None:
            planner["time_limit_s"] = req.time_limit_s
        fleet = dataclasses.replace(self.fleet, planner=planner)
        starts = {}

        def check():
            starts["of"] = self._telemetry_starts()

        def work(job: Job):
            t0, rounds, stages = time.monotonic(), [0], ["starting"]

            def stage(name, _elapsed_s, detail):
                rounds[0] += name == "environment"
                name = "flyable and missions" if name == "done" else name  # the planner is done; the judging is not
                stages.append(name)
                job.progress = {"stage": name, "stages": list(stages), "detail": detail or None, "round": rounds[0],
                                "elapsed_s": round(time.monotonic() - t0, 3)}
            job.progress = {"stage": "starting", "stages": list(stages), "elapsed_s": 0.0}
            plan = plan_fleet(fleet, starts=starts["of"], progress=stage)
            self.plan = plan
            s = plan.solution
            stages.append("done")
            job.progress = {**job.progress, "stage": "done", "stages": list(stages), "detail": None,
                            "elapsed_s": round(time.monotonic() - t0, 3)}
            return M.PlanSummary(status=str(s.status), planning_time_s=s.planning_time_s,
                                 sum_of_arrival_times_s=M.finite(s.sum_of_arrival_times_s), rounds=plan.rounds,
                                 min_separation_m=M.finite(plan.report.min_separation_m),
                                 flyable_min_separation_m=M.finite(plan.flyable_report.min_separation_m),
                                 encoded_min_separation_m=M.finite(plan.encoded_min_separation_m),
                                 missions_verified=plan.mission_report.ok, vehicles=list(plan.missions))
        return self._submit(JobKind.PLAN, work, check)

    def _telemetry_starts(self) -> dict | None:
        """Where vehicles whose start is ``"telemetry"`` stand now (502 for one without a position)."""
        starts = {}
        for v in self.fleet.vehicles:
            if v.start is None:
                self._admit([v.name], "planning from telemetry")
                t = self.link_of(v.name).telemetry
                if t.lat_deg is None:
                    raise VehicleFailed(f"vehicle {v.name!r} ({v.url}): its start is 'telemetry' but no position "
                                        "has arrived", [v.name])
                starts[v.name] = tuple(float(c) for c in self.fleet.geo.to_map(t.lat_deg, t.lon_deg))
        return starts or None

    def do_upload(self, req: M.UploadRequest) -> Job:
        chosen = {}

        def check():
            plan = self._need_plan()
            names = req.vehicles or list(plan.missions)
            unknown = [n for n in names if n not in plan.missions]
            if unknown:
                raise NotFound(f"no such vehicle in the plan: {', '.join(map(repr, unknown))} (it has "
                               f"{', '.join(plan.missions)})", unknown)
            why = plan.missions_refusal()
            if why:
                raise BadInput(f"upload refused: {why}")
            self._admit(names, "upload")
            chosen.update(plan=plan, names=names)

        def work(job: Job):
            plan, names = chosen["plan"], chosen["names"]
            vehicles = {n: M.VehicleProgress(state="waiting", items=len(plan.missions[n].items)) for n in names}
            job.progress = {"stage": "uploading", "vehicles": vehicles}

            def progress(name, k, n):
                vehicles[name] = M.VehicleProgress(state="verifying" if k >= n else "uploading", items_sent=k, items=n)
            with self._mission_lock:
                results = self.links.upload_plan(plan, names, progress)
            for n, r in results.items():
                p = vehicles[n]
                vehicles[n] = p.model_copy(update={"state": "verified" if r.ok else "failed", "error": r.error})
            job.progress = {"stage": "done", "vehicles": vehicles}
            bad = {n: r.error for n, r in results.items() if not r.ok}
            if bad:
                raise VehicleFailed("upload failed: " + "; ".join(bad.values()), bad)
            if set(names) == set(plan.missions):
                self.uploaded_plan = plan
            return M.UploadResult(vehicles={n: _result(r) for n, r in results.items()})
        return self._submit(JobKind.UPLOAD, work, check)

    def do_start(self, _req: M.StartRequest) -> Job:
        said: list[str] = []

        def check():
            plan = self._need_plan()
            self._admit(list(plan.missions), "start")
            self.flight = Flight(self.links, plan, say=lambda text: said.append(text))
            self.verdict = None

        def work(job: Job):
            flight = self.flight
            job.live = lambda: {"stage": flight.state.value, "flight": self.flight_status(flight),
                                "messages": said[-20:]}
            try:
                flight.run()
            except FlightFailed as exc:
                # judged all the same: the page shows what flew of a flight that did not finish (a
                # judgement that fails must not hide why the flight did)
                try:
                    self.verdict = judge_telemetry(flight, flight.plan)
                except Exception:  # noqa: BLE001
                    log.exception("the flight that %s could not be judged", flight.state.value)
                if flight.state is FlightState.ABORTED:
                    raise Conflict(str(exc)) from None  # the operator's abort ended it
                raise VehicleFailed(str(exc)) from None
            verdict = self.verdict = judge_telemetry(flight, flight.plan)  # what the telemetry showed of it
            said.append(verdict.line)
            if not verdict.ok:
                raise VehicleFailed(verdict.line)
            return self.flight_status(flight)
        return self._submit(JobKind.START, work, check)

    def job(self, job_id: str) -> Job:
        try:
            return self.jobs.get(job_id)
        except KeyError:
            raise NotFound(f"no such job: {job_id!r}") from None

    # --- immediate operations ---------------------------------------------------------------
    def flight_status(self, f: Flight | None = None) -> M.FlightStatus:
        f = f or self.flight
        if f is None:
            return M.FlightStatus(state=FlightState.IDLE)
        snap, r = f.snapshot, f.report
        return M.FlightStatus(
            state=f.state, error=f.error, tau_s=None if snap is None else snap.tau_s,
            rate=None if snap is None else snap.rate, holds=[] if snap is None else list(snap.holds),
            errors_m={} if snap is None else {k: v for k, v in snap.errors_m.items() if M.finite(v) is not None},
            parameters_changed=[M.ParamChangeOut(**dataclasses.asdict(p)) for p in f.params],
            report=None if r is None else M.FlightReportOut(
                end_tau_s=r.end_tau_s, vehicle_seconds=r.vehicle_seconds, slow_s=r.slow_s, stopped_s=r.stopped_s,
                lost_s=r.lost_s, min_separation_m=M.finite(r.min_separation_m), max_error_m=dict(r.max_error_m),
                arrival_error_s={k: M.finite(v) for k, v in r.arrival_error_s.items()}, holds=list(r.holds)),
            flying=list(f.flying), lost=[M.LostOut(vehicle=n, tau_s=t, trouble=why) for n, (t, why) in f.lost.items()],
            replans=[M.ReplanOut(tau_s=t, lost=list(who), seconds=s) for t, who, s in f.replans])

    def _running_flight(self, what: str) -> Flight:
        f = self.flight
        if f is None or f.supervisor is None or f.state not in (FlightState.RUNNING, FlightState.HOLDING):
            state = "no flight" if f is None else f"the flight is {f.state.value}"
            raise Conflict(f"no flight is running ({state}): nothing to {what}")
        return f

    def do_hold(self) -> M.FlightStatus:
        self._running_flight("hold").hold()
        return self.flight_status()

    def do_resume(self) -> M.FlightStatus:
        self._running_flight("resume").resume()
        return self.flight_status()

    def do_abort(self) -> M.AbortOut:
        """Cancel the flight (or its start) in progress: hold, then land in place; with no flight,
        every vehicle stops and lands where it is."""
        f, active = self.flight, self.jobs.active()
        if f is not None and active is not None and active.kind is JobKind.START:
            f.abort()
            deadline = time.monotonic() + ABORT_ACK_S
            while f.state not in FINISHED_FLIGHT and time.monotonic() < deadline:
                time.sleep(0.05)
            return M.AbortOut(flight=self.flight_status(f), vehicles={})
        res = self.links.abort(landed_timeout_s=None)  # LAND confirmed; the landing is not waited for
        bad = {n: r.error for n, r in res.items() if not r.ok}
        if bad:
            raise VehicleFailed("abort failed: " + "; ".join(bad.values()), bad)
        return M.AbortOut(flight=None, vehicles={n: _result(r) for n, r in res.items()})

    def mission_status(self) -> dict[str, M.MissionHeld]:
        """Read every vehicle's mission back (all at once) and compare it with the plan's."""
        plan = self._need_plan()
        active = self.jobs.active()
        checking = self.flight is not None and self.flight.state is FlightState.CHECKING  # preflight reads them back
        if active is not None and (active.kind is JobKind.UPLOAD or (active.kind is JobKind.START and checking)):
            raise Conflict(f"job {active.id} is using the mission protocol: ask again when it is done")

        def one(name):
            state, _, why = self.link_state(name)
            if state not in M.USABLE:
                return why
            return self.links.holds_mission(name, plan.missions[name])
        if not self._mission_lock.acquire(blocking=False):
            raise Conflict("the missions are being uploaded or read back: ask again in a moment")
        try:
            with cf.ThreadPoolExecutor(max_workers=max(1, min(16, len(plan.missions)))) as pool:
                whys = dict(zip(plan.missions, pool.map(one, plan.missions)))
        finally:
            self._mission_lock.release()
        return {n: M.MissionHeld(holds_mission=why is None, detail=why) for n, why in whys.items()}

    def file(self, name: str, fmt: str) -> str:
        plan = self._need_plan()
        if name not in plan.missions:
            raise NotFound(f"no such vehicle in the plan: {name!r}")
        m = plan.missions[name]
        return json.dumps(plan_json(m), indent=4) if fmt == "plan" else wpl_text(m)

    def close(self) -> None:
        active = self.jobs.active()
        if self.flight is not None and active is not None and active.kind is JobKind.START:
            self.flight.abort()
            deadline = time.monotonic() + 30.0
            while active.active and time.monotonic() < deadline:
                time.sleep(0.05)
        self.links.close()


def _result(r: VehicleResult) -> M.VehicleResultOut:
    return M.VehicleResultOut(ok=r.ok, error=r.error, seconds=round(r.seconds, 3))
