"""The flight supervisor: drives every vehicle along its flyable trajectory on one fleet clock.

Every step (``target_rate_hz`` times per second of vehicle time) it

1. reads each vehicle's position and velocity (telemetry) and compares it with where its
   trajectory was at the fleet time tau of that measurement: the *tracking error*;
2. chooses the clock's rate: 1 while every vehicle's *lateness* is below half the tracking
   margin m, falling linearly to 0 at m (a late vehicle makes the whole fleet wait; relative
   timing, hence separation, is kept); 0 with an emergency deceleration when a link is lost, a
   position is stale, a vehicle left GUIDED, an operator holds, a tracking error exceeds m, or
   the separation monitor sees a risk. Lateness is the tracking error without its part ahead
   along the path: a vehicle ahead is early, and a slower clock would leave it further ahead.
   ArduCopter is ahead where it brakes (it overshoots a slowing target: up to 0.12 m ahead at
   the fleet's stops in SITL's tlogs), so a symmetric error slowed the fleet at every stop;
3. predicts each vehicle over the next second from telemetry (its trajectory ahead at the
   present rate, plus its present position and velocity errors carried on) and holds the fleet
   when any two predictions come closer than d_min or one comes closer than the UAV radius to an
   obstacle; both judged by the verifier's own functions (``planner.verify.separation``,
   ``planner.maps.freespace``);
4. sends every vehicle its trajectory's state at tau as a SET_POSITION_TARGET_LOCAL_NED with
   position, velocity (x rate) and acceleration feed-forward (x rate^2, plus velocity x the
   rate's change; the acceleration taken ``accel_lead_s`` ahead, for ArduCopter's attitude lag):
   ArduCopter tracked such targets within 0.14 m (shared/ARDUCOPTER.md). Not
   SET_POSITION_TARGET_GLOBAL_INT: ArduCopter 4.7 drops its acceleration (it calls
   set_destination_posvel; seen in SITL's GUIDED target log: acceleration always 0, tracking
   errors of 0.3-0.46 m). The local frame is the vehicle's EKF origin, found from pairs of
   GLOBAL_POSITION_INT and LOCAL_POSITION_NED of the same instant (``ned_origin``).

Holds caused by trouble end by themselves when the trouble is gone (every vehicle back, in
GUIDED, within its margin); operator holds need ``resume()``. The clock and the links are
injected, so the supervisor runs on a stepped clock with fake links in tests.

The margin budget: what a hold costs when targets stop
------------------------------------------------------
"A hold is always safe" only if every way a vehicle can leave its trajectory fits in the margins
the plans keep: a tracking margin m (0.2 m) from every other vehicle's trajectory (d_min + 2 m
between any two) and an obstacle margin m_o (0.1 m) beyond the UAV radius.

1. Tracking. ArduCopter follows these targets within 0.08-0.11 m (SITL, 8 UAVs), the simulator
   within 0.09 m. The clock slows from m/2 of lateness and stops at m.
2. Latency is not lateness. A position is dated by the vehicle's ``time_boot_ms`` and the
   link's least one-way delay (TIMESYNC: ``gcs.link.RoundTrips``); a target is for the fleet
   time at which it arrives, and a position is judged against the target its vehicle had then
   (``_target_tau_at``). 0.3 s each way: 18.9 s for an 18.1 s plan, no hold (was 68-95 s).
3. Targets stop (this loop late, its process stopped, a link cut off or silent). ArduCopter
   flies its last target on, velocity and acceleration, for GUID_TIMEOUT T, then zeroes them:
   the vehicle overshoots the target's end point by b and comes back to it (ArduCopter SITL from
   1 m/s: full speed for T + 0.13 s, b = 0.59-0.60 m whatever T, back at 0.36 m/s to 0.04 m past
   the end point; in a bend it keeps the last acceleration and ends 0.05 m from the arc; the
   simulator: b = 0.54 m). So every vehicle
   cut off at one instant (a stalled ground station) stops at its last target's tau + T, and the
   supervisor, when it runs again, stops the clock at that tau (``_coast_tau``); a vehicle that
   falls silent alone stops at the tau of its last position + T + half a telemetry period, and
   the clock runs on at its rate to that tau and freezes there, so that the others overshoot and
   come back as it does, at the same fleet time (the clock used to hold a second after it,
   1.3 s of the others' flight: 0.32 m apart with d_min 0.5). T is chosen per flight
   (``gcs.flight.Flight.fly_on_s``): at least ``[flight] guid_timeout_s`` (0.5 s) and at least
   the links' round trip + SILENT_AFTER_S + a target period + 0.25 s of queueing, so that the
   fleet learns of a silence and its stop reaches the others before the silent vehicle stops.
   On straight legs this keeps the configuration at one fleet time up to how b differs with
   speed (at most b's part v^2/2a between a vehicle at full speed and one at rest: 0.2 s of
   plan, about 0.15 m of the slower one's start) -- inside m with the tracking error.
4. Wherever the path turns or ends within the stop's reach the straight fly-on and braking run
   leave it: at 1 m/s with T = 0.8 s, 1.4 m straight on (a 3 s stall before a corner took a
   simulated vehicle 0.15 m into the wall; in bends the tangent alone is b^2/2R, 0.12-0.15 m).
   No obstacle margin a plan can keep covers that, so the clock's rate is capped where a stop
   would not keep the margins (``gcs.stop_safe``: every vehicle's stop path at the clock's rate
   keeps the obstacle margin, every two d_min + m): stalls and silences cost no clearance at
   the price of a slower flight (18.9 s -> about 23 s for the demo's 8 UAVs).
5. The ground station's own lateness: a step later than LATE_STEP_S slows the clock to half
   rate for a second (the vehicles flew on meanwhile, so the clock first carries on over the gap);
   one later than GUID_TIMEOUT stops it where the vehicles stopped (3.); a stall of more than
   STALL_LAND_S real seconds lands every vehicle in place; a sped-up simulation flies only as
   fast as the machine keeps up with (``gcs.pace``).
"""
from __future__ import annotations

