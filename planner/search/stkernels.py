"""Compiled kernels (numba) of the search's space-time checks.

The low level asks tens of thousands of times whether a short motion keeps d_min from the
other UAVs' trajectories; in numpy each question cost about 0.1 ms of per-call overhead for a
few microseconds of arithmetic. These loops do the same closed-form closest approach as
``spacetime`` documents (and ``separation`` implements independently for the verifier), one
(motion piece, segment) pair at a time, stopping at the first pair that violates the bound.

Arrays: a segment table ``seg`` of shape (N, 11) with columns t0, t1, x, y, vx, vy, lox, loy,
hix, hiy (box of the segment's swept points) and run: the short segments first, sorted by t0,
``run`` the running maximum of their t1 (so rows before the first whose run reaches a query's
start cannot overlap it), then the long ones (run = inf), sorted by t0; a motion ``mot`` of shape
(K, 6) with columns t0, t1, x, y, vx, vy (times relative to a shift added by the caller).

Every kernel has its signature, so it is compiled (or loaded from numba's cache) when this
module is imported, never inside a planning call and its deadline.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

T0, T1, X, Y, VX, VY, LOX, LOY, HIX, HIY, RUN = range(11)


@njit("int64(float64[:, :], int64, float64, int64, int64)", cache=True, nogil=True)
def _first_at_least(seg, col, value, lo, hi):
    """The first row in [lo, hi) whose (non-decreasing) column col is >= value, or hi."""
    while lo < hi:
        mid = (lo + hi) // 2
        if seg[mid, col] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit("float64(float64[:, :], int64, float64[:, :], float64, float64, float64)", cache=True, nogil=True,
      inline="always")
def _row_distance(seg, s, mot, shift, best, stop_below):
    """min(best, closest approach of the motion to segment s), stopping below ``stop_below``."""
    st0 = seg[s, T0]
    st1 = seg[s, T1]
    for p in range(mot.shape[0]):
        pt0 = mot[p, 0] + shift
        pt1 = mot[p, 1] + shift
        lo_t = max(pt0, st0)
        hi_t = min(pt1, st1)
        span = hi_t - lo_t
        if span < 0.0:
            continue
        dx = (mot[p, 2] + mot[p, 4] * (lo_t - pt0)) - (seg[s, X] + seg[s, VX] * (lo_t - st0))
        dy = (mot[p, 3] + mot[p, 5] * (lo_t - pt0)) - (seg[s, Y] + seg[s, VY] * (lo_t - st0))
        wx = mot[p, 4] - seg[s, VX]
        wy = mot[p, 5] - seg[s, VY]
        ww = wx * wx + wy * wy
        tau = 0.0
        if ww > 0.0:
            tau = -(dx * wx + dy * wy) / ww
            if tau < 0.0:
                tau = 0.0
            elif tau > span:
                tau = span
        cx = dx + wx * tau
        cy = dy + wy * tau
        d = math.sqrt(cx * cx + cy * cy)
        if d < best:
            best = d
            if best < stop_below:
                return best
    return best


@njit("boolean(float64[:, :], int64, float64, float64, float64, float64, float64, float64, float64)",
      cache=True, nogil=True, inline="always")
def _may_meet(seg, s, ta, tb, lox, loy, hix, hiy, best):
    """Whether segment s overlaps [ta, tb] and comes within ``best`` of the box."""
    if seg[s, T1] < ta or seg[s, T0] > tb:
        return False
    return not (seg[s, LOX] > hix + best or seg[s, HIX] < lox - best or seg[s, LOY] > hiy + best
                or seg[s, HIY] < loy - best)


@njit("Tuple((float64, int64))(float64[:, :], float64[:, :], float64, float64, float64, float64, float64, float64, float64)",
      cache=True, nogil=True)
def closest(seg, mot, shift, lox, loy, hix, hiy, d_limit, stop_below):
    """Closest approach of the motion (shifted by ``shift`` s) to any segment, capped at
    ``d_limit``, and the segment's row (-1: none under ``d_limit``); returns as soon as a pair
    closer than ``stop_below`` is found."""
    best = d_limit
    row = -1
    k = mot.shape[0]
    ta = mot[0, 0] + shift
    tb = mot[k - 1, 1] + shift
    n = seg.shape[0]
    first = _first_at_least(seg, RUN, ta, 0, n)  # rows before it end before ta
    long0 = _first_at_least(seg, RUN, math.inf, first, n)  # the block of long rows
    s = first
    while s < n:
        if s < long0 and seg[s, T0] > tb:  # sorted short rows: none further can overlap
            s = long0
            continue
        if _may_meet(seg, s, ta, tb, lox, loy, hix, hiy, best):
            d = _row_distance(seg, s, mot, shift, best, stop_below)
            if d < best:
                best, row = d, s
                if best < stop_below:
                    return best, row
        s += 1
    return best, row


@njit("int64(float64[:], float64, int64, int64)", cache=True, nogil=True)
def _first_at_least_1d(a, value, lo, hi):
    """The first index in [lo, hi) whose (non-decreasing) a is >= value, or hi."""
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit("Tuple((float64, int64))(float64[:, :], int64[:], int64[:], float64[:], float64[:], float64[:, :], float64, float64, float64, float64, float64, float64, float64)",
      cache=True, nogil=True)
def closest_in_cells(seg, cell_ptr, cell_rows, cell_run, grid, mot, shift, lox, loy, hix, hiy, d_limit, stop_below):
    """``closest`` over the segments binned by ``cell_index`` (grid: x0, y0, cell, nx, ny; its
    reach at least ``d_limit``): only the cells the motion's box meets, each scanned from its
    first row that can still overlap the motion in time (a segment in several of them may be
    looked at more than once: the same answer). A motion that leaves the grid is answered by
    ``closest``."""
    best = d_limit
    row = -1
    ta = mot[0, 0] + shift
    tb = mot[mot.shape[0] - 1, 1] + shift
    x0, y0, cell, nx = grid[0], grid[1], grid[2], int(grid[3])
    i0 = int(math.floor((lox - x0) / cell))
    i1 = int(math.floor((hix - x0) / cell))
    j0 = int(math.floor((loy - y0) / cell))
    j1 = int(math.floor((hiy - y0) / cell))
    if i0 < 0 or j0 < 0 or i1 >= nx or j1 >= int(grid[4]):  # the motion leaves the grid: scan the table
        return closest(seg, mot, shift, lox, loy, hix, hiy, d_limit, stop_below)
    for j in range(j0, j1 + 1):
        for i in range(i0, i1 + 1):
            c = j * nx + i
            end = cell_ptr[c + 1]
            q = _first_at_least_1d(cell_run, ta, cell_ptr[c], end)
            long0 = _first_at_least_1d(cell_run, math.inf, q, end)
            while q < end:
                s = cell_rows[q]
                if q < long0 and seg[s, T0] > tb:
                    q = long0
                    continue
                if _may_meet(seg, s, ta, tb, lox, loy, hix, hiy, best):
                    d = _row_distance(seg, s, mot, shift, best, stop_below)
                    if d < best:
                        best, row = d, s
                        if best < stop_below:
                            return best, row
                q += 1
    return best, row


@njit("float64(float64[:, :], float64[:, :], float64, float64, float64, float64, float64, float64, float64)", cache=True, nogil=True)
def min_distance(seg, mot, shift, lox, loy, hix, hiy, d_limit, stop_below):
    """``closest`` without the row."""
    return closest(seg, mot, shift, lox, loy, hix, hiy, d_limit, stop_below)[0]


@njit("boolean(float64[:, :], int64, float64)", cache=True, nogil=True)
def stands_for_ever(seg, row, forever):
    """Whether segment ``row`` is a UAV standing still from its start time for ever (parked at
    its goal): a motion it blocks at one start time it blocks at every later one too."""
    return row >= 0 and seg[row, VX] == 0.0 and seg[row, VY] == 0.0 and seg[row, T1] >= forever


@njit("int64(float64[:, :], float64[:, :], float64, float64, int64, float64, float64, float64, float64, float64, float64)",
      cache=True, nogil=True)
def first_clear_shift(seg, mot, shift, step, tries, lox, loy, hix, hiy, d_min, forever):
    """The first of shift, shift + step, ... (``tries`` of them) at which the motion keeps d_min
    from every segment, as an index k (shift + k step); -1 if none, -2 if a UAV standing for
    ever blocks it (then no later shift can clear: ``stands_for_ever``)."""
    lim = d_min - 1e-9
    for k in range(tries):
        d, row = closest(seg, mot, shift + k * step, lox, loy, hix, hiy, d_min, lim)
        if d >= lim:
            return k
        if stands_for_ever(seg, row, forever):
            return -2
    return -1


@njit("int64(float64[:, :], int64[:], int64[:], float64[:], float64[:], float64[:, :], float64, float64, int64, float64, float64, float64, float64, float64, float64)",
      cache=True, nogil=True)
def first_clear_shift_in_cells(seg, cell_ptr, cell_rows, cell_run, grid, mot, shift, step, tries, lox, loy, hix, hiy,
                               d_min, forever):
    """``first_clear_shift`` by ``closest_in_cells``."""
    lim = d_min - 1e-9
    for k in range(tries):
        d, row = closest_in_cells(seg, cell_ptr, cell_rows, cell_run, grid, mot, shift + k * step, lox, loy, hix, hiy,
                                  d_min, lim)
        if d >= lim:
            return k
        if stands_for_ever(seg, row, forever):
            return -2
    return -1


@njit("float64[:, :](float64[:, :], int64[:], float64, float64, float64, float64)", cache=True, nogil=True)
def unsafe_intervals_of_rows(seg, rows, px, py, d_min, tol):
    """Merged time intervals (M, 2) during which standing at (px, py) is closer than d_min to
    one of the segments ``rows`` (every segment that can come that close must be among them)."""
    n = rows.shape[0]
    lim = d_min - tol
    starts = np.empty(n)
    ends = np.empty(n)
    m = 0
    for r in range(n):
        s = rows[r]
        if seg[s, LOX] > px + lim or seg[s, HIX] < px - lim or seg[s, LOY] > py + lim or seg[s, HIY] < py - lim:
            continue
        rx = seg[s, X] - px
        ry = seg[s, Y] - py
        vx = seg[s, VX]
        vy = seg[s, VY]
        a = vx * vx + vy * vy
        b = 2.0 * (rx * vx + ry * vy)
        c = rx * rx + ry * ry - lim * lim
        dur = seg[s, T1] - seg[s, T0]
        if a <= 1e-18:
            if c < 0.0:
                s0, s1 = 0.0, dur
            else:
                continue
        else:
            disc = b * b - 4.0 * a * c
            if disc <= 0.0:
                continue
            root = math.sqrt(disc)
            s0 = max((-b - root) / (2.0 * a), 0.0)
            s1 = min((-b + root) / (2.0 * a), dur)
        if s1 > s0:
            starts[m] = seg[s, T0] + s0
            ends[m] = seg[s, T0] + s1
            m += 1
    out = np.empty((m, 2))
    if m == 0:
        return out
    order = np.argsort(starts[:m])
    q = 0
    for idx in order:
        s0 = starts[idx]
        e = ends[idx]
        if q > 0 and s0 <= out[q - 1, 1]:
            out[q - 1, 1] = max(out[q - 1, 1], e)
        else:
            out[q, 0] = s0
            out[q, 1] = e
            q += 1
    return out[:q]


@njit("float64[:, :](float64[:, :], float64, float64, float64, float64)", cache=True, nogil=True)
def unsafe_intervals(seg, px, py, d_min, tol):
    """Merged time intervals (M, 2) during which standing at (px, py) is closer than d_min."""
    return unsafe_intervals_of_rows(seg, np.arange(seg.shape[0]), px, py, d_min, tol)


@njit("float64[:, :](float64[:, :], int64[:], float64, float64, float64, float64, float64)", cache=True, nogil=True)
def safe_intervals_of_rows(seg, rows, px, py, d_min, tol, forever):
    """The complement of ``unsafe_intervals_of_rows`` in [0, forever], as rows (start, end)."""
    bad = unsafe_intervals_of_rows(seg, rows, px, py, d_min, tol)
    out = np.empty((bad.shape[0] + 1, 2))
    q = 0
    t = 0.0
    for k in range(bad.shape[0]):
        if bad[k, 0] > t:
            out[q, 0] = t
            out[q, 1] = bad[k, 0]
            q += 1
        t = max(t, bad[k, 1])
    if t < forever:
        out[q, 0] = t
        out[q, 1] = forever
        q += 1
    return out[:q]


@njit("float64[:, :](float64[:, :], float64, float64, float64, float64, float64)", cache=True, nogil=True)
def safe_intervals(seg, px, py, d_min, tol, forever):
    """The complement of ``unsafe_intervals`` in [0, forever], as rows (start, end)."""
    return safe_intervals_of_rows(seg, np.arange(seg.shape[0]), px, py, d_min, tol, forever)


@njit("UniTuple(int64, 4)(float64[:, :], int64, float64, float64, float64, int64, int64, float64)",
      cache=True, nogil=True)
def _cells_of(seg, s, x0, y0, cell, nx, ny, reach):
    """The cell ranges (i0, i1, j0, j1) that segment s's box, grown by ``reach``, meets."""
    i0 = max(0, int(math.floor((seg[s, LOX] - reach - x0) / cell)))
    i1 = min(nx - 1, int(math.floor((seg[s, HIX] + reach - x0) / cell)))
    j0 = max(0, int(math.floor((seg[s, LOY] - reach - y0) / cell)))
    j1 = min(ny - 1, int(math.floor((seg[s, HIY] + reach - y0) / cell)))
    return i0, i1, j0, j1


