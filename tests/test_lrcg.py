"""LRCG channels and refinement (paper eq. 12-33, Remarks 1 and 2), judged by the exact checker."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.geometry import segments_cross
from planner.graph.attach import CentreIndex, attach_point
from planner.graph.environment import Environment
from planner.graph.refine import GraphView, RefinementCache
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid

from .conftest import random_blocks_grid

ENVS = {seed: Environment.build(random_blocks_grid(seed), 0.15) for seed in range(3)}


def all_envs(scenario1_env, scenario2_env):
    return [scenario1_env, scenario2_env, *ENVS.values()]


@pytest.fixture
def envs(scenario1_env, scenario2_env):
    return all_envs(scenario1_env, scenario2_env)


def test_every_circle_lies_in_free_space(envs):
    for env in envs:
        exact = FreeSpaceChecker(env.grid, env.field.uav_radius_m)
        for ch in env.lrcg.edges:
            clearance = exact.point_clearance(ch.centres)
            assert np.all(clearance >= ch.radii - 1e-9), "a channel disc reaches into an obstacle"


def test_consecutive_circles_meet_eq14(envs):
    lam = 0.6
    for env in envs:
        for ch in env.lrcg.edges:
            c, r, flags = ch.centres, ch.radii, ch.by_eq14
            if not ch.built_from_a:  # check in the direction the construction ran
                c, r, flags = c[::-1], r[::-1], flags[::-1]
            for k in range(len(r) - 1):
                d = math.dist(c[k], c[k + 1])
                # every step's segment is covered by the two free discs
                assert d <= r[k] + r[k + 1] + 1e-12
                if flags[k]:
                    assert d >= max(lam * r[k], math.sqrt(max(r[k] ** 2 - r[k + 1] ** 2, 0))) - 1e-9
                    assert d <= r[k] + 1e-9
                    assert d * d >= r[k + 1] ** 2 - r[k] ** 2 - 1e-9


def test_most_channel_steps_follow_eq14(scenario1_env, scenario2_env):
    # the exceptions are the last step onto the end vertex (eq. 16) and sub-two-cell corridors
    for env in (scenario1_env, scenario2_env):
        inner = [ch.by_eq14[:-1] for ch in env.lrcg.edges if len(ch.radii) > 2]
        share = np.concatenate(inner).mean()
        assert share >= 0.9


def test_channel_centre_lines_are_free(envs):
    for env in envs:
        exact = FreeSpaceChecker(env.grid, env.field.uav_radius_m)
        for ch in env.lrcg.edges:
            assert exact.polyline_is_free(ch.centres)


@pytest.mark.parametrize("L", [2, 3, 5])
def test_remark1_sub_paths_are_free_and_do_not_cross(envs, L):
    for env in envs:
        exact = FreeSpaceChecker(env.grid, env.field.uav_radius_m)
        cache = RefinementCache(env.lrcg)
        refined = 0
        for eid, ch in enumerate(env.lrcg.edges):
            ref = cache.get(eid, L)
            if ref is None or len(ch.radii) <= 2:
                continue
            refined += 1
            subs = [m.points for v, ms in ref.moves.items() if not isinstance(v, int) and v[-1] == 0
                    for m in ms if not isinstance(m.to, int) and m.to[-1] == 1]
            assert len(subs) == L
            for s in subs:
                assert exact.polyline_is_free(s)
            for i in range(L):
                for j in range(i + 1, L):
                    for k in range(len(subs[i]) - 1):
                        assert not segments_cross(subs[i][k], subs[i][k + 1], subs[j][k], subs[j][k + 1])
        assert refined >= 0.7 * sum(len(ch.radii) > 2 for ch in env.lrcg.edges), "most edges must be refinable"


@pytest.mark.slow
def test_remark2_edges_from_extended_vertices_are_free(envs):
    for env in envs:
        exact = FreeSpaceChecker(env.grid, env.field.uav_radius_m)
        cache = RefinementCache(env.lrcg)
        for eid in range(len(env.lrcg.edges)):
            ref = cache.get(eid, 3)
            if ref is None:
                continue
            for moves in ref.moves.values():
                for m in moves:
                    assert exact.polyline_is_free(m.points)


def test_refining_a_view_leaves_the_base_and_other_views_alone(scenario1_env):
    base = scenario1_env.lrcg
    n_v, n_e = base.n_vertices, len(base.edges)
    cache = RefinementCache(base)
    root = GraphView(base, cache)
    child = root.refine({0: 3})
    grandchild = child.refine({1: 2})
    assert root.refined == {} and child.refined == {0: 3} and grandchild.refined == {0: 3, 1: 2}
    assert (base.n_vertices, len(base.edges)) == (n_v, n_e)
    a = base.edges[0].a
    assert len(child.moves(a)) > len(root.moves(a))
    # the refinement is built once and shared by every view that refines edge 0 into 3
    assert child.refinements()[0] is grandchild.refinements()[0]


def test_refinement_state_is_kept_once_per_edge(scenario1_env):
    cache = RefinementCache(scenario1_env.lrcg)
    view = GraphView(scenario1_env.lrcg, cache).refine({0: 3})
    assert view.refine({0: 5}).refined[0] == 3  # a refined edge is not refined again (RSM = 1)


def test_bundled_lrcg_is_connected(scenario1_env, scenario2_env):
    for env in (scenario1_env, scenario2_env):
        assert len(set(env.lrcg.components())) == 1


@settings(max_examples=40, deadline=None)
@given(seed=st.sampled_from(sorted(ENVS)), x=st.floats(0.2, 5.8), y=st.floats(0.2, 5.8))
def test_any_free_point_attaches_by_free_segments(seed, x, y):
    env = ENVS[seed]
    p = np.array([x, y])
    exact = FreeSpaceChecker(env.grid, env.field.uav_radius_m)
    # a point the planner would take: certified free with about 1.5 cells of room (a point a few
    # millimetres clear cannot start a certified segment; plan() names such points)
    assume(env.field.radius_at(p) >= 1.5 * env.field.cell_m)
    g = env.lrcg.copy()
    v = attach_point(g, p, "start", CentreIndex(env.lrcg))
    assert g.adj[v], "an attached point has at least one edge"
    for _, eid in g.adj[v]:
        assert exact.polyline_is_free(g.edges[eid].centres)


OPEN_FIELD = Environment.build(OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05), 0.25)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(0.3, 9.7), y=st.floats(0.3, 9.7))
def test_any_point_of_an_open_field_attaches_by_free_segments(x, y):
    """An open field (no obstacle but the map's edge) has a GVD of one vertex and no channel:
    every free point is still joined to it, by segments that are free."""
    env = OPEN_FIELD
    p = np.array([x, y])
    assume(env.field.radius_at(p) >= 1.5 * env.field.cell_m)
    g = env.lrcg.copy()
    v = attach_point(g, p, "start", CentreIndex(env.lrcg))
    assert g.adj[v], "an attached point has at least one edge"
    exact = FreeSpaceChecker(env.grid, env.field.uav_radius_m)
    for _, eid in g.adj[v]:
        assert exact.polyline_is_free(g.edges[eid].centres)


def test_two_points_of_one_component_are_joined(scenario1_env):
    g = scenario1_env.lrcg.copy()
    index = CentreIndex(scenario1_env.lrcg)
    s = attach_point(g, [0.6, 0.6], "start", index)
    t = attach_point(g, [14.4, 14.4], "goal", index)
    comp = g.components()
    assert comp[s] == comp[t]


def _construct_channel_in_python(chain, radii, lam):
    """Eq. (14)-(16) as the planner wrote them before they were compiled (the oracle)."""
    n = len(chain)
    idx, by_eq14, k = [0], [], 0
    step = max(float(np.min(np.hypot(*np.diff(chain, axis=0).T))) if n > 1 else 1.0, 1e-9)
    while True:
        xk, rk = chain[k], radii[k]
        if np.hypot(*(xk - chain[-1])) <= rk or k >= n - 2:
            return np.array(idx + [n - 1]), np.array(by_eq14 + [False])
        cand = np.arange(k + 1, min(n - 1, k + 2 + int(3.0 * rk / step)))
        d = np.hypot(*(chain[cand] - xk).T)
        rn = radii[cand]
        ok = (d >= np.maximum(lam * rk, np.sqrt(np.maximum(rk * rk - rn * rn, 0.0)))) & (d <= rk)
        ok &= d * d >= rn * rn - rk * rk
        by_eq14.append(bool(ok.any()))
        inside = np.nonzero(d <= rk)[0]
        k = int(cand[int(np.argmax(ok))]) if ok.any() else int(cand[inside[-1]]) if len(inside) else k + 1
        idx.append(k)


@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.floats(0.1, 1.0))
@settings(max_examples=200, deadline=None)
def test_compiled_channel_construction_is_eq14_as_written(seed, n, lam):
    from planner.graph.lrcg import construct_channel

    rng = np.random.default_rng(seed)
    chain = np.cumsum(rng.normal(0.0, 0.05, (n, 2)), axis=0)
    radii = rng.uniform(0.0, 0.5, n)
    idx, flags = construct_channel(chain, radii, lam)
    idx_py, flags_py = _construct_channel_in_python(chain, radii, lam)
    assert np.array_equal(idx, idx_py) and np.array_equal(flags, flags_py)
