"""The distance field r_M: a certified lower bound of the clearance of any point.

The free space of a UAV of radius ``uav_radius_m`` is the set of points whose distance to every
occupied cell (a closed square) and to the outside of the map is at least the radius (the map
border counts as obstacle). ``radius_at`` returns, for any point, a number that is *never larger*
than that margin, so a disc C(x, r_M(x)) always lies in free space:

* the grid is first split into cells of at most ``max_cell_m`` (coarse maps, such as Moving AI
  ones read at 0.5 m per cell, would otherwise lose their one-cell corridors);
* at a cell centre p, with d the distance to the nearest occupied cell *centre* (an exact
  Euclidean transform), every occupied square is at least ``max(d - s/sqrt(2), s/2)`` away
  (s = cell size), which is the clearance bound before subtracting the radius;
* the clearance is 1-Lipschitz, so at any point x, ``max_p (c(p) - |x - p|)`` over the four
  surrounding centres is a lower bound as well.

The bound is at most about 1.5 fine cells (7 cm at 0.05 m) below the true clearance.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .grid import OccupancyGrid


class ClearanceField:
    """r_M(x) of the inflated map, and the conservative free-cell mask the GVD is built on."""

    def __init__(self, grid: OccupancyGrid, uav_radius_m: float, max_cell_m: float = 0.05):
        self.grid = grid
        self.uav_radius_m = float(uav_radius_m)
        self.factor = max(1, math.ceil(grid.resolution_m / max_cell_m - 1e-9))
        fine = grid.upsampled(self.factor)
        self.cell_m = fine.resolution_m
        # one ring of obstacle cells around the map: the border counts as obstacle
        self.shape = (fine.height + 2, fine.width + 2)
        self._fine = fine
        #: clearance lower bound at each padded cell centre (metres, minus the UAV radius), and
        #: the cells whose centre is far enough inside free space that the segment to any
        #: 8-neighbour in the mask is certified free (each point is within s/sqrt(2) of a centre)
        self.clearance, self.mask = _clearance_of_blocks(grid.occupied.view(np.uint8), self.factor, self.cell_m,
                                                         self.uav_radius_m)
        self._flat_clearance = self.clearance.ravel()

    # --- pixel <-> map frame for the padded fine grid ------------------------------------------
    def pixel_to_xy(self, rows, cols) -> np.ndarray:
        """Map-frame centre of padded fine-grid pixels."""
        return self._fine.cell_to_xy(np.asarray(rows) - 1, np.asarray(cols) - 1)

    def xy_to_pixel_float(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Continuous padded-pixel coordinates whose integer points are cell centres."""
        row, col = self._fine.xy_to_cell_float(xy)
        return row + 0.5, col + 0.5  # +1 for the pad, -0.5 so that centres are whole numbers

    def xy_to_pixel(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """The padded pixel whose cell holds each point."""
        row, col = self.xy_to_pixel_float(xy)
        return np.floor(row + 0.5).astype(np.int64), np.floor(col + 0.5).astype(np.int64)

    def radius_at(self, xy) -> np.ndarray:
        """r_M at map-frame points: a lower bound of the free margin (0 where none is certified).

        Compiled (the planner asks for one point or a handful thousands of times, where numpy's
        per-call overhead was most of the cost); the arithmetic is the vectorised formula's,
        operation for operation (``tests/test_freespace.py`` compares). A NaN coordinate has
        no clearance.
        """
        xy = np.asarray(xy, dtype=float)
        pts = np.ascontiguousarray(xy.reshape(-1, 2))
        fine = self._fine
        out = _radius_at(pts, self._flat_clearance, self.shape[0], self.shape[1], self.cell_m, fine.origin_m[0],
                         fine.origin_m[1], fine.resolution_m, float(fine.height))
        return out.reshape(xy.shape[:-1])[()]  # a numpy scalar for one point, as numpy gives

    def margin_at(self, xy) -> float:
        """``radius_at`` at one point before it is clipped at 0: how much more UAV radius the
        field would certify there (negative: how much less it needs to certify any). -inf in an
        obstacle's cells. For messages on points the field cannot certify."""
        row, col = self.xy_to_pixel_float(np.asarray(xy, dtype=float).reshape(1, 2))
        h, w = self.shape
        row = min(max(float(row[0]), 0.0), h - 1.000001)
        col = min(max(float(col[0]), 0.0), w - 1.000001)
        r0, c0 = int(row), int(col)
        best = -math.inf
        for dr in (0, 1):
            for dc in (0, 1):
                best = max(best, float(self.clearance[r0 + dr, c0 + dc]) - math.hypot(row - r0 - dr, col - c0 - dc) * self.cell_m)
        return best

    def radius_at_vectorised(self, xy) -> np.ndarray:
        """``radius_at`` in numpy: the formula as first written, kept as its reference."""
        xy = np.asarray(xy, dtype=float)
        row, col = self.xy_to_pixel_float(xy)
        h, w = self.shape
        # points outside the padded grid are outside the map: no clearance there
        row = np.minimum(np.maximum(row, 0.0), h - 1.000001)
        col = np.minimum(np.maximum(col, 0.0), w - 1.000001)
        r0 = row.astype(np.int64)
        c0 = col.astype(np.int64)
        fr, fc = row - r0, col - c0
        flat = self._flat_clearance
        base = r0 * w + c0
        s = self.cell_m
        best = flat[base] - np.sqrt(fr * fr + fc * fc) * s
        best = np.maximum(best, flat[base + 1] - np.sqrt(fr * fr + (1 - fc) ** 2) * s)
        best = np.maximum(best, flat[base + w] - np.sqrt((1 - fr) ** 2 + fc * fc) * s)
        best = np.maximum(best, flat[base + w + 1] - np.sqrt((1 - fr) ** 2 + (1 - fc) ** 2) * s)
        return np.maximum(best, 0.0)

    def certify_segments(self, a, b, max_steps: int = 2000) -> np.ndarray:
        """Which segments a[i]-b[i] are certified free, by sphere tracing the distance field
        (``certify_segments_vectorised`` says how). Compiled: the planner asks about one or a
        few segments thousands of times per plan, and in numpy each question cost about 0.2 ms
        of per-call overhead; ``tests/test_freespace.py`` holds the two to the same answers."""
        a = np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=float)))
        b = np.ascontiguousarray(np.atleast_2d(np.asarray(b, dtype=float)))
        fine = self._fine
        return _certify(a, b, self._flat_clearance, self.shape[0], self.shape[1], self.cell_m, fine.origin_m[0],
                        fine.origin_m[1], fine.resolution_m, float(fine.height), max_steps)

    def certify_segments_vectorised(self, a, b, max_steps: int = 2000) -> np.ndarray:
        """Which segments a[i]-b[i] are certified free, by sphere tracing the distance field.

        From a point at distance t along the segment, the disc of radius r_M there is free, so
        the segment is free up to t + r_M; the march moves there and repeats. It marches from
        both ends at once (about half the steps of one march, one field look-up per step); a
        segment is certified when the two free stretches meet, refused when a step from ``a``
        would be under a micrometre (the segment grazes or enters an obstacle). A march from
        ``b`` that stalls (b on the edge of the certified space) just stops, so this certifies
        every segment the one-ended march from ``a`` would.
        """
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        unit = np.divide(d, length[:, None], out=np.zeros_like(d), where=length[:, None] > 0)
        from_a = np.zeros(len(a))
        from_b = np.zeros(len(a))
        done = length <= 0
        ok = np.zeros(len(a), dtype=bool)
        if done.any():  # a point: certified where the field certifies it, as a march would start
            ok[done] = self.radius_at(a[done]) >= 1e-6
        active = np.nonzero(~done)[0]
        for _ in range(max_steps):
            if len(active) == 0:
                break
            n = len(active)
            u = unit[active]
            r = self.radius_at(np.vstack([a[active] + u * from_a[active, None], b[active] - u * from_b[active, None]]))
            ra, rb = r[:n], r[n:]
            stuck = ra < 1e-6
            from_a[active] += ra
            from_b[active] += np.where(rb < 1e-6, 0.0, rb)  # a stuck b-end only stops helping
            reached = from_a[active] + from_b[active] >= length[active]
            ok[active[reached & ~stuck]] = True
            active = active[~(reached | stuck)]
        return ok


