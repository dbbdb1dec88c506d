"""The one clock of a simulation: real time, sped up K times, or stepped by hand (tests)."""
from __future__ import annotations

import threading
import time


class SimClock:
    """Simulated seconds since the start, and the simulated UTC (what SYSTEM_TIME carries)."""

    def __init__(self, speedup: float = 1.0, stepped: bool = False, start_utc_s: float | None = None):
        if speedup <= 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.speedup = float(speedup)
        self.stepped = stepped
        self._t0 = time.monotonic()
        self._manual = 0.0
        self.start_utc_s = time.time() if start_utc_s is None else float(start_utc_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        """Simulated seconds since the clock started."""
        if self.stepped:
            with self._lock:
                return self._manual
        return (time.monotonic() - self._t0) * self.speedup

    def advance(self, dt: float) -> None:
        """Move a stepped clock forward."""
        if not self.stepped:
            raise RuntimeError("only a stepped clock can be advanced by hand")
        with self._lock:
            self._manual += dt

    def utc(self) -> float:
        """Simulated UNIX time (runs at the speed-up rate)."""
        return self.start_utc_s + self.now()

    def real_seconds(self, sim_seconds: float) -> float:
        """How long a span of simulated time takes in real time."""
        return sim_seconds / self.speedup
