"""The daemon's ground station: the fleet's links read live, the plan, the flight, and the
long operations (plan, upload, start) as jobs, one at a time (``gcs.jobs``).

Every refusal is a ``DaemonError`` with the HTTP status it means: 422 bad input, 409 a
conflicting operation or state, 404 an unknown vehicle or job, 502 a vehicle that failed. The
state of a link is never remembered: every answer reads the live link (``VehicleLink.state``),
so a vehicle that comes up after the daemon started is admitted, and one that falls silent is
shown lost with the age of its last heartbeat.
"""
from __future__ import annotations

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
from .flight import FINISHED, Flight, FlightState
from .jobs import Busy, Failure, Job, JobBoard, JobKind
from .link import VehicleLink, mode_name
from .timeouts import HEARTBEAT_TIMEOUT_S
from .operations import MissionBusy, VehicleResult
from .service import FleetService, NoFlight, NoPlan

log = logging.getLogger(__name__)
REOPEN_EVERY_S = 2.0  # a link that could not be opened is tried again this often (when asked about)
ABORT_ACK_S = 3.0  # POST /abort waits this long for the flight to take the abort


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


def _of_service(name: str, doc: str) -> property:
    """The service's attribute ``name``, read and set through the station (the live view and
    tests read the station as they read ``gcs demo``'s service)."""
    return property(lambda self: getattr(self.service, name), lambda self, value: setattr(self.service, name, value),
                    doc=doc)


