"""Stop-safe speeds: the fleet clock runs only as fast as lets every vehicle stop in free space.

When targets stop reaching a vehicle (this ground station stalled, its link silent or blocked)
ArduCopter flies on at its last target's velocity and acceleration for GUID_TIMEOUT T and then
brakes in a straight line along its velocity: ``v (T + REACT_S)`` plus a jerk-limited braking
distance (SITL from 1 m/s: full speed for T + 0.13 s, then 0.59-0.60 m; shared/ARDUCOPTER.md,
gcs/supervisor.py's margin budget). At 1 m/s with T = 0.8 s that is 1.4 m straight on: a stall
just before a corner took a simulated vehicle into the wall (0.15 m inside its radius), and no
obstacle margin a plan can keep covers it.

So the clock's rate r is capped along the plan: at every fleet time tau, for every vehicle at
its trajectory's state scaled to rate r (velocity v r, acceleration a r^2), the *stop path* (the
fly-on arc for T, then the straight braking run) must keep the obstacle margin, and every two
vehicles' stop paths, flown at the same time, ``d_min`` plus one tracking margin (each vehicle's
own tracking error, about half a margin, comes on top; the plans keep d_min + 2 m). The cap is
the fastest of ``RATE_LEVELS`` that passes, judged by the verifier's own functions
(``planner.maps.freespace``, ``planner.verify.separation``). Lowered ahead of time by
``SLOPE_PER_S`` per second of plan, so that the clock (which brakes like a copter,
``gcs.fleet_clock``) is down to the cap when it gets there. Slowing the one clock keeps every
vehicle on its path and on time relative to the others: separation of the plan is untouched.

A choice: the cap assumes a lower rate never makes a stop longer (true of both the fly-on run and
the braking distance); a rate whose stop path fails at a tau does not lower the cap further than
the first level that passes. What it costs (``python -m gcs.bench stopsafe``): the demo's 8-UAV plan
of 18.9 s takes about 20 s at the cap with T = 0.5 s, 23 s with 0.8 s (loopback) and 34 s with
1.4 s (0.3 s of latency each way): a short GUID_TIMEOUT is the cheapest safety there is.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from planner.flyable import FlyablePlan, MotionLimits
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid
from planner.verify.separation import min_separation

log = logging.getLogger(__name__)

#: the rates the cap is chosen from, fastest first (the slowest needs no check: at 10 % of the
#: plan's speed a stop path is centimetres long)
RATE_LEVELS = (1.0, 0.85, 0.7, 0.55, 0.4, 0.3, 0.2, 0.1)
#: how much the cap may fall per second of fleet time ahead of a slow part (the clock slows at
#: up to 0.8 of rate per vehicle second after a jerk-limited start: half of it leaves it time)
SLOPE_PER_S = 0.4
#: how far ahead the supervisor looks into the cap (fleet seconds): the clock heads for its target
#: with a lag
LOOK_AHEAD_S = 1.0
TAU_STEP_S = 0.1
#: ArduCopter's delay between GUID_TIMEOUT and braking (SITL: 0.13 s at full speed), rounded up to
#: cover its 0.59-0.60 m from 1 m/s
REACT_S = 0.15
#: a braking run ends with the vehicle back at the stop point this long after (for separation:
#: the pair's stop paths are compared over their whole time)
RETURN_S = 1.5


def braking_distance_m(speed_m_s, limits: MotionLimits):
    """How far past the point where it brakes a vehicle moving at ``speed_m_s`` goes before it
    stops: ``REACT_S`` at speed, then a jerk-limited deceleration to rest (triangular acceleration
    below a^2/j, trapezoidal above)."""
    v = np.maximum(np.asarray(speed_m_s, dtype=float), 0.0)
    a, j = limits.accel_m_s2, limits.jerk_m_s3
    brake = np.where(v < a * a / j, v * np.sqrt(v / j), v * v / (2.0 * a) + v * a / (2.0 * j))
    return REACT_S * v + brake


def stop_paths(p, v, a, rate: float, fly_on_s: float, limits: MotionLimits):
    """Stop paths of vehicles at states (p, v, a) (arrays (n, 2)) with the clock at ``rate``: times
    (k,) from the moment targets stop and positions (n, k, 2): the fly-on arc (sampled at three
    points), the braking run to its end, the return to the stop point."""
    V, A, T = v * rate, a * rate * rate, fly_on_s
    q = p + V * T + A * (T * T / 2.0)
    mid = p + V * (T / 2.0) + A * (T * T / 8.0)
    V_end = V + A * T
    speed = np.hypot(V_end[:, 0], V_end[:, 1])
    unit = V_end / np.maximum(speed, 1e-9)[:, None]
    run = braking_distance_m(speed, limits)
    end = q + unit * run[:, None]
    # the braking run takes REACT_S plus about twice what it would at constant speed
    t_brake = REACT_S + 2.0 * float(np.max((run - REACT_S * speed) / np.maximum(speed, 1e-3), initial=0.0))
    times = np.array([0.0, T / 2.0, T, T + t_brake, T + t_brake + RETURN_S])
    return times, np.stack([p, mid, q, end, q], axis=1)


@dataclass
class StopSafeRates:
    """The rate cap along a flyable plan (``cap_at``), and what it costs."""

    taus_s: np.ndarray  # fleet times, TAU_STEP_S apart
    safe: np.ndarray  # the fastest rate level whose stop paths pass at each tau
    cap: np.ndarray  # ``safe`` lowered ahead of time by SLOPE_PER_S

    def cap_at(self, tau_s: float) -> float:
        """The rate the clock may head for at ``tau_s``: the lowest cap within LOOK_AHEAD_S."""
        if len(self.taus_s) == 0:
            return 1.0
        i0 = int(np.searchsorted(self.taus_s, tau_s, side="left"))
        i1 = int(np.searchsorted(self.taus_s, tau_s + LOOK_AHEAD_S, side="right"))
        window = self.cap[max(0, min(i0, len(self.cap) - 1)): max(i1, i0 + 1)]
        return float(window.min()) if len(window) else 1.0

    @property
    def capped_s(self) -> float:
        """How much of the plan (fleet seconds) the cap keeps below full rate."""
        return float(np.sum(self.cap < 1.0)) * TAU_STEP_S

    @property
    def flown_s(self) -> float:
        """How long the plan takes at the cap, ignoring the clock's own ramps (vehicle seconds)."""
        return float(np.sum(TAU_STEP_S / self.cap))


