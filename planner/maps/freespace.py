"""The independent free-space judge: exact distances from points and segments to obstacles.

Works on the raw occupancy grid, not on the planner's distance field: the obstacle set is the
union of the occupied cells as closed squares plus everything outside the map, and a point is
free for a UAV of radius r when its distance to that set is at least r. Segment-to-square
distances are computed in closed form, so nothing is sampled.
"""
from __future__ import annotations

import math

import numpy as np

from .grid import OccupancyGrid


class FreeSpaceChecker:
    """Answers 'is this point / segment at least ``uav_radius_m`` from every obstacle?'."""

    def __init__(self, grid: OccupancyGrid, uav_radius_m: float):
        from scipy.spatial import cKDTree  # scipy only when a checker is made (not to read a file)

        self.grid = grid
        self.radius = float(uav_radius_m)
        occ = np.pad(grid.occupied, 1, constant_values=True)
        free = ~occ
        # only occupied cells that touch a free cell can be nearest to a free point
        near_free = np.zeros_like(occ)
        near_free[1:, :] |= free[:-1, :]
        near_free[:-1, :] |= free[1:, :]
        near_free[:, 1:] |= free[:, :-1]
        near_free[:, :-1] |= free[:, 1:]
        rows, cols = np.nonzero(occ & near_free)
        self._centres = grid.cell_to_xy(rows - 1, cols - 1).reshape(-1, 2)
        self._tree = cKDTree(self._centres) if len(self._centres) else None
        self._half = grid.resolution_m / 2.0

    def point_clearance(self, xy) -> np.ndarray:
        """Distance from points to the obstacle set, minus the UAV radius (<0: in collision)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        inside = ~self.grid.is_occupied_at(xy)
        out = np.full(len(xy), -self.radius)
        if self._tree is None:
            return out
        h = self._half
        nearest, _ = self._tree.query(xy)
        for i in np.nonzero(inside)[0]:
            # the nearest square is at most (nearest centre - h) away, and a square's centre is
            # at most h*sqrt(2) further than its square: no other cell can be nearer
            idx = self._tree.query_ball_point(xy[i], nearest[i] + h * math.sqrt(2.0) + 1e-9)
            c = self._centres[idx]
            dx = np.maximum(np.abs(xy[i, 0] - c[:, 0]) - h, 0.0)
            dy = np.maximum(np.abs(xy[i, 1] - c[:, 1]) - h, 0.0)
            out[i] = float(np.hypot(dx, dy).min()) - self.radius
        return out

    def segment_clearance(self, a, b) -> float:
        """Minimum over the segment a-b of the distance to obstacles, minus the UAV radius."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        ends = np.stack([a, b])
        if self.grid.is_occupied_at(ends).any():
            return -self.radius
        if self._tree is None:
            return math.inf
        length = float(np.hypot(*(b - a)))
        step = self._half
        n = max(2, int(math.ceil(length / step)) + 1)
        samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        # the nearest square to the segment is nearer than (nearest centre to some sample), and
        # its centre is within half a step plus half a diagonal of a sample: look no further
        nearest, _ = self._tree.query(samples)
        search = float(nearest.min()) + step / 2 + self._half * math.sqrt(2.0) + 1e-9
        hits = self._tree.query_ball_point(samples, search)
        idx = np.unique(np.concatenate([np.asarray(h, dtype=np.int64) for h in hits]))
        dist = segment_box_distance(a, b, self._centres[idx], self._half)
        return float(dist.min()) - self.radius

    def segment_clearance_lower_bounds(self, a, b) -> np.ndarray:
        """For many segments a[i]-b[i] at once, a number no larger than each one's
        ``segment_clearance``: an endpoint is at least (nearest border-cell centre - half a
        diagonal) from every square, and no point of a segment is further than half its length
        from an endpoint. Lets a caller skip the exact test where it cannot matter."""
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        if self._tree is None:
            return np.full(len(a), math.inf)
        da, _ = self._tree.query(a)
        db, _ = self._tree.query(b)
        ends = np.maximum(np.minimum(da, db) - self._half * math.sqrt(2.0), 0.0)
        bound = np.maximum(ends - np.hypot(*(b - a).T) / 2.0, 0.0) - self.radius
        inside = self.grid.is_occupied_at(a) | self.grid.is_occupied_at(b)
        bound[inside] = -self.radius
        return bound - 1e-9

    def segment_clearance_piece_bounds(self, a, b, piece_m: float | None = None) -> np.ndarray:
        """For many segments a[i]-b[i], a number no larger than each one's ``segment_clearance``
        and within about ``piece_m`` + 1.5 cells of it: points every ``piece_m`` (default two
        cells) along the segment, ends included, are each at least (nearest border-cell centre
        - half a diagonal) from every square, and no point of the segment is further than half
        a piece from one of them. Tighter than ``segment_clearance_lower_bounds`` on long
        segments (that bound loses half the segment's length), for a caller that needs the
        exact value only where it can matter."""
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        if self._tree is None:
            return np.full(len(a), math.inf)
        piece = float(piece_m) if piece_m is not None else 4.0 * self._half
        length = np.hypot(*(b - a).T)
        pieces = np.maximum(1, np.ceil(length / piece).astype(np.int64))
        owner = np.repeat(np.arange(len(a)), pieces + 1)
        first = np.concatenate([[0], np.cumsum(pieces + 1)[:-1]])
        frac = (np.arange(len(owner)) - first[owner]) / pieces[owner]
        pts = a[owner] + frac[:, None] * (b - a)[owner]
        d, _ = self._tree.query(pts)
        nearest = np.full(len(a), np.inf)
        np.minimum.at(nearest, owner, d)
        bound = np.maximum(nearest - self._half * math.sqrt(2.0) - 0.5 * length / pieces, 0.0) - self.radius
        # the nearest border cell bounds the distance to the obstacles only from a free point
        inside = np.zeros(len(a), dtype=bool)
        np.logical_or.at(inside, owner, self.grid.is_occupied_at(pts))
        bound[inside] = -self.radius
        return bound - 1e-9

    def segment_is_free(self, a, b, tol: float = 1e-9) -> bool:
        """Whether every point of segment a-b is free."""
        return self.segment_clearance(a, b) >= -tol

    def polyline_is_free(self, points, tol: float = 1e-9) -> bool:
        """Whether every segment of a polyline is free (a single point: whether it is free)."""
        pts = np.asarray(points, dtype=float)
        if len(pts) == 1:
            return bool(self.point_clearance(pts)[0] >= -tol)
        return all(self.segment_is_free(pts[i], pts[i + 1], tol) for i in range(len(pts) - 1))


