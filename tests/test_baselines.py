"""The paper's baselines: each solves the same problem, and ``verify`` accepts what it returns."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.baselines import PLANNERS, BaselineConfig
from planner.baselines.lns import plan_lns
from planner.baselines.pbs import lower_in_order, with_priority
from planner.graph.roadmap import grid_roadmap, prm_roadmap
from planner.errors import PlannerError, TaskError
from planner.graph.environment import Environment
from planner.maps.field import ClearanceField
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.grid import OccupancyGrid
from planner.scenarios import random_task, swap_task
from planner.task import Task
from planner.verify import verify

from .conftest import random_blocks_grid

COARSE = BaselineConfig(grid_spacing_m=0.2)  # a 0.2 m lattice keeps the grid baselines quick in tests


def solve(name, grid, task, field, config=COARSE, deadline_s=60.0):
    sol = PLANNERS[name](grid, task, config, deadline_s=deadline_s, field=field)
    assert sol.status == "solved", f"{name}: {sol.status} {sol.message}"
    assert sol.planner == name
    rep = verify(grid, task, sol)
    assert rep.ok, f"{name}: {rep.summary()}"
    return sol, rep


@pytest.mark.parametrize("name", sorted(PLANNERS))
@pytest.mark.parametrize("pairs", [1, 2])
def test_each_baseline_solves_the_paper_swaps(scenario1_grid, scenario1_env, name, pairs):
    task = swap_task(scenario1_env, pairs)
    sol, rep = solve(name, scenario1_grid, task, scenario1_env.field)
    assert [p.name for p in sol.paths] == [u.name for u in task.uavs]
    assert rep.min_separation_m >= task.d_min_m - 1e-6
    assert sol.planning_time_s > 0 and sol.stats["roadmap_vertices"] > 0


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_each_baseline_on_a_cluttered_map_at_its_own_resolution(name):
    grid = random_blocks_grid(3, n=100, res=0.1)
    field = ClearanceField(grid, 0.15)
    task = random_task(Environment.build(grid, 0.15), 3, seed=5)
    solve(name, grid, task, field, BaselineConfig())  # lattice = the map's 0.1 m cells


def test_grid_paths_are_octile_on_an_empty_map():
    """Alone on an empty map, a lattice path is an 8-connected shortest path: within the octile
    distance between the lattice points next to start and goal, plus the two joins."""
    grid = OccupancyGrid(np.zeros((60, 60), dtype=bool), 0.1)
    task = Task.from_points([(0.75, 0.75)], [(5.15, 2.35)])
    for name in ("cbs", "pbs", "lns"):
        sol, _ = solve(name, grid, task, None, BaselineConfig(grid_spacing_m=0.2))
        dx, dy = 5.15 - 0.75, 2.35 - 0.75
        octile = max(dx, dy) + (math.sqrt(2) - 1) * min(dx, dy)
        assert math.hypot(dx, dy) - 1e-9 <= sol.paths[0].length_m <= octile + 2 * 0.2 * math.sqrt(2)
        assert sol.sum_of_arrival_times_s == pytest.approx(sol.paths[0].length_m / task.speed_m_s)


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(st.integers(0, 10_000))
def test_roadmap_edges_are_free_by_the_exact_judge(seed):
    grid = random_blocks_grid(seed, n=80)
    field = ClearanceField(grid, 0.15)
    exact = FreeSpaceChecker(grid, 0.15)
    rng = np.random.default_rng(seed)
    free = [p for p in rng.uniform(0.3, 3.7, size=(200, 2)) if field.radius_at(p) > 0.05]
    if len(free) < 2:
        return
    task = Task.from_points([free[0]], [free[-1]], d_min_m=0.0)
    for roadmap, _, _ in (grid_roadmap(field, task, 0.1), prm_roadmap(field, task, 150, rng)):
        for a, b in roadmap.edge_segments():
            assert exact.segment_is_free(a, b), (a, b)


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 7), st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), max_size=12))
def test_pbs_priorities_stay_a_transitive_partial_order(n, additions):
    above: dict = {}
    for hi, lo in additions:
        hi, lo = hi % n, lo % n
        if hi == lo or lo in above.get(hi, ()):  # PBS never adds an order that would cycle
            continue
        above = with_priority(above, hi, lo, n)
        assert hi in above[lo]
        for k, ks in above.items():
            assert k not in ks  # no cycles
            for a in ks:
                assert above.get(a, frozenset()) <= ks  # transitive
        order = lower_in_order(above, lo, n)
        assert order[0] == lo and len(set(order)) == len(order)
        for pos, k in enumerate(order):  # every UAV comes after the UAVs of the group above it
            assert all(order.index(a) < pos for a in above.get(k, ()) if a in order)


@pytest.mark.slow
def test_lns_never_ends_worse_than_it_started(scenario2_grid, scenario2_env):
    task = random_task(scenario2_env, 6, seed=2)
    sol = plan_lns(scenario2_grid, task, COARSE, field=scenario2_env.field)
    assert sol.status == "solved" and verify(scenario2_grid, task, sol).ok
    assert sol.sum_of_arrival_times_s <= sol.stats["initial_cost_s"] + 1e-9
    none = plan_lns(scenario2_grid, task, BaselineConfig(grid_spacing_m=0.2, lns_iterations=0),
                    field=scenario2_env.field)
    assert none.sum_of_arrival_times_s == pytest.approx(none.stats["initial_cost_s"])


def test_cbs_mp_is_reproducible_and_reports_a_roadmap_that_misses(scenario1_grid, scenario1_env):
    task = swap_task(scenario1_env, 1)
    a, _ = solve("cbs-mp", scenario1_grid, task, scenario1_env.field, BaselineConfig(seed=4))
    b, _ = solve("cbs-mp", scenario1_grid, task, scenario1_env.field, BaselineConfig(seed=4))
    assert a.sum_of_arrival_times_s == b.sum_of_arrival_times_s
    sparse = PLANNERS["cbs-mp"](scenario1_grid, task, BaselineConfig(prm_vertices=4), field=scenario1_env.field)
    assert sparse.status == "no_solution" and "does not join its start and goal" in sparse.message
    assert not sparse.paths


@pytest.mark.parametrize("name", ["pbs", "lns"])
def test_a_search_that_runs_out_of_expansions_is_a_timeout_not_a_proof(scenario1_grid, scenario1_env, name):
    """PBS dropped a child whose replanning ran out of a budget and, with none left, said
    ``no_solution``; a 0.3 s deadline met inside that replanning did it on CI."""
    task = random_task(scenario1_env, 8, seed=1)
    sol = PLANNERS[name](scenario1_grid, task, BaselineConfig(grid_spacing_m=0.2, max_expansions=30),
                         field=scenario1_env.field)
    assert sol.status == "timeout" and not sol.paths, sol.message


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_a_deadline_ends_the_search_with_timeout(scenario1_grid, scenario1_env, name):
    task = random_task(scenario1_env, 16, seed=1)
    sol = PLANNERS[name](scenario1_grid, task, BaselineConfig(), deadline_s=0.3, field=scenario1_env.field)
    assert sol.status == "timeout" and not sol.paths
    assert sol.planning_time_s < 30  # it stopped: building the roadmap is all that may run past the deadline


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_bad_starts_are_named(scenario1_grid, scenario1_env, name):
    occupied = scenario1_grid.cell_to_xy(*np.argwhere(scenario1_grid.occupied)[0])
    task = Task.from_points([occupied, (7.5, 7.5)], [(7.5, 7.5), occupied], names=["red", "blue"])
    with pytest.raises(TaskError, match="UAV 'red': start"):
        PLANNERS[name](scenario1_grid, task, COARSE, field=scenario1_env.field)


def test_configuration_is_checked():
    with pytest.raises(PlannerError):
        BaselineConfig(grid_spacing_m=-1)
    with pytest.raises(PlannerError):
        BaselineConfig(prm_vertices=1)


def test_cbs_mp_roadmaps_approach_straight_lines_in_open_space():
    """PRM* connects each sample to k(n) ~ 2 e ln n neighbours, so alone on an empty map a
    500-sample roadmap path is close to the straight line, and a denser one is no worse."""
    grid = OccupancyGrid(np.zeros((60, 60), dtype=bool), 0.1)
    task = Task.from_points([(0.6, 0.6)], [(5.4, 4.8)])
    straight = math.hypot(4.8, 4.2)
    lengths = {}
    for nv in (100, 500, 2000):
        runs = [solve("cbs-mp", grid, task, None, BaselineConfig(prm_vertices=nv, seed=s))[0].paths[0].length_m
                for s in range(3)]
        lengths[nv] = sum(runs) / len(runs)
    assert lengths[500] <= 1.1 * straight
    assert lengths[2000] <= lengths[100] + 1e-9
