"""AUTO: flying the stored mission as ArduCopter does.

* Waypoints are flown on S-curve legs (``legs``) at the mission speed (WPNAV_SPEED until a
  DO_CHANGE_SPEED). A waypoint with a hold, or one followed by anything but a waypoint, is a
  stop: it is *reached* when the leg's profile has ended and the vehicle is within
  WPNAV_RADIUS, and its hold (whole seconds, as stored) counts from then. A waypoint without a
  hold before another waypoint is passed: the next leg is blended in as far as WPNAV_RADIUS
  allows, and the waypoint counts as reached halfway through the blend.
* A DO item runs when the NAV item before it completes; MISSION_ITEM_REACHED is sent once for
  the NAV item and the DO items completing with it (the last seq).
* NAV_DELAY holds where the vehicle is: param1 > 0 seconds (fractions honoured) counted from
  when the item starts, or param1 = -1 and a UTC time of day in param2-4 on the vehicle's clock.
* LAND flies to its position (if it has one) and descends; it is never reported reached: the
  vehicle disarms 2 s after touchdown and the mission goes back to item 1, still in AUTO.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from .modes import FlightMode, Rtl, stopping_point

M = mav
NAV_COMMANDS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_DELAY,
                M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_RETURN_TO_LAUNCH}
TAKEOFF_DONE_M = 0.1  # a takeoff completes this close below its altitude


class MissionRunner(FlightMode):
    """The AUTO mode: the current item and its progress."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.rtl = Rtl(mission=True)
        self.goto(1)

    # --- where in the mission ----------------------------------------------------------------
    def goto(self, seq: int) -> None:
        """Make seq the current item; it starts from wherever the vehicle is."""
        self.next_leg_seq = None  # the item whose leg is already flying (blended into)
        self._advance(seq)

    def _advance(self, seq: int) -> None:
        self.v.seq = seq
        self.started = False
        self.reached_at = None  # a stop waypoint: when the vehicle was within the radius
        self.delay_until = None
        self.landing = False
        self.loiter_at = None

    def enter(self, v, now_s):
        v.alt_target_m = float(v.state.pos[2])
        v.flyer.clear()
        v.mission_speed_m_s = None  # ArduCopter starts AUTO at WPNAV_SPEED
        self.goto(max(1, v.seq))

    def _items(self):
        return self.v.store.items

    def _next_nav(self, seq: int):
        """(seq, item) of the first NAV item after seq, or (None, None)."""
        items = self._items()
        for k in range(seq + 1, len(items)):
            if items[k].command in NAV_COMMANDS:
                return k, items[k]
        return None, None

    def _complete(self, seq: int) -> None:
        """A NAV item is done: run the DO items after it, report the last seq (coalesced)."""
        items = self._items()
        k, last = seq + 1, seq
        while k < len(items) and items[k].command not in NAV_COMMANDS:
            self._run_do(items[k])
            last = k
            k += 1
        self.v.send(self.v.mav.mission_item_reached_encode(last))
        self._advance(k)

    def _run_do(self, it) -> None:
        if it.command == M.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
            self.v.set_mission_speed(float(it.param2))

    def _speed_after(self, seq: int, until: int) -> float:
        """The mission speed once the DO items between seq and until have run (for a blend)."""
        speed = self.v.speed_m_s()
        for it in self._items()[seq + 1:until]:
            if it.command == M.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                speed = float(it.param2)
        return speed

    # --- flying ------------------------------------------------------------------------------
    def step(self, v, now_s, dt):
        items = self._items()
        while v.seq < len(items) and items[v.seq].command not in NAV_COMMANDS and not self.started:
            self._run_do(items[v.seq])  # DO items at the head of the mission run at once
            v.seq += 1
        if v.seq >= len(items):
            self._hold(dt)  # mission done: hover
            return
        it = items[v.seq]
        first = not self.started
        self.started = True
        handler = {M.MAV_CMD_NAV_TAKEOFF: self._takeoff, M.MAV_CMD_NAV_WAYPOINT: self._waypoint,
                   M.MAV_CMD_NAV_LOITER_TIME: self._loiter, M.MAV_CMD_NAV_LOITER_UNLIM: self._loiter,
                   M.MAV_CMD_NAV_DELAY: self._delay, M.MAV_CMD_NAV_LAND: self._land,
                   M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._rtl}[it.command]
        handler(it, first, now_s, dt)

    def _hold(self, dt: float) -> None:
        v = self.v
        if v.flyer.legs:
            v.track_step(dt)
        else:
            v.sp.hold(v.sp.p)

    def _takeoff(self, it, first, now_s, dt):
        v = self.v
        if first:
            v.alt_target_m = float(it.z)
            if v.state.pos[2] < it.z - TAKEOFF_DONE_M:
                v.begin_takeoff()
                v.flyer.clear()
                v.sp.hold(v.sp.p)
        self._hold(dt)
        if v.state.pos[2] >= it.z - TAKEOFF_DONE_M:
            self._complete(v.seq)

    def _waypoint(self, it, first, now_s, dt):
        self._fly_item(self.v.enu_of_e7(it.x, it.y), float(it.z), float(it.param1), first, now_s, dt)

    def _loiter(self, it, first, now_s, dt):
        v = self.v
        if first:  # without a position: where it is
            self.loiter_at = ((v.enu_of_e7(it.x, it.y), float(it.z)) if (it.x or it.y)
                              else (v.sp.p, float(it.z) or float(v.state.pos[2])))
        dest, alt = self.loiter_at
        self._fly_item(dest, alt, float(it.param1), first, now_s, dt, forever=it.command == M.MAV_CMD_NAV_LOITER_UNLIM)

    def _fly_item(self, dest: complex, alt_m: float, hold_s: float, first: bool, now_s: float, dt: float,
                  forever: bool = False) -> None:
        """Fly to dest and hold there hold_s (stop), or pass it into the next waypoint (fast)."""
        v = self.v
        radius = v.params.si("WPNAV_RADIUS")
        nxt_seq, nxt = self._next_nav(v.seq)
        fast = hold_s <= 0 and not forever and nxt is not None and nxt.command == M.MAV_CMD_NAV_WAYPOINT
        if first:
            v.begin_takeoff()
            v.alt_target_m = alt_m
            if self.next_leg_seq != v.seq or v.flyer.current is None:
                v.fly_to(dest, v.speed_m_s())
            self.next_leg_seq = None
            if fast:
                speed = self._speed_after(v.seq, nxt_seq) * v.cfg.speed_factor
                v.flyer.plan_blend(v.enu_of_e7(nxt.x, nxt.y), speed, radius, v.params.si("WPNAV_JERK"),
                                   v.params.si("WPNAV_ACCEL"))
                self.next_leg_seq = nxt_seq
        v.track_step(dt)
        if fast:
            if v.flyer.passed_waypoint():
                self._complete(v.seq)
            return
        if self.reached_at is None and v.flyer.finished():
            if math.hypot(abs(v.here() - dest), alt_m - v.state.pos[2]) <= radius:
                self.reached_at = now_s
        if self.reached_at is not None and not forever and now_s >= self.reached_at + max(0.0, hold_s):
            self._complete(v.seq)

    def _delay(self, it, first, now_s, dt):
        if first or self.delay_until is None:
            self.delay_until = self._delay_target(it, now_s)
        self._hold(dt)
        if now_s >= self.delay_until:
            self._complete(self.v.seq)

    def _delay_target(self, it, now_s: float) -> float:
        if it.param1 >= 0:
            return now_s + float(it.param1)
        utc = self.v.clock.utc()
        day = utc - (utc % 86400.0)
        target = day + it.param2 * 3600 + it.param3 * 60 + it.param4
        if target < utc - 0.5:
            target += 3600 if it.param2 < 0 else 86400  # a target already past rolls over
        return now_s + (target - utc)

    def _land(self, it, first, now_s, dt):
        v = self.v
        if first:
            dest = v.enu_of_e7(it.x, it.y) if (it.x or it.y) else stopping_point(v.sp, v.params.si("WPNAV_ACCEL"))
            v.fly_to(dest, v.speed_m_s())
        v.track_step(dt)
        if not self.landing and v.flyer.finished():
            self.landing = True
        if self.landing:
            v.land_step(now_s, mission=True)

    def _rtl(self, it, first, now_s, dt):
        if first:
            self.rtl.enter(self.v, now_s)
        self.rtl.step(self.v, now_s, dt)
