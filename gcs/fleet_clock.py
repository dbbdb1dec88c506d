"""The fleet clock tau: one plan time for the whole fleet (shared/DESIGN.md, "Flying a plan").

tau advances at a rate r in [0, 1] of vehicle time; r itself changes at a bounded rate, so that
every vehicle, driven to its trajectory's state at tau, slows and stops *along its path* with a
bounded deceleration. Stopping tau is a hold: the configuration at every tau is one the
verifier proved safe. tau never runs backwards. Pure arithmetic: no clock, no links.
"""
from __future__ import annotations

from dataclasses import dataclass

#: how fast the rate may change, per second of vehicle time
RESUME_PER_S = 0.5  # 2 s from standstill to full speed
SLOW_PER_S = 1.0  # the rate follows the tracking error this fast
STOP_PER_S = 2.0  # a hold: from full speed to a stop in 0.5 s (tau advances 0.25 s meanwhile)


@dataclass
class FleetClock:
    tau_s: float = 0.0
    rate: float = 0.0
    rate_per_s: float = 0.0  # d(rate)/dt over the last step (the targets' acceleration feed-forward)
    elapsed_s: float = 0.0  # vehicle seconds since the clock started
    slow_s: float = 0.0  # of which at a rate below 1 (the first ramp up included)
    stopped_s: float = 0.0  # ... and standing still

    @property
    def lost_s(self) -> float:
        """How far the fleet is behind the plan: elapsed time minus tau (the integral of 1 - rate)."""
        return self.elapsed_s - self.tau_s

    def advance(self, dt_s: float, target_rate: float, emergency: bool = False) -> float:
        """Move tau on by ``dt_s`` vehicle seconds, the rate heading for ``target_rate``."""
        target = min(1.0, max(0.0, target_rate))
        if dt_s <= 0:
            return self.tau_s
        if target >= self.rate:
            limit = RESUME_PER_S
        else:
            limit = STOP_PER_S if emergency else SLOW_PER_S
        step = max(-limit * dt_s, min(limit * dt_s, target - self.rate))
        new_rate = self.rate + step
        self.tau_s += 0.5 * (self.rate + new_rate) * dt_s
        self.rate_per_s = step / dt_s
        self.rate = new_rate
        self.elapsed_s += dt_s
        if self.rate < 0.99:
            self.slow_s += dt_s
        if self.rate <= 1e-9:
            self.stopped_s += dt_s
        return self.tau_s
