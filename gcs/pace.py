"""How fast this machine can fly a simulated fleet: the speed-up a busy computer can keep.

A sped-up simulation makes every hold-up of the ground station longer in vehicle time: at 5x a
0.1 s hiccup of the supervisor's loop is 0.5 s of flight without targets, a whole GUID_TIMEOUT,
after which every vehicle stops by itself (gcs/supervisor.py, the margin budget). The flight is
still safe (the fleet clock stops where the vehicles stop), but it holds again and again instead
of flying. So before a simulated flight the ground station measures how late a sleeping loop of
its own wakes up (``wake_lateness_s``) and flies at the largest speed-up at which that lateness,
doubled for the heavier real loop, stays within ``LATE_STEP_S`` less one step (``affordable``), and
says so when it is less than asked. Real vehicles fly at 1x whatever this says: a late step there
holds the fleet (the supervisor's own watch), and a stall lands it.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from .supervisor import LATE_STEP_S

PROBE_PERIOD_S = 0.02  # the supervisor's period at 5x
#: the real loop (links, supervisor, in tests the simulator too) wakes later than a bare sleep
REAL_LOOP_FACTOR = 2.0


#: what a supervisor step of an 8-UAV fleet costs (python -m gcs.bench supervisor: 5.2 ms median)
PROBE_WORK_S = 0.005


def wake_lateness_s(seconds: float = 0.6, period_s: float = PROBE_PERIOD_S, work_s: float = PROBE_WORK_S) -> float:
    """The 95th percentile of how late a thread that works ``work_s`` and then sleeps to the next
    multiple of ``period_s`` wakes (real s), as the supervisor's loop does: under load, and beside
    the other threads of this process, it wakes late."""
    late: list[float] = []

    def probe():
        start = time.monotonic()
        end = start + seconds
        due = start
        while time.monotonic() < end:
            spin = time.monotonic() + work_s
            while time.monotonic() < spin:  # holds the interpreter, as a step's Python does
                pass
            due += period_s
            time.sleep(max(0.0, due - time.monotonic()))
            late.append(max(0.0, time.monotonic() - due))
            due = max(due, time.monotonic())

    t = threading.Thread(target=probe, name="pace-probe", daemon=True)
    t.start()
    t.join(seconds + 5.0)
    return float(np.percentile(late, 95)) if late else math.inf


def affordable(requested: float, step_s: float = 0.1, lateness_s: float | None = None) -> tuple[float, float]:
    """(the speed-up to fly at: at most ``requested``, in halves, at least 1; the lateness it
    was chosen from, real seconds). ``step_s``: the supervisor's period in vehicle seconds."""
    late = wake_lateness_s() if lateness_s is None else lateness_s
    budget = max(LATE_STEP_S - step_s, 1e-3)
    keeps = budget / max(REAL_LOOP_FACTOR * late, 1e-6)
    return float(min(requested, max(1.0, math.floor(keeps * 2.0) / 2.0))), late
