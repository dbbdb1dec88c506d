"""Fleet operations: one link per vehicle, connect, upload and verify, the fleet's abort.

Flying a plan is ``gcs.flight`` (checks, arming, take-off, the supervisor on the fleet clock).
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import enum
import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.fleet import Fleet, VehicleSpec
from mission_io.items import Mission

from . import protocol
from .errors import GcsError
from .link import AUTOPILOT_COMPID, FlightMode, VehicleLink, gps_fix_name, mode_name, system_status_name
from .preflight import ekf_ok
from .timeouts import HEARTBEAT_TIMEOUT_S

log = logging.getLogger(__name__)
#: real seconds for a vehicle's HEARTBEAT to show a mode or arming state after the command
#: (ArduCopter sends one a second)
MODE_CONFIRM_S = 5.0
#: vehicle seconds a landing in place may take until the vehicle disarms (ArduCopter descends at
#: LAND_SPEED, 0.5 m/s, below LAND_ALT_LOW: about 6 s from the fleet's 3 m, then it detects the
#: landing and disarms)
LANDED_CONFIRM_S = 60.0
ON_THE_GROUND_M = 0.3  # an armed vehicle this low is disarmed, not landed
STOPPED_M_S = 0.15
BRAKE_S = 4.0  # real seconds LOITER may take to stop it before LAND


class Outcome(str, enum.Enum):
    """What an operation came to for one vehicle (a str: it goes into JSON as its value)."""

    OK = "ok"
    FAILED = "failed"
    NOT_CONFIRMED = "not confirmed"  # an abort its telemetry did not confirm (``NotConfirmed``)


@dataclass
class VehicleResult:
    name: str
    ok: bool
    error: str | None = None
    seconds: float = 0.0
    detail: str | None = None  # what fn returned (e.g. what an abort confirmed)
    outcome: Outcome | None = None  # OK or FAILED from ``ok`` unless given

    def __post_init__(self):
        if self.outcome is None:
            self.outcome = Outcome.OK if self.ok else Outcome.FAILED


def parallel(fn, names: list[str], max_workers: int = 32) -> dict[str, VehicleResult]:
    """Run fn(name) for every vehicle at once; errors are collected per vehicle, not raised."""
    out: dict[str, VehicleResult] = {}

    def run(name):
        t0 = time.monotonic()
        try:
            out = fn(name)
            return VehicleResult(name, True, None, time.monotonic() - t0, out if isinstance(out, str) else None)
        except GcsError as exc:
            outcome = Outcome.NOT_CONFIRMED if isinstance(exc, NotConfirmed) else Outcome.FAILED
            return VehicleResult(name, False, str(exc), time.monotonic() - t0, outcome=outcome)

    with cf.ThreadPoolExecutor(max_workers=min(max_workers, max(1, len(names)))) as pool:
        for r in pool.map(run, names):
            out[r.name] = r
    return out


class FleetLinks:
    """One link per vehicle of a fleet (recording DIR/NAME.tlog of each when ``tlog_dir`` is given).

    ``hold=True`` (every command that changes missions or flies): the fleet is held for this
    process first (``gcs.fleet_lock``: FleetHeld names the process that holds it) and its view of
    the vehicles is published for read-only commands until ``close()``.

    A vehicle's mission protocol is one transaction at a time (``transaction``): an upload, a
    read-back and a flight's preflight read-back or fence upload never interleave on it."""

    def __init__(self, fleet: Fleet, tlog_dir=None, hold: bool = False):
        self.fleet = fleet
        self.tlog_dir = None if tlog_dir is None else Path(tlog_dir)
        self.links: dict[str, VehicleLink] = {}
        self.specs: dict[str, VehicleSpec] = {v.name: v for v in fleet.vehicles}
        self._lock = None
        self._rows_fn = self.status_rows  # what is published while held (``publish``)
        self._transactions = {v.name: threading.Lock() for v in fleet.vehicles}
        #: items of the plan's mission each vehicle was verified to hold by this process (read back)
        self.verified_items: dict[str, int] = {}
        if hold:
            from .fleet_lock import FleetLock

            self._lock = FleetLock(fleet).acquire()
            self._lock.publish(lambda: self._rows_fn())

    def publish(self, rows_fn) -> None:
        """Publish ``rows_fn()`` (a fuller view than ``status_rows``) for read-only commands instead."""
        self._rows_fn = rows_fn

    @contextlib.contextmanager
    def transaction(self, name: str, wait: bool = True):
        """The vehicle's mission protocol for this block alone; without ``wait``, MissionBusy at
        once when another transaction has it."""
        lock = self._transactions[name]
        if not lock.acquire(blocking=wait):
            raise MissionBusy(f"vehicle {name!r}: its mission is being uploaded or read back: ask again in a moment",
                              vehicles=(name,))
        try:
            yield
        finally:
            lock.release()

    def open(self, name: str) -> VehicleLink:
        """Open one vehicle's link (its tlog, its signing key) without waiting for it to speak;
        LinkError when the link cannot be opened."""
        spec = self.specs[name]
        tlog = None if self.tlog_dir is None else self.tlog_dir / f"{name}.tlog"
        link = VehicleLink(name, spec.url, spec.sysid, tlog_path=tlog, signing_key=spec.signing_key)
        self.links[name] = link
        return link

    def connect(self, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S) -> dict[str, VehicleResult]:
        def one(name):
            self.open(name).wait_heartbeat(heartbeat_timeout_s)
        return parallel(one, list(self.specs))

    def close(self) -> None:
        for link in self.links.values():
            link.close()
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def status_rows(self, connected: dict[str, VehicleResult] | None = None,
                    on_board: dict[str, str | None] | None = None) -> list[dict]:
        """Every vehicle's state as ``gcs status --json`` gives it, from the links as they are.
        ``on_board``: what a download of each vehicle's mission showed against the fleet
        (``mission_problem``: None when it could be the fleet's mission); never downloaded here,
        as the fleet lock publishes these rows every second."""
        return [self.status_row(v.name, (connected or {}).get(v.name), on_board) for v in self.fleet.vehicles]

    def status_row(self, name: str, r: VehicleResult | None = None, on_board: dict[str, str | None] | None = None
                   ) -> dict:
        """One vehicle's row of ``status_rows`` (the daemon's /vehicles carries it too)."""
        v = self.specs[name]
        link = self.links.get(v.name)
        t = link.telemetry if link else None
        heard = link is not None and math.isfinite(link.age_s("HEARTBEAT"))
        return {"name": v.name, "state": link.state.value if link else "unavailable",
                 "connected": r.ok if r else heard, "error": r.error if r else (None if heard else "not heard"),
                 "heartbeat_age_s": _finite_or_none(link.age_s("HEARTBEAT")) if link else None,
                 "signing": link.signing_problem() if link else None,
                 **self._telemetry_fields(v, t),
                 "mission_on_board": None if on_board is None or v.name not in on_board
                 else (on_board[v.name] or "take-off at its start, last waypoint at its goal"),
                 "plan_mission_items": self.verified_items.get(v.name),
                 "schedule_error_m": None,  # only a flight has a schedule: ask the daemon that flies it
                 "dropped_packets": None if not link else dict(link.dropped),
                 "peer": None if not link or link.peer is None else f"{link.peer[0]}:{link.peer[1]}"}

    def _telemetry_fields(self, v: VehicleSpec, t) -> dict:
        """What a vehicle's telemetry says of it, for a status row (None where it said nothing yet)."""
        at = t.position_deg() if t else None
        xy = None if at is None else self.fleet.geo.to_map(*at)
        vel = None if t is None else t.vel_ne_m_s
        off = None if xy is None or v.start is None else math.hypot(xy[0] - v.start[0], xy[1] - v.start[1])
        return {"mode": None if not t else mode_name(t.mode, None) or t.mode, "armed": bool(t and t.armed),
                "system_status": None if not t else system_status_name(t.system_status),
                "lat_deg": None if at is None else at[0], "lon_deg": None if at is None else at[1],
                "x_m": None if xy is None else round(float(xy[0]), 3),
                "y_m": None if xy is None else round(float(xy[1]), 3),
                "alt_rel_m": None if not t else t.alt_rel_m,
                "heading_deg": None if not t else t.heading_deg,
                "ground_speed_m_s": None if vel is None else round(math.hypot(*vel), 2),
                "start_distance_m": None if off is None else round(off, 3),  # from the fleet file's start
                "gps_fix": None if not t else t.gps_fix, "gps_fix_name": None if not t else gps_fix_name(t.gps_fix),
                "satellites": None if not t else t.satellites,
                "battery_pct": None if not t else t.battery_pct,
                "battery_v": None if not t or t.battery_v is None else round(t.battery_v, 2),
                "ekf_ok": None if not t else ekf_ok(t.ekf_flags),
                "ekf_flags": None if not t else t.ekf_flags,
                "ready_to_arm": None if not t else prearm_ok(t),
                "mission_item": None if not t else t.mission_seq,
                "mission_items": None if not t else t.mission_total}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- missions -----------------------------------------------------------------------
    def upload_and_verify(self, missions: dict[str, Mission], names=None, progress=None) -> dict[str, VehicleResult]:
        def one(name):
            link = self.links[name]
            items = missions[name].items
            with self.transaction(name):
                self.verified_items.pop(name, None)
                protocol.upload(link, items, progress=(lambda k, n: progress(name, k, n)) if progress else None)
                protocol.verify(link, items)
                self.verified_items[name] = len(items)
        return parallel(one, names or list(missions))

    def upload_plan(self, plan, names=None, progress=None) -> dict[str, VehicleResult]:
        """Upload a fleet plan's missions, refused (GcsError) unless the verifier accepted them
        as encoded."""
        why = plan.missions_refusal()
        if why:
            raise GcsError(f"upload refused: {why}")
        return self.upload_and_verify(plan.missions, names, progress)

    def missions_on_board(self, start_tol_m: float | None = None, starts=None) -> dict[str, str | None]:
        """Each vehicle's mission, downloaded, against the fleet (``mission_problem``): None where it
        could be this fleet's, else why not (a failed download says why). ``starts``: planned starts
        of vehicles whose start is their telemetry, checked within ``start_tol_m``."""
        out: dict[str, str | None] = {}

        def one(name):
            start = (starts or {}).get(name)
            tol = ON_BOARD_TOL_M if start is None or start_tol_m is None else start_tol_m
            with self.transaction(name):
                items = protocol.download(self.links[name])
            out[name] = mission_problem(items, self.specs[name], self.fleet.geo, start, tol)
        for name, r in parallel(one, [n for n in self.specs if n in self.links]).items():
            if not r.ok:
                out[name] = f"its mission could not be read: {r.error}"
        return {n: out[n] for n in self.specs if n in out}  # in the fleet's order, not the downloads

    def holds_mission(self, name: str, mission: Mission, wait: bool = True) -> str | None:
        """None if the vehicle holds the mission, else why not (e.g. after a reboot). Without
        ``wait``, MissionBusy while another transaction has the vehicle's mission protocol."""
        with self.transaction(name, wait):
            return self._compare(name, mission)

    def _compare(self, name: str, mission: Mission) -> str | None:
        try:
            return protocol.compare(mission.items, protocol.download(self.links[name]))
        except GcsError as exc:
            return str(exc)

    def abort(self, mode_timeout_s: float = MODE_CONFIRM_S, landed_timeout_s: float | None = LANDED_CONFIRM_S
              ) -> dict[str, VehicleResult]:
        """Without a flight in this process: every vehicle stops where it is (LOITER, which
        brakes within a metre) and lands in place; vehicles on the ground are disarmed. Each is
        confirmed from its own telemetry (``confirm_abort``): a HEARTBEAT after the command in
        LAND (and, unless ``landed_timeout_s`` is None, a later one disarmed: landed), or
        disarmed; a vehicle not heard from is NOT CONFIRMED (no heartbeat). Every vehicle of the
        fleet has a result, those whose link could not be opened too."""
        def one(name):
            link = self.links.get(name)
            if link is None:
                raise NotConfirmed(name, "no heartbeat", "its link could not be opened")
            return confirm_abort(link, mode_timeout_s, landed_timeout_s)
        return parallel(one, list(self.specs))