@njit("Tuple((int64[:], int64[:], float64[:]))(float64[:, :], float64, float64, float64, int64, int64, float64)",
      cache=True, nogil=True)
def cell_index(seg, x0, y0, cell, nx, ny, reach):
    """The segments near each square cell of a grid (origin x0, y0; ``cell`` m; nx x ny cells,
    row-major by y then x), as CSR (ptr, rows, run): every segment whose box, grown by
    ``reach``, meets the cell, in table order (short rows by start time, then the long ones),
    and ``run`` the running maximum of their end times within the cell (inf on long rows), as
    the table's RUN column. A point's safe intervals then need only the rows of its own cell,
    and a motion's closest approach (within ``reach``) only those of the cells it crosses."""
    n = seg.shape[0]
    counts = np.zeros(nx * ny + 1, dtype=np.int64)
    for s in range(n):
        i0, i1, j0, j1 = _cells_of(seg, s, x0, y0, cell, nx, ny, reach)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                counts[j * nx + i + 1] += 1
    ptr = np.cumsum(counts)
    fill = ptr[:-1].copy()
    rows = np.empty(ptr[-1], dtype=np.int64)
    for s in range(n):
        i0, i1, j0, j1 = _cells_of(seg, s, x0, y0, cell, nx, ny, reach)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                rows[fill[j * nx + i]] = s
                fill[j * nx + i] += 1
    run = np.empty(rows.shape[0])
    for c in range(nx * ny):
        top = -math.inf
        for q in range(ptr[c], ptr[c + 1]):
            s = rows[q]
            if seg[s, RUN] == math.inf:
                run[q] = math.inf
            else:
                top = max(top, seg[s, T1])
                run[q] = top
    return ptr, rows, run


