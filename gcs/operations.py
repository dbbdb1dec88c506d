"""Fleet operations: connect, plan, upload and verify, start together, keep the schedule, abort.

Start together (ArduCopter): every vehicle goes GUIDED, arms (retried while its pre-arm
checks fail, e.g. no GPS yet), takes off to its layer; when all are up, a common start time
T0 is taken from the vehicles' own clocks (SYSTEM_TIME; in a sped-up simulation the GCS
measures how fast that clock runs) plus a margin, written into every mission's NAV_DELAY
(time-of-day form) and uploaded and verified again; then AUTO and MISSION_START. Each
mission's TAKEOFF item completes at once (already at altitude) and its NAV_DELAY holds the
vehicle until T0, so all start on one clock.
"""
from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.build import trajectory_of
from mission_io.fleet import Fleet, VehicleSpec
from mission_io.items import Mission

from . import protocol
from .errors import CommandFailed, GcsError
from .link import VehicleLink

log = logging.getLogger(__name__)
GUIDED, AUTO, LOITER, RTL = 4, 3, 5, 6
WP_RADIUS_CM = 10.0  # ArduCopter's 2 m waypoint radius cuts corners by up to 2 m: far more than d_min


@dataclass
class VehicleResult:
    name: str
    ok: bool
    error: str | None = None
    seconds: float = 0.0


def parallel(fn, names: list[str], max_workers: int = 32) -> dict[str, VehicleResult]:
    """Run fn(name) for every vehicle at once; errors are collected per vehicle, not raised."""
    out: dict[str, VehicleResult] = {}

    def run(name):
        t0 = time.monotonic()
        try:
            fn(name)
            return VehicleResult(name, True, None, time.monotonic() - t0)
        except GcsError as exc:
            return VehicleResult(name, False, str(exc), time.monotonic() - t0)

    with cf.ThreadPoolExecutor(max_workers=min(max_workers, max(1, len(names)))) as pool:
        for r in pool.map(run, names):
            out[r.name] = r
    return out