def prearm_ok(t) -> bool | None:
    """The autopilot's own pre-arm verdict (SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK bit, which
    ArduPilot sets while its pre-arm checks pass); None when it does not report one."""
    bit = mav.MAV_SYS_STATUS_PREARM_CHECK
    if t.sensors_present is None or not t.sensors_present & bit:
        return None
    return bool(t.sensors_health & bit)


#: how far the mission's take-off and last waypoint may be from the fleet's start and goal: the
#: missions are quantised to 1e-7 degrees (about 1 cm, ``planning.ENCODED_TOL_M`` 2 cm)
ON_BOARD_TOL_M = 0.05


def mission_problem(items: list, spec: VehicleSpec, geo, start_xy=None, start_tol_m: float = ON_BOARD_TOL_M
                    ) -> str | None:
    """Why the mission a vehicle holds (downloaded ``items``, item 0 home) cannot be one planned
    for it by this fleet, without planning: none at all, a take-off away from its start
    (``start_xy``, else the fleet file's; none known: not checked), a take-off altitude not the
    fleet's, or a last waypoint away from its goal (its start, for a planned return). None: it
    could be (the flight's preflight then compares it item by item with the plan)."""
    from mission_io.items import NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT

    if len(items) <= 1:
        return "holds no mission" + (": only its home" if items else "")
    start = start_xy if start_xy is not None else spec.start
    takeoff = items[1]
    if takeoff.command != NAV_TAKEOFF:
        return f"holds another mission: item 1 is {takeoff.name}, not this ground station's NAV_TAKEOFF"
    if abs(takeoff.z - spec.alt_rel_m) > ON_BOARD_TOL_M:
        return f"holds another mission: it takes off to {takeoff.z:g} m, the fleet flies at {spec.alt_rel_m:g} m"

    def off(item, xy) -> float:
        return float(math.hypot(*(geo.to_map(item.lat_deg, item.lon_deg) - np.asarray(xy, dtype=float))))

    if start is not None and off(takeoff, start) > start_tol_m:
        return (f"holds another mission: its take-off is {off(takeoff, start):.2f} m from its start "
                f"({start[0]:g}, {start[1]:g})")
    last = [it for it in items[1:] if it.command in (NAV_WAYPOINT, NAV_LAND)]
    end, what = (start, "start (a planned return)") if spec.end == "rtl" and start is not None else (spec.goal, "goal")
    if last and off(last[-1], end) > ON_BOARD_TOL_M:
        return f"holds another mission: it ends {off(last[-1], end):.2f} m from its {what} ({end[0]:g}, {end[1]:g})"
    return None


