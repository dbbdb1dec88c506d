"""The fleet service: the one fleet workflow under the CLI, the daemon and ``gcs demo``.

It owns the fleet's links (``FleetLinks``: with ``hold`` the fleet lock too, and each vehicle's
mission transaction lock), the plan, the plan every vehicle was verified to hold, the flight and
its verdict. Its operations (connect, plan, upload, verify, start and fly, hold, resume, abort,
status) are what each face runs: the CLI maps arguments and prints, the daemon maps HTTP
(``gcs.station``), the demo starts the simulator first. Per-vehicle results are
``VehicleResult``s (``outcome``: ``Outcome``); refusals are ``GcsError``s naming their vehicles.

Its public attributes (``fleet``, ``links``, ``plan``, ``uploaded_plan``, ``flight``,
``verdict``, ``flown_tracks``, ``links_closed``) are what the live view reads (``gcs.web.state``).
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from typing import TYPE_CHECKING

from mission_io.fleet import Fleet
from mission_io.items import Mission

from .errors import GcsError
from .link import USABLE_LINK
from .operations import LANDED_CONFIRM_S, FleetLinks, VehicleResult
from .timeouts import HEARTBEAT_TIMEOUT_S

if TYPE_CHECKING:  # the planner and the flight are imported when first used: status and abort need neither
    from .flight import Flight, FlightFailed
    from .planning import FleetPlan

log = logging.getLogger(__name__)
#: real seconds ``telemetry_starts`` waits for the position of a vehicle that starts where it stands
POSITION_WAIT_S = 5.0


class NoPlan(GcsError):
    """An operation that needs a plan, asked for before there is one."""


class NoFlight(GcsError):
    """Hold or resume with no flight in the air."""


class FleetService:
    """One fleet's ground station in this process (see the module's doc)."""

    def __init__(self, fleet: Fleet, tlog_dir=None, hold: bool = True):
        self.fleet = fleet
        self.names = [v.name for v in fleet.vehicles]
        self.plan: FleetPlan | None = None
        #: the plan whose missions every vehicle holds (uploaded and read back by this process)
        self.uploaded_plan: FleetPlan | None = None
        self.flight: Flight | None = None
        self.verdict = None  # of the last flight that ended (``gcs.verdict.Verdict``)
        #: what the live view shows after a flight: the flight logs' tracks (name: map xy), and
        #: that the links are closed (a vehicle not heard since is not lost)
        self.flown_tracks: dict | None = None
        self.links_closed = False
        self.links = FleetLinks(fleet, tlog_dir, hold=hold)
        self.links.publish(self.status)  # read-only commands see the flight's schedule errors too

    def close(self) -> None:
        self.links.close()
        self.links_closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- links ------------------------------------------------------------------------------
    def connect(self, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S) -> dict[str, VehicleResult]:
        """Open every vehicle's link and wait for its first HEARTBEAT."""
        return self.links.connect(heartbeat_timeout_s)

    def telemetry_starts(self, wait_s: float = POSITION_WAIT_S) -> dict | None:
        """Where each vehicle whose start is ``"telemetry"`` stands now (map xy), waiting up to
        ``wait_s`` for its first position; GcsError naming the vehicle without one (or without a
        link). None when every start is the fleet file's."""
        starts = {}
        for v in self.fleet.vehicles:
            if v.start is not None:
                continue
            link = self.links.links.get(v.name)
            if link is None:
                raise GcsError(f"vehicle {v.name!r} ({v.url}): its start is 'telemetry' but its link is not open",
                               vehicles=[v.name])
            tel, deadline = link.telemetry, time.monotonic() + wait_s
            while tel.lat_deg is None and time.monotonic() < deadline:
                time.sleep(0.05)
            if tel.lat_deg is None:
                raise GcsError(f"vehicle {v.name!r} ({v.url}): its start is 'telemetry' but no position has arrived",
                               vehicles=[v.name])
            starts[v.name] = tuple(float(c) for c in self.fleet.geo.to_map(tel.lat_deg, tel.lon_deg))
        return starts or None

    def status(self) -> list[dict]:
        """Every vehicle's status row (``FleetLinks.status_row``) with, during a flight, how far
        it is from its place on the plan: the one snapshot every face renders."""
        return [self.status_row(n) for n in self.names]

    def status_row(self, name: str, connected: VehicleResult | None = None,
                   on_board: dict[str, str | None] | None = None) -> dict:
        row = self.links.status_row(name, connected, on_board)
        row["schedule_error_m"] = self.schedule_error_m(name)
        return row

    def schedule_error_m(self, name: str) -> float | None:
        """How far the vehicle was from its place on the plan at the supervisor's last step; None
        without a flight in the air."""
        supervisor = None if self.flight is None else self.flight.supervisor
        view = None if supervisor is None else supervisor.views.get(name)
        error = None if view is None else view.error_m
        return None if error is None or not math.isfinite(error) else float(error)  # JSON has no NaN

    # --- plan and missions ------------------------------------------------------------------
    def make_plan(self, map_path=None, starts=None, progress=None, planner: dict | None = None) -> FleetPlan:
        """Plan, make flyable, encode and judge the fleet's missions (``plan_fleet``); ``planner``
        overrides the fleet file's planner parameters (a seed, a time limit). The new plan is
        the service's plan."""
        from .planning import plan_fleet

        fleet = self.fleet if not planner else dataclasses.replace(self.fleet, planner={**self.fleet.planner, **planner})
        plan = plan_fleet(fleet, map_path, starts, progress=progress)
        self.plan = plan
        return plan

    def need_plan(self) -> FleetPlan:
        if self.plan is None:
            raise NoPlan("no plan yet: plan first")
        return self.plan

    def upload_refusal(self) -> str | None:
        """Why the plan's missions may not be uploaded (the verifier did not accept them as
        encoded), or None."""
        why = self.need_plan().missions_refusal()
        return None if why is None else f"upload refused: {why}"

    def upload(self, names: list[str] | None = None, progress=None) -> dict[str, VehicleResult]:
        """Upload the plan's missions (every vehicle's, or ``names``') and read each back; refused
        (GcsError) unless the verifier accepted them as encoded. Once every vehicle of the plan
        holds its mission, the plan is ``uploaded_plan``."""
        plan = self.need_plan()
        why = self.upload_refusal()
        if why:
            raise GcsError(why)
        names = list(names or plan.missions)
        results = self.links.upload_and_verify(plan.missions, names, progress)
        if set(names) == set(plan.missions) and all(r.ok for r in results.values()):
            self.uploaded_plan = plan
        return results

    def judge_missions(self, missions: dict[str, Mission], grid, starts=None):
        """The verifier's judgement of missions not planned here (edited files), as encoded,
        against the fleet's task at its top speed, over the whole flight (a planned return ends
        at its start): (the task, ``planner.verify``'s report)."""
        from mission_io.fleet import fleet_task

        from .planning import judge_missions, whole_flight_task

        task = dataclasses.replace(fleet_task(self.fleet, starts), speed_m_s=self.fleet.max_speed_m_s)
        task = whole_flight_task(task, self.fleet)
        return task, judge_missions(grid, task, missions, self.fleet)

    def upload_missions(self, missions: dict[str, Mission], progress=None) -> dict[str, VehicleResult]:
        """Upload missions that are not the service's plan (edited files the verifier judged)."""
        self.uploaded_plan = None
        return self.links.upload_and_verify(missions, list(missions), progress)

    def verify(self, wait: bool = True, why_not=None) -> dict[str, VehicleResult]:
        """Every vehicle's mission read back and compared with the plan's: ``ok`` where it holds
        it, else ``error`` says why not. ``why_not(name)``: why a vehicle cannot be asked now
        (None: it can); by default, a link not open or not heard. Without ``wait``, MissionBusy
        when another transaction has a vehicle's mission protocol."""
        import concurrent.futures as cf

        plan = self.need_plan()
        why_not = why_not or self._why_not_connected

        def one(name):
            t0 = time.monotonic()
            why = why_not(name) or self.links.holds_mission(name, plan.missions[name], wait)
            return VehicleResult(name, why is None, why, time.monotonic() - t0)
        with cf.ThreadPoolExecutor(max_workers=max(1, min(16, len(plan.missions)))) as pool:
            return {r.name: r for r in pool.map(one, plan.missions)}

    def _why_not_connected(self, name: str) -> str | None:
        link = self.links.links.get(name)
        if link is None:
            return f"vehicle {name!r}: its link is not open"
        return None if link.state in USABLE_LINK else f"vehicle {name!r} ({link.url}): {link.describe_state()}"

    def missions_on_board(self, starts=None) -> dict[str, str | None]:
        """Each vehicle's mission, downloaded, against the fleet (``operations.mission_problem``)."""
        return self.links.missions_on_board(self.fleet.flight.start_tolerance_m, starts)

    # --- the flight ---------------------------------------------------------------------------
    def new_flight(self, say=None) -> Flight:
        """A flight of the plan (``Flight``: checks, arming, take-off, the fleet clock), not yet
        run; the last verdict is forgotten."""
        from .flight import Flight

        self.flight = Flight(self.links, self.need_plan(), say=say)
        self.verdict = None
        return self.flight

    def fly(self, progress=None) -> FlightFailed | None:
        """Run the flight ``new_flight`` made until it ends; None when it did, else why it did not."""
        from .flight import FlightFailed

        try:
            self.flight.run(progress=progress)
        except FlightFailed as exc:
            return exc
        return None

    def judge(self):
        """What the telemetry showed of the flight that ended (``gcs.verdict.judge_telemetry``),
        kept as the service's verdict."""
        from .verdict import judge_telemetry

        self.verdict = judge_telemetry(self.flight, self.flight.plan)
        return self.verdict

    def running_flight(self, what: str) -> Flight:
        """The flight in the air (its supervisor flying, or holding), else NoFlight."""
        from .flight import FLYING

        f = self.flight
        if f is None or f.supervisor is None or f.state not in FLYING:
            state = "no flight" if f is None else f"the flight is {f.state.value}"
            raise NoFlight(f"no flight is running ({state}): nothing to {what}")
        return f

    def hold(self) -> Flight:
        """Stop the fleet clock: every vehicle brakes on its path."""
        f = self.running_flight("hold")
        f.hold()
        return f

    def resume(self) -> Flight:
        f = self.running_flight("resume")
        f.resume()
        return f

    def abort(self, landed_timeout_s: float | None = LANDED_CONFIRM_S) -> tuple[Flight | None, dict[str, VehicleResult]]:
        """Abort: a flight of this service that has not ended is cancelled (its step's own safe
        end: in the air hold, then land in place; on the ground disarm) and returned, with no
        per-vehicle results; without one every vehicle lands in place (``land``)."""
        from .flight import FINISHED

        f = self.flight
        if f is not None and f.state not in FINISHED:
            f.abort()
            return f, {}
        return None, self.land(landed_timeout_s)

    def land(self, landed_timeout_s: float | None = LANDED_CONFIRM_S) -> dict[str, VehicleResult]:
        """With no flight of this service: every vehicle stops and lands in place (on the ground:
        disarms), each confirmed from its own HEARTBEAT (``FleetLinks.abort``)."""
        return self.links.abort(landed_timeout_s=landed_timeout_s)

