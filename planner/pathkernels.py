"""The compiled kernel of ``TimedPath.simplified``, in a module of its own: reading or writing
a solution (``planner.solution``, which the GCS and ``mission_io`` import for every command)
needs no numba; making paths does."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit("int64[:](float64[:], float64[:, :], float64)", cache=True, nogil=True)
def simplified_keep(t, xy, tol):
    """The breakpoints ``TimedPath.simplified`` keeps: a point stays when the velocity from the
    last kept point to it differs from the velocity of the next segment (compiled: in Python this
    loop was 4 % of a 32-UAV plan's time, called on every path every search finds)."""
    n = t.shape[0]
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    m = 1
    for k in range(1, n - 1):
        i = keep[m - 1]
        if t[k] - t[i] <= tol:
            continue
        dt1, dt2 = t[k] - t[i], max(t[k + 1] - t[k], tol)
        dx = abs((xy[k, 0] - xy[i, 0]) / dt1 - (xy[k + 1, 0] - xy[k, 0]) / dt2)
        dy = abs((xy[k, 1] - xy[i, 1]) / dt1 - (xy[k + 1, 1] - xy[k, 1]) / dt2)
        if max(dx, dy) > 1e-7:
            keep[m] = k
            m += 1
    if n > 1:
        if t[n - 1] - t[keep[m - 1]] > tol:
            keep[m] = n - 1
            m += 1
        else:
            keep[m - 1] = n - 1
    return keep[:m].copy()
