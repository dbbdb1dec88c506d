"""One flight of the fleet as one state machine whose every step is all-or-nothing.

CHECKING (named preflight checks of every vehicle; any failure: nobody arms) -> ARMING (GUIDED,
arm; any refusal: everybody disarms) -> TAKING_OFF (every vehicle climbs in place over its
start; if one fails, nobody starts: the others hold, then land in place) -> RUNNING (the
supervisor flies the plan on one fleet clock; HOLDING while the clock is stopped) -> ENDING
(each vehicle's end action: hover = LOITER at the goal, land = LAND there; a planned return was
part of the plan) -> DONE. ``abort()`` cancels whatever step is running: on the ground everybody
disarms, in the air the fleet holds on its paths and lands in place.

Before arming, every vehicle gets what keeps it safe without this ground station, each change
listed and put back at the end (``flight_params``): GUID_TIMEOUT (a vehicle whose targets stop
flies on for under a second, not three), the ground-station-loss failsafe (FS_GCS_ENABLE Land,
FS_GCS_TIMEOUT) and the geofence (the map's bounds uploaded as mission_type FENCE and read back,
a ceiling, brake on a breach). In the air: a hold for trouble that does not clear within
``hold_limit_s`` lands everyone; a vehicle in its own trouble for ``lost_after_s`` is lost: it is
landed in place and the others are replanned from where they stand and fly on (``gcs.replan``).
"""
from __future__ import annotations

import enum
import logging
import math
import threading
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from planner.flyable import MotionLimits

from . import preflight, protocol
from .errors import GcsError
from mission_io.build import LANDS_AT_END

from .link import FlightMode
from .operations import FleetLinks, parallel
from .planning import FleetPlan
from .replan import lost_zone, replan
from .stop_safe import describe as describe_stop_safe
from .stop_safe import stop_safe_rates
from .link import HEARTBEAT_PERIOD_S
from .supervisor import SILENT_AFTER_S, STALL_LAND_S, FlightReport, Supervisor, SupervisorState

log = logging.getLogger(__name__)
PREFLIGHT_WAIT_S = 60.0  # real seconds to wait for checks that settle (a fresh ArduCopter needs ~40 s)
ALT_TOL_M = 0.15
STOPPED_M_S = 0.15
#: how much later than the link's least round trip a position or target may be before a slow link
#: is taken for a silent one (vehicle seconds): what a busy machine adds to the queues
JITTER_ALLOWANCE_S = 0.25
#: FS_GCS_ENABLE's action "Land" (ArduCopter: 1 RTL, 3 SmartRTL or RTL, 4 SmartRTL or Land, 5 Land,
#: 6 Auto DO_LAND_START or RTL, 7 Brake or Land): in place, where the vehicle stopped, the only
#: action that flies nowhere the plan has not proved free
FS_GCS_LAND = 5
#: how long (real seconds) a lost vehicle is told to land until it is seen landing
LAND_LOST_FOR_S = 120.0
#: the geofence (``Flight.fence``): FENCE_TYPE bits altitude (1) and polygon (4); FENCE_ACTION 4,
#: "brake or land": the vehicle stops at the fence and hovers, its hold makes it lost (out of
#: GUIDED) and the flight lands it in place and flies the others round it; with this ground
#: station gone its failsafe lands it. Land at once (2) would descend from wherever the breach
#: carried it; RTL (1) would climb and fly home across the map, through the others
FENCE_TYPE_ALT_POLYGON = 5
#: ArduCopter's fence avoidance (AVOID_ENABLE's default) holds a GUIDED vehicle FENCE_MARGIN (2 m)
#: inside its fence (SITL: stopped 1.99 m short of a fence 4 m away): the polygon lies this far
#: outside the map, so that no trajectory inside it is ever bent, and a vehicle flying away is
#: held half a metre outside the map (and braked where avoidance cannot hold it)
FENCE_OUTSIDE_MAP_M = 2.5
FENCE_ACTION_BRAKE = 4
FENCE_ALT_ABOVE_M = 3.0  # the ceiling this far above the highest layer
FENCE_ALT_MAX_MIN_M = 10.0  # ArduCopter's smallest FENCE_ALT_MAX
FENCE = mav.MAV_MISSION_TYPE_FENCE
#: the shortest FS_GCS_TIMEOUT set (vehicle seconds)
GCS_TIMEOUT_MIN_S = 3.0