def _finite_or_none(x: float) -> float | None:
    """Seconds for JSON: inf (never heard) is null, JSON has no Infinity."""
    return round(x, 2) if math.isfinite(x) else None


class MissionBusy(GcsError):
    """Another mission transaction has the vehicle (an upload, a read-back, a flight's checks)."""


class NotConfirmed(GcsError):
    """An abort that the vehicle's own telemetry did not confirm: ``NOT CONFIRMED (why)``."""

    def __init__(self, name: str, why: str, detail: str = ""):
        self.name, self.why, self.detail = name, why, detail
        super().__init__(f"NOT CONFIRMED ({why})" + (f": {detail}" if detail else ""))


def _heartbeat_after(link: VehicleLink, since: float, ok, timeout_s: float) -> bool:
    """Wait (at most ``timeout_s`` real seconds) for a HEARTBEAT that arrived after ``since`` and
    whose telemetry satisfies ``ok(telemetry)``; False on the timeout, or once the link is lost
    (nothing more will come)."""
    deadline = time.monotonic() + timeout_s
    while True:
        tel = link.telemetry
        beat = tel.last_heartbeat
        if beat is not None and beat > since:
            # the link sets the beat's time before its mode and arming: read them a moment later,
            # and only if no newer beat came meanwhile
            time.sleep(0.005)
            if ok(tel) and tel.last_heartbeat == beat:
                return True
        if time.monotonic() >= deadline or (link.lost and time.monotonic() > since + link.lost_after_s):
            return False
        time.sleep(0.05)