def segment_box_distance(a: np.ndarray, b: np.ndarray, centres: np.ndarray, half: float) -> np.ndarray:
    """Exact distance from segment a-b to each axis-aligned square (centre, half side)."""
    lo = centres - half
    hi = centres + half
    d = b - a
    # Liang-Barsky: does the segment enter the box?
    t0 = np.zeros(len(centres))
    t1 = np.ones(len(centres))
    hit = np.ones(len(centres), dtype=bool)
    for k in (0, 1):
        if abs(d[k]) < 1e-15:
            hit &= (a[k] >= lo[:, k]) & (a[k] <= hi[:, k])
        else:
            ta = (lo[:, k] - a[k]) / d[k]
            tb = (hi[:, k] - a[k]) / d[k]
            t0 = np.maximum(t0, np.minimum(ta, tb))
            t1 = np.minimum(t1, np.maximum(ta, tb))
    hit &= t0 <= t1

    def point_box(p):
        dx = np.maximum(np.maximum(lo[:, 0] - p[0], p[0] - hi[:, 0]), 0.0)
        dy = np.maximum(np.maximum(lo[:, 1] - p[1], p[1] - hi[:, 1]), 0.0)
        return np.hypot(dx, dy)

    best = np.minimum(point_box(a), point_box(b))
    dd = float(d @ d)
    for cx, cy in ((lo[:, 0], lo[:, 1]), (lo[:, 0], hi[:, 1]), (hi[:, 0], lo[:, 1]), (hi[:, 0], hi[:, 1])):
        if dd == 0.0:
            break
        t = np.clip(((cx - a[0]) * d[0] + (cy - a[1]) * d[1]) / dd, 0.0, 1.0)
        best = np.minimum(best, np.hypot(a[0] + t * d[0] - cx, a[1] + t * d[1] - cy))
    return np.where(hit, 0.0, best)