class FlightState(enum.Enum):
    IDLE = "idle"
    CHECKING = "checking"
    ARMING = "arming"
    TAKING_OFF = "taking off"
    RUNNING = "running"
    HOLDING = "holding"
    ENDING = "ending"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"


#: the supervisor flies the plan (or holds it): a flight in the air, which hold and resume act on
FLYING = frozenset({FlightState.RUNNING, FlightState.HOLDING})
#: a flight in these states has ended
FINISHED = frozenset({FlightState.DONE, FlightState.ABORTED, FlightState.FAILED})


class FlightFailed(GcsError):
    """A step of the flight failed for the fleet; the message names the vehicles and checks, and
    ``checks`` holds the preflight checks that failed (``preflight.Check``)."""

    def __init__(self, *args, vehicles=(), checks=()):
        super().__init__(*args, vehicles=vehicles)
        self.checks = frozenset(checks)


@dataclass(frozen=True)
class ClockAtEnd:
    """The fleet clock when the supervised part of a flight ended (arrived, aborted or failed):
    what a view shows of the flight afterwards (an abort's hold and landing put no more time
    behind the plan)."""

    tau_s: float
    behind_s: float  # elapsed vehicle time minus tau
    vehicle_seconds: float  # from the start of the clock


@dataclass
class ParamChange:
    vehicle: str
    name: str
    old: float
    new: float


