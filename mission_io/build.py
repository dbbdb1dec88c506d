"""A timed path in the map frame -> the mission items an autopilot flies on schedule, and back.

The mission of one UAV (ArduPilot layout):

0. home at the start point (ArduPilot replaces item 0 by its home on upload; PX4 keeps no home
   item and numbers the mission from 0, so for PX4 the same list is uploaded without it),
1. NAV_TAKEOFF to the altitude layer,
2. NAV_DELAY until the common start time: time-of-day form (param1 = -1, UTC hour, minute,
   second; whole seconds, which is what ArduPilot stores) or, as an option, a relative delay,
3. per leg of the plan: DO_CHANGE_SPEED (ground speed = leg length / leg duration) where the
   speed changes, then NAV_WAYPOINT at the leg's end. A wait becomes a NAV_DELAY of its exact
   length in seconds after that waypoint (``HoldEncoding.DELAY``, the default: ArduPilot keeps
   the delay as float seconds and the copter stops at a waypoint followed by a delay), or the
   waypoint's hold time param1 rounded *up* to ``hold_resolution_s`` (``HoldEncoding.WAYPOINT``,
   for autopilots without NAV_DELAY). Either way no wait ends before its planned time: a
   vehicle never leaves a hold early. Rounding up makes the later legs later; the missions as
   encoded are judged again (``trajectory_of`` + ``planner.verify``) before any upload.
   Legs that neither turn nor change speed are merged first,
4. the end: nothing (the copter holds at its last waypoint), NAV_LAND or NAV_RETURN_TO_LAUNCH.

Plan time 0 is the start time. ``trajectory_of`` decodes a mission into the ideal timed
trajectory it encodes (constant speed per leg, holds, the delays).

What real autopilots do differently: ArduCopter ignores the acceptance radius (it uses
WPNAV_RADIUS, 2 m), blends through waypoints that have no hold, and accelerates along jerk-
limited S-curves, so an AUTO mission runs late at every stop and corner. The mission is the
vehicle's own copy of the plan and the artifact people inspect; in flight the GCS drives every
vehicle along the flyable version of the plan on one fleet clock (``gcs.supervisor``).
"""
from __future__ import annotations

import enum
import math
import time as _time
from dataclasses import dataclass

import numpy as np

from planner.solution import TimedPath, merge_straight

from .errors import MissionFormatError
from .geo import GeoFrame
from .start import start_delay_problem
from .items import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
    NAV_DELAY,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Mission,
    MissionItem,
    deg_to_e7,
)

class EndAction(enum.StrEnum):
    """What a vehicle does at the end of its mission (a fleet file's ``end``; a str, so files and
    JSON keep the word)."""

    HOVER = "hover"  # LOITER at the goal
    LAND = "land"  # LAND at the goal
    RTL = "rtl"  # a planned return to the start, landed there


END_ACTIONS = tuple(a.value for a in EndAction)
#: end actions that end on the ground (a planned return lands over home)
LANDS_AT_END = frozenset({EndAction.LAND, EndAction.RTL})
TIME_TOL_S = 1e-3  # a leg flown at the previous speed may miss its time by this much
QUANTISATION_TOL_M = 0.01  # a waypoint stays this close to the planned point
STRAIGHT_TOL_M = 0.01  # breakpoints this close to a straight, steady motion are merged


class HoldEncoding(enum.Enum):
    """How a wait at a waypoint is written into the mission."""

    DELAY = "delay"  # NAV_WAYPOINT, then NAV_DELAY of the exact wait (float seconds)
    WAYPOINT = "waypoint"  # NAV_WAYPOINT hold time param1, rounded up to hold_resolution_s


@dataclass(frozen=True)
class MissionOptions:
    """How to encode a path: altitude layer, start, end, autopilot quantisation."""

    alt_rel_m: float = 2.0
    end: str = "hover"
    start_utc_s: float | None = None  # time-of-day NAV_DELAY until this UNIX time (whole seconds)
    start_delay_s: float | None = None  # or a relative NAV_DELAY of this many seconds
    max_speed_m_s: float = 1.05  # the vehicle's limit (see ``build_mission``)
    hold_encoding: HoldEncoding = HoldEncoding.DELAY
    hold_resolution_s: float = 1.0  # WAYPOINT holds: ArduCopter stores them in whole seconds; 0: exact
    acceptance_radius_m: float = 0.0  # ArduCopter ignores it; PX4 honours it
    straight_tol_m: float = STRAIGHT_TOL_M  # breakpoints this close to a steady straight motion merge
    vehicle_speed_tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.end not in END_ACTIONS:
            raise MissionFormatError("mission options", "end", f"must be one of {END_ACTIONS}, got {self.end!r}")
        if not (math.isfinite(self.alt_rel_m) and self.alt_rel_m > 0):
            raise MissionFormatError("mission options", "alt_rel_m", f"must be > 0, got {self.alt_rel_m}")
        if self.start_utc_s is not None and self.start_delay_s is not None:
            raise MissionFormatError("mission options", "start", "give start_utc_s or start_delay_s, not both")
        if self.start_delay_s is not None and start_delay_problem(self.start_delay_s):
            raise MissionFormatError("mission options", "start_delay_s", start_delay_problem(self.start_delay_s))
        if self.start_utc_s is not None and not (math.isfinite(self.start_utc_s) and 0 <= self.start_utc_s < 2**31):
            raise MissionFormatError("mission options", "start_utc_s", f"must be a UNIX time, got {self.start_utc_s!r}")


