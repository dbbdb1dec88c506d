"""Occupancy grids in the map frame.

Conventions (ROS map_server): ``occupied[row, col]`` with row 0 the *top* row of the image; the
map frame has x to the right and y up, in metres; ``origin_m`` is the map-frame position of the
lower-left corner of the lower-left cell. This module is the only place where cells and metres
are converted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MapError

XY = np.ndarray  # (..., 2) float array of map-frame metres

#: a cell larger than this is no map a vehicle can fly by, and products of such numbers overflow
MAX_RESOLUTION_M = 100.0
#: a map origin further away than this (a tenth of the Earth's circumference) is a typo
MAX_ORIGIN_M = 4.0e6


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A boolean occupancy grid; ``True`` is an obstacle (unknown cells count as obstacles)."""

    occupied: np.ndarray
    resolution_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)
    source: str = "<array>"

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] < 2 or occ.shape[1] < 2:
            raise MapError(self.source, f"a map must be a 2-D grid of at least 2 x 2 cells, got shape {occ.shape}")
        if not (np.isfinite(self.resolution_m) and 0 < self.resolution_m <= MAX_RESOLUTION_M):
            raise MapError(self.source, f"must be a positive number of metres per cell, at most {MAX_RESOLUTION_M:g}, "
                                        f"got {self.resolution_m!r}", "resolution")
        if not all(np.isfinite(v) and abs(v) <= MAX_ORIGIN_M for v in self.origin_m):
            raise MapError(self.source, f"must be finite metres within {MAX_ORIGIN_M:g} of the frame's origin, "
                                        f"got {self.origin_m!r}", "origin")
        object.__setattr__(self, "occupied", np.ascontiguousarray(occ, dtype=bool))
        object.__setattr__(self, "origin_m", (float(self.origin_m[0]), float(self.origin_m[1])))

    @classmethod
    def from_array(cls, occupied, resolution_m: float, origin_m=(0.0, 0.0), source="<array>") -> "OccupancyGrid":
        """A grid from a numpy array (truthy = obstacle), row 0 at the top as in an image."""
        return cls(np.asarray(occupied).astype(bool), float(resolution_m), tuple(origin_m), source)

    @property
    def height(self) -> int:
        return self.occupied.shape[0]

    @property
    def width(self) -> int:
        return self.occupied.shape[1]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the map in metres."""
        return self.width * self.resolution_m, self.height * self.resolution_m

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the map area in the map frame."""
        ox, oy = self.origin_m
        w, h = self.size_m
        return ox, oy, ox + w, oy + h

    def free_ratio(self) -> float:
        """Share of cells that are free."""
        return float(1.0 - self.occupied.mean())

    # --- the one place where cells and metres meet -------------------------------------------
    def xy_to_cell_float(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (row, col) of map-frame points: cell (r, c) spans [r, r+1) x [c, c+1)."""
        xy = np.asarray(xy, dtype=float)
        col = (xy[..., 0] - self.origin_m[0]) / self.resolution_m
        row = self.height - (xy[..., 1] - self.origin_m[1]) / self.resolution_m
        return row, col

    def xy_to_cell(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the cells holding map-frame points (may lie outside the grid)."""
        row, col = self.xy_to_cell_float(xy)
        return np.floor(row).astype(np.int64), np.floor(col).astype(np.int64)

    def cell_to_xy(self, row, col) -> XY:
        """Map-frame centre of cells; fractional rows and columns are allowed."""
        row = np.asarray(row, dtype=float)
        col = np.asarray(col, dtype=float)
        x = self.origin_m[0] + (col + 0.5) * self.resolution_m
        y = self.origin_m[1] + (self.height - row - 0.5) * self.resolution_m
        return np.stack([x, y], axis=-1)

    def contains(self, xy) -> np.ndarray:
        """Whether map-frame points lie inside the map area."""
        xy = np.asarray(xy, dtype=float)
        x0, y0, x1, y1 = self.bounds_m
        return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)

    def is_occupied_at(self, xy) -> np.ndarray:
        """Whether points fall in an occupied cell or outside the map (the border is an obstacle)."""
        row, col = self.xy_to_cell(xy)
        inside = (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)
        out = np.ones(np.shape(row), dtype=bool)
        out[inside] = self.occupied[row[inside], col[inside]]
        return out

    def upsampled(self, factor: int) -> "OccupancyGrid":
        """The same map with each cell split into factor x factor cells (obstacles unchanged)."""
        if factor == 1:
            return self
        occ = np.repeat(np.repeat(self.occupied, factor, axis=0), factor, axis=1)
        return OccupancyGrid(occ, self.resolution_m / factor, self.origin_m, self.source)
