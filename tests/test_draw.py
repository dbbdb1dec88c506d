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


# --- issue 28: a picture that tells the story -------------------------------------------------

def _near(image, colour_rgb, tol=40):
    """Pixels within ``tol`` (RGB distance) of a colour."""
    return np.linalg.norm(image.astype(float) - np.array(colour_rgb[::-1], float), axis=2) < tol


def test_the_first_vehicles_get_a_qualitative_palette_of_distinct_hues():
    from planner.draw import QUALITATIVE

    assert palette(len(QUALITATIVE)) == list(QUALITATIVE) == palette(64)[:len(QUALITATIVE)]
    lab = _lab(palette(8))
    d = np.linalg.norm(lab[:, None] - lab[None], axis=-1) + np.eye(8) * 1e9
    assert d.min() > 25.0  # an 8-vehicle fleet: no two alike (the uav4/uav8, uav2/uav7)


def test_the_key_shows_every_vehicles_colour_beside_the_map(grid):
    paths = [TimedPath(f"uav{k + 1}", np.array([0.0, 1.0]), np.array([[1.0, 1.0 + k], [14.0, 1.0 + k]]))
             for k in range(8)]
    cv = draw_plan(grid, paths, max_side_px=600)
    right = int(cv.offset[0]) + cv.map_size_px[0] + 2
    key = cv.image[:, right:]
    for k, colour in enumerate(palette(8)):
        assert _near(key, colour, 20).sum() > 30, f"uav{k + 1}'s colour is not in the key"
    assert (key.min(axis=2) < 100).sum() > 200  # the names, in ink


def test_a_goal_is_a_square_around_another_vehicles_start_ring(grid):
    a = TimedPath("uav1", np.array([0.0, 10.0]), np.array([[2.0, 7.5], [12.0, 7.5]]))
    b = TimedPath("uav2", np.array([0.0, 10.0]), np.array([[12.0, 7.5], [2.0, 7.5]]))  # a swap
    cv = draw_plan(grid, [a, b], max_side_px=600)
    c1, c2 = palette(2)
    x, y = cv._ipx([2.0, 7.5])  # uav1's start, uav2's goal
    ring, goal = cv.ring_px(0.12), cv.ring_px(0.12) + 4
    assert _near(cv.image[y - goal - 1:y - goal + 2, x - goal:x + goal + 1], c2).mean() > 0.3  # uav2's square
    assert _near(cv.image[y - ring - 1:y - ring + 2, x - 1:x + 2], c1).any()  # uav1's ring, inside it
    inside = cv.image[y - ring + 2:y + ring - 1, x - ring + 2:x + ring - 1]
    assert not _near(inside, c2, 30)[:, :2].any()  # uav2's path enters from the right only: no marker of it


def test_flown_tracks_are_drawn_over_the_planned_paths(grid):
    paths = _two_paths()
    cross = np.array([[7.0, 0.0], [7.0, 14.0]])  # uav1 flew across uav2's planned path (y 9)
    cv = draw_plan(grid, paths, None, [paths[0].xy_m, cross], max_side_px=600)
    c1, c2 = palette(2)
    row = int(round(cv.px([0.0, 0.4])[1]))
    x0, x1 = (int(round(cv.px([x, 0.4])[0])) for x in (3.0, 12.0))
    along = cv.image[row - 1:row + 2, x0:x1]
    assert _near(along, c1, 30).any(axis=0).mean() > 0.4  # the flown dashes, full colour, over its own path
    from planner.draw import tint

    assert _near(along, tint(c1), 30).any(axis=0).mean() > 0.1  # the planned path shows between them
    x, y = cv._ipx([7.0, 9.0])
    assert _near(cv.image[y - 7:y + 8, x - 2:x + 3], c2, 30).sum() > 4  # uav2's flown track over uav1's plan


def test_time_marks_tick_every_5_s_along_the_paths(grid):
    from planner.draw import _dark

    p = TimedPath("uav1", np.array([0.0, 20.0]), np.array([[1.0, 7.5], [14.0, 7.5]]))
    cv = draw_plan(grid, [p], max_side_px=600)
    dark = _near(cv.image, _dark(palette(1)[0]), 25)
    row = int(round(cv.px([0.0, 7.5])[1]))
    for t in (5.0, 10.0, 15.0):
        x, _ = cv._ipx(p.position(t))
        assert dark[row - 5:row - 2, x - 1:x + 2].any() and dark[row + 3:row + 6, x - 1:x + 2].any(), t
    x, _ = cv._ipx(p.position(7.5))  # between two marks: the path only
    assert not dark[row - 5:row - 2, x - 1:x + 2].any()


def test_a_failed_flights_title_is_red_and_a_good_ones_green(grid):
    top = int(Canvas.MARGIN[1] + Canvas.TITLE_PX)
    failed = draw_plan(grid, _two_paths(), title="FLIGHT FAILED: uav2 did not arrive", title_ok=False).image[:top]
    good = draw_plan(grid, _two_paths(), title="FLIGHT OK", title_ok=True).image[:top]
    assert _near(failed, (220, 0, 0), 60).sum() > 100 and not _near(failed, (0, 140, 0), 60).any()
    assert _near(good, (0, 140, 0), 60).sum() > 30