def legs_of(path: TimedPath, hold_resolution_s: float,
            straight_tol_m: float = STRAIGHT_TOL_M) -> list[tuple[np.ndarray, float, float]]:
    """(end point, leg duration, hold after the leg) per leg; a wait at the very start is a
    zero-length first leg, a wait at the very end is dropped. With ``hold_resolution_s`` > 0
    holds are rounded *up* to it, so that no hold ends before its planned time."""
    p = merge_straight(path.simplified(), straight_tol_m)
    t, xy = p.t_s, p.xy_m
    legs: list[list] = []
    for k in range(len(t) - 1):
        dt = float(t[k + 1] - t[k])
        moved = float(np.hypot(*(xy[k + 1] - xy[k]))) > 1e-9
        if moved:
            legs.append([xy[k + 1], dt, 0.0])
        elif legs:
            legs[-1][2] += dt
        else:
            legs.append([xy[k], 0.0, dt])  # waits before moving: hold at the start point
    if legs and legs[-1][1] > 0:
        legs[-1][2] = 0.0  # a wait at the very end is at the goal, where the UAV stays anyway
    if hold_resolution_s > 0:
        for leg in legs:
            leg[2] = math.ceil(leg[2] / hold_resolution_s - 1e-9) * hold_resolution_s
    return [(np.asarray(e), float(d), float(h)) for e, d, h in legs]


