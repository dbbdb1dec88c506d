"""Pictures of maps, GVDs, LRCGs and plans (OpenCV), for people to look at.

Every picture has axes in metres (map frame) with ticks and a scale bar; plans have a legend
(start ring, goal square, planned path, flown track dashed over it, time marks along the paths),
a key from vehicle to colour beside the map, and one colour per vehicle from a qualitative
palette of distinct hues (``QUALITATIVE``, then more as far apart as possible: never grey, up to
64 vehicles and more).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import cv2
import numpy as np

from .maps.grid import OccupancyGrid
from .files import atomic_write_bytes

FONT = cv2.FONT_HERSHEY_SIMPLEX
INK = (30, 30, 30)
FLOWN_DASH_PX = (8, 6)  # on, off (2 px wide, its round ends take a pixel of each gap)
FLOWN_PX = 2  # a flown track's width: over the planned path (3 px, its light tint), both show
PLANNED_PX = 3
TIME_MARK_S = 5.0  # a tick across every planned path this often (at least; more on long plans)
TINT = 0.45  # a planned path under flown tracks: this much of its colour, the rest white


def tint(colour) -> tuple[int, int, int]:
    """A light tint of an RGB colour: a planned path under its flown track, which is drawn in the
    full colour."""
    return tuple(int(round(TINT * c + (1.0 - TINT) * 255)) for c in colour)


def vehicle_key_width(names) -> int:
    """Width in pixels of one column of ``Canvas.vehicle_key``."""
    return max([cv2.getTextSize(str(n), FONT, 0.4, 1)[0][0] for n in names] or [0]) + 42


def time_step_s(arrival_s: float) -> float:
    """The time marks' spacing: ``TIME_MARK_S``, or a nicer longer one that gives at most about
    8 marks along the longest path."""
    return max(TIME_MARK_S, nice_step(arrival_s, 8))


#: the vehicles' colours, in order (RGB): a qualitative palette of distinct hues at lightnesses
#: that show on the map's white and on its dark obstacles (d3's category10 without its grey,
#: brown made more saturated, a dark indigo added); CIE76 Delta E >= 27 between any two. The
#: one place vehicle colours come from (``palette``; the live page takes them from there too)
QUALITATIVE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (23, 190, 207), (227, 119, 194),
               (188, 189, 34), (166, 86, 40), (57, 59, 121), (214, 39, 40))


@functools.lru_cache(maxsize=8)
def _palette_lab(n: int) -> np.ndarray:
    """``QUALITATIVE``, then farthest-point sampling in CIE Lab over strongly coloured, in-gamut
    candidates (each next colour as far as possible from all those before it)."""
    first = cv2.cvtColor(np.array([QUALITATIVE], np.float32) / 255.0, cv2.COLOR_RGB2Lab)[0]
    if n <= len(first):
        return first[:n]
    hue = np.radians(np.arange(0.0, 360.0, 5.0))
    cand = np.array([[lum, c * math.cos(h), c * math.sin(h)] for lum in (35.0, 45.0, 55.0, 65.0, 75.0)
                     for c in (45.0, 60.0, 75.0, 90.0) for h in hue], dtype=np.float32)
    rgb = cv2.cvtColor(cand[None], cv2.COLOR_Lab2RGB)[0]
    back = cv2.cvtColor(np.clip(rgb, 0, 1)[None], cv2.COLOR_RGB2Lab)[0]
    cand = cand[np.linalg.norm(back - cand, axis=1) < 1.0]  # only colours sRGB can show
    chosen = list(first)
    dist = np.min(np.linalg.norm(cand[:, None] - first[None], axis=-1), axis=1)
    while len(chosen) < min(n, len(cand) + len(first)):
        k = int(np.argmax(dist))
        chosen.append(cand[k])
        dist = np.minimum(dist, np.linalg.norm(cand - cand[k], axis=1))
    return np.array(chosen, dtype=np.float32)


def palette(n: int) -> list[tuple[int, int, int]]:
    """``n`` distinct RGB colours, deterministic: ``QUALITATIVE`` first, then colours picked one
    after another as far as possible (in CIE Lab, a perceptual space) from those already picked,
    among colours of chroma >= 45 (none reads as grey); beyond the few hundred candidates the
    list repeats. A vehicle keeps its colour whatever the fleet's size."""
    if n <= len(QUALITATIVE):
        return list(QUALITATIVE[:max(0, n)])
    lab = _palette_lab(n)
    rgb = np.clip(cv2.cvtColor(lab[None], cv2.COLOR_Lab2RGB)[0] * 255.0, 0, 255)
    out = [tuple(int(round(c)) for c in v) for v in rgb]
    out[:len(QUALITATIVE)] = QUALITATIVE  # exactly, not through a float round trip
    return [out[k % len(out)] for k in range(n)]


