"""The GVD graph: thin, joined to every free region, with loops and non-convex obstacles."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi

from planner.environment import Environment
from planner.grid import OccupancyGrid
from planner.gvd import TERMINAL

from .conftest import random_blocks_grid


def env_of(occ, res=0.05, radius=0.0):
    return Environment.build(OccupancyGrid(occ, res), radius)


def test_gvd_is_one_cell_thin(scenario1_env):
    skel = scenario1_env.gvd.skeleton
    # no 2 x 2 block of GVD pixels anywhere
    blocks = skel[:-1, :-1] & skel[1:, :-1] & skel[:-1, 1:] & skel[1:, 1:]
    assert not blocks.any()


def test_single_square_obstacle_makes_a_loop_with_vertices():
    occ = np.zeros((80, 80), dtype=bool)
    occ[30:50, 30:50] = True
    env = env_of(occ)
    g = env.gvd
    # the loop between the obstacle and the border is split by vertices into real edges
    assert len(g.edges) >= g.degree().size >= 2
    lengths = [np.hypot(*np.diff(c, axis=0).T).sum() for _, _, c in g.edges.values()]
    assert sum(lengths) > 4 * 2 * 0.5  # around the obstacle, at least the inner perimeter
    assert min(lengths) > 0.5


def test_gvd_of_a_single_non_convex_obstacle_enters_its_bay():
    # a U-shaped obstacle: the GVD must run into the U, equidistant from its two arms
    occ = np.zeros((100, 100), dtype=bool)
    occ[20:80, 20:30] = True  # left arm
    occ[20:80, 70:80] = True  # right arm
    occ[70:80, 20:80] = True  # bottom (image rows grow downwards)
    env = env_of(occ)
    rows, cols = np.nonzero(env.gvd.skeleton)
    inside_bay = (rows > 25) & (rows < 65) & (cols >= 49) & (cols <= 52)
    assert inside_bay.sum() > 20


def test_ring_corridor_gets_a_vertex_on_its_loop():
    occ = np.zeros((60, 60), dtype=bool)
    occ[10:50, 10:50] = True
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    env = env_of(occ)
    assert env.lrcg.n_vertices >= 2
    assert len(env.lrcg.edges) >= 2


@pytest.mark.parametrize("seed", range(5))
def test_graph_is_connected_within_each_free_component(seed):
    grid = random_blocks_grid(seed)
    env = Environment.build(grid, 0.15)
    labels, _ = ndi.label(env.field.mask, structure=np.ones((3, 3)))
    comp = env.lrcg.components()
    rows, cols = env.field.xy_to_pixel(np.array(env.lrcg.points))
    pix_label = labels[rows, cols]
    for lab in np.unique(pix_label):
        assert len(set(comp[pix_label == lab])) == 1, f"free region {lab} split into several graph components"
    # every sizeable free region carries part of the graph
    sizes = ndi.sum(np.ones_like(labels), labels, np.arange(1, labels.max() + 1))
    for lab, size in enumerate(sizes, start=1):
        if size > 50:
            assert lab in pix_label


def test_spurs_are_pruned_but_dead_ends_kept():
    occ = np.zeros((60, 120), dtype=bool)
    occ[:25, 40:] = True
    occ[35:, 40:] = True  # a 10-cell dead-end corridor going right from a 40-cell room
    occ[24, 60] = False  # a one-cell dent: grid noise
    env = env_of(occ)
    g = env.gvd
    tips = [p for p, k in zip(g.points, g.kinds) if k == TERMINAL]
    assert any(p[0] > 5.0 for p in tips), "the dead end of the corridor is a terminal vertex"
    assert len(tips) <= 5