@numba.njit(cache=True, nogil=True)
def _clearance_of_blocks(occupied, factor, s, radius):
    """Clearance and mask of the padded fine grid, straight from the coarse grid.

    d is the exact Euclidean distance from a fine cell centre to the nearest occupied fine
    centre (the ring around the map included), by the two 1-D passes of Felzenszwalb and
    Huttenlocher's transform, in float64. A fine column's obstacles are those of its coarse
    column, so the first pass runs once per coarse column. The clearance bound is
    ``max(d s - s/sqrt(2), s/2) - 1e-6 - radius`` on free cells, -inf on obstacles.

    Departure from the earlier field, which took d from ``cv2.distanceTransform`` (exact mode)
    on the upsampled grid: 2.5 times faster on a 4800 x 5100 fine grid (brc202d's size), no
    100 MB image, and d is no longer rounded to float32. That rounding is what the micrometre
    was for, and it covered it only up to about 16 m of clearance; now it is pure margin. The
    field differs from OpenCV's by that rounding, about 1e-7 of the distance
    (``tests/test_freespace.py`` compares).
    """
    h, w = occupied.shape
    H, W = h * factor + 2, w * factor + 2
    # pass 1: per coarse column, the squared distance from each padded fine row to the nearest
    # obstacle row of that column (the ring rows 0 and H - 1 are obstacles everywhere)
    # obstacle ring (sweeping row by row, all columns at once: the grid is row-major)
    vertical = np.empty((H, w), dtype=np.int64)
    last = np.zeros(w, dtype=np.int64)
    for r in range(H):
        ring = r == 0 or r == H - 1
        for b in range(w):
            if ring or occupied[(r - 1) // factor, b]:
                last[b] = r
            vertical[r, b] = r - last[b]
    last[:] = H - 1
    for r in range(H - 1, -1, -1):
        ring = r == 0 or r == H - 1
        for b in range(w):
            if ring or occupied[(r - 1) // factor, b]:
                last[b] = r
            vertical[r, b] = min(vertical[r, b], last[b] - r) ** 2
    clearance = np.empty((H, W))
    mask = np.zeros((H, W), dtype=np.bool_)
    half_diagonal = s / math.sqrt(2.0)
    g = np.zeros(W, dtype=np.int64)  # the ring columns 0 and W - 1 are obstacles: 0
    v = np.zeros(W, dtype=np.int64)
    z = np.zeros(W + 1)
    for r in range(H):
        for c in range(1, W - 1):
            g[c] = vertical[r, (c - 1) // factor]
        # pass 2: lower envelope of the parabolas g[q] + (c - q)^2 (the divisions compare
        # rationals of small integers: float64 orders them exactly)
        k = 0
        v[0] = 0
        z[0] = -np.inf
        z[1] = np.inf
        for q in range(1, W):
            x = ((g[q] + q * q) - (g[v[k]] + v[k] * v[k])) / (2.0 * (q - v[k]))
            while x <= z[k]:
                k -= 1
                x = ((g[q] + q * q) - (g[v[k]] + v[k] * v[k])) / (2.0 * (q - v[k]))
            k += 1
            v[k] = q
            z[k] = x
            z[k + 1] = np.inf
        k = 0
        for c in range(W):
            while z[k + 1] < c:
                k += 1
            d2 = (c - v[k]) * (c - v[k]) + g[v[k]]
            if d2 == 0:  # an obstacle cell
                clearance[r, c] = -np.inf
                continue
            d = math.sqrt(d2)
            value = max(d * s - half_diagonal, 0.5 * s) - 1e-6 - radius
            clearance[r, c] = value
            mask[r, c] = value >= half_diagonal
    return clearance, mask


@numba.njit("float64(float64, float64, float64[:], int64, int64, float64, float64, float64, float64, float64)",
            cache=True, nogil=True)
def _radius_one(x, y, flat, h, w, s, ox, oy, res, fine_height):
    """``ClearanceField.radius_at_vectorised`` at one point (same operations, same order)."""
    if not (x == x and y == y):  # NaN: nothing is certified there
        return 0.0
    # the fine grid's xy_to_cell_float, then +0.5 (pad and centres)
    row = (fine_height - (y - oy) / res) + 0.5
    col = (x - ox) / res + 0.5
    # points outside the padded grid are outside the map: no clearance there
    row = min(max(row, 0.0), h - 1.000001)
    col = min(max(col, 0.0), w - 1.000001)
    r0 = np.int64(row)
    c0 = np.int64(col)
    fr, fc = row - r0, col - c0
    base = r0 * w + c0
    best = flat[base] - math.sqrt(fr * fr + fc * fc) * s
    best = max(best, flat[base + 1] - math.sqrt(fr * fr + (1 - fc) * (1 - fc)) * s)
    best = max(best, flat[base + w] - math.sqrt((1 - fr) * (1 - fr) + fc * fc) * s)
    best = max(best, flat[base + w + 1] - math.sqrt((1 - fr) * (1 - fr) + (1 - fc) * (1 - fc)) * s)
    return max(best, 0.0)


@numba.njit(cache=True, nogil=True)
def _radius_at(pts, flat, h, w, s, ox, oy, res, fine_height):
    """``_radius_one`` at every point."""
    out = np.empty(len(pts))
    for i in range(len(pts)):
        out[i] = _radius_one(pts[i, 0], pts[i, 1], flat, h, w, s, ox, oy, res, fine_height)
    return out


@numba.njit("boolean[:](float64[:, :], float64[:, :], float64[:], int64, int64, float64, float64, float64, float64, float64, int64)",
            cache=True, nogil=True)
def _certify(a, b, flat, h, w, s, ox, oy, res, fine_height, max_steps):
    """``ClearanceField.certify_segments_vectorised`` segment by segment (the same marches)."""
    n = a.shape[0]
    ok = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        dx, dy = b[i, 0] - a[i, 0], b[i, 1] - a[i, 1]
        length = math.hypot(dx, dy)
        if length <= 0:  # a point: certified where the field certifies it
            ok[i] = _radius_one(a[i, 0], a[i, 1], flat, h, w, s, ox, oy, res, fine_height) >= 1e-6
            continue
        ux, uy = dx / length, dy / length
        from_a = 0.0
        from_b = 0.0
        for _ in range(max_steps):
            ra = _radius_one(a[i, 0] + ux * from_a, a[i, 1] + uy * from_a, flat, h, w, s, ox, oy, res, fine_height)
            rb = _radius_one(b[i, 0] - ux * from_b, b[i, 1] - uy * from_b, flat, h, w, s, ox, oy, res, fine_height)
            stuck = ra < 1e-6
            from_a += ra
            if rb >= 1e-6:  # a stuck b-end only stops helping
                from_b += rb
            if from_a + from_b >= length:
                ok[i] = not stuck
                break
            if stuck:
                break
    return ok
