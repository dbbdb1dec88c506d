"""Pictures of maps, GVDs, LRCGs and plans (OpenCV), for people to look at."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .grid import OccupancyGrid
from .mapio import atomic_write_bytes

PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


class Canvas:
    """A scaled picture of a grid; draws map-frame geometry onto it."""

    def __init__(self, grid: OccupancyGrid, max_side_px: int = 1200):
        self.grid = grid
        self.scale = max(1.0, min(8.0, max_side_px / max(grid.width, grid.height)))
        base = np.where(grid.occupied, 60, 245).astype(np.uint8)
        w, h = int(grid.width * self.scale), int(grid.height * self.scale)
        self.image = cv2.cvtColor(cv2.resize(base, (w, h), interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)

    def px(self, xy) -> np.ndarray:
        row, col = self.grid.xy_to_cell_float(np.asarray(xy, dtype=float))
        return np.stack([col * self.scale, row * self.scale], axis=-1)

    def polyline(self, pts, colour, thickness=1):
        p = np.round(self.px(pts)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(self.image, [p], False, colour[::-1], thickness, cv2.LINE_AA)

    def circle(self, xy, radius_m, colour, thickness=1):
        c = np.round(self.px(xy)).astype(int)
        r = max(1, int(round(radius_m / self.grid.resolution_m * self.scale)))
        cv2.circle(self.image, (int(c[0]), int(c[1])), r, colour[::-1], thickness, cv2.LINE_AA)

    def dot(self, xy, colour, radius_px=3):
        c = np.round(self.px(xy)).astype(int)
        cv2.circle(self.image, (int(c[0]), int(c[1])), radius_px, colour[::-1], -1, cv2.LINE_AA)

    def text(self, xy, label, colour=(0, 0, 0)):
        c = np.round(self.px(xy)).astype(int)
        cv2.putText(self.image, label, (int(c[0]) + 4, int(c[1]) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour[::-1], 1,
                    cv2.LINE_AA)

    def save(self, path) -> None:
        ok, data = cv2.imencode(".png", self.image)
        if not ok:
            raise OSError(f"could not encode {path}")
        atomic_write_bytes(Path(path), data.tobytes())


def draw_environment(env, view=None, max_side_px: int = 1200) -> Canvas:
    """The map with its GVD (grey), channel discs (light blue), channel centre lines (blue),
    vertices (red joints, green terminals) and, given a refined view, its sub-paths (green)."""
    cv = Canvas(env.grid, max_side_px)
    if env.gvd.skeleton is not None:
        rows, cols = np.nonzero(env.gvd.skeleton)
        for p in env.field.pixel_to_xy(rows, cols)[:: max(1, len(rows) // 20000)]:
            cv.dot(p, (150, 150, 150), 1)
    for ch in env.lrcg.edges:
        for c, r in zip(ch.centres, ch.radii):
            cv.circle(c, r, (190, 210, 255))
    if view is not None:
        for ref in view.refinements():
            for moves in ref.moves.values():
                for m in moves:
                    cv.polyline(m.points, (40, 170, 40))
    for ch in env.lrcg.edges:
        cv.polyline(ch.centres, (30, 60, 220), 2)
    for p, kind in zip(env.lrcg.points, env.lrcg.kinds):
        cv.dot(p, (220, 30, 30) if kind == "joint" else (30, 160, 30), 4)
    return cv


def draw_plan(grid: OccupancyGrid, paths, task=None, flown=None, max_side_px: int = 1200) -> Canvas:
    """Planned paths in colour (start: ring, goal: dot), optionally the flown ones dashed grey."""
    cv = Canvas(grid, max_side_px)
    for k, p in enumerate(paths):
        colour = PALETTE[k % len(PALETTE)]
        cv.polyline(p.xy_m, colour, 2)
        cv.circle(p.xy_m[0], 0.12, colour, 2)
        cv.dot(p.xy_m[-1], colour, 4)
        cv.text(p.xy_m[0], p.name, colour)
        if flown is not None and k < len(flown) and flown[k] is not None and len(flown[k]) > 1:
            cv.polyline(np.asarray(flown[k]), (90, 90, 90), 1)
    return cv