import enum
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.fleet import FlightSettings
from mission_io.geo import GeoFrame
from planner.flyable import FlyablePlan
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid
from planner.verify.separation import min_separation

from .fleet_clock import FleetClock
from .link import AUTOPILOT_COMPID, COPTER_MODES, STREAMS

log = logging.getLogger(__name__)
GUIDED = COPTER_MODES["GUIDED"]
PREDICT_S = 1.0
PREDICT_STEPS = 4
#: a vehicle's velocity error is its controller's transient, gone in a few tenths of a second
#: (a vehicle that keeps flying on is a lost link, held for by its own reason)
VELOCITY_ERROR_DECAY_S = 0.4
RESUME_AFTER_STEPS = 5  # trouble must be gone this many steps in a row before tau runs again
#: the period of the position telemetry the links ask for (vehicle seconds)
TELEMETRY_PERIOD_S = 1.0 / STREAMS["GLOBAL_POSITION_INT"]
#: a vehicle is *silent* when no position newer than its link's one-way delay plus this has come,
#: or no target has gone out to it for this long (vehicle seconds); see ``_coast_tau``
SILENT_AFTER_S = 3.0 * TELEMETRY_PERIOD_S
#: a step this late (vehicle seconds since the one before) slows the fleet clock to LATE_RATE for
#: a second of vehicle time
LATE_STEP_S = 0.25
LATE_RATE = 0.5
#: a step this late in *real* seconds lands every vehicle in place: whatever the stall, each vehicle
#: has stopped by its GUID_TIMEOUT and hovers (``_coast_tau``), so this is not about the vehicles
#: but about a ground station that cannot be trusted to fly them (judged on its own clock, as a
#: sped-up simulation must not make a busy machine's every hiccup a landing)
STALL_LAND_S = 2.5
#: a hold for trouble (not the operator's) that has not cleared after this many vehicle seconds
#: lands every vehicle in place: a fleet must not hover until its batteries are flat
HOLD_LIMIT_S = FlightSettings.hold_limit_s
#: while held, the progress line comes this often (vehicle seconds), not every second
HOLD_PROGRESS_EVERY_S = 5.0
#: the error a position's age stands for: what an acceleration of this size (the trajectories'
#: own, 40 % of WPNAV_ACCEL) makes of the prediction from position and velocity over that age
AGE_ACCEL_M_S2 = 1.0
ARRIVED_M = 0.3
ALONG_MIN_M = 0.02  # a path that moves less in a second round tau has no way along it (at rest)
#: position + velocity + acceleration, yaw and yaw rate left to the vehicle
TYPE_MASK = mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


class HoldReason(enum.Enum):
    OPERATOR = "operator hold"
    LINK_LOST = "link lost"
    STALE_POSITION = "no position"
    NOT_GUIDED = "left GUIDED"
    SEPARATION_RISK = "separation at risk"
    OBSTACLE_RISK = "obstacle clearance at risk"
    TRACKING = "off its trajectory by more than the margin"
    SILENT = "silent: it stops by its GUID_TIMEOUT, the fleet stops where it does"
    CUT_OFF = "no target reaches it: it stops by its GUID_TIMEOUT, the fleet stops where it does"
    GCS_STALLED = "ground station stalled: every vehicle stopped by its GUID_TIMEOUT, the fleet stops there"


class SupervisorState(enum.Enum):
    RUNNING = "running"
    HOLDING = "holding"
    DONE = "done"
    STALLED = "stalled"  # the ground station stalled past STALL_LAND_S: land everyone in place
    HOLD_EXPIRED = "hold expired"  # trouble held the fleet past its hold limit: land everyone in place
    VEHICLE_LOST = "vehicle lost"  # held for some vehicles' own trouble past lost_after_s: replan the others


#: the states that end ``Supervisor.run``
ENDS = (SupervisorState.DONE, SupervisorState.STALLED, SupervisorState.HOLD_EXPIRED, SupervisorState.VEHICLE_LOST)
#: a vehicle's own troubles that make it *lost* when they last (its link, its mode, its motion)
LOST_TROUBLES = frozenset({HoldReason.LINK_LOST, HoldReason.STALE_POSITION, HoldReason.NOT_GUIDED, HoldReason.TRACKING})