class GroundStation:
    """The daemon's face of the fleet service (``gcs.service.FleetService``): its operations as
    jobs and HTTP answers, and links that could not be opened tried again when asked about."""

    fleet = _of_service("fleet", "the fleet file's fleet")
    links = _of_service("links", "the fleet's links (``FleetLinks``)")
    plan = _of_service("plan", "the last plan")
    flight = _of_service("flight", "the flight, flying or ended")
    uploaded_plan = _of_service("uploaded_plan", "the plan whose missions every vehicle holds")
    verdict = _of_service("verdict", "the verdict of the last flight that ended (``gcs.verdict``)")

    def __init__(self, fleet: Fleet, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S, tlog_dir=None):
        self.names = [v.name for v in fleet.vehicles]
        self.service = FleetService(fleet, tlog_dir)
        #: the first wait for heartbeats, for the daemon's start-up lines only: never shown as the state
        self.startup = self.service.connect(heartbeat_timeout_s)
        self.jobs = JobBoard(self.failure_of)
        self._open_errors = {n: r.error for n, r in self.startup.items() if n not in self.links.links}
        self._open_tried = dict.fromkeys(self._open_errors, time.monotonic())
        self._open_lock = threading.Lock()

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
            status=self.service.status_row(name),
            name=name, url=spec.url, sysid=spec.sysid, state=state, connected=state in M.USABLE,
            heartbeat_age_s=None if age is None else round(age, 2), error=why, reboots=0 if t is None else t.reboots,
            dropped_packets={} if link is None else dict(link.dropped),
            peer=None if link is None or link.peer is None else f"{link.peer[0]}:{link.peer[1]}",
            telemetry=None if t is None else M.TelemetryOut(
                lat_deg=t.lat_deg, lon_deg=t.lon_deg, alt_rel_m=M.finite(t.alt_rel_m), mode=t.mode,
                mode_name=mode_name(t.mode, None), armed=t.armed, mission_seq=t.mission_seq, gps_fix=t.gps_fix,
                satellites=t.satellites, battery_pct=t.battery_pct, vehicle_utc_s=M.finite(link.vehicle_utc_now())))

    def schedule_error_m(self, name: str) -> float | None:
        return self.service.schedule_error_m(name)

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
        if isinstance(exc, (Busy, NoPlan, NoFlight, MissionBusy)):
            return Failure(409, detail, named)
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
        planner = {k: v for k, v in (("seed", req.seed), ("time_limit_s", req.time_limit_s)) if v is not None}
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
            plan = self.service.make_plan(starts=starts["of"], progress=stage, planner=planner)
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
        self._admit([v.name for v in self.fleet.vehicles if v.start is None], "planning from telemetry")
        try:
            return self.service.telemetry_starts(wait_s=0.0)
        except GcsError as exc:
            raise VehicleFailed(str(exc), exc.vehicles) from None

    def do_upload(self, req: M.UploadRequest) -> Job:
        chosen = {}

        def check():
            plan = self._need_plan()
            names = req.vehicles or list(plan.missions)
            unknown = [n for n in names if n not in plan.missions]
            if unknown:
                raise NotFound(f"no such vehicle in the plan: {', '.join(map(repr, unknown))} (it has "
                               f"{', '.join(plan.missions)})", unknown)
            why = self.service.upload_refusal()
            if why:
                raise BadInput(why)
            self._admit(names, "upload")
            chosen.update(plan=plan, names=names)

        def work(job: Job):
            plan, names = chosen["plan"], chosen["names"]
            vehicles = {n: M.VehicleProgress(state="waiting", items=len(plan.missions[n].items)) for n in names}
            job.progress = {"stage": "uploading", "vehicles": vehicles}

            def progress(name, k, n):
                vehicles[name] = M.VehicleProgress(state="verifying" if k >= n else "uploading", items_sent=k, items=n)
            results = self.service.upload(names, progress)
            for n, r in results.items():
                p = vehicles[n]
                vehicles[n] = p.model_copy(update={"state": "verified" if r.ok else "failed", "error": r.error})
            job.progress = {"stage": "done", "vehicles": vehicles}
            bad = {n: r.error for n, r in results.items() if not r.ok}
            if bad:
                raise VehicleFailed("upload failed: " + "; ".join(bad.values()), bad)
            return M.UploadResult(vehicles={n: _result(r) for n, r in results.items()})
        return self._submit(JobKind.UPLOAD, work, check)

    def do_start(self, _req: M.StartRequest) -> Job:
        said: list[str] = []

        def check():
            plan = self._need_plan()
            self._admit(list(plan.missions), "start")
            self.service.new_flight(say=lambda text: said.append(text))

        def work(job: Job):
            flight = self.flight
            job.live = lambda: {"stage": flight.state.value, "flight": self.flight_status(flight),
                                "messages": said[-20:]}
            failed = self.service.fly()
            if failed is not None:
                # judged all the same: the page shows what flew of a flight that did not finish (a
                # judgement that fails must not hide why the flight did)
                try:
                    self.service.judge()
                except Exception:  # noqa: BLE001
                    log.exception("the flight that %s could not be judged", flight.state.value)
                if flight.state is FlightState.ABORTED:
                    raise Conflict(str(failed)) from None  # the operator's abort ended it
                raise VehicleFailed(str(failed)) from None
            verdict = self.service.judge()  # what the telemetry showed of it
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

    def do_hold(self) -> M.FlightStatus:
        self.service.hold()
        return self.flight_status()

    def do_resume(self) -> M.FlightStatus:
        self.service.resume()
        return self.flight_status()

    def do_abort(self) -> M.AbortOut:
        """Cancel the flight (or its start) in progress: hold, then land in place; with no flight,
        every vehicle stops and lands where it is."""
        f, res = self.service.abort(landed_timeout_s=None)  # LAND confirmed; the landing is not waited for
        if f is not None:
            deadline = time.monotonic() + ABORT_ACK_S
            while f.state not in FINISHED and time.monotonic() < deadline:
                time.sleep(0.05)
            return M.AbortOut(flight=self.flight_status(f), vehicles={})
        bad = {n: r.error for n, r in res.items() if not r.ok}
        if bad:
            raise VehicleFailed("abort failed: " + "; ".join(bad.values()), bad)
        return M.AbortOut(flight=None, vehicles={n: _result(r) for n, r in res.items()})

    def mission_status(self) -> dict[str, M.MissionHeld]:
        """Read every vehicle's mission back (all at once) and compare it with the plan's."""
        self._need_plan()
        active = self.jobs.active()
        checking = self.flight is not None and self.flight.state is FlightState.CHECKING  # preflight reads them back
        if active is not None and (active.kind is JobKind.UPLOAD or (active.kind is JobKind.START and checking)):
            raise Conflict(f"job {active.id} is using the mission protocol: ask again when it is done")
        held = self.service.verify(wait=False, why_not=lambda name: self.link_state(name)[2])
        return {n: M.MissionHeld(holds_mission=r.ok, detail=r.error) for n, r in held.items()}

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
        self.service.close()


def _result(r: VehicleResult) -> M.VehicleResultOut:
    return M.VehicleResultOut(ok=r.ok, error=r.error, seconds=round(r.seconds, 3), outcome=r.outcome)