def build_mission(path: TimedPath, frame: GeoFrame, options: MissionOptions) -> Mission:
    """The mission items of one UAV's timed path (see the module docstring for the layout).

    Positions are quantised to 1e-7 degrees (about 1 cm), rounding each waypoint towards the
    previous one so that no leg gets longer; leg speeds are computed from the quantised
    positions so that every waypoint keeps its planned time. Where a very short leg would then
    need more than ``max_speed_m_s`` (the vehicle's limit) it is flown at the limit and the
    few milliseconds it runs over are caught up on the next leg. A planned leg faster than the
    limit is an error.
    """
    items: list[MissionItem] = []
    alt = float(options.alt_rel_m)

    def add(**kw):
        items.append(MissionItem(seq=len(items), **kw))

    def pos(xy, prev=None):
        """The 1e-7 degree integers of a point and where they put it in the map frame. Of the
        roundings within 1 cm of the point, the one nearest the previous waypoint is taken, so
        a leg is never longer than planned; leg speeds come from the quantised positions, so
        that the decoded timing is exact."""
        lat, lon, _ = frame.to_wgs84(xy)
        la, lo = float(lat) * 1e7, float(lon) * 1e7
        best = None
        for x in {math.floor(la), math.ceil(la)}:
            for y in {math.floor(lo), math.ceil(lo)}:
                q = frame.to_map(x / 1e7, y / 1e7)
                err = float(np.hypot(*(q - xy)))
                key = float(np.hypot(*(q - prev))) if prev is not None else err
                if err <= QUANTISATION_TOL_M and (best is None or key < best[0]):
                    best = (key, x, y, q)
        if best is None:  # cannot happen away from the poles; nearest rounding then
            x, y = deg_to_e7(float(lat)), deg_to_e7(float(lon))
            return x, y, frame.to_map(x / 1e7, y / 1e7)
        return best[1], best[2], best[3]

    sx, sy, prev = pos(np.asarray(path.xy_m[0]))
    add(frame=FRAME_GLOBAL, command=NAV_WAYPOINT, current=0, x=sx, y=sy, z=float(frame.alt_amsl_m))
    add(frame=FRAME_GLOBAL_RELATIVE_ALT, command=NAV_TAKEOFF, param4=math.nan, x=sx, y=sy, z=alt)
    if options.start_utc_s is not None:
        start = float(options.start_utc_s)
        if abs(start - round(start)) > 1e-6:
            raise MissionFormatError(path.name, "start_utc_s", "a time-of-day start must be a whole second")
        tm = _time.gmtime(round(start))
        add(frame=FRAME_MISSION, command=NAV_DELAY, param1=-1.0, param2=float(tm.tm_hour), param3=float(tm.tm_min),
            param4=float(tm.tm_sec))
    elif options.start_delay_s is not None:
        add(frame=FRAME_MISSION, command=NAV_DELAY, param1=float(options.start_delay_s), param2=-1.0, param3=-1.0,
            param4=-1.0)
    speed = None
    debt = 0.0  # seconds a short leg ran over (quantisation), to be caught up on the next leg
    prev_planned = np.asarray(path.xy_m[0], dtype=float)
    by_waypoint = options.hold_encoding is HoldEncoding.WAYPOINT
    resolution = options.hold_resolution_s if by_waypoint else 0.0
    for end, dt, hold in legs_of(path, resolution, options.straight_tol_m):
        x, y, q = pos(end, prev)
        length = float(np.hypot(*(q - prev)))
        if length > 1e-9:
            if dt <= 0:
                raise MissionFormatError(path.name, f"leg to ({end[0]:.3f}, {end[1]:.3f})", "takes no time")
            available = dt - debt
            v = length / available if available > 0 else math.inf
            planned_v = float(np.hypot(*(end - prev_planned))) / dt
            if v > options.max_speed_m_s and planned_v <= options.max_speed_m_s * (1 + options.vehicle_speed_tol):
                v = options.max_speed_m_s  # fly at the limit; the few ms left over go to the next leg
            if v > options.max_speed_m_s * (1 + options.vehicle_speed_tol):
                raise MissionFormatError(path.name, f"leg to ({end[0]:.3f}, {end[1]:.3f})",
                                         f"needs {v:.3f} m/s, faster than the vehicle's {options.max_speed_m_s} m/s")
            debt = max(0.0, length / v - available)
            # a new speed only where keeping the last one would miss the leg's time by > 1 ms
            if speed is None or abs(length / speed - length / v) > TIME_TOL_S:
                add(frame=FRAME_MISSION, command=DO_CHANGE_SPEED, param1=1.0, param2=v, param3=-1.0, param4=0.0)
                speed = v
        add(frame=FRAME_GLOBAL_RELATIVE_ALT, command=NAV_WAYPOINT, param1=hold if by_waypoint else 0.0,
            param2=options.acceptance_radius_m, param4=math.nan, x=x, y=y, z=alt)
        if hold > 0 and not by_waypoint:
            add(frame=FRAME_MISSION, command=NAV_DELAY, param1=hold, param2=-1.0, param3=-1.0, param4=-1.0)
        prev, prev_planned = q, end
    if options.end == "land":
        x, y, _ = pos(path.xy_m[-1])
        add(frame=FRAME_GLOBAL_RELATIVE_ALT, command=NAV_LAND, param4=math.nan, x=x, y=y, z=0.0)
    elif options.end == "rtl":
        add(frame=FRAME_MISSION, command=NAV_RETURN_TO_LAUNCH)
    lat, lon, _ = frame.to_wgs84(path.xy_m[0])
    return Mission(path.name, items, float(lat), float(lon), float(frame.alt_amsl_m), speed or options.max_speed_m_s,
                   {"start_utc_s": options.start_utc_s, "alt_rel_m": alt, "end": options.end})


def trajectory_of(mission: Mission, frame: GeoFrame) -> TimedPath:
    """The ideal timed trajectory a mission encodes, in the map frame; time 0 is the moment its
    NAV_DELAY releases the vehicle (the start time), with the vehicle above its start point."""
    items = mission.items
    if not items:
        raise MissionFormatError(mission.name, None, "the mission has no items")
    pos = frame.to_map(mission.home_lat_deg, mission.home_lon_deg)
    t = 0.0
    ts, xs = [0.0], [np.asarray(pos, dtype=float)]
    speed = mission.cruise_speed_m_s
    started = False  # the first NAV_DELAY releases the vehicle at plan time 0; later ones are holds
    for it in items[1:]:
        if it.command == NAV_TAKEOFF:
            if it.x or it.y:
                pos = frame.to_map(it.lat_deg, it.lon_deg)
                xs[-1] = pos
        elif it.command == NAV_DELAY:
            if started and it.param1 > 0:
                t += float(it.param1)
                ts.append(t)
                xs.append(np.asarray(pos, dtype=float))
            started = True
        elif it.command == DO_CHANGE_SPEED:
            if it.param2 > 0:
                speed = float(it.param2)
        elif it.command in (NAV_WAYPOINT, NAV_LAND):
            started = True
            target = frame.to_map(it.lat_deg, it.lon_deg)
            d = float(np.hypot(*(target - pos)))
            if d > 1e-9:
                t += d / speed
                ts.append(t)
                xs.append(target)
            pos = target
            hold = float(it.param1) if it.command == NAV_WAYPOINT and math.isfinite(it.param1) else 0.0
            if hold > 0:
                t += hold
                ts.append(t)
                xs.append(target)
        elif it.command == NAV_RETURN_TO_LAUNCH:
            break
        else:
            raise MissionFormatError(mission.name, f"item {it.seq}", f"{it.name} is not a command this decoder knows")
    return TimedPath(mission.name, np.array(ts), np.array(xs))


