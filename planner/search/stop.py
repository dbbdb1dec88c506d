"""Deadlines for compiled searches: a stop flag the kernel reads, set by a watchdog thread.

A compiled kernel cannot read a clock without calling back into Python (numba's ``objmode``), and
a cached kernel with an ``objmode`` block is not really cached: loading ``sipp.search`` from
numba's cache rebuilt and compiled the functions it calls (10-15 s of CPU at every process
start, issue 24). So the clock stays in Python: ``stop_flag(deadline)`` is a one-element int64
array that one watchdog thread sets to 1 at ``deadline`` (a ``time.perf_counter()`` value); the
kernel reads it (``flag_set``, an atomic load the compiler cannot hoist out of a loop) every few
expansions and stops. The kernels are ``nogil``, so the watchdog runs while a search runs; a
search asked to stop at a deadline returns within a few expansions of the watchdog's wake-up.

Every search given the same deadline shares one flag (a plan's deadline is one number), and one
thread serves every deadline of the process. An infinite deadline gets ``NEVER``, which is
never set.
"""
from __future__ import annotations

import heapq
import itertools
import math
import os
import threading
import time

import numpy as np
from numba import types
from numba.extending import intrinsic

#: the flag of an infinite deadline: never set (do not write to it)
NEVER = np.zeros(1, dtype=np.int64)

#: the longest the watchdog sleeps at once (a far deadline is waited for in steps)
MAX_SLEEP_S = 3600.0


@intrinsic
def flag_set(typingctx, flag):
    """``flag[0]`` (an int64 array) read by an atomic (monotonic) load in a compiled kernel:
    another thread's write is seen, and the read is never hoisted out of the kernel's loop."""
    if not (isinstance(flag, types.Array) and flag.dtype == types.int64 and flag.ndim == 1):
        return None
    sig = types.int64(flag)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.load_atomic(ary.data, "monotonic", 8)

    return sig, codegen


class _Watchdog:
    """One daemon thread that sets each deadline's flag when its time comes."""

    def __init__(self) -> None:
        self._reset()

    def _reset(self) -> None:
        self._cond = threading.Condition()
        self._heap: list[tuple[float, int, np.ndarray]] = []
        self._flags: dict[float, np.ndarray] = {}
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None

    def flag(self, deadline: float) -> np.ndarray:
        if not math.isfinite(deadline):
            return NEVER
        with self._cond:
            f = self._flags.get(deadline)
            if f is not None:
                return f
            f = np.zeros(1, dtype=np.int64)
            if time.perf_counter() >= deadline:
                f[0] = 1
                return f
            self._flags[deadline] = f
            heapq.heappush(self._heap, (deadline, next(self._seq), f))
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="planner-deadlines", daemon=True)
                self._thread.start()
            self._cond.notify()
            return f

    def _run(self) -> None:
        with self._cond:
            while True:
                now = time.perf_counter()
                while self._heap and self._heap[0][0] <= now:
                    deadline, _, f = heapq.heappop(self._heap)
                    f[0] = 1
                    self._flags.pop(deadline, None)
                self._cond.wait(min(self._heap[0][0] - now, MAX_SLEEP_S) if self._heap else MAX_SLEEP_S)

    def pending(self) -> int:
        """Deadlines still waited for (for tests)."""
        with self._cond:
            return len(self._heap)


_WATCHDOG = _Watchdog()
if hasattr(os, "register_at_fork"):  # a forked child has no watchdog thread: it starts its own when asked
    os.register_at_fork(after_in_child=_WATCHDOG._reset)


def stop_flag(deadline: float) -> np.ndarray:
    """The flag that becomes 1 at ``deadline`` (``time.perf_counter()`` seconds); already 1 when
    the deadline has passed, ``NEVER`` when it is infinite."""
    return _WATCHDOG.flag(float(deadline))