class FleetLinks:
    """One link per vehicle of a fleet."""

    def __init__(self, fleet: Fleet):
        self.fleet = fleet
        self.links: dict[str, VehicleLink] = {}
        self.specs: dict[str, VehicleSpec] = {v.name: v for v in fleet.vehicles}

    def connect(self, heartbeat_timeout_s: float = 10.0) -> dict[str, VehicleResult]:
        def one(name):
            spec = self.specs[name]
            link = VehicleLink(name, spec.url, spec.sysid)
            self.links[name] = link
            link.wait_heartbeat(heartbeat_timeout_s)
        return parallel(one, list(self.specs))

    def close(self) -> None:
        for link in self.links.values():
            link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- missions -----------------------------------------------------------------------
    def upload_and_verify(self, missions: dict[str, Mission], names=None, progress=None) -> dict[str, VehicleResult]:
        def one(name):
            link = self.links[name]
            items = missions[name].items
            protocol.upload(link, items, progress=(lambda k, n: progress(name, k, n)) if progress else None)
            protocol.verify(link, items)
        return parallel(one, names or list(missions))

    def holds_mission(self, name: str, mission: Mission) -> str | None:
        """None if the vehicle holds the mission, else why not (e.g. after a reboot)."""
        try:
            return protocol.compare(mission.items, protocol.download(self.links[name]))
        except GcsError as exc:
            return str(exc)

    # --- start together -----------------------------------------------------------------
    def take_off(self, name: str, arm_timeout_s: float = 120.0) -> None:
        link, spec = self.links[name], self.specs[name]
        protocol.set_param(link, "WPNAV_RADIUS", WP_RADIUS_CM)
        protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED, name="set mode GUIDED")
        deadline = time.monotonic() + arm_timeout_s
        while True:
            try:
                protocol.command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, name="arm")
                break
            except CommandFailed:
                if time.monotonic() > deadline:
                    texts = "; ".join(link.telemetry.status_texts[-2:])
                    raise CommandFailed(name, link.url, f"arm (pre-arm checks: {texts})",
                                        mav.MAV_RESULT_FAILED) from None
                time.sleep(0.5)
        protocol.command(link, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, spec.alt_rel_m, name="takeoff")
        deadline = time.monotonic() + 60.0
        while (link.telemetry.alt_rel_m or 0.0) < spec.alt_rel_m - 0.15:
            if time.monotonic() > deadline:
                raise GcsError(f"vehicle {name!r} ({link.url}): did not reach {spec.alt_rel_m} m after takeoff")
            time.sleep(0.05)

    def common_start_time(self, margin_real_s: float = 3.0, margin_vehicle_s: float = 2.0) -> float:
        """A whole-second UTC, on the vehicles' clocks, that every vehicle can make."""
        latest, rate = None, 1.0
        for link in self.links.values():
            utc = link.vehicle_utc_now()
            if utc is None:
                raise GcsError(f"vehicle {link.name!r} ({link.url}): no SYSTEM_TIME yet: cannot agree a start time")
            latest = utc if latest is None else max(latest, utc)
            rate = max(rate, link.clock_rate)
        return float(math.ceil(latest + margin_real_s * rate + margin_vehicle_s))

    def start(self, missions: dict[str, Mission]) -> tuple[float, dict[str, VehicleResult]]:
        """Take off, agree T0, upload the missions with T0, AUTO + MISSION_START."""
        names = list(missions)
        results = parallel(self.take_off, names)
        ready = [n for n in names if results[n].ok]
        if not ready:
            return math.nan, results
        t0 = self.common_start_time(margin_real_s=4.0 + 0.5 * len(ready) / 8)
        timed = {n: with_start_time(missions[n], t0) for n in ready}
        up = self.upload_and_verify(timed, ready)
        for n in ready:
            if not up[n].ok:
                results[n] = up[n]
        go = [n for n in ready if up[n].ok]

        def auto(name):
            link = self.links[name]
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, AUTO, name="set mode AUTO")
            protocol.command(link, mav.MAV_CMD_MISSION_START, 0, 0, name="mission start")
            late = (link.vehicle_utc_now() or 0.0) - t0
            if late > 0:  # it will start late: the others do not wait for it
                raise GcsError(f"vehicle {name!r} ({link.url}): started {late:.1f} s after the common start time")
        for n, r in parallel(auto, go).items():
            if not r.ok:
                results[n] = r
        missions.update(timed)
        return t0, results

    def abort(self, mode: int = LOITER) -> dict[str, VehicleResult]:
        """Every vehicle to LOITER (or RTL) at once."""
        return parallel(lambda n: protocol.command(self.links[n], mav.MAV_CMD_DO_SET_MODE, 1, mode,
                                                   name="set mode " + ("RTL" if mode == RTL else "LOITER")),
                        list(self.links))


def with_start_time(mission: Mission, start_utc_s: float) -> Mission:
    """The mission with its NAV_DELAY set to the time of day ``start_utc_s``."""
    tm = time.gmtime(round(start_utc_s))
    items = [replace(it, param1=-1.0, param2=float(tm.tm_hour), param3=float(tm.tm_min), param4=float(tm.tm_sec))
             if it.command == mav.MAV_CMD_NAV_DELAY else it for it in mission.items]
    return Mission(mission.name, items, mission.home_lat_deg, mission.home_lon_deg, mission.home_alt_amsl_m,
                   mission.cruise_speed_m_s, {**mission.meta, "start_utc_s": start_utc_s})


@dataclass
class ScheduleReport:
    max_error_s: dict[str, float] = field(default_factory=dict)
    corrections: dict[str, int] = field(default_factory=dict)


