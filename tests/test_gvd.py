"""The GVD graph: thin, joined to every free region, with loops and non-convex obstacles."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.graph.environment import Environment
from planner.graph.gvd import TERMINAL
from planner.maps.grid import OccupancyGrid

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


# --- the thinning and the tracing behind the GVD ------------------------------------------------

def _topology(mask: np.ndarray) -> tuple[int, int]:
    """(8-connected components, 4-connected background components) with a background ring."""
    padded = np.pad(mask, 1)
    return ndi.label(padded, structure=np.ones((3, 3)))[1], ndi.label(~padded)[1]


def _thin_by_full_scans(mask: np.ndarray) -> np.ndarray:
    """The directional thinning as the parallel algorithm states it: every pixel, every pass."""
    from planner.graph.thinning import TABLES

    img = np.pad(mask, 1).astype(np.uint8)
    w = img.shape[1]
    flat = img.ravel()
    changed = True
    while changed:
        changed = False
        for table in TABLES:
            p = np.flatnonzero(flat)
            code = (flat[p + 1] | flat[p - w + 1] << 1 | flat[p - w] << 2 | flat[p - w - 1] << 3 | flat[p - 1] << 4
                    | flat[p + w - 1] << 5 | flat[p + w] << 6 | flat[p + w + 1] << 7)
            gone = p[table[code] == 1]
            flat[gone] = 0
            changed |= len(gone) > 0
    return img[1:-1, 1:-1].astype(bool)


masks = st.integers(0, 2**32 - 1).flatmap(lambda seed: st.tuples(st.just(seed), st.integers(3, 40), st.integers(3, 40),
                                                                  st.floats(0.3, 0.95), st.integers(0, 3)))


def _mask(seed, h, w, density, closing):
    m = np.random.default_rng(seed).random((h, w)) < density
    return ndi.binary_closing(m, iterations=closing) if closing else m


@given(masks)
@settings(max_examples=150, deadline=None)
def test_thinning_keeps_components_and_holes(params):
    from planner.graph.thinning import thin

    mask = _mask(*params)
    skel = thin(mask, check_every=1 + params[0] % 5)
    assert not (skel & ~mask).any()
    assert _topology(skel) == _topology(mask)
    # the front-based compiled thinning is the parallel algorithm itself
    assert np.array_equal(skel, _thin_by_full_scans(mask))


def _assert_tracings_agree(occ: np.ndarray) -> None:
    from planner.graph.gvd import _trace
    from planner.graph.thinning import thin
    from planner.maps.field import ClearanceField

    from .gvd_reference import trace_reference

    field = ClearanceField(OccupancyGrid(occ, 0.05), 0.0)
    skel = thin(field.mask)
    new, old = _trace(skel, field), trace_reference(skel, field)
    assert new.kinds == old.kinds
    assert all(np.array_equal(a, b) for a, b in zip(new.points, old.points)) and len(new.points) == len(old.points)
    assert list(new.edges) == list(old.edges)
    for key, (a, b, chain) in new.edges.items():
        a_old, b_old, chain_old = old.edges[key]
        assert (a, b) == (a_old, b_old) and np.array_equal(chain, chain_old)


@given(st.integers(0, 2**32 - 1), st.floats(0.1, 0.35))
@settings(max_examples=40, deadline=None)
def test_compiled_tracing_gives_the_graph_the_python_tracing_gave(seed, density):
    _assert_tracings_agree(np.random.default_rng(seed).random((40, 50)) < density)


def test_compiled_tracing_agrees_on_a_loop_without_vertices():
    occ = np.zeros((60, 60), dtype=bool)
    occ[10:50, 10:50] = True
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    _assert_tracings_agree(occ)


def test_preparation_stops_when_asked(scenario1_grid):
    from planner.errors import PreparationStopped

    with pytest.raises(PreparationStopped, match="distance field"):
        Environment.build(scenario1_grid, 0.15, should_stop=lambda: True)
    calls = []

    def stop_later():  # let the distance field through, stop inside the GVD or the LRCG
        calls.append(1)
        return len(calls) > 2

    with pytest.raises(PreparationStopped):
        Environment.build(scenario1_grid, 0.15, should_stop=stop_later)


def test_a_build_that_is_never_stopped_is_the_default_build(scenario1_grid, scenario1_env):
    env = Environment.build(scenario1_grid, 0.15, should_stop=lambda: False)
    assert env.sizes() == scenario1_env.sizes()
    for a, b in zip(env.lrcg.edges, scenario1_env.lrcg.edges):
        assert np.array_equal(a.centres, b.centres) and np.array_equal(a.radii, b.radii)
