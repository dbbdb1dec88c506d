"""Reference single-UAV shortest paths, independent of the LRCG: the benchmark's lower bound.

The sum over UAVs of each one's own shortest path time (ignoring the others) bounds the sum of
arrival times from below. We compute each shortest path on the exact free space: Dijkstra on
the 16-connected grid of cells whose centre the exact checker finds free, then string-pulled
with exact segment checks (``FreeSpaceChecker``). A string-pulled grid path is close to the
any-angle optimum but can be slightly longer (never shorter than free space allows), so the
"bound" is an estimate and "ratio to the bound" errs slightly in the planner's favour; it is
not a proven lower bound.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.ndimage as ndi
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .maps.freespace import FreeSpaceChecker
from .maps.grid import OccupancyGrid

MOVES = [(dr, dc) for dr in range(-2, 3) for dc in range(-2, 3)
         if (dr or dc) and math.gcd(abs(dr), abs(dc)) == 1]


def _cells_crossed(dr: int, dc: int) -> list[tuple[int, int]]:
    """Cells next to a move's straight line that must be free for the move to be."""
    if abs(dr) == 1 and abs(dc) == 1:
        return [(dr, 0), (0, dc)]
    if abs(dr) == 2:
        return [(dr // 2, 0), (dr // 2, dc)]
    if abs(dc) == 2:
        return [(0, dc // 2), (dr, dc // 2)]
    return []


class ReferencePlanner:
    """Shortest single-UAV paths on one map for one UAV radius."""

    def __init__(self, grid: OccupancyGrid, uav_radius_m: float, max_cell_m: float = 0.1):
        self.checker = FreeSpaceChecker(grid, uav_radius_m)
        factor = max(1, math.ceil(grid.resolution_m / max_cell_m - 1e-9))
        fine = grid.upsampled(factor)
        if fine.resolution_m < max_cell_m / 2 and grid.resolution_m < max_cell_m:
            fine = grid  # already fine enough
        self.grid = fine
        # free cells: centre at least the radius from every occupied square (cheap bound, then exact)
        dist = ndi.distance_transform_edt(np.pad(~fine.occupied, 1, constant_values=False))[1:-1, 1:-1]
        free = dist * fine.resolution_m - fine.resolution_m / 2 >= uav_radius_m
        self.free = free
        h, w = free.shape
        ids = -np.ones(free.shape, dtype=np.int64)
        ids[free] = np.arange(int(free.sum()))
        self.ids = ids
        rows, cols = np.nonzero(free)
        self.rc = np.stack([rows, cols], axis=1)
        src, dst, cost = [], [], []
        for dr, dc in MOVES:
            r2, c2 = rows + dr, cols + dc
            ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
            ok[ok] = free[r2[ok], c2[ok]]
            for mr, mc in _cells_crossed(dr, dc):  # no cutting past a blocked cell
                rr, cc = rows[ok] + mr, cols[ok] + mc
                inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
                sub = np.zeros(int(ok.sum()), dtype=bool)
                sub[inside] = free[rr[inside], cc[inside]]
                ok[ok] = sub
            src.append(ids[rows[ok], cols[ok]])
            dst.append(ids[r2[ok], c2[ok]])
            cost.append(np.full(int(ok.sum()), math.hypot(dr, dc) * fine.resolution_m))
        n = int(free.sum())
        self.graph = coo_matrix((np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()

    def _node(self, xy) -> int:
        row, col = self.grid.xy_to_cell(np.asarray(xy, dtype=float))
        if 0 <= row < self.grid.height and 0 <= col < self.grid.width and self.ids[row, col] >= 0:
            return int(self.ids[row, col])
        # the nearest free cell the point sees
        d = np.hypot(*(self.grid.cell_to_xy(self.rc[:, 0], self.rc[:, 1]) - xy).T)
        for k in np.argsort(d)[:50]:
            if self.checker.segment_is_free(xy, self.grid.cell_to_xy(*self.rc[k])):
                return int(k)
        raise ValueError(f"no free cell near {xy}")

    def path(self, start, goal) -> np.ndarray | None:
        """A near-shortest free polyline from start to goal (None if unreachable)."""
        s, g = self._node(start), self._node(goal)
        dist, pred = dijkstra(self.graph, indices=s, return_predecessors=True)
        if not np.isfinite(dist[g]):
            return None
        nodes = [g]
        while nodes[-1] != s:
            nodes.append(int(pred[nodes[-1]]))
        cells = self.rc[nodes[::-1]]
        pts = np.vstack([np.asarray(start, float), self.grid.cell_to_xy(cells[:, 0], cells[:, 1]), np.asarray(goal, float)])
        return self._pull(pts)

    def _pull(self, pts: np.ndarray) -> np.ndarray:
        out = [pts[0]]
        i = 0
        n = len(pts)
        while i < n - 1:
            j = i + 1
            while j + 1 < n and self.checker.segment_is_free(pts[i], pts[j + 1]):
                j += 1
            out.append(pts[j])
            i = j
        return np.array(out)

    def length(self, start, goal) -> float:
        p = self.path(start, goal)
        return math.inf if p is None else float(np.hypot(*np.diff(p, axis=0).T).sum())