class ScheduleKeeper:
    """Keeps every vehicle on the plan's clock with DO_CHANGE_SPEED corrections.

    Twice a second (of vehicle time) it projects each vehicle's position on its planned path
    near where the plan says it should be, turns the distance it is behind (or ahead) into
    seconds, and asks for the planned leg speed scaled by 1 + gain x error (clamped), when that
    differs from the last request by more than 3 % or the vehicle has moved on to another
    mission item since (the mission's own DO_CHANGE_SPEED items replace the requested speed).
    Real copters lose time to acceleration at starts and corners; this wins it back. The
    largest timing error per vehicle is reported.
    """

    def __init__(self, links: FleetLinks, missions: dict[str, Mission], t0_utc: float, gain: float = 0.6,
                 max_change: float = 0.3, period_s: float = 0.5):
        self.links, self.t0 = links, t0_utc
        self.paths = {n: trajectory_of(m, links.fleet.geo) for n, m in missions.items()}
        self.gain, self.max_change, self.period_s = gain, max_change, period_s
        self.report = ScheduleReport({n: 0.0 for n in missions}, {n: 0 for n in missions})
        self._last: dict[str, float] = {}  # the speed last asked of each vehicle ...
        self._seq: dict[str, int | None] = {}  # ... and its mission item then
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="schedule", daemon=True)

    def start(self) -> "ScheduleKeeper":
        self._thread.start()
        return self

    def stop(self) -> ScheduleReport:
        self._stop.set()
        self._thread.join(2.0)
        return self.report

    def timing_error(self, name: str) -> float | None:
        """Seconds behind the plan (negative: ahead), or None when it cannot be told."""
        link = self.links.links[name]
        tel = link.telemetry
        utc = tel.position_utc_s  # when the position was measured, on the vehicle's clock
        path = self.paths[name]
        if utc is None or tel.lat_deg is None:
            return None
        t = utc - self.t0
        if t < 0 or t > path.arrival_s:
            return None
        xy = self.links.fleet.geo.to_map(tel.lat_deg, tel.lon_deg)
        s_plan, v_plan = _arc_at(path, t)
        if v_plan < 0.05:
            return None  # holding: the vehicle's own hold timer rules
        s_act = _project(path, xy, s_plan, window_m=3.0)
        return (s_plan - s_act) / v_plan

    def _run(self) -> None:
        # the period is in vehicle seconds: a sped-up simulation needs the keeper as often
        while not self._stop.wait(self.period_s / max(l.clock_rate for l in self.links.links.values())):
            self.step()

    def step(self) -> None:
        """One correction round over every vehicle."""
        for name, link in self.links.links.items():
            if name not in self.paths or link.lost:
                continue
            e = self.timing_error(name)
            if e is None:
                continue
            self.report.max_error_s[name] = max(self.report.max_error_s[name], abs(e))
            _, v_plan = _arc_at(self.paths[name], link.telemetry.position_utc_s - self.t0)
            want = v_plan * (1.0 + max(-self.max_change, min(self.max_change, self.gain * e)))
            last = self._last.get(name)
            seq = link.telemetry.mission_seq
            if self._seq.get(name) != seq:
                last = None  # a DO_CHANGE_SPEED item of the mission may have replaced our speed since
            if last is None or abs(want - last) > 0.03 * max(last, 0.1):
                link.send("command_long", link.sysid, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 1, want, -1, 0, 0, 0, 0)
                self._last[name] = want
                self._seq[name] = seq
                self.report.corrections[name] += 1


def _arc_at(path, t: float) -> tuple[float, float]:
    """(distance along the path at time t, planned speed at t)."""
    seg = np.hypot(*np.diff(path.xy_m, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = float(np.interp(t, path.t_s, cum))
    k = int(np.clip(np.searchsorted(path.t_s, t, side="right") - 1, 0, len(seg) - 1)) if len(seg) else 0
    dt = path.t_s[k + 1] - path.t_s[k] if len(seg) else 1.0
    return s, float(seg[k] / dt) if len(seg) and dt > 0 else 0.0


def _project(path, xy, s_hint: float, window_m: float) -> float:
    """Arc length of the point of the path nearest to xy, within window_m of s_hint."""
    pts = path.xy_m
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    best, best_s = math.inf, s_hint
    for k in range(len(seg)):
        if seg[k] <= 0 or cum[k + 1] < s_hint - window_m or cum[k] > s_hint + window_m:
            continue
        d = pts[k + 1] - pts[k]
        u = float(np.clip(np.dot(xy - pts[k], d) / (seg[k] ** 2), 0.0, 1.0))
        dist = float(np.hypot(*(pts[k] + u * d - xy)))
        if dist < best:
            best, best_s = dist, float(cum[k] + u * seg[k])
    return best_s