def nice_step(span: float, target_ticks: int = 8) -> float:
    """A tick spacing of 1, 2 or 5 times a power of ten giving about ``target_ticks`` ticks."""
    raw = max(span, 1e-9) / target_ticks
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


class Canvas:
    """A scaled picture of a grid inside a frame with metre axes; draws map-frame geometry onto it."""

    MARGIN = (58, 16, 16, 44)  # left, top, right, bottom (px)
    TITLE_PX = 26  # room above the map for a title

    def __init__(self, grid: OccupancyGrid, max_side_px: int = 1200, title: str | None = None,
                 title_colour=INK, key_px: int = 0):
        """``key_px``: room right of the map for a key (``vehicle_key``)."""
        self.grid = grid
        self.scale = max(1.0, min(8.0, max_side_px / max(grid.width, grid.height)))
        base = np.where(grid.occupied, 60, 245).astype(np.uint8)
        w, h = int(grid.width * self.scale), int(grid.height * self.scale)
        left, top, right, bottom = self.MARGIN
        top += self.TITLE_PX if title else 0
        right += key_px
        self.offset = np.array([left, top], dtype=float)
        self.map_size_px = (w, h)
        self.image = np.full((h + top + bottom, w + left + right, 3), 255, np.uint8)
        self.image[top:top + h, left:left + w] = cv2.cvtColor(
            cv2.resize(base, (w, h), interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)
        self._taken: list[tuple[int, int, int, int]] = []  # boxes labels must not cover (x0, y0, x1, y1)
        self._axes()
        if title:
            self._title(title, title_colour)

    def _title(self, text: str, colour) -> None:
        """One line above the map, bold, shrunk to fit the picture's width."""
        width = self.image.shape[1] - 8
        size = 0.6
        while size > 0.3 and cv2.getTextSize(text, FONT, size, 2)[0][0] > width:
            size -= 0.05
        (tw, th), _ = cv2.getTextSize(text, FONT, size, 2)
        left = int(self.offset[0])
        x = max(4, min(left, self.image.shape[1] - tw - 4))
        cv2.putText(self.image, text, (x, 6 + th + 4), FONT, size, colour[::-1], 2, cv2.LINE_AA)

    @property
    def px_per_m(self) -> float:
        return self.scale / self.grid.resolution_m

    def px(self, xy) -> np.ndarray:
        row, col = self.grid.xy_to_cell_float(np.asarray(xy, dtype=float))
        return np.stack([col * self.scale, row * self.scale], axis=-1) + self.offset

    def _ipx(self, xy) -> tuple[int, int]:
        c = np.round(self.px(xy)).astype(int)
        return int(c[0]), int(c[1])

    def polyline(self, pts, colour, thickness=1):
        p = np.round(self.px(pts)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(self.image, [p], False, colour[::-1], thickness, cv2.LINE_AA)

    def dashed(self, pts, colour, thickness=1, dash_px=FLOWN_DASH_PX):
        """A polyline drawn as dashes of ``dash_px`` = (on, off) pixels along its length."""
        p = self.px(np.asarray(pts, dtype=float))
        if len(p) < 2:
            return
        seg = np.diff(p, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        s = np.concatenate([[0.0], np.cumsum(lengths)])
        period = float(sum(dash_px))
        for a in np.arange(0.0, s[-1], period):
            b = min(a + dash_px[0], s[-1])
            along = np.concatenate([[a], s[(s > a) & (s < b)], [b]])
            q = np.stack([np.interp(along, s, p[:, 0]), np.interp(along, s, p[:, 1])], axis=-1)
            cv2.polylines(self.image, [np.round(q).astype(np.int32).reshape(-1, 1, 2)], False, colour[::-1],
                          thickness, cv2.LINE_AA)

    def ring_px(self, radius_m: float) -> int:
        return max(1, int(round(radius_m * self.px_per_m)))

    def circle(self, xy, radius_m, colour, thickness=1):
        cv2.circle(self.image, self._ipx(xy), self.ring_px(radius_m), colour[::-1], thickness, cv2.LINE_AA)

    def dot(self, xy, colour, radius_px=3):
        cv2.circle(self.image, self._ipx(xy), radius_px, colour[::-1], -1, cv2.LINE_AA)

    def keep_clear(self, xy, radius_px: int) -> None:
        """Labels placed later stay off this disc (its bounding box)."""
        x, y = self._ipx(xy)
        self._taken.append((x - radius_px, y - radius_px, x + radius_px, y + radius_px))

    def text(self, xy, label, colour=INK):
        x, y = self._ipx(xy)
        cv2.putText(self.image, label, (x + 4, y - 4), FONT, 0.4, colour[::-1], 1, cv2.LINE_AA)

    def label(self, xy, label: str, colour=INK, clear_px: int = 6, size: float = 0.4) -> tuple[int, int, int, int]:
        """A label beside ``xy``, ``clear_px`` away from it, on the first of eight sides where it
        covers no other label or kept-clear disc (else the least crowded side), on a white box."""
        (tw, th), base = cv2.getTextSize(label, FONT, size, 1)
        x, y = self._ipx(xy)
        g = clear_px + 2
        sides = [(g, -g - th), (g, g), (-g - tw, -g - th), (-g - tw, g), (-tw // 2, -g - th - 2), (-tw // 2, g + 2),
                 (g + 2, -th // 2), (-g - tw - 2, -th // 2)]
        h_img, w_img = self.image.shape[:2]

        def overlap(box):
            return sum(max(0, min(box[2], o[2]) - max(box[0], o[0])) * max(0, min(box[3], o[3]) - max(box[1], o[1]))
                       for o in self._taken)

        best = None
        for dx, dy in sides:
            box = (x + dx - 1, y + dy - 1, x + dx + tw + 1, y + dy + th + base + 1)
            if box[0] < 0 or box[1] < 0 or box[2] >= w_img or box[3] >= h_img:
                continue
            score = overlap(box)
            if best is None or score < best[0]:
                best = (score, box)
            if score == 0:
                break
        if best is None:
            best = (0, (x + g, y + g, x + g + tw + 2, y + g + th + base + 2))
        box = best[1]
        cv2.rectangle(self.image, box[:2], (box[2], box[3]), (255, 255, 255), -1)
        cv2.putText(self.image, label, (box[0] + 1, box[1] + 1 + th), FONT, size, colour[::-1], 1, cv2.LINE_AA)
        self._taken.append(box)
        return box

    def square(self, xy, half_px: int, colour, thickness=2) -> None:
        """A square outline of half-side ``half_px`` centred on ``xy`` (a goal)."""
        x, y = self._ipx(xy)
        cv2.rectangle(self.image, (x - half_px, y - half_px), (x + half_px, y + half_px), colour[::-1], thickness,
                      cv2.LINE_AA)

    def tick(self, xy, direction, colour, half_px: int = 5, thickness: int = 2) -> None:
        """A short stroke across a path at ``xy`` (``direction``: the path's direction there, map frame)."""
        d = np.asarray(direction, dtype=float) * np.array([1.0, -1.0])  # y up in the map, down in the image
        n = float(np.hypot(*d))
        if n < 1e-12:
            return
        normal = np.array([-d[1], d[0]]) / n * half_px
        c = self.px(xy)
        a, b = np.round(c - normal).astype(int), np.round(c + normal).astype(int)
        cv2.line(self.image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), colour[::-1], thickness, cv2.LINE_AA)

    def vehicle_key(self, names, colours, flown: bool = False) -> None:
        """The key from vehicle to colour, right of the map: a sample of each vehicle's line
        (planned, and flown when ``flown``) and its name, in columns as the map's height allows."""
        (left, top), (w, h) = self.offset.astype(int), self.map_size_px
        x0, row_px = left + w + 12, 16
        per_column = max(1, (h - 8) // row_px)
        width = vehicle_key_width(names)
        for k, (name, colour) in enumerate(zip(names, colours)):
            x, y = x0 + (k // per_column) * width, top + 10 + (k % per_column) * row_px
            if flown:
                cv2.line(self.image, (x, y), (x + 24, y), tint(colour)[::-1], 3, cv2.LINE_AA)
                cv2.line(self.image, (x, y), (x + 24, y), colour[::-1], 2, cv2.LINE_AA)
            else:
                cv2.line(self.image, (x, y), (x + 24, y), colour[::-1], 3, cv2.LINE_AA)
            cv2.putText(self.image, name, (x + 30, y + 4), FONT, 0.4, INK, 1, cv2.LINE_AA)

    def _axes(self) -> None:
        """A frame around the map, ticks and labels in metres on the left and bottom, a scale bar."""
        x0, y0, x1, y1 = self.grid.bounds_m
        (left, top), (w, h) = self.offset.astype(int), self.map_size_px
        cv2.rectangle(self.image, (left - 1, top - 1), (left + w, top + h), INK, 1)
        step = nice_step(max(x1 - x0, y1 - y0))
        for v in np.arange(math.ceil(x0 / step) * step, x1 + 1e-9, step):
            px = int(round(self.px([v, y0])[0]))
            cv2.line(self.image, (px, top + h), (px, top + h + 5), INK, 1)
            text = f"{v:g}"
            (tw, th), _ = cv2.getTextSize(text, FONT, 0.4, 1)
            cv2.putText(self.image, text, (px - tw // 2, top + h + 8 + th), FONT, 0.4, INK, 1, cv2.LINE_AA)
        for v in np.arange(math.ceil(y0 / step) * step, y1 + 1e-9, step):
            py = int(round(self.px([x0, v])[1]))
            cv2.line(self.image, (left - 6, py), (left - 1, py), INK, 1)
            text = f"{v:g}"
            (tw, th), _ = cv2.getTextSize(text, FONT, 0.4, 1)
            cv2.putText(self.image, text, (left - 9 - tw, py + th // 2), FONT, 0.4, INK, 1, cv2.LINE_AA)
        cv2.putText(self.image, "x (m)", (left + w // 2 - 16, top + h + 36), FONT, 0.45, INK, 1, cv2.LINE_AA)
        cv2.putText(self.image, "y (m)", (4, top + 12), FONT, 0.45, INK, 1, cv2.LINE_AA)
        # scale bar, bottom right under the axis labels' line
        bar_m = nice_step(x1 - x0, 10)
        bar_px = int(round(bar_m * self.px_per_m))
        bx1, by = left + w, top + h + 32
        bx0 = bx1 - bar_px
        cv2.rectangle(self.image, (bx0, by - 3), (bx1, by + 1), INK, -1)
        text = f"{bar_m:g} m"
        (tw, th), _ = cv2.getTextSize(text, FONT, 0.4, 1)
        cv2.putText(self.image, text, (bx0 - tw - 6, by + 2), FONT, 0.4, INK, 1, cv2.LINE_AA)

    def legend(self, entries) -> None:
        """A key in the top-right corner of the map: ``entries`` are (kind, label, colour) with kind
        ``start`` (ring), ``goal`` (square), ``planned`` (solid line), ``planned-under`` (its light
        tint, under a flown track), ``flown`` (dashed line), ``time`` (a tick across a path),
        ``violation``, ``hold``."""
        rows = list(entries)
        if not rows:
            return
        width = max(cv2.getTextSize(label, FONT, 0.4, 1)[0][0] for _, label, _ in rows) + 44
        height = 16 * len(rows) + 8
        (left, top), (w, _) = self.offset.astype(int), self.map_size_px
        x, y = left + w - width - 6, top + 6
        sub = self.image[y:y + height, x:x + width]
        sub[:] = (0.15 * sub + 0.85 * 255).astype(np.uint8)
        cv2.rectangle(self.image, (x, y), (x + width, y + height), INK, 1)
        for k, (kind, label, colour) in enumerate(rows):
            cy = y + 12 + 16 * k
            c = colour[::-1]
            if kind == "start":
                cv2.circle(self.image, (x + 18, cy), 5, c, 2, cv2.LINE_AA)
            elif kind == "goal":
                cv2.rectangle(self.image, (x + 13, cy - 5), (x + 23, cy + 5), c, 2, cv2.LINE_AA)
            elif kind == "planned":
                cv2.line(self.image, (x + 6, cy), (x + 30, cy), c, 2, cv2.LINE_AA)
            elif kind == "planned-under":
                cv2.line(self.image, (x + 6, cy), (x + 30, cy), tint(colour)[::-1], 3, cv2.LINE_AA)
            elif kind == "time":
                cv2.line(self.image, (x + 6, cy), (x + 30, cy), tint(colour)[::-1], 3, cv2.LINE_AA)
                cv2.line(self.image, (x + 18, cy - 5), (x + 18, cy + 5), c, 2, cv2.LINE_AA)
            elif kind == "flown":
                for a in range(6, 30, sum(FLOWN_DASH_PX)):
                    cv2.line(self.image, (x + a, cy), (x + min(30, a + FLOWN_DASH_PX[0]), cy), c, FLOWN_PX, cv2.LINE_AA)
            elif kind == "violation":
                _violation_marker(self.image, (x + 18, cy), c)
            elif kind == "hold":
                _hold_marker(self.image, (x + 18, cy), c)
            else:
                cv2.circle(self.image, (x + 18, cy), 3, c, -1, cv2.LINE_AA)
            cv2.putText(self.image, label, (x + 38, cy + 4), FONT, 0.4, INK, 1, cv2.LINE_AA)
        self._taken.append((x, y, x + width, y + height))

    def save(self, path) -> None:
        ok, data = cv2.imencode(".png", self.image)
        if not ok:
            raise OSError(f"could not encode {path}")
        atomic_write_bytes(Path(path), data.tobytes())


VIOLATION = (220, 0, 0)  # RGB
HOLD = (235, 140, 0)


def _violation_marker(image, at, bgr, r: int = 7) -> None:
    """A red ring with a cross: a vehicle where a violation happened."""
    cv2.circle(image, at, r, bgr, 2, cv2.LINE_AA)
    d = int(round(r * 0.7))
    cv2.line(image, (at[0] - d, at[1] - d), (at[0] + d, at[1] + d), bgr, 2, cv2.LINE_AA)
    cv2.line(image, (at[0] - d, at[1] + d), (at[0] + d, at[1] - d), bgr, 2, cv2.LINE_AA)


def _hold_marker(image, at, bgr, r: int = 3) -> None:
    """A small filled diamond: a vehicle where the fleet began to hold."""
    pts = np.array([[at[0], at[1] - r], [at[0] + r, at[1]], [at[0], at[1] + r], [at[0] - r, at[1]]], np.int32)
    cv2.fillConvexPoly(image, pts, bgr, cv2.LINE_AA)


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
    key = [("vertex", "joint vertex", (220, 30, 30)), ("vertex", "terminal vertex", (30, 160, 30)),
           ("planned", "channel centre line", (30, 60, 220)), ("start", "channel disc", (190, 210, 255))]
    if view is not None:
        key.append(("planned", "refined sub-path", (40, 170, 40)))
    cv.legend(key)
    return cv


def draw_plan(grid: OccupancyGrid, paths, task=None, flown=None, max_side_px: int = 1200, title: str | None = None,
              title_ok: bool | None = None, violations=(), holds=()) -> Canvas:
    """Planned paths, one colour per vehicle, with a key from vehicle to colour beside the map:
    start a ring, goal a square around the point (larger than any ring, so that a goal on
    another vehicle's start encloses its ring instead of sitting inside it), the name beside the
    start, a tick across each path every ``time_step_s`` seconds of plan time labelled with it
    (two paths that cross at different ticks do not meet). Given ``flown`` (one xy track per
    path, or None) the planned paths are drawn in a light tint and the flown tracks dashed in the
    full colours over all of them. ``task`` gives the UAV radius the start rings are drawn with.
    ``title``: a line above the map (green when ``title_ok``, red when it is False: a failed
    flight says so there); ``violations``: (label, positions) of each violation, a red marker at
    every position and the label beside the first; ``holds``: positions of vehicles where a hold
    began, small markers."""
    colour = INK if title_ok is None else ((0, 140, 0) if title_ok else VIOLATION)
    names = [p.name for p in paths]
    cv = Canvas(grid, max_side_px, title, colour, key_px=_key_px(grid, max_side_px, names))
    colours = palette(len(paths))
    ring_m = getattr(task, "uav_radius_m", None) or 0.12
    tracks = [None] * len(paths) if flown is None else list(flown) + [None] * max(0, len(paths) - len(flown))
    flying = any(t is not None and len(t) > 1 for t in tracks)
    for p, colour in zip(paths, colours):
        cv.polyline(p.xy_m, tint(colour) if flying else colour, PLANNED_PX if flying else 2)
    ring_px = cv.ring_px(ring_m)
    goal_px = ring_px + 4
    for p in paths:
        cv.keep_clear(p.xy_m[0], ring_px + 2)
        cv.keep_clear(p.xy_m[-1], goal_px + 1)
    step = time_step_s(max([p.arrival_s for p in paths] or [0.0]))
    marks = [(p, colour, t) for p, colour in zip(paths, colours) for t in _mark_times(p, step)]
    for p, colour, t in marks:
        cv.tick(p.position(t), _direction(p, t), _dark(colour))
    for track, colour in zip(tracks, colours):  # over every planned path, not only its own
        if track is not None and len(track) > 1:
            cv.dashed(np.asarray(track, dtype=float), colour, FLOWN_PX)
    for p, colour in zip(paths, colours):
        cv.square(p.xy_m[-1], goal_px, colour, 2)
    for p, colour in zip(paths, colours):  # rings last: nothing of another vehicle drawn over one
        cv.circle(p.xy_m[0], ring_m, colour, 2)
    holds = [h for h in holds if h is not None]
    for xy in holds:
        _hold_marker(cv.image, cv._ipx(xy), HOLD[::-1])
    violations = [(label, [q for q in pts if q is not None]) for label, pts in violations]
    for _, pts in violations:
        for xy in pts:
            _violation_marker(cv.image, cv._ipx(xy), VIOLATION[::-1])
            cv.keep_clear(xy, 9)
    key = [("start", "start", INK), ("goal", "goal", INK),
           ("planned-under" if flying else "planned", "planned path", INK)]
    if flying:
        key.append(("flown", "flown track", INK))
    if marks:
        key.append(("time", f"plan time, every {step:g} s", INK))
    if violations:
        key.append(("violation", f"violation ({len(violations)})", VIOLATION))
    if holds:
        key.append(("hold", "where a hold began", HOLD))
    cv.legend(key)
    cv.vehicle_key(names, colours, flying)
    for p, colour in zip(paths, colours):
        cv.label(p.xy_m[0], p.name, colour, clear_px=ring_px + 2)
    for label, pts in violations:
        if pts:
            cv.label(pts[0], label, VIOLATION, clear_px=9)
    for p, colour, t in marks:
        cv.label(p.position(t), f"{t:g}", _dark(colour), clear_px=4, size=0.33)
    return cv


def _key_px(grid: OccupancyGrid, max_side_px: int, names) -> int:
    """Room right of the map for the vehicle key: as many columns as its height needs."""
    scale = max(1.0, min(8.0, max_side_px / max(grid.width, grid.height)))
    per_column = max(1, (int(grid.height * scale) - 8) // 16)
    return 12 + -(-len(names) // per_column) * vehicle_key_width(names) if names else 0


def _mark_times(path, step_s: float) -> list[float]:
    """Plan times of a path's time marks: every ``step_s`` before it arrives."""
    return [float(t) for t in np.arange(step_s, path.arrival_s - 1e-9, step_s)]


def _direction(path, t: float) -> np.ndarray:
    """Where the path heads at ``t`` (a wait: the way it came, else the way it goes on)."""
    for dt in (0.05, 0.5, 2.0):
        d = path.position(t + dt) - path.position(max(0.0, t - dt))
        if np.hypot(*d) > 1e-6:
            return d
    return np.array([1.0, 0.0])


def _dark(colour) -> tuple[int, int, int]:
    """A darker shade of a colour, for the time marks and their labels (readable on white)."""
    return tuple(int(round(0.7 * c)) for c in colour)