@njit("UniTuple(float64, 2)(float64[:], float64[:, :], float64)", cache=True, nogil=True, inline="always")
def _at(t, xy, s):
    n = t.shape[0]
    if s <= t[0]:
        return xy[0, 0], xy[0, 1]
    if s >= t[n - 1]:
        return xy[n - 1, 0], xy[n - 1, 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if t[mid] <= s:
            lo = mid
        else:
            hi = mid
    f = (s - t[lo]) / (t[hi] - t[lo])
    return xy[lo, 0] + f * (xy[hi, 0] - xy[lo, 0]), xy[lo, 1] + f * (xy[hi, 1] - xy[lo, 1])

@njit("boolean(float64[:], float64[:, :], float64[:], float64[:, :], float64, float64)", cache=True, nogil=True)
def trajectories_clear(ta, xa, tb, xb, d_min, t_to):
    """Whether two timed polylines (each holding its last point afterwards, up to ``t_to``)
    keep at least d_min (less a nanometre) over continuous time: the pre-filter of conflict
    detection (the conflict itself is computed by ``separation``, the verifier's code)."""
    lim = d_min - 1e-9
    i, j = 0, 0
    na, nb = ta.shape[0], tb.shape[0]
    t = 0.0
    t_end = max(ta[na - 1], tb[nb - 1]) if t_to < 0 else t_to
    # walk the union of breakpoints
    prev_t = t
    pax, pay = _at(ta, xa, prev_t)
    pbx, pby = _at(tb, xb, prev_t)
    while True:
        while i < na and ta[i] <= prev_t:
            i += 1
        while j < nb and tb[j] <= prev_t:
            j += 1
        nt = t_end
        if i < na and ta[i] < nt:
            nt = ta[i]
        if j < nb and tb[j] < nt:
            nt = tb[j]
        if nt <= prev_t:
            d0x, d0y = pax - pbx, pay - pby
            return d0x * d0x + d0y * d0y >= lim * lim
        qax, qay = _at(ta, xa, nt)
        qbx, qby = _at(tb, xb, nt)
        d0x, d0y = pax - pbx, pay - pby
        wx, wy = (qax - qbx) - d0x, (qay - qby) - d0y
        ww = wx * wx + wy * wy
        s = 0.0
        if ww > 0.0:
            s = -(d0x * wx + d0y * wy) / ww
            s = 0.0 if s < 0.0 else (min(s, 1.0))
        cx, cy = d0x + wx * s, d0y + wy * s
        if cx * cx + cy * cy < lim * lim:
            return False
        if nt >= t_end:
            return True
        prev_t = nt
        pax, pay, pbx, pby = qax, qay, qbx, qby