class Flight:
    """Fly a verified plan with a connected fleet (``run``), from any thread: ``hold``, ``resume``,
    ``abort``, ``state``, ``snapshot``."""

    def __init__(self, links: FleetLinks, plan: FleetPlan, say=None, clock=None):
        self.links, self.plan = links, plan
        self.fleet = links.fleet
        self.settings = self.fleet.flight
        self.names = list(plan.flyable.paths)
        self.state = FlightState.IDLE
        self.cancel = threading.Event()
        self.params: list[ParamChange] = []
        self.supervisor: Supervisor | None = None
        self.report: FlightReport | None = None
        self.snapshot = None
        self.error: str | None = None
        self._say = say or (lambda text: log.info(text))
        self._armed: set[str] = set()  # vehicles whose arming this flight saw acknowledged
        self._clock = clock
        self.guid_timeout_s = self.settings.guid_timeout_s  # as set for this flight (``fly_on_s``)
        #: the vehicles flying now and the plan they fly (after a replan: the survivors and theirs)
        self.flying: list[str] = list(self.names)
        self.flying_plan = plan
        self.lost: dict[str, tuple[float, str]] = {}  # name: (fleet time, trouble) of each vehicle lost
        self.replans: list[tuple[float, list[str], float]] = []  # (fleet time, lost, seconds to replan)
        #: the take-off was commanded: from then on the fleet is no longer where the plan starts
        self.took_off = False
        self.clock_at_end: ClockAtEnd | None = None

    def say(self, text: str) -> None:
        self._say(text)

    # --- from other threads ---------------------------------------------------------------
    def hold(self) -> None:
        if self.supervisor is not None:
            self.supervisor.hold()

    def resume(self) -> None:
        if self.supervisor is not None:
            self.supervisor.resume()

    def abort(self) -> None:
        self.cancel.set()

    # --- the flight -----------------------------------------------------------------------
    def run(self, progress=None) -> FlightReport | None:
        try:
            self._check()
            self._set_params()
            self._arm()
            self._take_off()
            self._fly(progress)
            self._note_clock_end()
            if self.cancel.is_set():
                raise FlightFailed("aborted by the operator")
            self._end()
            self.state = FlightState.DONE
            return self.report
        except FlightFailed as exc:
            self._note_clock_end()
            self.error = str(exc)
            failed_in = self.state
            self.state = FlightState.ABORTED if self.cancel.is_set() else FlightState.FAILED
            self._safe_end(failed_in)
            raise
        finally:
            self._restore_params()

    def _note_clock_end(self) -> None:
        """Keep the fleet clock as it was when the supervised flight ended (once)."""
        sup = self.supervisor
        if self.clock_at_end is None and sup is not None:
            fc = sup.fleet_clock
            self.clock_at_end = ClockAtEnd(fc.tau_s, fc.lost_s, sup.report.vehicle_seconds)

    def _vehicle(self, name):
        return self.links.links[name], self.links.specs[name]

    def _cancelled(self) -> None:
        if self.cancel.is_set():
            raise FlightFailed("aborted by the operator")

    def _check(self) -> None:
        self.state = FlightState.CHECKING
        starts = {n: self.plan.flyable.paths[n].planned.xy_m[0] for n in self.names}
        deadline = time.monotonic() + PREFLIGHT_WAIT_S
        passed: dict[str, frozenset] = {n: frozenset() for n in self.names}
        while True:
            self._cancelled()
            results = {}
            for n in self.names:
                link, _ = self._vehicle(n)
                with self.links.transaction(n):  # it reads the mission back
                    results[n] = preflight.check_vehicle(link, starts[n], self.plan.missions.get(n), self.fleet.geo,
                                                         self.settings, passed[n])
                passed[n] = frozenset(r.check for r in results[n] if r.ok and r.check is preflight.Check.MISSION)
            bad = [r for n in self.names for r in preflight.failures(results[n])]
            if not bad:
                self.say(f"preflight: every check passed on {len(self.names)} vehicle(s)")
                return
            if all(preflight.settled(results[n]) for n in self.names) or time.monotonic() > deadline:
                raise FlightFailed("preflight failed, nobody armed: " + "; ".join(str(r) for r in bad),
                                   vehicles=sorted({r.vehicle for r in bad}), checks={r.check for r in bad})
            time.sleep(0.5)

    def fly_on_s(self) -> float:
        """GUID_TIMEOUT for this flight (vehicle seconds): ``[flight] guid_timeout_s``, or longer
        where the links are slow. A silent vehicle stops by itself GUID_TIMEOUT after its last
        target; the fleet must learn of the silence (a position that does not come: one-way
        delay + ``SILENT_AFTER_S``) and its stop must reach the others (one-way delay again) within
        that time, with a step of this loop to spare, or the others stop later than it does."""
        rate = max(link.clock_rate for link in self.links.links.values())
        rtt = max((self.links.links[n].round_trips.least_s or 0.0) for n in self.names) * rate
        needed = rtt + SILENT_AFTER_S + 2.0 / self.settings.target_rate_hz + JITTER_ALLOWANCE_S
        return max(self.settings.guid_timeout_s, math.ceil(needed * 10.0 - 1e-9) / 10.0)

    def gcs_timeout_s(self) -> float:
        """FS_GCS_TIMEOUT for this flight (vehicle seconds): a vehicle that has heard no heartbeat
        of this ground station for that long lands by itself (it died, or its link did). Longer
        than the stall after which the ground station lands everyone itself (STALL_LAND_S, real
        seconds) and than two heartbeat periods, in vehicle time: a shorter stall is ridden out."""
        rate = max(link.clock_rate for link in self.links.links.values())
        real_s = max(STALL_LAND_S, 2.0 * HEARTBEAT_PERIOD_S) + 0.5
        return float(max(GCS_TIMEOUT_MIN_S, math.ceil(real_s * rate)))

    def flight_params(self) -> dict[str, float]:
        """The parameters this flight sets on every vehicle (each restored afterwards)."""
        params = {"GUID_TIMEOUT": self.guid_timeout_s}
        if self.settings.gcs_failsafe_land:
            params.update(FS_GCS_ENABLE=FS_GCS_LAND, FS_GCS_TIMEOUT=self.gcs_timeout_s())
        if self.settings.geofence:
            top = max(self.links.specs[n].alt_rel_m for n in self.names)
            # FENCE_ENABLE last: the fence is whole (polygon, type, action, ceiling) before it acts
            params.update(FENCE_TYPE=FENCE_TYPE_ALT_POLYGON, FENCE_ACTION=FENCE_ACTION_BRAKE,
                          FENCE_ALT_MAX=float(max(FENCE_ALT_MAX_MIN_M, math.ceil(top + FENCE_ALT_ABOVE_M))),
                          FENCE_ENABLE=1.0)
        return params

    def fence(self) -> list:
        """The geofence every vehicle gets (mission_type FENCE): the map's bounds grown by
        FENCE_OUTSIDE_MAP_M as an inclusion polygon; nothing where ``[flight] geofence`` is off."""
        if not self.settings.geofence:
            return []
        from mission_io.convert import map_fence
        from mission_io.items import fence_items

        return fence_items(map_fence(self.fleet, grow_m=FENCE_OUTSIDE_MAP_M))

    def _set_params(self) -> None:
        self.guid_timeout_s = self.fly_on_s()
        if self.guid_timeout_s > self.settings.guid_timeout_s:
            self.say(f"GUID_TIMEOUT {self.guid_timeout_s:g} s for this flight, not {self.settings.guid_timeout_s:g} s: "
                     "the links' round trip, a silence's detection and queueing need that long")
        wanted = self.flight_params()
        if "FS_GCS_TIMEOUT" in wanted:
            self.say(f"ground-station-loss failsafe: a vehicle that hears no heartbeat of this ground station "
                     f"for {wanted['FS_GCS_TIMEOUT']:g} s lands in place (FS_GCS_ENABLE {FS_GCS_LAND})")

        fence = self.fence()
        if fence:
            self.say(f"geofence: the map's bounds + {FENCE_OUTSIDE_MAP_M:g} m ({len(fence)} vertices) and "
                     f"{wanted['FENCE_ALT_MAX']:g} m up; a breach brakes the vehicle (FENCE_ACTION 4), the fleet holds "
                     "for it and lands it")

        def one(name):
            link, _ = self._vehicle(name)
            if fence:  # the polygon on board, read back, before the parameters that enable it
                with self.links.transaction(name):
                    protocol.upload(link, fence, mission_type=FENCE)
                    protocol.verify(link, fence, mission_type=FENCE)
            for param, new in wanted.items():
                old = protocol.get_param(link, param)
                if abs(old - new) > 1e-3:
                    protocol.set_param(link, param, new)
                    self.params.append(ParamChange(name, param, old, new))
        res = parallel(one, self.names)
        for p in self.params:
            self.say(f"parameter {p.name} on {p.vehicle}: {p.old:g} -> {p.new:g} (restored after the flight)")
        bad = [r for r in res.values() if not r.ok]
        if bad:
            raise FlightFailed("parameters not set, nobody armed: " + "; ".join(r.error for r in bad),
                               vehicles=[r.name for r in bad])

    def _arm(self) -> None:
        self.state = FlightState.ARMING
        self._cancelled()

        def one(name):
            link, _ = self._vehicle(name)
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, FlightMode.GUIDED, name="set mode GUIDED")
            protocol.command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, name="arm")
            self._armed.add(name)
        res = parallel(one, self.names)
        bad = [r for r in res.values() if not r.ok]
        if bad:
            raise FlightFailed("arming failed, nobody flies: " + "; ".join(r.error for r in bad),
                               vehicles=[r.name for r in bad])
        self.say(f"armed {len(self.names)} vehicle(s) in GUIDED")

    def _take_off(self) -> None:
        self.state = FlightState.TAKING_OFF
        self._cancelled()
        self.took_off = True

        def one(name):
            link, spec = self._vehicle(name)
            protocol.command(link, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, spec.alt_rel_m, name="takeoff")
        res = parallel(one, self.names)
        bad = [r.error for r in res.values() if not r.ok]
        failed = [r.name for r in res.values() if not r.ok]
        rate = max(link.clock_rate for link in self.links.links.values())
        deadline = time.monotonic() + self.settings.takeoff_timeout_s / rate
        while not bad:
            self._cancelled()
            low = [n for n in self.names if (self._vehicle(n)[0].telemetry.alt_rel_m or 0.0)
                   < self._vehicle(n)[1].alt_rel_m - ALT_TOL_M]
            if not low:
                self.say("every vehicle at its altitude over its start")
                return
            if time.monotonic() > deadline:
                failed += low
                for n in low:
                    link, spec = self._vehicle(n)
                    texts = "; ".join(link.telemetry.status_texts[-2:])
                    bad.append(f"vehicle {n!r} ({link.url}): did not reach {spec.alt_rel_m} m within "
                               f"{self.settings.takeoff_timeout_s:g} s (at {link.telemetry.alt_rel_m or 0.0:.2f} m)"
                               + (f"; it said: {texts}" if texts else ""))
            time.sleep(0.05)
        raise FlightFailed("take-off failed, nobody starts: " + "; ".join(bad), vehicles=failed)

    def _fly(self, progress) -> None:
        self.state = FlightState.RUNNING
        self.flying = list(self.names)
        self.flying_plan = self.plan
        self.supervisor = self._new_supervisor(self.plan, self.flying)

        def watch(snap):
            self.snapshot = snap
            self.state = FlightState.HOLDING if snap.state is SupervisorState.HOLDING else FlightState.RUNNING
            if progress:
                progress(snap)
        while True:
            self.report = self.supervisor.run(self.cancel, watch)
            if not self.report.lost or self.cancel.is_set():
                break
            self._replan_without(self.report.lost)  # a new supervisor, or FlightFailed
        if self.report.hold_expired is not None:
            held_s, why = self.report.hold_expired
            # ``run`` lands everyone in place (``_safe_end``): the fleet is held already
            raise FlightFailed(f"the fleet held for {held_s:.0f} s without the trouble clearing ({why}; "
                               f"[flight] hold_limit_s = {self.settings.hold_limit_s:g} s): every vehicle lands in place")
        if self.report.stalled_s is not None:
            self._set_mode(self.flying, FlightMode.LAND)
            self.say(f"the ground station stalled for {self.report.stalled_s:.1f} s (limit "
                     f"{self.supervisor.stall_land_s:g} s): every vehicle lands in place")
            raise FlightFailed(f"the ground station stalled for {self.report.stalled_s:.1f} s "
                               f"(limit {self.supervisor.stall_land_s:g} s): every vehicle landed in place")

    def _land_lost(self, names: list[str], every_s: float = 2.0) -> None:
        """Command LAND to lost vehicles until each is seen (its own telemetry) landing or disarmed:
        one whose link comes back after it was given up hovers in GUIDED with no targets, and its
        failsafe does not fire while it hears this ground station. For LAND_LOST_FOR_S at most (a
        link that never comes back: the vehicle's ground-station-loss failsafe lands it)."""
        waiting = list(names)
        deadline = time.monotonic() + LAND_LOST_FOR_S
        while waiting and time.monotonic() < deadline:
            for n in list(waiting):
                tel = self._vehicle(n)[0].telemetry
                if not tel.armed or tel.mode == FlightMode.LAND:
                    self.say(f"lost {n}: {'disarmed' if not tel.armed else 'landing'} (its telemetry says)")
                    waiting.remove(n)
                elif not self._vehicle(n)[0].lost:
                    self._set_mode([n], FlightMode.LAND)
            time.sleep(every_s)

    def _new_supervisor(self, plan: FleetPlan, names: list[str], previous: Supervisor | None = None) -> Supervisor:
        """A supervisor flying ``plan`` with the vehicles ``names`` on a new fleet clock; after a
        replan (``previous``) it keeps the flight's tracks, holds, clock rate and time flown."""
        links = {n: self.links.links[n] for n in names}
        alts = {n: self.links.specs[n].alt_rel_m for n in names}
        task = plan.task
        sup = Supervisor(links, plan.flyable, self.fleet.geo, alts, plan.grid, task.d_min_m, task.uav_radius_m,
                         plan.margin_m, self.settings.target_rate_hz, clock=self._clock,
                         accel_lead_s=self.settings.accel_lead_s, fly_on_s=self.guid_timeout_s,
                         rate_cap=self._stop_safe_rates(plan), hold_limit_s=self.settings.hold_limit_s,
                         lost_after_s=self.settings.lost_after_s)
        if previous is not None:
            sup.carry_on_from(previous)
        return sup

    def _replan_without(self, lost: dict[str, str]) -> None:
        """``lost`` (name: trouble) are landed in place if they answer; the other flying vehicles
        are planned anew from where they stand round the lost ones (``gcs.replan``) and fly on
        with a new supervisor. FlightFailed (everyone lands) where that cannot be done."""
        sup = self.supervisor
        tau = sup.fleet_clock.tau_s
        who = ", ".join(f"{n} ({why})" for n, why in sorted(lost.items()))
        for n, why in lost.items():
            self.lost[n] = (tau, why)
        survivors = [n for n in self.flying if n not in lost]
        self.say(f"LOST at tau {tau:.1f} s: {who}; landing it in place if it answers")
        threading.Thread(target=self._land_lost, args=(sorted(lost),), name="land-lost", daemon=True).start()
        if not self.settings.replan_on_loss:
            raise FlightFailed(f"{who} lost at tau {tau:.1f} s ([flight] replan_on_loss = false): every vehicle "
                               "lands in place", vehicles=sorted(lost))
        if not survivors:
            raise FlightFailed(f"{who} lost at tau {tau:.1f} s: nobody is left to fly", vehicles=sorted(lost))
        here = {n: sup.position_of(n) for n in self.flying}
        unknown = [n for n in survivors if here[n] is None]
        if unknown:
            raise FlightFailed(f"{who} lost; no position of {', '.join(unknown)} to replan from: every vehicle "
                               "lands in place")
        limits = MotionLimits(self.settings.accel_m_s2, self.settings.jerk_m_s3)
        zones = [lost_zone(n, *here[n], limits) for n in lost if here[n] is not None]
        self.say(f"replanning the other {len(survivors)} from where they stand, round "
                 + ", ".join(f"{z.name} at ({z.xy[0]:.1f}, {z.xy[1]:.1f}) m" for z in zones))
        started = time.monotonic()
        try:
            new = replan(self.fleet, self.flying_plan.grid, {n: here[n][0] for n in survivors}, zones,
                         self.plan.margin_m, self.plan.obstacle_margin_m)
        except GcsError as exc:
            raise FlightFailed(f"{who} lost at tau {tau:.1f} s, and replanning the others failed ({exc}): every "
                               "vehicle lands in place") from exc
        took = time.monotonic() - started
        self.replans.append((tau, sorted(lost), took))
        margin = "" if new.obstacle_margin_m >= self.plan.obstacle_margin_m else \
            f", obstacle margin {new.obstacle_margin_m:g} m (not {self.plan.obstacle_margin_m:g} m: they stand near walls)"
        self.say(f"replanned {len(survivors)} vehicle(s) in {took:.1f} s, verified: plan "
                 f"{new.report.min_separation_m:.3f} m, flyable trajectories {new.flyable_report.min_separation_m:.3f} m "
                 f"apart (d_min {new.task.d_min_m:g} m){margin}; flying on a new fleet clock from tau 0 "
                 f"({new.flyable.end_s:.1f} s of plan)")
        self.flying, self.flying_plan = survivors, new
        self.supervisor = self._new_supervisor(new, survivors, previous=sup)

    def _stop_safe_rates(self, plan: FleetPlan):
        """The clock's stop-safe cap of ``plan`` for this flight's GUID_TIMEOUT (``gcs.stop_safe``),
        or None where ``[flight] stop_safe`` is off."""
        if not self.settings.stop_safe:
            self.say("stop-safe speeds OFF ([flight] stop_safe = false): a vehicle whose targets stop "
                     "near an obstacle may fly into it")
            return None
        rates = stop_safe_rates(plan.flyable, plan.grid, plan.task.uav_radius_m, plan.obstacle_margin_m,
                                plan.task.d_min_m, plan.margin_m, self.guid_timeout_s,
                                MotionLimits(self.settings.accel_m_s2, self.settings.jerk_m_s3))
        self.say(describe_stop_safe(rates, plan.flyable.end_s))
        return rates

    def _end(self) -> None:
        self.state = FlightState.ENDING

        def one(name):
            link, spec = self._vehicle(name)
            mode = FlightMode.LAND if spec.end in LANDS_AT_END else FlightMode.LOITER  # a planned return: over home
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, mode, name=f"set mode {mode.name}")
        res = parallel(one, self.flying)
        bad = [r.error for r in res.values() if not r.ok]
        if bad:
            raise FlightFailed("end actions failed: " + "; ".join(bad))
        self._wait_landed([n for n in self.flying if self.links.specs[n].end in LANDS_AT_END])
        self.say("every vehicle has landed or hovers at its goal")

    def _wait_landed(self, names, timeout_s: float = 60.0) -> None:
        rate = max(link.clock_rate for link in self.links.links.values())
        deadline = time.monotonic() + timeout_s / rate
        while time.monotonic() < deadline:
            if all(not self._vehicle(n)[0].telemetry.armed for n in names):
                return
            time.sleep(0.1)
        log.warning("not every vehicle disarmed within %.0f s of landing", timeout_s)

    def _safe_end(self, failed_in: "FlightState") -> None:
        """After a failure or an abort: before take-off everybody disarms; from take-off on,
        the fleet holds where it is and every armed vehicle lands in place (a vehicle that is
        still climbing refuses to disarm: it must be landed)."""
        # a vehicle armed a moment ago may not have said so yet (HEARTBEAT comes once a second)
        armed = [n for n in self.names if self._vehicle(n)[0].telemetry.armed or n in self._armed]
        if failed_in in (FlightState.CHECKING, FlightState.ARMING, FlightState.IDLE):
            for n in armed:
                try:
                    protocol.command(self._vehicle(n)[0], mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, name="disarm")
                except GcsError as exc:
                    log.warning("%s", exc)
                    self._set_mode([n], FlightMode.LAND)
            return
        if self.cancel.is_set() or self.settings.land_if_takeoff_fails or self.supervisor is not None:
            self._hold_then_land(armed)
        else:
            self._set_mode(armed, FlightMode.LOITER)

    def _hold_then_land(self, names) -> None:
        if self.supervisor is not None and names:
            self.supervisor.hold()
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and self.supervisor.fleet_clock.rate > 0:
                self.supervisor.step()
                time.sleep(0.02)
            self._wait_stopped(names)
        else:
            self._set_mode(names, FlightMode.LOITER)
            self._wait_stopped(names)
        self._set_mode(names, FlightMode.LAND)
        self.say("holding, then landing in place: " + ", ".join(names) if names else "nobody was airborne")

    def _wait_stopped(self, names, timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            speeds = [sum(c * c for c in (self._vehicle(n)[0].telemetry.vel_ne_m_s or (0, 0))) ** 0.5 for n in names]
            if all(s < STOPPED_M_S for s in speeds):
                return
            time.sleep(0.05)

    def _set_mode(self, names, mode: FlightMode) -> None:
        res = parallel(lambda n: protocol.command(self._vehicle(n)[0], mav.MAV_CMD_DO_SET_MODE, 1, mode,
                                                  name=f"set mode {mode.name}"), list(names))
        for r in res.values():
            if not r.ok:
                log.warning("%s", r.error)

    def _restore_params(self) -> None:
        """Every parameter this flight changed, set back, each vehicle in its own thread (a dead
        link holds up no other); a vehicle whose link is lost is not asked (each try would wait
        for its timeouts), and whatever a link raises is reported, never let out of the flight."""
        def one(name):
            link, _ = self._vehicle(name)
            for p in reversed([p for p in self.params if p.vehicle == name]):  # FENCE_ENABLE off first
                if link.lost:
                    self.say(f"parameter {p.name} on {name} NOT restored (its link is lost): set it back to {p.old:g}")
                    continue
                try:
                    protocol.set_param(link, p.name, p.old)
                    self.say(f"parameter {p.name} on {name} restored to {p.old:g}")
                except Exception as exc:  # noqa: BLE001 -- pymavlink's reconnect raises AttributeError on a dead TCP link
                    self.say(f"parameter {p.name} on {name} NOT restored ({exc}): set it back to {p.old:g}")
        parallel(one, sorted({p.vehicle for p in self.params}))