class MonotonicClock:
    """Real time (the default); tests pass a stepped one with the same two methods."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))


@dataclass
class VehicleView:
    """One vehicle as the supervisor saw it in the last step."""

    error_m: float = math.nan
    late_m: float = math.nan  # the error without its part ahead along the path (what slows the clock)
    ahead_m: float = 0.0  # the error's part along the path (negative: behind)
    max_error_m: float = 0.0
    trouble: HoldReason | None = None
    arrived_tau_s: float | None = None  # fleet time it was first within ARRIVED_M of its goal at rest
    age_s: float = math.nan  # of its newest position (vehicle seconds)


@dataclass
class Snapshot:
    tau_s: float
    rate: float
    state: SupervisorState
    holds: list[str]
    errors_m: dict[str, float]
    min_separation_m: float  # between measured positions, so far
    held_s: float = 0.0  # vehicle seconds the fleet has been held for trouble (0: not held for trouble)


@dataclass
class FlightReport:
    end_tau_s: float = 0.0
    vehicle_seconds: float = 0.0  # from the start of the clock to the end
    slow_s: float = 0.0  # below full rate
    stopped_s: float = 0.0
    lost_s: float = 0.0  # elapsed - tau: how far the fleet fell behind the plan
    min_separation_m: float = math.inf
    #: who were that close, and when (fleet time): what a live view names
    min_separation_pair: tuple[str, str] | None = None
    min_separation_tau_s: float | None = None
    max_error_m: dict[str, float] = field(default_factory=dict)
    arrival_error_s: dict[str, float] = field(default_factory=dict)  # flown arrival (vehicle time) - planned
    #: fleet time of each arrival seen in telemetry minus its trajectory's end: on one clock every
    #: vehicle arrives at its own end, however slowly the clock ran (a few tenths: its settling)
    arrival_tau_late_s: dict[str, float] = field(default_factory=dict)
    holds: list[tuple[float, str]] = field(default_factory=list)  # (tau, why) each time a hold began
    #: the ground station's own steps: the longest gap between two (vehicle seconds), how many
    #: were later than LATE_STEP_S, and the gap that landed the fleet (None: it did not)
    max_step_gap_s: float = 0.0
    late_steps: int = 0
    stalled_s: float | None = None
    #: (vehicle seconds held, why) when trouble held the fleet past the supervisor's hold limit
    hold_expired: tuple[float, str] | None = None
    #: {vehicle: its trouble} of the vehicles held for past ``lost_after_s`` (state VEHICLE_LOST)
    lost: dict[str, str] = field(default_factory=dict)


class Supervisor:
    def __init__(self, links: dict, flyable: FlyablePlan, geo: GeoFrame, alts_m: dict[str, float],
                 grid: OccupancyGrid, d_min_m: float, uav_radius_m: float, margin_m: float,
                 target_rate_hz: float = 10.0, clock=None, accel_lead_s: float = 0.0, fly_on_s: float = 0.5,
                 stall_land_s: float = STALL_LAND_S, rate_cap=None, hold_limit_s: float = HOLD_LIMIT_S,
                 lost_after_s: float | None = None):
        self.links, self.flyable, self.geo, self.alts = links, flyable, geo, alts_m
        #: GUID_TIMEOUT as set on the vehicles: how long one flies on at its last target's
        #: velocity when targets stop reaching it, before it stops (vehicle seconds)
        self.fly_on_s = float(fly_on_s)
        self.stall_land_s = float(stall_land_s)
        self.hold_limit_s = float(hold_limit_s)
        #: a hold for some vehicles' own trouble (LOST_TROUBLES) this long makes them lost (None: never)
        self.lost_after_s = lost_after_s
        self._trouble_since: float | None = None  # vehicle seconds at which a hold for trouble began
        self._own_trouble_since: dict[str, float] = {}  # name: vehicle seconds since its own trouble began
        #: ``gcs.stop_safe.StopSafeRates`` (or None: full rate everywhere): the clock runs only as
        #: fast as lets every vehicle whose targets stop stop in free space
        self.rate_cap = rate_cap
        self.accel_lead_s = float(accel_lead_s)
        self.names = list(flyable.paths)
        self.d_min, self.margin = d_min_m, margin_m
        self.checker = FreeSpaceChecker(grid, uav_radius_m)
        self.period_s = 1.0 / target_rate_hz
        self.clock = clock or MonotonicClock()
        # full rate from the start: every flyable trajectory leaves its start from rest, so the
        # clock's rate multiplies a zero velocity there (a ramp up would only make everyone late)
        self.fleet_clock = FleetClock(rate=1.0)
        self.state = SupervisorState.RUNNING
        self.views = {n: VehicleView() for n in self.names}
        self.report = FlightReport(max_error_m={n: 0.0 for n in self.names})
        self._operator_hold = False
        self._clear_steps = 0
        self._slow_until = -math.inf  # monotonic time until which a late step slows the clock
        self._rate_v: float | None = None  # ``rate_of_vehicle_time``, fixed at the first use
        self._holds: set[HoldReason] = set()
        self._history: list[tuple[float, float, float]] = []  # (monotonic, tau, rate) of recent steps
        self._last_now: float | None = None
        self._goal = {n: p.state(p.arrival_s)[0][0] for n, p in flyable.paths.items()}
        self._origins: dict = {}  # name: (the pairs it was found from, origin)
        #: every vehicle's positions as telemetry gave them: (monotonic time it was taken, x, y) in
        #: the map frame, one row per GLOBAL_POSITION_INT (what the flight's verdict judges)
        self.tracks: dict[str, list[tuple[float, float, float]]] = {n: [] for n in self.names}
        self._last_fix: dict = {}
        self._sent: dict[str, list[tuple[float, float]]] = {n: [] for n in self.names}  # (monotonic, target tau)

    def carry_on_from(self, previous: "Supervisor") -> None:
        """Go on with the flight ``previous`` flew (a replan): its tracks (every vehicle's,
        the lost ones' too: the verdict judges them all), its holds, its measured clock rate and
        the vehicle time flown so far."""
        self.tracks = previous.tracks
        for n in self.names:
            self.tracks.setdefault(n, [])
        self._rate_v = previous.rate_of_vehicle_time
        rep, old = self.report, previous.report
        rep.holds = list(old.holds)
        rep.vehicle_seconds = old.vehicle_seconds
        rep.min_separation_m = old.min_separation_m
        rep.min_separation_pair, rep.min_separation_tau_s = old.min_separation_pair, old.min_separation_tau_s
        rep.late_steps, rep.max_step_gap_s = old.late_steps, old.max_step_gap_s
        rep.max_error_m = dict(old.max_error_m)
        for n in self.names:
            self.views[n].max_error_m = old.max_error_m.get(n, 0.0)

    def position_of(self, name: str):
        """(map xy, speed m/s, age of that position in vehicle seconds) from the newest telemetry
        of ``name``, or None."""
        fix = self.links[name].telemetry.fix
        if fix is None:
            return None
        lat, lon, vn, ve, at = fix
        return (self.geo.to_map(lat, lon), float(math.hypot(vn, ve)),
                (self.clock.now() - at) * self.rate_of_vehicle_time)

    # --- operator ---------------------------------------------------------------------------
    def hold(self) -> None:
        self._operator_hold = True

    def resume(self) -> None:
        self._operator_hold = False

    @property
    def holds(self) -> list[str]:
        """Why the fleet holds now, as of the last step (the flight's snapshot lags up to a step of
        its own)."""
        return sorted(r.value for r in self._holds)

    @property
    def rate_of_vehicle_time(self) -> float:
        """Vehicle seconds per real second (a sped-up simulation runs faster than 1), as the links
        measured it when the flight began and kept for the flight: after a stall of this process
        the SYSTEM_TIME messages that waited in its sockets arrive together and the links' own
        estimate swings (0.25-0.8, then 1.2-3.9 for 1.5 s, on SITL), which read a flight at full
        speed as every vehicle silent."""
        if self._rate_v is None:
            rates = [getattr(link, "clock_rate", 1.0) for link in self.links.values()]
            self._rate_v = max(rates) if rates else 1.0
        return self._rate_v

    # --- one step ---------------------------------------------------------------------------
    def step(self) -> Snapshot:
        now = self.clock.now()
        if self._last_now is None:
            # the first targets reach the vehicles a link delay from now: they are for tau 0 (a
            # vehicle at rest that gets a target already moving starts late and lags)
            self.fleet_clock.tau_s = -self._lead_s()
        gap_real = 0.0 if self._last_now is None else now - self._last_now
        dt = gap_real * self.rate_of_vehicle_time
        step_s = dt  # the vehicle time this step covers (a late step's gap included)
        self._last_now = now
        fc = self.fleet_clock
        rep = self.report
        rep.max_step_gap_s = max(rep.max_step_gap_s, dt)
        if gap_real > self.stall_land_s:
            # this loop (or its whole process) stood still: every vehicle stopped by its own
            # GUID_TIMEOUT long ago; a ground station that stalls this long lands the fleet
            rep.stalled_s = gap_real
            self.state = SupervisorState.STALLED
            log.error("the ground station stalled for %.1f s (limit %.1f s): landing every vehicle in place",
                      gap_real, self.stall_land_s)
            return Snapshot(fc.tau_s, fc.rate, self.state, [HoldReason.GCS_STALLED.value],
                            {n: v.error_m for n, v in self.views.items()}, rep.min_separation_m)
        # where the fleet must stop for the vehicles that get no targets (or say nothing): each of
        # those stops by itself where its last target has moved on to after GUID_TIMEOUT
        coast = {n: c for n in self.names if (c := self._coast_tau(n, now)) is not None}
        stop_at = min(c[0] for c in coast.values()) if coast else None
        lead = self._lead_s()
        late = dt > LATE_STEP_S
        if late:
            # the vehicles flew on along their targets meanwhile (as far as GUID_TIMEOUT let them):
            # the clock carries on over the gap at its rate, and only then slows (LATE_RATE for a
            # second): a loop that runs late but still in time is a slower fleet, not a stopped one
            # (a stop and restart costs 4 s of flight, and under load late steps came every few
            # seconds: the 8-UAV flight stood still); one that missed GUID_TIMEOUT has every vehicle
            # stopped by itself, and ``stop_at`` stops the clock exactly there
            rep.late_steps += 1
            self._slow_until = now + 1.0 / self.rate_of_vehicle_time
            log.warning("ground station late: %.2f s of vehicle time since its last step (period %.2f s)",
                        dt, self.period_s)
            fc.advance(dt - self.period_s, fc.rate, stop_at=stop_at, lead_s=lead)
            dt = self.period_s
        seen = {n: self._observe(n, now, stop_at) for n in self.names}
        reasons = {v.trouble for v in self.views.values() if v.trouble is not None}
        if self._operator_hold:
            reasons.add(HoldReason.OPERATOR)
        risk = self._predicted_risk(seen, fc.rate)
        if risk:
            reasons.add(risk)
        late = {n: v.late_m for n, v in self.views.items() if not math.isnan(v.late_m)}
        target = min([1.0] + [self._rate_for(m) for m in late.values()])
        if now < self._slow_until:
            target = min(target, LATE_RATE)
        if self.rate_cap is not None:
            target = min(target, self.rate_cap.cap_at(fc.tau_s))
        if target < 1.0 and log.isEnabledFor(logging.DEBUG):
            who = max(late, key=late.get)
            v = self.views[who]
            log.debug("tau %.2f s: rate heading for %.2f, %s %.3f m late (tracking error %.3f m, %+.3f m along "
                      "the path)", fc.tau_s, target, who, late[who], v.error_m, v.ahead_m)
        stopped_for = []  # the vehicles the clock stops (or stands) for, this step
        if stop_at is not None and stop_at <= fc.tau_s + (lead + dt) * fc.rate + 1e-9:
            stopped_for = sorted(n for n, c in coast.items() if c[0] <= fc.tau_s + (lead + dt) * fc.rate + 1e-9)
            kinds = {coast[n][1] for n in stopped_for}
            if HoldReason.CUT_OFF in kinds and len(stopped_for) == len(self.names):
                reasons.add(HoldReason.GCS_STALLED)
            reasons |= kinds
        if reasons:
            self._clear_steps = 0
        else:
            self._clear_steps += 1
        held = bool(reasons) or (self._holds and self._clear_steps < RESUME_AFTER_STEPS)
        for r in reasons - self._holds:
            rep.holds.append((fc.tau_s, r.value))
            who = [n for n, v in self.views.items() if v.trouble is r]
            if r in (HoldReason.SILENT, HoldReason.CUT_OFF, HoldReason.GCS_STALLED):
                who = stopped_for
            log.warning("fleet hold at tau %.2f s: %s%s", fc.tau_s, r.value, f" ({', '.join(who)})" if who else "")
        self._holds = reasons if reasons else (self._holds if held else set())
        # a vehicle off by the margin already has the clock stopping; only the other reasons
        # (lost links, risks, an operator) brake harder. A silent vehicle stops the clock where
        # it stops itself (``stop_at``): until then the clock keeps its rate, as that vehicle does
        coasting = {HoldReason.SILENT, HoldReason.CUT_OFF, HoldReason.GCS_STALLED}
        slowing = (reasons or (self._holds if held else set())) - coasting
        urgent = bool(slowing - {HoldReason.TRACKING})
        want = 0.0 if held else target
        fc.advance(dt, want, emergency=urgent, stop_at=stop_at, lead_s=lead)
        self._history = (self._history + [(now, fc.tau_s, fc.rate)])[-50:]
        self._send_targets()
        self._track_arrivals(seen)
        done = fc.tau_s >= self.flyable.end_s and all(v.arrived_tau_s is not None for v in self.views.values())
        self.state = SupervisorState.DONE if done else (SupervisorState.HOLDING if held else SupervisorState.RUNNING)
        self.report.end_tau_s = fc.tau_s
        self.report.slow_s, self.report.stopped_s, self.report.lost_s = fc.slow_s, fc.stopped_s, fc.lost_s
        self.report.vehicle_seconds += step_s
        held_s = self._hold_for_trouble(held)
        return Snapshot(fc.tau_s, fc.rate, self.state, self.holds,
                        {n: v.error_m for n, v in self.views.items()}, self.report.min_separation_m, held_s)

    def _hold_for_trouble(self, held: bool) -> float:
        """How long (vehicle seconds) the fleet has been held for trouble; past ``hold_limit_s`` the
        state becomes HOLD_EXPIRED (the flight lands everyone). An operator's hold has no limit."""
        now = self.report.vehicle_seconds
        # how long each vehicle has been in its own trouble without a break (a vehicle that has
        # just come back off its path after a long hold for another reason is not lost)
        for n, v in self.views.items():
            if v.trouble in LOST_TROUBLES:
                self._own_trouble_since.setdefault(n, now)
            else:
                self._own_trouble_since.pop(n, None)
        trouble = self._holds - {HoldReason.OPERATOR}
        if not (held and trouble):
            self._trouble_since = None
            return 0.0
        if self._trouble_since is None:
            self._trouble_since = now
        held_s = now - self._trouble_since
        lost = {n: self.views[n].trouble.value for n, since in self._own_trouble_since.items()
                if self.lost_after_s is not None and now - since > self.lost_after_s}
        if lost and len(lost) < len(self.names):
            self.report.lost = lost
            self.state = SupervisorState.VEHICLE_LOST
            log.error("held for %.0f s, lost after %.0f s in trouble: %s", held_s, self.lost_after_s,
                      ", ".join(f"{n} ({why})" for n, why in sorted(lost.items())))
        elif held_s > self.hold_limit_s:
            who = sorted({n for n, v in self.views.items() if v.trouble in trouble})
            why = ", ".join(sorted(r.value for r in trouble)) + (f" ({', '.join(who)})" if who else "")
            self.report.hold_expired = (held_s, why)
            self.state = SupervisorState.HOLD_EXPIRED
            log.error("the fleet has held for %.0f s (limit %.0f s): %s; landing every vehicle in place",
                      held_s, self.hold_limit_s, why)
        return held_s

    def _rate_for(self, error_m: float) -> float:
        """1 below half the margin, 0 at the margin."""
        lo, hi = 0.5 * self.margin, self.margin
        return float(min(1.0, max(0.0, (hi - error_m) / (hi - lo))))

    def _tau_at(self, t_mono: float) -> float:
        """The fleet clock's tau at a monotonic time: between steps as interpolated, after the last
        step carried on at the clock's rate. Most positions are taken after the last step; held at
        that step's tau they read as ahead of the trajectory by up to a step of flight (0.1 m at
        1 m/s, half the margin), and a hold-up of this loop added its whole length to that."""
        if not self._history:
            return self.fleet_clock.tau_s
        t_last, tau_last, _ = self._history[-1]
        if t_mono >= t_last:
            return tau_last + (t_mono - t_last) * self.rate_of_vehicle_time * self.fleet_clock.rate
        ts = [h[0] for h in self._history]
        taus = [h[1] for h in self._history]
        return float(np.interp(t_mono, ts, taus))

    def _target_tau_at(self, name: str, t_mono: float) -> float:
        """The tau of the target a vehicle was flying to at a monotonic time: the one sent a link
        delay before (carried on at the clock's rate after the last one). A position is judged
        against what its vehicle had been told, not against the clock: over a slow link the
        clock's own changes of rate reach the vehicle a round trip after they are measured, and
        judged against the clock they came back as lateness, slowed the clock again and made it
        swing (0.3 s each way: +-0.2 m, holds every second; ``tests/test_stalls.py``)."""
        sent = self._sent[name]
        if not sent:
            return self._tau_at(t_mono)
        t = t_mono - self.links[name].round_trips.one_way_s
        t_last, tau_last = sent[-1]
        if t >= t_last:
            return tau_last + (t - t_last) * self.rate_of_vehicle_time * self.fleet_clock.rate
        ts, taus = zip(*sent)
        return float(np.interp(t, ts, taus))

    def _rate_at(self, t_mono: float) -> float:
        """The clock's rate at the last step at or before a monotonic time (the present rate after)."""
        rate = self.fleet_clock.rate
        for t, _, r in reversed(self._history):
            if t <= t_mono:
                return r
        return rate

    def _observe(self, name: str, now: float, stop_at: float | None = None):
        """(position, velocity, tau of the measurement, the trajectory's position and velocity at
        that tau) in the map frame, or None; sets the view."""
        link, view = self.links[name], self.views[name]
        tel = link.telemetry
        view.trouble = None
        if link.lost:
            view.trouble = HoldReason.LINK_LOST
        fix = tel.fix
        if view.trouble is None and fix is None:
            view.trouble = HoldReason.STALE_POSITION
        elif view.trouble is None and (tel.mode != GUIDED or not tel.armed):
            view.trouble = HoldReason.NOT_GUIDED
        if fix is None:
            view.error_m = view.late_m = math.nan
            return None
        lat, lon, vn, ve, at = fix
        xy = self.geo.to_map(lat, lon)
        if self._last_fix.get(name) is not fix:
            self._last_fix[name] = fix
            self.tracks[name].append((at, float(xy[0]), float(xy[1])))
        vel = self.geo.enu_to_map(np.array([ve, vn]))
        tau_m = self._target_tau_at(name, at)
        if stop_at is not None:
            tau_m = min(tau_m, max(stop_at, self.fleet_clock.tau_s))  # nobody flies past where they all stop
        # the trajectory at tau_m, and the way along it: over a second round tau_m, so that it is
        # known at a stop too
        pos, vel_then, _ = self.flyable.paths[name].state(np.array([tau_m, tau_m - 0.5, tau_m + 0.5]))
        off = xy - pos[0]
        view.error_m = float(np.hypot(*off))
        way = pos[2] - pos[1]
        length = float(np.hypot(*way))
        view.ahead_m = float(off @ way) / length if length > ALONG_MIN_M else 0.0
        view.late_m = float(np.sqrt(max(0.0, view.error_m ** 2 - max(0.0, view.ahead_m) ** 2)))
        view.max_error_m = max(view.max_error_m, view.error_m)
        self.report.max_error_m[name] = view.max_error_m
        # a position older than the link makes it is uncertain too: its error may have grown since,
        # by the velocity error and an acceleration, for the age beyond the link's own latency and
        # one telemetry period (that much age every position has, and it is judged at its own
        # time: latency is not lateness; a silent vehicle's age is ``_coast_tau``'s business)
        age = max(0.0, (now - at) * self.rate_of_vehicle_time)
        view.age_s = age
        excess = min(max(0.0, age - self._one_way_s(name) - TELEMETRY_PERIOD_S), SILENT_AFTER_S)
        dv = float(np.hypot(*(vel - vel_then[0] * self._rate_at(at))))
        aged = dv * excess + 0.5 * AGE_ACCEL_M_S2 * excess * excess
        if view.error_m + aged > self.margin and view.trouble is None:
            view.trouble = HoldReason.TRACKING
        return xy, vel, tau_m, pos[0], vel_then[0]

    def _predicted_risk(self, seen: dict, rate: float) -> HoldReason | None:
        """Where every vehicle will be over the next second if nothing changes; a risk if two
        come closer than d_min or one comes closer than its radius to an obstacle."""
        s = np.linspace(0.0, PREDICT_S, PREDICT_STEPS + 1)
        tau = self.fleet_clock.tau_s
        pred = {}
        for name, obs in seen.items():
            if obs is None:
                continue
            xy, vel, _, p_then, v_then = obs
            ahead, _, _ = self.flyable.paths[name].state(tau + rate * s)
            carried = VELOCITY_ERROR_DECAY_S * (1.0 - np.exp(-s / VELOCITY_ERROR_DECAY_S))
            pred[name] = ahead + (xy - p_then) + np.outer(carried, vel - v_then * rate)
        names = list(pred)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                now_d = float(np.hypot(*(pred[a][0] - pred[b][0])))
                if now_d < self.report.min_separation_m:
                    self.report.min_separation_m, self.report.min_separation_pair = now_d, (a, b)
                    self.report.min_separation_tau_s = tau
                if now_d > self.d_min + 2 * PREDICT_S * 3.0:
                    continue  # too far apart to meet within the horizon
                d, *_ = min_separation(s, pred[a], s, pred[b])
                if d < self.d_min:
                    return HoldReason.SEPARATION_RISK
        if not names:
            return None
        # each prediction as two segments; the exact clearance only where a cheap lower bound of it
        # is below zero (most of a flight is further than that from any obstacle)
        mid = len(s) // 2
        a_pts = np.array([pred[n][0] for n in names] + [pred[n][mid] for n in names])
        b_pts = np.array([pred[n][mid] for n in names] + [pred[n][-1] for n in names])
        bounds = self.checker.segment_clearance_lower_bounds(a_pts, b_pts)
        for k in np.nonzero(bounds < 0)[0]:
            if self.checker.segment_clearance(a_pts[k], b_pts[k]) < 0:
                return HoldReason.OBSTACLE_RISK
        return None

    def ned_origin(self, name: str):
        """(map-frame xy, down offset) of a vehicle's local NED origin, or None while unknown."""
        pairs = self.links[name].telemetry.local_pairs
        known = self._origins.get(name)
        if not pairs or (known is not None and known[0] is pairs):
            return known[1] if known else None  # no pairs yet, or no new ones (the link replaces the list)
        p = np.array(pairs[-10:], dtype=float)
        xy = self.geo.to_map(p[:, 0], p[:, 1]) - self.geo.enu_to_map(np.column_stack([p[:, 4], p[:, 3]]))
        # relative altitude is up from home, local z down from the origin: their sum is the
        # origin's height below home (0 when the EKF origin is home, as on a fresh vehicle)
        origin = (np.median(xy, axis=0), float(np.median(p[:, 5] + p[:, 2])))
        self._origins[name] = (pairs, origin)
        return origin

    def _one_way_s(self, name: str) -> float:
        """The link's one-way delay in vehicle seconds (half its least TIMESYNC round trip)."""
        return self.links[name].round_trips.one_way_s * self.rate_of_vehicle_time

    def _lead_s(self) -> float:
        """The largest one-way delay of the fleet's links (vehicle seconds)."""
        return max(self._one_way_s(n) for n in self.names)

    def _coast_tau(self, name: str, now: float) -> float | None:
        """(the fleet time at which a vehicle that gets no more targets stops by itself, why), or
        None while it is neither silent nor cut off.

        Cut off: its link has held a target unsent for SILENT_AFTER_S (a blocked link), or no
        target has gone out to it for GUID_TIMEOUT (this loop or its process stood still). It flies on at its last target's velocity for GUID_TIMEOUT
        and then stops where that target has moved on to: at the last target's tau plus
        GUID_TIMEOUT at the last target's rate. Silent: its newest position is older than the
        link's one-way delay, a telemetry period and SILENT_AFTER_S; its uplink is taken to have gone when its
        downlink did (a radio out of range), so its last target is the one it had when it took
        that position, half a telemetry period on. Both stop as an instant freeze of tau does
        (ArduCopter zeroes the target's velocity and acceleration, shared/ARDUCOPTER.md), so the
        fleet freezes its clock at that tau: everyone overshoots and settles the same way, on
        their paths, as at one instant of the plan."""
        rate_v = self.rate_of_vehicle_time
        stops = []
        link = self.links[name]
        sent = link.last_target_sent
        # cut off: a target has waited unsent in its link's mailbox (a blocked link), or none went
        # out for GUID_TIMEOUT (this loop stood still: the vehicle has stopped by now). Not
        # merely a late step: while the clock stands, the last target's tau *is* the stop, and
        # a late step read as a stop would hold the clock there for ever
        pending = link.pending_since
        blocked = pending is not None and (now - pending) * rate_v > SILENT_AFTER_S
        if sent is not None and (blocked or (now - sent[0]) * rate_v > self.fly_on_s):
            tau_sent, rate_sent = sent[1]
            stops.append((tau_sent + self.fly_on_s * rate_sent, HoldReason.CUT_OFF))
        fix = self.links[name].telemetry.fix
        # (a position comes every telemetry period, a link delay after it was taken)
        if fix is not None and (now - fix[4]) * rate_v > self._one_way_s(name) + TELEMETRY_PERIOD_S + SILENT_AFTER_S:
            stops.append((self._tau_at(fix[4]) + (self.fly_on_s + 0.5 * TELEMETRY_PERIOD_S) * self._rate_at(fix[4]),
                          HoldReason.SILENT))
        return min(stops, key=lambda x: x[0]) if stops else None

    def _send_targets(self) -> None:
        fc = self.fleet_clock
        for n in self.names:
            # a target reaches the vehicle one link delay after it leaves: it is for the tau of
            # then, so that the vehicle is where the plan has it at the fleet time of the moment
            # (latency is not lateness)
            tau = fc.tau_s + self._one_way_s(n) * fc.rate
            self._sent[n] = (self._sent[n] + [(self.clock.now(), tau)])[-50:]
            # the acceleration ``accel_lead_s`` of vehicle time ahead (FlightSettings.accel_lead_s)
            pos, v, a = self.flyable.paths[n].state(np.array([tau, tau + self.accel_lead_s * fc.rate]))
            origin = self.ned_origin(n)
            if origin is None:
                continue  # no local frame yet: the vehicle holds its last target (or its take-off)
            # the target's tau moves at rate + lead x d(rate)/dt: its velocity must match its
            # positions, or a vehicle over a slow link overshoots wherever the clock changes rate
            lead = self._one_way_s(n)
            tau_rate = fc.rate + lead * fc.rate_per_s
            vel = v[0] * tau_rate
            acc = a[1] * tau_rate ** 2 + v[0] * fc.rate_per_s
            e, nn = self.geo.map_to_enu(pos[0] - origin[0])
            ve, vn = self.geo.map_to_enu(vel)
            ae, an = self.geo.map_to_enu(acc)
            link = self.links[n]
            # never waits: the link's own thread sends it (a blocked link holds up no other)
            link.offer_target((tau, fc.rate), "set_position_target_local_ned", 0, link.sysid, AUTOPILOT_COMPID,
                              mav.MAV_FRAME_LOCAL_NED, TYPE_MASK, float(nn), float(e), float(origin[1] - self.alts[n]),
                              float(vn), float(ve), 0.0, float(an), float(ae), 0.0, 0.0, 0.0)

    def _track_arrivals(self, seen: dict) -> None:
        for name, obs in seen.items():
            view = self.views[name]
            if obs is None or view.arrived_tau_s is not None:
                continue
            xy, vel, tau_m, _, _ = obs
            path = self.flyable.paths[name]
            if tau_m >= path.arrival_s - 1e-6 and np.hypot(*(xy - self._goal[name])) < ARRIVED_M \
                    and np.hypot(*vel) < 0.2:
                view.arrived_tau_s = tau_m
                # arrival error in vehicle time: the clock's slow-downs are part of it
                self.report.arrival_error_s[name] = self.report.vehicle_seconds - path.arrival_s
                self.report.arrival_tau_late_s[name] = tau_m - path.arrival_s

    def telemetry_paths(self):
        """Every vehicle's track as telemetry reported it, as ``TimedPath``s on one time axis
        (vehicle seconds from the first sample of any vehicle), for ``planner.verify``."""
        from planner.solution import TimedPath

        rows = {n: np.array(r, dtype=float).reshape(-1, 3) for n, r in self.tracks.items()}
        starts = [r[0, 0] for r in rows.values() if len(r)]
        t0 = min(starts) if starts else 0.0
        rate = self.rate_of_vehicle_time
        paths = []
        for n, r in rows.items():
            if len(r) == 0:
                continue
            keep = np.concatenate([[True], np.diff(r[:, 0]) > 1e-6])  # strictly increasing times
            r = r[keep]
            paths.append(TimedPath(n, (r[:, 0] - t0) * rate, r[:, 1:]))
        return paths

    # --- the loop ---------------------------------------------------------------------------
    def run(self, cancel=None, progress=None, progress_every_s: float = 1.0, timeout_s: float | None = None) -> FlightReport:
        """Step until every vehicle has arrived (or ``cancel`` is set); returns the report."""
        last_progress = -math.inf
        was_holding = False
        started = self.clock.now()
        while True:
            t0 = self.clock.now()
            snap = self.step()
            # a hold is said when it begins and then every HOLD_PROGRESS_EVERY_S, not every second
            holding = snap.state is SupervisorState.HOLDING
            every = HOLD_PROGRESS_EVERY_S if holding else progress_every_s
            if progress and (snap.state in ENDS or (holding and not was_holding)
                             or self.report.vehicle_seconds - last_progress >= every):
                last_progress = self.report.vehicle_seconds
                progress(snap)
            was_holding = holding
            if snap.state in ENDS or (cancel is not None and cancel.is_set()):
                break
            if timeout_s is not None and t0 - started > timeout_s:
                log.warning("supervisor gave up after %.0f s", timeout_s)
                break
            self.clock.sleep(self.period_s / self.rate_of_vehicle_time - (self.clock.now() - t0))
        return self.report