def _blind_land(link: VehicleLink) -> None:
    """LAND sent once, unanswered: a vehicle we cannot hear may still hear us."""
    try:
        link.send("command_long", link.sysid, AUTOPILOT_COMPID, mav.MAV_CMD_DO_SET_MODE, 0, 1, FlightMode.LAND, 0, 0, 0, 0, 0)
    except (GcsError, OSError) as exc:
        log.debug("%s: blind LAND not sent: %s", link.name, exc)


def confirm_abort(link: VehicleLink, mode_timeout_s: float = MODE_CONFIRM_S,
                  landed_timeout_s: float | None = LANDED_CONFIRM_S) -> str:
    """Stop one vehicle and land it in place (on the ground: disarm it), and confirm it from its
    own HEARTBEAT: the mode (LAND) and later the disarmed state, each seen in a HEARTBEAT that
    came after the command. Returns what was confirmed; raises NotConfirmed saying why not."""
    name = link.name
    if link.lost:  # never heard, or not for lost_after_s: nothing it says can confirm anything
        _blind_land(link)
        age = link.age_s("HEARTBEAT")
        heard = "never heard from" if math.isinf(age) else f"none for {age:.1f} s"
        raise NotConfirmed(name, "no heartbeat", f"{heard}; LAND was sent without an answer")
    t0 = time.monotonic()
    rate = max(getattr(link, "clock_rate", 1.0) or 1.0, 1e-3)
    if not link.telemetry.armed:
        # disarmed, as of a HEARTBEAT that may be seconds old: a newer one must say so
        if not _heartbeat_after(link, t0, lambda t: True, mode_timeout_s):
            raise NotConfirmed(name, "no heartbeat", f"none within {mode_timeout_s:g} s")
        if not link.telemetry.armed:
            return "on the ground, disarmed (its HEARTBEAT)"
    alt = link.telemetry.alt_rel_m  # unknown: taken as airborne (LAND on the ground disarms too)
    if alt is not None and alt <= ON_THE_GROUND_M:
        try:
            protocol.command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, name="disarm")
        except GcsError as exc:
            log.warning("%s", exc)  # its HEARTBEAT says whether it took it
        if _heartbeat_after(link, time.monotonic(), lambda t: not t.armed, mode_timeout_s):
            return f"on the ground, disarmed (its HEARTBEAT, {time.monotonic() - t0:.1f} s)"
        # it would not disarm (climbing?): land it
    return _land(link, t0, rate, mode_timeout_s, landed_timeout_s)


