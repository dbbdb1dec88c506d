"""The fleet clock tau: one plan time for the whole fleet (shared/DESIGN.md, "Flying a plan").

tau advances at a rate r in [0, 1] of vehicle time. Every vehicle is driven to its trajectory's
state at tau, so a change of r is felt by every vehicle as an acceleration v dr/dt along its
path and as a jerk v d2r/dt2. Both are bounded: r follows its target like a jerk-limited
velocity (a square-root approach, as ArduPilot's position controller does), so that slowing
and stopping happen *along the paths* with accelerations a copter can follow. An instant step
of dr/dt (2 m/s^2 at once) made ArduCopter SITL overshoot its stopped target by 0.6 m.
Stopping tau is a hold: the configuration at every tau is one the verifier proved safe. tau
never runs backwards. Pure arithmetic: no clock, no links.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: (largest dr/dt, largest d2r/dt2, gain near the target) per second of vehicle time; x the path
#: speed (~1 m/s) these are the accelerations and jerks the clock adds to every trajectory
RESUME = (0.5, 1.0, 3.0)  # about 2.5 s from standstill to full speed
SLOW = (0.8, 2.0, 3.0)
STOP = (1.5, 4.0, 3.0)  # a hold from full speed in about 1.3 s, tau advancing about 0.6 s meanwhile
SNAP = 1e-3


def _approach(gap: float, gain: float, jerk: float) -> float:
    """The rate of change that brings ``gap`` to 0 without overshoot: linear near 0, the
    square root of a constant deceleration further out (ArduPilot's sqrt controller)."""
    e = abs(gap)
    linear = jerk / (gain * gain)
    v = gain * e if e <= linear else math.sqrt(2.0 * jerk * (e - linear / 2.0))
    return math.copysign(v, gap)


@dataclass
class FleetClock:
    tau_s: float = 0.0
    rate: float = 0.0
    rate_per_s: float = 0.0  # d(rate)/dt now (the targets' acceleration feed-forward)
    elapsed_s: float = 0.0  # vehicle seconds since the clock started
    slow_s: float = 0.0  # of which at a rate below 1
    stopped_s: float = 0.0  # ... and standing still

    @property
    def lost_s(self) -> float:
        """How far the fleet is behind the plan: elapsed time minus tau (the integral of 1 - rate)."""
        return self.elapsed_s - self.tau_s

    def _freeze(self, tau_s: float, dt_s: float) -> None:
        self.tau_s, self.rate, self.rate_per_s = tau_s, 0.0, 0.0
        dt = max(0.0, dt_s)
        self.elapsed_s += dt
        self.slow_s += dt
        self.stopped_s += dt

    def advance(self, dt_s: float, target_rate: float, emergency: bool = False, stop_at: float | None = None,
                lead_s: float = 0.0) -> float:
        """Move tau on by ``dt_s`` vehicle seconds, the rate heading for ``target_rate``.

        With ``stop_at``: once tau + ``lead_s`` x rate (the tau the vehicles are sent) reaches it,
        tau stops there at once (rate 0), never going back: the stop of a vehicle that gets no
        more targets, which the whole fleet must share."""
        if stop_at is not None and self.rate > 0.0 and self.tau_s + lead_s * self.rate >= stop_at:
            self._freeze(max(self.tau_s, stop_at - lead_s * self.rate), dt_s)
            return self.tau_s
        if dt_s <= 0:
            return self.tau_s
        target = min(1.0, max(0.0, target_rate))
        gap = target - self.rate
        max_d, jerk, gain = RESUME if gap > 0 else (STOP if emergency else SLOW)
        want = max(-max_d, min(max_d, _approach(gap, gain, jerk)))
        step = max(-jerk * dt_s, min(jerk * dt_s, want - self.rate_per_s))
        d_rate = self.rate_per_s + step
        new_rate = min(1.0, max(0.0, self.rate + d_rate * dt_s))
        if abs(target - new_rate) < SNAP and abs(d_rate) < 10 * SNAP / max(dt_s, 1e-3):
            new_rate, d_rate = target, 0.0
        if new_rate in (0.0, 1.0):
            d_rate = 0.0 if new_rate == self.rate else d_rate
        new_tau = self.tau_s + 0.5 * (self.rate + new_rate) * dt_s
        if stop_at is not None and new_tau >= stop_at:
            self._freeze(max(self.tau_s, stop_at), dt_s)
            return self.tau_s
        self.tau_s = new_tau
        self.rate_per_s = d_rate
        self.rate = new_rate
        self.elapsed_s += dt_s
        if self.rate < 0.99:
            self.slow_s += dt_s
        if self.rate <= 1e-9:
            self.stopped_s += dt_s
        return self.tau_s