DAY_S = 86400.0


@dataclass(frozen=True)
class MissionStart:
    """A mission's start NAV_DELAY: until a UTC time of day (``seconds`` of the day), or a delay
    of ``seconds`` after take-off (no start NAV_DELAY: a delay of 0)."""

    time_of_day: bool
    seconds: float

    def __str__(self) -> str:
        if self.time_of_day:
            s = int(self.seconds)
            return f"at {s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d} UTC"
        return f"{self.seconds:g} s after take-off" if self.seconds else "at take-off (no start delay)"


def start_of(mission: Mission) -> MissionStart:
    """The start the mission waits for: the NAV_DELAY before its first waypoint, as
    ``trajectory_of`` reads it (param1 > 0: that many seconds; else hour, minute and second of
    a UTC time of day, ArduPilot's rule). A relative delay of 0 with no time (what
    ``build_mission`` writes for ``start_delay_s=0``) is read as no delay."""
    for it in mission.items[1:]:
        if it.command in (NAV_TAKEOFF, DO_CHANGE_SPEED):
            continue
        if it.command != NAV_DELAY:
            break
        if it.param1 > 0:
            return MissionStart(False, float(it.param1))
        h, m, s = it.param2, it.param3, it.param4
        if 0 <= h < 24 and 0 <= m < 60 and 0 <= s < 60:
            return MissionStart(True, float(h * 3600 + m * 60 + s))
        return MissionStart(False, 0.0)
    return MissionStart(False, 0.0)


def start_offsets(missions: dict[str, Mission]) -> dict[str, float]:
    """When each mission leaves its start, in seconds after the first one does: the time-of-day
    starts of the same day (the nearest day either way), or the delays after take-off of
    vehicles that take off together. A mix of the two has no common time: refused, naming
    one of each."""
    starts = {name: start_of(m) for name, m in missions.items()}
    clock = {n for n, s in starts.items() if s.time_of_day}
    if clock and len(clock) < len(starts):
        a, b = next(iter(clock)), next(n for n in starts if n not in clock)
        raise MissionFormatError(f"mission {b!r}", "start", f"starts {starts[b]} but mission {a!r} {starts[a]}: the "
                                 "missions have no common start time (files of different exports?); export them again")
    if not starts:
        return {}
    first = next(iter(starts.values())).seconds
    # time of day: each start relative to one of them, wrapped to the nearest day (-12 h, 12 h]
    rel = {n: (s.seconds - first + DAY_S / 2) % DAY_S - DAY_S / 2 if clock else s.seconds for n, s in starts.items()}
    lead = min(rel.values())
    return {n: float(r - lead) for n, r in rel.items()}


def describe_starts(missions: dict[str, Mission]) -> str | None:
    """One line on starts that differ between the missions (None if they are all the same)."""
    groups: dict[MissionStart, list[str]] = {}
    for name, m in missions.items():
        groups.setdefault(start_of(m), []).append(name)
    if len(groups) < 2:
        return None
    return "the missions' starts differ: " + "; ".join(f"{', '.join(names)} start {s}" for s, names in groups.items())


def trajectories_of(missions: dict[str, Mission], frame: GeoFrame) -> dict[str, TimedPath]:
    """The timed trajectories a fleet's missions encode on one time axis: ``trajectory_of`` of
    each, later by its ``start_offsets`` (hovering above its start point until then); time 0
    is the first start."""
    offsets = start_offsets(missions)
    out = {}
    for name, m in missions.items():
        p, dt = trajectory_of(m, frame), offsets[name]
        if dt > 0:
            p = TimedPath(p.name, np.concatenate([[0.0], p.t_s + dt]), np.vstack([p.xy_m[:1], p.xy_m]))
        out[name] = p
    return out
