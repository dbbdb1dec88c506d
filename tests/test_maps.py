"""Loading maps: ROS map_server YAML + PGM/PNG, Moving AI .map, numpy; and the errors for bad ones."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.errors import MapError
from planner.maps.grid import OccupancyGrid
from planner.maps.mapio import load_map, load_movingai_map, load_ros_map, save_ros_map

from .conftest import shared_map


def write_ros(tmp_path, pixels: np.ndarray, name="m", ext=".pgm", **meta):
    cv2.imwrite(str(tmp_path / f"{name}{ext}"), pixels)
    fields = {"image": f"{name}{ext}", "resolution": 0.1, "origin": [1.0, 2.0, 0.0], **meta}
    text = "\n".join(f"{k}: {v}" for k, v in fields.items() if v is not None)
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def test_trinary_pgm_free_occupied_and_unknown(tmp_path):
    img = np.array([[254, 0, 205], [254, 254, 254]], dtype=np.uint8)
    grid = load_ros_map(write_ros(tmp_path, img))
    assert grid.occupied.tolist() == [[False, True, True], [False, False, False]]
    assert grid.resolution_m == 0.1 and grid.origin_m == (1.0, 2.0)


def test_png_with_negate(tmp_path):
    img = np.array([[0, 255], [0, 0]], dtype=np.uint8)  # negate: white is occupied
    grid = load_ros_map(write_ros(tmp_path, img, ext=".png", negate=1))
    assert grid.occupied.tolist() == [[False, True], [False, False]]


def test_transparent_pixels_are_unknown(tmp_path):
    img = np.full((2, 2, 4), 254, dtype=np.uint8)
    img[0, 0, 3] = 0
    grid = load_ros_map(write_ros(tmp_path, img, ext=".png"))
    assert grid.occupied.tolist() == [[True, False], [False, False]]


def test_raw_mode_reads_occupancy_percent(tmp_path):
    img = np.array([[0, 100], [255, 10]], dtype=np.uint8)
    grid = load_ros_map(write_ros(tmp_path, img, mode="raw"))
    assert grid.occupied.tolist() == [[False, True], [True, False]]


def test_scale_mode_in_between_counts_as_obstacle(tmp_path):
    img = np.array([[250, 150], [20, 250]], dtype=np.uint8)
    grid = load_ros_map(write_ros(tmp_path, img, mode="scale"))
    assert grid.occupied.tolist() == [[False, True], [True, False]]


@pytest.mark.parametrize("key", ["image", "resolution", "origin"])
def test_missing_required_key_is_named(tmp_path, key):
    img = np.full((3, 3), 254, dtype=np.uint8)
    path = write_ros(tmp_path, img, **{key: None})
    with pytest.raises(MapError, match=f"{path.name}: {key}: required key is missing"):
        load_ros_map(path)


def test_nonpositive_resolution(tmp_path):
    path = write_ros(tmp_path, np.full((3, 3), 254, np.uint8), resolution=0)
    with pytest.raises(MapError, match="resolution: must be > 0"):
        load_ros_map(path)


def test_missing_image_file(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match=r"m.yaml: image: image file .*nowhere.pgm does not exist"):
        load_ros_map(path)


def test_image_that_is_not_an_image(tmp_path):
    (tmp_path / "m.pgm").write_text("this is not a picture")
    path = tmp_path / "m.yaml"
    path.write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="image: .* is not an image"):
        load_ros_map(path)


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("image: m.pgm\nresolution: [0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="m.yaml: line"):
        load_ros_map(path)


def test_missing_yaml_file(tmp_path):
    with pytest.raises(MapError, match="cannot read"):
        load_ros_map(tmp_path / "absent.yaml")


def test_save_and_load_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    grid = OccupancyGrid(rng.random((7, 9)) < 0.3, 0.25, (-3.0, 4.5))
    save_ros_map(grid, tmp_path / "x.yaml")
    back = load_map(tmp_path / "x.yaml")
    assert np.array_equal(back.occupied, grid.occupied)
    assert back.resolution_m == 0.25 and back.origin_m == (-3.0, 4.5)


def test_movingai_map_from_the_benchmark():
    grid = load_movingai_map(shared_map("movingai", "room-64-64-8", "room-64-64-8.map"), 0.5)
    assert (grid.height, grid.width) == (64, 64)
    assert abs(grid.free_ratio() - 0.79) < 0.02
    assert grid.size_m == (32.0, 32.0)


def test_movingai_bad_cell_names_the_line(tmp_path):
    path = tmp_path / "bad.map"
    path.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.X.\n")
    with pytest.raises(MapError, match=r"bad.map: line 6: unknown cell 'X'"):
        load_movingai_map(path, 0.5)


def test_movingai_needs_a_resolution(tmp_path):
    path = tmp_path / "m.map"
    path.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(MapError, match="resolution"):
        load_map(path)


def test_movingai_row_count_checked(tmp_path):
    path = tmp_path / "short.map"
    path.write_text("type octile\nheight 3\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(MapError, match="expected 3 rows"):
        load_movingai_map(path, 0.5)


def test_numpy_grid_rejects_bad_resolution():
    with pytest.raises(MapError, match="resolution"):
        OccupancyGrid.from_array(np.zeros((3, 3)), -1.0)


def test_lower_left_pixel_is_at_the_origin():
    occ = np.zeros((4, 5), dtype=bool)
    occ[3, 0] = True  # bottom-left in the image
    grid = OccupancyGrid(occ, 0.5, (10.0, 20.0))
    assert grid.is_occupied_at(np.array([10.1, 20.1]))
    assert not grid.is_occupied_at(np.array([10.6, 20.1]))
    assert np.allclose(grid.cell_to_xy(3, 0), [10.25, 20.25])


def test_outside_the_map_counts_as_obstacle():
    grid = OccupancyGrid(np.zeros((4, 4), dtype=bool), 1.0)
    assert grid.is_occupied_at(np.array([-0.1, 2.0])) and grid.is_occupied_at(np.array([2.0, 4.1]))


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(0.01, 2.0), st.floats(-100, 100), st.floats(-100, 100))
def test_cell_and_metre_conversion_round_trip(x, y, res, ox, oy):
    grid = OccupancyGrid(np.zeros((10, 10), dtype=bool), res, (ox, oy))
    row, col = grid.xy_to_cell_float(np.array([x, y]))
    back = grid.cell_to_xy(row - 0.5, col - 0.5)
    assert np.allclose(back, [x, y], atol=1e-6 * max(1.0, abs(x), abs(y), abs(ox), abs(oy)))
