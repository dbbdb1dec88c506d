"""The free-space lattice of the prioritised fallback and the anytime search (issue 12).

A crowded fleet is planned on the refined LRCG view *and* on a 16-connected lattice of the free
space, each UAV keeping the earlier arrival: these tests hold the lattice's searches to the
Python low level's rules, check that a crowded fleet flies shorter with it, and that the
planner goes on without it when it cannot be built.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner import api
from planner.api import PlannerConfig, free_space_lattice, plan
from planner.bench.scale import Family, scale_task
from planner.errors import TaskError
from planner.graph.roadmap import grid_roadmap
from planner.search.lowlevel import LowLevel, SearchLimits, to_timed_path
from planner.search.spacetime import SegmentSet
from planner.verify import verify


@pytest.fixture(scope="module")
def family():
    return Family()


@pytest.fixture(scope="module")
def lattice_case(family):
    _, env, _ = family.get(1)
    task = scale_task(env, 12, seed=77)
    roadmap, starts, goals = grid_roadmap(env.field, task, 0.2, knight_moves=True)  # the planner's lattice
    return task, roadmap, starts, goals


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(uav=st.integers(0, 11), movers=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_the_compiled_lattice_search_keeps_the_python_search_s_arrival_time(lattice_case, uav, movers, seed):
    """Other UAVs fly straight between random lattice points; UAV ``uav`` crosses among them."""
    task, roadmap, starts, goals = lattice_case
    rng = np.random.default_rng(seed)
    items = []
    for k in range(movers):
        a, b = roadmap.points[rng.integers(0, roadmap.n_vertices, 2)]
        t0 = float(rng.uniform(0.0, 4.0))
        t1 = t0 + float(np.hypot(*(b - a)))  # at 1 m/s, the speed the UAVs fly
        items.append((k, np.array([t0, t1]), np.stack([a, b]), 0.0, t1 + float(rng.uniform(0.0, 6.0))))
    obstacles = SegmentSet.from_trajectories(items)
    low = LowLevel(task.speed_m_s, task.d_min_m, SearchLimits(40000, float("inf"), 0.5))
    low.compiled = False
    python = low.search(roadmap, starts[uav], goals[uav], obstacles)
    why_python = low.last_reason
    low.compiled = True
    compiled = low.search(roadmap, starts[uav], goals[uav], obstacles)
    assert (python is None) == (compiled is None), (why_python, low.last_reason)
    if python is not None:
        assert compiled.arrival_s == pytest.approx(python.arrival_s, abs=1e-6)
        # the compiled path flies the lattice's own edges: every move is one certified edge
        for k, m in enumerate(compiled.moves):
            u, w = compiled.vertices[k], compiled.vertices[k + 1]
            if m is None:
                assert u == w
            else:
                assert roadmap.graph[u, w] > 0 and m.to == w
                assert np.allclose(m.points, roadmap.points[[u, w]])
        # its trajectory, worked out at once from the search's steps, is the one its moves give
        assert compiled.trajectory is not None
        by_moves = to_timed_path("uav", replace(compiled, trajectory=None), roadmap, task.speed_m_s)
        at_once = to_timed_path("uav", compiled, roadmap, task.speed_m_s)
        assert np.array_equal(at_once.t_s, by_moves.t_s) and np.array_equal(at_once.xy_m, by_moves.xy_m)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(uav=st.integers(0, 11), seed=st.integers(0, 10_000), compiled=st.booleans())
def test_a_search_told_to_arrive_by_a_time_finds_the_same_path_or_says_it_stopped_at_its_horizon(
        lattice_case, uav, seed, compiled):
    """The anytime search asks only for a path that still lets its round win (``arrive_by``):
    the bound must prune, never change the path found."""
    from planner.search.lowlevel import SearchEnd

    task, roadmap, starts, goals = lattice_case
    rng = np.random.default_rng(seed)
    items = []
    for k in range(4):
        a, b = roadmap.points[rng.integers(0, roadmap.n_vertices, 2)]
        t1 = float(np.hypot(*(b - a)))
        items.append((k, np.array([0.0, t1]), np.stack([a, b]), 0.0, t1 + 3.0))
    obstacles = SegmentSet.from_trajectories(items)
    low = LowLevel(task.speed_m_s, task.d_min_m, SearchLimits(40000, float("inf"), 0.5))
    low.compiled = compiled
    free = low.search(roadmap, starts[uav], goals[uav], obstacles)
    assume(free is not None)
    held = low.search(roadmap, starts[uav], goals[uav], obstacles, arrive_by=free.arrival_s + 1e-6)
    assert held is not None and held.arrival_s == pytest.approx(free.arrival_s, abs=1e-9)
    assert low.search(roadmap, starts[uav], goals[uav], obstacles, arrive_by=free.arrival_s - 0.05) is None
    assert low.last_reason is SearchEnd.HORIZON


def test_a_crowded_fleet_flies_shorter_with_the_free_space_lattice(family):
    grid, env, _ = family.get(0)
    task = scale_task(env, 32, seed=32_000)  # the scale bench's first 32-UAV instance
    with_lattice = plan(grid, task, PlannerConfig(), deadline_s=60.0, env=env)
    view_only = plan(grid, task, PlannerConfig(lattice_m=0.0), deadline_s=60.0, env=env)
    for sol in (with_lattice, view_only):
        assert sol.status == "solved" and verify(grid, task, sol).ok
    assert with_lattice.stats.get("fallback") == "prioritised"
    assert with_lattice.stats.get("lattice_paths", 0) > 0 and "lattice_paths" not in view_only.stats
    assert with_lattice.sum_of_arrival_times_s < 0.95 * view_only.sum_of_arrival_times_s


def test_the_plan_goes_on_without_the_lattice_when_it_cannot_be_built(family, monkeypatch):
    import planner.graph.roadmap as roadmap_module

    def no_lattice(field, task, spacing_m, knight_moves=False, should_stop=None):
        raise TaskError(f"UAV {task.uavs[0].name!r}: start sees no grid vertex within 0.42 m")

    monkeypatch.setattr(roadmap_module, "grid_roadmap", no_lattice)
    grid, env, _ = family.get(0)
    task = scale_task(env, 24, seed=24_000)
    sol = plan(grid, task, PlannerConfig(), deadline_s=60.0, env=env)
    assert sol.status == "solved" and verify(grid, task, sol).ok
    assert sol.stats["lattice"].startswith("off: UAV 'uav1'") and "lattice_paths" not in sol.stats


def test_a_large_map_gets_a_coarser_lattice_of_bounded_size(family, monkeypatch):
    grid, env, _ = family.get(2)
    task = scale_task(env, 4, seed=5)
    monkeypatch.setattr(api, "LATTICE_MAX_POINTS", 2_000)
    stats: dict = {}
    roadmap, starts, goals = free_space_lattice(env.field, task, 0.2, stats)
    x0, y0, x1, y1 = grid.bounds_m
    spacing = float(stats["lattice"].split(", ")[1].split(" m")[0])
    assert spacing == pytest.approx(np.sqrt((x1 - x0) * (y1 - y0) / 2_000))
    assert roadmap.n_vertices <= 2_000 + 2 * len(task.uavs)
    assert len(starts) == len(goals) == len(task.uavs)


@pytest.fixture(scope="module")
def open_field():
    from planner.maps.field import ClearanceField
    from planner.maps.grid import OccupancyGrid

    grid = OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05)  # 10 m x 10 m, no obstacle
    return ClearanceField(grid, 0.25)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.tuples(*[st.floats(0.6, 9.4)] * 4))
def test_the_planner_s_lattice_flies_within_three_percent_of_the_straight_line(open_field, xyxy):
    """Knight moves (16-connected): a lattice path is off the straight line by at most 13 degrees,
    2.7 % in length; the 8-connected lattice of the baselines can be 8.2 % longer."""
    from planner.task import Task

    start, goal = np.array(xyxy[:2]), np.array(xyxy[2:])
    straight = float(np.hypot(*(goal - start)))
    assume(straight > 4.0)
    task = Task.from_points([start], [goal], d_min_m=0.5, uav_radius_m=0.25, speed_m_s=1.0)
    knight, s16, g16 = free_space_lattice(open_field, task, 0.2, {})
    king, s8, g8 = grid_roadmap(open_field, task, 0.2)
    d16 = knight.distances_to(g16[0])[s16[0]]
    d8 = king.distances_to(g8[0])[s8[0]]
    # start and goal join the best of the lattice points they see nearby: a few centimetres
    # (measured at most -0.013 m over 1.0275 times the line; the 8-connected lattice 0.41 m)
    assert d16 <= 1.0275 * straight + 0.05
    assert d16 <= d8 + 1e-9