def _land(link: VehicleLink, t0: float, rate: float, mode_timeout_s: float, landed_timeout_s: float | None) -> str:
    name = link.name
    try:
        protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, FlightMode.LOITER, name="set mode LOITER")
        deadline = time.monotonic() + BRAKE_S
        while time.monotonic() < deadline:
            vn, ve = link.telemetry.vel_ne_m_s or (0.0, 0.0)
            if (vn * vn + ve * ve) ** 0.5 < STOPPED_M_S:
                break
            time.sleep(0.05)
    except GcsError as exc:
        log.warning("%s (landing at once)", exc)
    refused = None
    try:
        protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, FlightMode.LAND, name="set mode LAND")
    except GcsError as exc:
        refused = str(exc)  # its HEARTBEAT may still show LAND (an answer lost): look
    sent = time.monotonic()
    if not _heartbeat_after(link, sent, lambda t: t.mode == FlightMode.LAND or not t.armed, mode_timeout_s):
        tel = link.telemetry
        if link.lost:
            raise NotConfirmed(name, "no heartbeat", f"none for {link.age_s('HEARTBEAT'):.1f} s after LAND"
                               + (f" ({refused})" if refused else ""))
        raise NotConfirmed(name, f"its HEARTBEAT says {mode_name(tel.mode)}, not LAND",
                           refused or f"LAND was accepted, but not taken within {mode_timeout_s:g} s")
    in_land = time.monotonic() - t0
    if not link.telemetry.armed:
        return f"landed in place, disarmed (its HEARTBEAT, {in_land:.1f} s)"
    if landed_timeout_s is None:
        return f"landing in place: LAND seen in its HEARTBEAT after {in_land:.1f} s"
    if _heartbeat_after(link, sent, lambda t: not t.armed, landed_timeout_s / rate):
        return (f"landed in place: LAND seen in its HEARTBEAT after {in_land:.1f} s, disarmed after "
                f"{time.monotonic() - t0:.1f} s")
    tel = link.telemetry
    alt = "unknown" if tel.alt_rel_m is None else f"{tel.alt_rel_m:.2f} m"
    if link.lost:
        raise NotConfirmed(name, "no heartbeat", f"LAND seen after {in_land:.1f} s, then none for "
                                                 f"{link.age_s('HEARTBEAT'):.1f} s (last at {alt})")
    raise NotConfirmed(name, "not landed", f"in {mode_name(tel.mode)}, still armed at {alt} after "
                                           f"{landed_timeout_s:g} s of vehicle time")
