"""The bundled scenario maps are what the seeded generator makes, with the paper's Table 1 numbers."""
from __future__ import annotations

import numpy as np
import pytest

from planner.maps.mapgen import (
    SCENARIOS,
    bundled_map_path,
    corridor_width_range,
    generate,
)
from planner.maps.mapio import load_map

TABLE1 = {"scenario1": (0.6417, (0.8, 2.8)), "scenario2": (0.7514, (1.4, 4.9))}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_shipped_map_is_what_the_generator_makes(name):
    shipped = load_map(bundled_map_path(name))
    made = generate(SCENARIOS[name])
    assert np.array_equal(shipped.occupied, made.occupied)
    assert shipped.resolution_m == made.resolution_m


@pytest.mark.parametrize("name", sorted(TABLE1))
def test_scenario_maps_match_table1(name):
    grid = load_map(bundled_map_path(name))
    ratio, (w_lo, w_hi) = TABLE1[name]
    assert (grid.height, grid.width) == (300, 300) and grid.size_m == (15.0, 15.0)
    assert abs(grid.free_ratio() - ratio) <= 0.01
    lo, hi = corridor_width_range(grid)
    cell = grid.resolution_m
    assert abs(lo - w_lo) <= cell + 1e-9 and abs(hi - w_hi) <= cell + 1e-9, (lo, hi)


def test_large_map_is_60_m():
    grid = load_map(bundled_map_path("large"))
    assert (grid.height, grid.width) == (1200, 1200) and grid.size_m == (60.0, 60.0)
