"""Pictures: distinct, never-grey colours; metre axes, a scale bar and a legend; flown tracks
dashed; vehicle names beside, not over, their start rings."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from planner.draw import Canvas, draw_plan, nice_step, palette
from planner.maps.mapgen import bundled_map_path
from planner.maps.mapio import load_map
from planner.solution import TimedPath


@pytest.fixture(scope="module")
def grid():
    return load_map(bundled_map_path("scenario1"))


def _lab(colours):
    return cv2.cvtColor(np.array([colours], np.float32) / 255.0, cv2.COLOR_RGB2Lab)[0]


def test_64_colours_are_distinct_and_none_is_grey():
    colours = palette(64)
    assert len(set(colours)) == 64
    lab = _lab(colours)
    d = np.linalg.norm(lab[:, None] - lab[None], axis=-1) + np.eye(64) * 1e9
    assert d.min() > 10.0  # CIE76 Delta E: clearly different side by side
    assert np.hypot(lab[:, 1], lab[:, 2]).min() > 35.0  # chroma: strongly coloured, never grey
    assert palette(8) == colours[:8]  # the same vehicle keeps its colour whatever the fleet size


def test_nice_steps():
    assert [nice_step(s) for s in (15.0, 40.0, 0.9, 120.0)] == pytest.approx([2.0, 5.0, 0.2, 20.0])


def test_the_frame_has_ticks_and_a_scale_bar(grid):
    cv = Canvas(grid, 600)
    left, top = cv.offset.astype(int)
    w, h = cv.map_size_px
    below = cv.image[top + h + 1:top + h + 6, left:left + w].min(axis=2)
    ticks = np.nonzero((below < 100).all(axis=0))[0]
    # a tick every 2 m over 15 m: 0, 2, ..., 14
    assert len(np.split(ticks, np.nonzero(np.diff(ticks) > 1)[0] + 1)) == 8
    bar_row = cv.image[top + h + 30, left:left + w].min(axis=1) < 100
    dark = np.nonzero(bar_row)[0]
    longest = max(len(run) for run in np.split(dark, np.nonzero(np.diff(dark) > 1)[0] + 1))  # not the text beside
    assert abs(longest - 2.0 * cv.px_per_m) <= 2  # a 2 m bar


def _two_paths():
    a = TimedPath("uav1", np.array([0.0, 10.0]), np.array([[1.0, 0.4], [14.0, 0.4]]))
    b = TimedPath("uav2", np.array([0.0, 10.0]), np.array([[1.0, 9.0], [14.0, 9.0]]))
    return [a, b]


def test_flown_tracks_are_dashed_in_their_vehicles_colour(grid):
    paths = _two_paths()
    flown = [np.array([[1.0, 8.5], [14.0, 8.5]]), None]  # uav1 flown 0.5 m off its path
    cv = draw_plan(grid, paths, None, flown, max_side_px=600)
    row = int(round(cv.px([0.0, 8.5])[1]))
    x0, x1 = (int(round(cv.px([x, 8.5])[0])) for x in (3.0, 12.0))
    colour = np.array(palette(2)[0][::-1], float)
    on = np.linalg.norm(cv.image[row - 1:row + 2, x0:x1].astype(float) - colour, axis=2).min(axis=0) < 60
    runs = np.diff(on.astype(int))
    assert 0.3 < on.mean() < 0.8 and (runs == 1).sum() >= 10  # dashes and gaps along the track


def test_planned_paths_are_never_grey(grid):
    paths = [TimedPath(f"uav{k}", np.array([0.0, 1.0]), np.array([[1.0, 0.4 + 0.2 * k], [14.0, 0.4 + 0.2 * k]]))
             for k in range(12)]
    cv = draw_plan(grid, paths, max_side_px=600)
    for k in range(12):
        x, y = (int(v) for v in np.round(cv.px([7.5, 0.4 + 0.2 * k])))
        b, g, r = (int(c) for c in cv.image[y, x])
        assert max(b, g, r) - min(b, g, r) > 60, (k, (r, g, b))


def test_labels_do_not_cover_start_rings_or_each_other(grid):
    paths = [TimedPath(f"uav{k + 1}", np.array([0.0, 1.0]), np.array([[1.0 + 0.6 * k, 14.0], [7.0, 0.5]]))
             for k in range(8)]
    cv = draw_plan(grid, paths, max_side_px=800)
    rings = [cv._ipx(p.xy_m[0]) for p in paths]
    labels = cv._taken[-8:]  # placed last, one per vehicle
    radius = cv.ring_px(0.12) + 2
    for x0, y0, x1, y1 in labels:
        for cx, cy in rings:  # no label box meets a ring's bounding box
            assert x1 <= cx - radius or x0 >= cx + radius or y1 <= cy - radius or y0 >= cy + radius
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]


def test_a_plan_picture_is_written(grid, tmp_path):
    out = tmp_path / "paths.png"
    draw_plan(grid, _two_paths(), None, [p.xy_m for p in _two_paths()]).save(out)
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] > grid.height
