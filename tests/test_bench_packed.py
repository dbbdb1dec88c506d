"""Issue 26: the packed and big-map bench families keep their own rules."""
from __future__ import annotations

import numpy as np

from planner.bench.packed import BIG_MAPS, MARGIN_M, PackedFamily, big_map_paths
from planner.bench.scale import MIN_TRIP_M, SPACING_M


def test_a_packed_task_is_as_dense_as_its_rules_allow_and_keeps_them():
    fam = PackedFamily()
    grid, env, _ = fam.get(1)
    task = fam.task(env, 128, 1)
    starts = np.array([u.start for u in task.uavs])
    goals = np.array([u.goal for u in task.uavs])
    for pts in (starts, goals):
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        assert d.min() >= SPACING_M - 1e-9
        assert (np.asarray(env.field.radius_at(pts)) >= MARGIN_M).all()
        # packed: most points have a neighbour at the spacing (a lattice, not a random scatter)
        assert np.median(d.min(axis=1)) < SPACING_M + 0.1
    assert (np.hypot(*(starts - goals).T) >= MIN_TRIP_M).all()


def test_the_big_map_bench_says_which_maps_are_missing(tmp_path, capsys):
    assert big_map_paths(tmp_path) == []
    out = capsys.readouterr().out
    assert all(f"skipped {name}: " in out for name in BIG_MAPS)