def stop_safe_rates(flyable: FlyablePlan, grid: OccupancyGrid, uav_radius_m: float, obstacle_margin_m: float,
                    d_min_m: float, tracking_margin_m: float, fly_on_s: float, limits: MotionLimits) -> StopSafeRates:
    """The cap for flying ``flyable`` with GUID_TIMEOUT ``fly_on_s`` on vehicles of ``limits``."""
    taus = np.arange(0.0, flyable.end_s + TAU_STEP_S, TAU_STEP_S)
    names = list(flyable.paths)
    states = [flyable.paths[n].state(taus) for n in names]
    checker = FreeSpaceChecker(grid, uav_radius_m + obstacle_margin_m)
    keep = d_min_m + tracking_margin_m
    safe = np.full(len(taus), RATE_LEVELS[-1])
    undecided = np.ones(len(taus), dtype=bool)
    for rate in RATE_LEVELS[:-1]:
        ok = undecided.copy()
        paths = []
        for p, v, a in states:
            times, pts = stop_paths(p, v, a, rate, fly_on_s, limits)
            paths.append((times, pts))
            for k in range(pts.shape[1] - 1):
                ok &= _clear(checker, pts[:, k], pts[:, k + 1], ok)
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                ok &= _apart(paths[i], paths[j], keep, ok)
        safe[ok] = rate
        undecided &= ~ok
        if not undecided.any():
            break
    cap = safe.copy()
    # lowered ahead: cap[i] <= cap[k] + SLOPE (tau_k - tau_i) for every later k
    for i in range(len(cap) - 2, -1, -1):
        cap[i] = min(cap[i], cap[i + 1] + SLOPE_PER_S * TAU_STEP_S)
    result = StopSafeRates(taus, safe, cap)
    log.info("stop-safe speeds: below full rate for %.1f s of the %.1f s plan; %.1f s at the cap",
             result.capped_s, flyable.end_s, result.flown_s)
    return result


def _clear(checker: FreeSpaceChecker, a: np.ndarray, b: np.ndarray, todo: np.ndarray) -> np.ndarray:
    """Which of the segments a[i]-b[i] keep the checker's radius (only those in ``todo`` judged)."""
    ok = np.ones(len(a), dtype=bool)
    bound = checker.segment_clearance_lower_bounds(a, b)
    for i in np.nonzero(todo & (bound < 0.0))[0]:
        ok[i] = checker.segment_clearance(a[i], b[i]) >= 0.0
    return ok


def _apart(one, other, keep_m: float, todo: np.ndarray) -> np.ndarray:
    """Which taus' stop paths of two vehicles stay ``keep_m`` apart while both stop."""
    (t, pa), (_, pb) = one, other
    ok = np.ones(len(pa), dtype=bool)
    # no point of a stop path is further from its start than the sum of its legs
    reach_a, reach_b = _reach(pa), _reach(pb)
    start_gap = np.linalg.norm(pa[:, 0] - pb[:, 0], axis=1)
    for i in np.nonzero(todo & (start_gap - reach_a - reach_b < keep_m))[0]:
        ok[i] = min_separation(t, pa[i], t, pb[i])[0] >= keep_m
    return ok


def _reach(pts: np.ndarray) -> np.ndarray:
    """The summed leg lengths of each stop path (n, k, 2): no point is further from its start."""
    return np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)


def describe(rates: StopSafeRates, plan_s: float) -> str:
    """One line for the operator."""
    if rates.capped_s <= 0:
        return "stop-safe speeds: full rate everywhere (every stop path keeps the margins)"
    return (f"stop-safe speeds: the clock runs slower for {rates.capped_s:.1f} s of the {plan_s:.1f} s plan, "
            f"so that a vehicle whose targets stop stops clear of obstacles and of the others "
            f"(about {rates.flown_s:.1f} s in all; slowest {float(rates.cap.min()):g} of full rate)")
