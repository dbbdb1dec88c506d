"""Shared fixtures: bundled maps and their environments, the public maps in ../shared/maps."""
from __future__ import annotations

import os
from pathlib import Path

# one thread per test process: pytest-xdist runs a worker per core, and the flight tests close
# their loops in real time, so a BLAS or numba pool on the other worker must not take their core
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np
import pytest

from planner.bench.common import MAPS_DIR_ENV, SHARED
from planner.graph.environment import Environment
from planner.maps.grid import OccupancyGrid
from planner.maps.mapgen import bundled_map_path
from planner.maps.mapio import load_map

REPO = Path(__file__).resolve().parents[1]
SHARED_MAPS = SHARED  # $LRCG_MAPS_DIR, else ../shared/maps (planner.bench.common)


@pytest.fixture(autouse=True)
def _gcs_state_in_tmp(tmp_path_factory, monkeypatch):
    """Signed links keep their state (gcs.signing_state) and fleet locks their files
    (gcs.fleet_lock) in folders of the test's own, never in the real home or /tmp (two tests in
    parallel that name the same offline endpoints are no two ground stations of one fleet);
    subprocesses inherit them through the environment."""
    monkeypatch.setenv("LRCG_GCS_STATE_DIR", str(tmp_path_factory.mktemp("gcs-state")))
    monkeypatch.setenv("LRCG_GCS_RUN_DIR", str(tmp_path_factory.mktemp("gcs-run")))


def shared_map(*parts: str) -> Path:
    """A public map from $LRCG_MAPS_DIR (else ../shared/maps), or a skip saying where it was looked for."""
    path = SHARED_MAPS.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"public map {path} is not here (set ${MAPS_DIR_ENV} to the folder of the public maps)")
    return path


@pytest.fixture(scope="session")
def scenario1_grid() -> OccupancyGrid:
    return load_map(bundled_map_path("scenario1"))


@pytest.fixture(scope="session")
def scenario2_grid() -> OccupancyGrid:
    return load_map(bundled_map_path("scenario2"))


@pytest.fixture(scope="session")
def scenario1_env(scenario1_grid) -> Environment:
    return Environment.build(scenario1_grid, 0.15)


@pytest.fixture(scope="session")
def scenario2_env(scenario2_grid) -> Environment:
    return Environment.build(scenario2_grid, 0.15)


def random_blocks_grid(seed: int, n: int = 120, blocks: int = 14, res: float = 0.05) -> OccupancyGrid:
    """A cluttered map of random rectangles (forest-like), for property tests."""
    rng = np.random.default_rng(seed)
    occ = np.zeros((n, n), dtype=bool)
    for _ in range(blocks):
        r, c = rng.integers(0, n, 2)
        h, w = rng.integers(4, n // 5, 2)
        occ[r:r + h, c:c + w] = True
    return OccupancyGrid(occ, res, (0.0, 0.0), f"<random {seed}>")
