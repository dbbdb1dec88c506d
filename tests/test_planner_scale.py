"""Issue 12: honest deadlines and statuses, the midline swap, the anytime mode, the scale bench."""
from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from planner.api import PlannerConfig, improve_rounds, plan
from planner.bench.scale import Family, run_one, scale_task
from planner.graph.roadmap import Roadmap
from planner.maps.grid import OccupancyGrid
from planner.search import anytime
from planner.task import Task
from planner.verify import verify


def empty_square(size_m: float, cell_m: float = 0.05) -> OccupancyGrid:
    n = round(size_m / cell_m)
    return OccupancyGrid(np.zeros((n, n), dtype=bool), cell_m)


@pytest.mark.slow
def test_500_uavs_return_within_the_deadline():
    # the stages before the search and the first loop of the search used to ignore the deadline
    occ = np.zeros((300, 300), dtype=bool)  # 30 m at 0.1 m, pillars of 0.4 m every 3 m
    for r in range(14, 300, 30):
        for c in range(14, 300, 30):
            occ[r:r + 4, c:c + 4] = True
    grid = OccupancyGrid(occ, 0.1)
    pts = [(0.5 + x, 0.5 + y) for y in range(30) for x in range(30)
           if max(abs((0.5 + x) % 3.0 - 1.6), abs((0.5 + y) % 3.0 - 1.6)) > 0.6][:500]
    rng = np.random.default_rng(0)
    goals = [pts[k] for k in rng.permutation(len(pts))]
    task = Task.from_points(pts, goals, d_min_m=0.5, uav_radius_m=0.15)
    from planner.api import warm_up

    from .deadlines import kept

    warm_up()  # loading the planner's kernels is not planning (``plan`` does it before its deadline)
    t0 = time.perf_counter()
    sol = plan(grid, task, deadline_s=2.0)
    kept(sol, 2.0, wall_s=time.perf_counter() - t0)


def test_a_spent_expansion_budget_is_a_timeout_not_no_solution():
    grid = empty_square(6.0)
    task = Task.from_points([(1.0, 1.0)], [(5.0, 5.0)], uav_radius_m=0.15)
    sol = plan(grid, task, PlannerConfig(max_expansions=1, shortcut_embedding=False))
    assert sol.status == "timeout"
    assert sol.stats["ran_out"] == "expansions"
    assert "ran out of expansions" in sol.message


@pytest.mark.slow
def test_two_uavs_swap_along_the_exact_midline_of_an_empty_square():
    # every vertex of the square's LRCG lies on the midline: the chords of its fast-growing discs
    # cannot be split, and the offset lanes are what lets the two pass each other
    grid = empty_square(10.0)
    task = Task.from_points([(1.0, 5.0), (9.0, 5.0)], [(9.0, 5.0), (1.0, 5.0)], d_min_m=0.5, uav_radius_m=0.15)
    sol = plan(grid, task, deadline_s=20.0)
    assert sol.status == "solved", sol.message
    assert verify(grid, task, sol).ok


@pytest.fixture(scope="module")
def family():
    return Family()


def test_scale_tasks_keep_the_family_spacing(family):
    _, env, _ = family.get(0)
    task = scale_task(env, 24, seed=3)
    s, g = task.starts, task.goals
    for pts in (s, g):
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        assert d[np.triu_indices(len(pts), 1)].min() >= 1.0
    assert np.hypot(*(s - g).T).min() >= 5.0


@pytest.mark.slow
def test_anytime_returns_a_verified_plan_no_worse_than_the_first(family):
    first = run_one(family, 8, 1, deadline_s=20.0, config=PlannerConfig(improve_time_factor=0))  # no improvement
    better = run_one(family, 8, 1, deadline_s=3.0, anytime=True)
    assert first["verified"] and better["verified"]
    assert better["anytime_first_cost_s"] == pytest.approx(first["cost_s"])
    assert better["cost_s"] <= first["cost_s"] + 1e-6
    assert better["time_s"] <= 3.0 + 0.5


def test_a_small_fleet_improves_its_first_plan_within_a_bounded_time(family):
    grid, env, _ = family.get(0)
    task = scale_task(env, 2, seed=2004)  # the first UAV parks on the other's shortest way
    plain = plan(grid, task, PlannerConfig(improve_time_factor=0), deadline_s=10.0, env=env)
    sol = plan(grid, task, deadline_s=10.0, env=env)
    assert verify(grid, task, sol).ok
    assert sol.stats["anytime_first_cost_s"] == pytest.approx(plain.sum_of_arrival_times_s)
    assert sol.sum_of_arrival_times_s <= plain.sum_of_arrival_times_s + 1e-6


def test_a_small_fleet_gets_the_same_improved_plan_on_every_run_whatever_the_load(family):
    """The improvement is bounded by rounds, not time: a plan made on a busy machine (every
    search step slowed) is the plan made on an idle one."""
    import planner.search.cdps as cdps_module

    grid, env, _ = family.get(1)
    task = scale_task(env, 8, seed=8001)
    idle = plan(grid, task, deadline_s=20.0, env=env)
    real = cdps_module.optimise_path

    def slow(*args, **kw):
        time.sleep(0.0005)
        return real(*args, **kw)

    cdps_module.optimise_path = slow
    try:
        busy = plan(grid, task, deadline_s=20.0, env=env)
    finally:
        cdps_module.optimise_path = real
    assert busy.stats["anytime_rounds"] == idle.stats["anytime_rounds"] <= PlannerConfig().improve_rounds_per_uav * 8
    assert [p.t_s.tolist() for p in busy.paths] == [p.t_s.tolist() for p in idle.paths]
    assert [p.xy_m.tolist() for p in busy.paths] == [p.xy_m.tolist() for p in idle.paths]


def test_a_large_fleet_gets_fewer_rounds_per_uav_and_a_plan_no_longer_than_its_first(family):
    grid, env, _ = family.get(2)
    task = scale_task(env, 16, seed=16002)
    config = PlannerConfig()
    plain = plan(grid, task, PlannerConfig(improve_time_factor=0), deadline_s=20.0, env=env)
    sol = plan(grid, task, config, deadline_s=20.0, env=env)
    assert verify(grid, task, sol).ok
    s = sol.stats
    assert improve_rounds(config, 16) < config.improve_rounds_per_uav * 16
    stop = s["anytime_last_improved_round"] + config.improve_stall_rounds
    if s.get("anytime_stopped") == "no gain" and s["anytime_rounds"] < stop:  # the work rule (``anytime.stalled``)
        assert s["anytime_rounds"] - s["anytime_last_improved_round"] >= config.improve_min_stall_rounds
    else:
        assert s["anytime_rounds"] == min(improve_rounds(config, 16), stop)
    assert sol.stats["anytime_first_cost_s"] == pytest.approx(plain.sum_of_arrival_times_s)
    assert sol.sum_of_arrival_times_s <= plain.sum_of_arrival_times_s + 1e-6


def test_the_bounded_rounds_stop_once_a_run_of_them_found_nothing_better(family):
    grid, env, _ = family.get(1)
    task = scale_task(env, 16, seed=16001)
    config = PlannerConfig(improve_stall_rounds=2)
    sol = plan(grid, task, config, deadline_s=20.0, env=env)
    s = sol.stats
    assert verify(grid, task, sol).ok
    assert s["anytime_rounds"] == s["anytime_last_improved_round"] + 2 < improve_rounds(config, 16)
    # anytime mode has a deadline to use: it goes on past such a run, until near its deadline
    # (how many rounds that is depends on the machine's speed)
    from planner.api import STRAIGHTEN_S_PER_UAV

    from .deadlines import kept

    anytime_sol = plan(grid, task, config, deadline_s=1.5, env=env, anytime=True)
    if kept(anytime_sol, 1.5, grid, task):
        reserve = min(STRAIGHTEN_S_PER_UAV * 16, 0.25 * 1.5)  # kept for the straightening
        improved_until = anytime_sol.planning_time_s - anytime_sol.stats["straighten_s"]
        assert improved_until >= 1.5 - reserve - anytime.MARGIN_S - 1e-3, anytime_sol.stats


def test_a_round_that_failed_on_the_same_plan_is_skipped_and_the_plan_stays_the_same(family, monkeypatch):
    grid, env, _ = family.get(1)
    task = scale_task(env, 8, seed=8001)  # 5 of its 17 rounds repeat a failed one
    replans = []
    real_replan = anytime._replan
    monkeypatch.setattr(anytime, "_replan", lambda *a: replans.append(a[2]) or real_replan(*a))
    skipping = plan(grid, task, PlannerConfig(), deadline_s=20.0, env=env)
    with_skips = len(replans)
    monkeypatch.setattr(anytime, "SKIP_REPEATS", False)
    replans.clear()
    flying_all = plan(grid, task, PlannerConfig(), deadline_s=20.0, env=env)
    assert skipping.stats["anytime_repeated_rounds"] > 0 == flying_all.stats["anytime_repeated_rounds"]
    assert skipping.stats["anytime_rounds"] == flying_all.stats["anytime_rounds"]
    assert with_skips < len(replans)
    for a, b in zip(skipping.paths, flying_all.paths, strict=True):
        assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.xy_m, b.xy_m)


def test_an_anytime_search_that_only_repeats_failed_rounds_ends_before_its_deadline():
    # two UAVs swapping: every neighbourhood is the pair, in one of two orders
    grid = empty_square(10.0)
    task = Task.from_points([(2.0, 5.2), (8.0, 4.8)], [(8.0, 5.2), (2.0, 4.8)], d_min_m=0.5, uav_radius_m=0.25)
    sol = plan(grid, task, PlannerConfig(), deadline_s=60.0, anytime=True)
    assert verify(grid, task, sol).ok
    s = sol.stats
    assert s["anytime_repeated_rounds"] >= anytime.REPEATS_TO_STOP
    assert sol.planning_time_s < 60.0  # ended by the repeats, not by the deadline


def test_a_bigger_fleet_never_gets_fewer_rounds_per_uav():
    config = PlannerConfig()
    per_uav = [improve_rounds(config, n) / n for n in range(config.improve_uavs + 1, 129)]
    assert all(a <= b + 1e-9 for a, b in zip(per_uav, per_uav[1:]))  # never fewer per UAV as it grows
    assert improve_rounds(config, 2 * config.big_fleet_uavs) == 4 * config.big_fleet_uavs  # n / 16 per UAV


@pytest.mark.slow
def test_the_plan_cli_reports_the_anytime_improvement(capsys):
    from planner.cli import main as planner_main
    from planner.maps.mapgen import DATA_DIR, bundled_map_path

    from .deadlines import SLACK_S

    args = ["plan", "--map", str(bundled_map_path("scenario1")), "--task", str(DATA_DIR / "scenario1_8uav.toml"),
            "--time-limit", "2", "--anytime"]
    code = planner_main(args)
    out = capsys.readouterr().out
    assert float(re.search(r"planning time: ([\d.]+) s", out).group(1)) <= 2.0 + SLACK_S, out
    if code == 0:
        assert "anytime: first plan" in out and "rounds improved it" in out
    else:  # no first plan within the 2 s (a busy machine): the CLI says so and exits 1
        assert code == 1 and "status: timeout" in out and "the time limit ran out" in out, out


@pytest.mark.slow
def test_the_compiled_searches_find_the_python_searches_arrival_times(family, monkeypatch):
    from planner.search import cdps, lowlevel

    search, optimise = lowlevel.LowLevel.search, cdps.optimise_path
    pairs = []
    lattice_searches = []  # per LRCG-view or lattice search, whether it was on the lattice

    def both_searches(self, view, start, goal, obstacles, t_start=0.0, max_expansions=None, h=None, accept=None,
                      arrive_by=math.inf):
        if h is None and accept is None and (hasattr(view, "cache") or isinstance(view, Roadmap)):
            lattice_searches.append(isinstance(view, Roadmap))
            self.compiled = False
            python = search(self, view, start, goal, obstacles, t_start, max_expansions, arrive_by=arrive_by)
            why = self.last_reason
            self.compiled = True
            compiled = search(self, view, start, goal, obstacles, t_start, max_expansions, arrive_by=arrive_by)
            pairs.append(((python and python.arrival_s, why), (compiled and compiled.arrival_s, self.last_reason)))
            return compiled
        return search(self, view, start, goal, obstacles, t_start, max_expansions, h, accept, arrive_by)

    def both_cdps(*args):
        monkeypatch.setattr(cdps, "COMPILED", False)
        python = optimise(*args)
        monkeypatch.setattr(cdps, "COMPILED", True)
        compiled = optimise(*args)
        pairs.append(((python and python.arrival_s, None), (compiled and compiled.arrival_s, None)))
        return compiled

    monkeypatch.setattr(lowlevel.LowLevel, "search", both_searches)
    monkeypatch.setattr(cdps, "optimise_path", both_cdps)
    assert run_one(family, 16, 1, deadline_s=60.0)["verified"]
    assert len(pairs) > 20
    assert any(lattice_searches) and not all(lattice_searches)  # both spaces were searched
    for (a, why_a), (b, why_b) in pairs:
        # the compiled search gives up on a move a UAV parked for ever blocks, where the Python
        # one retries until its horizon: its "horizon" may be the compiled one's proof
        assert (a is None) == (b is None)
        assert why_a == why_b or (why_a, why_b) == (lowlevel.SearchEnd.HORIZON, lowlevel.SearchEnd.EXHAUSTED)
        assert a is None or a == pytest.approx(b, abs=1e-6)


def test_a_single_uav_flies_within_one_percent_of_the_shortest_path(family):
    # this task's channels all go the long way round a block; the grid shortcut finds the gap
    grid, env, ref = family.get(0)
    task = scale_task(env, 1, seed=1000)
    sol = plan(grid, task, deadline_s=10.0, env=env)
    assert verify(grid, task, sol).ok
    u = task.uavs[0]
    assert sol.paths[0].arrival_s <= 1.01 * ref.length(u.start, u.goal) / task.speed_m_s


def test_the_scale_bench_prints_its_table_and_writes_json(tmp_path, capsys):
    import json
    from argparse import Namespace

    from planner.bench import scale

    out = tmp_path / "scale.json"
    args = Namespace(counts="2", instances=1, deadline=10.0, quick=False, anytime=False, json=out)
    assert scale.run(args) == 0
    text = capsys.readouterr().out
    assert "| UAVs | solved+verified | median time s" in text and "|    2 |             1/1 |" in text
    rows = json.loads(out.read_text())["rows"]
    assert rows[0]["verified"] and rows[0]["uavs"] == 2 and rows[0]["waypoints"] >= 2


def test_the_maze_bench_plans_on_moving_ai_maze_32_32_4(tmp_path, capsys):
    import json
    from argparse import Namespace

    from planner.bench import maze
    from planner.maps.mapio import load_movingai_map

    grid = load_movingai_map(maze.MAZE_PATH, maze.MAZE_CELL_M)
    assert grid.occupied.shape == (32, 32) and grid.resolution_m == 1.0
    assert grid.occupied[0].all() and not grid.occupied[1, 1:20].any()  # wall on top, a 4 m corridor below
    out = tmp_path / "maze.json"
    args = Namespace(counts="4", instances=1, deadline=10.0, anytime=False, json=out)
    assert maze.run(args) == 0
    text = capsys.readouterr().out
    assert "|    4 |             1/1 |" in text
    rows = json.loads(out.read_text())["rows"]
    assert rows[0]["verified"] and rows[0]["uavs"] == 4


def test_a_seed_prepared_once_gives_cdps_the_same_path_as_the_seed_against_any_obstacles(family):
    from planner.search.cdps import LayerProblem, optimise_path
    from planner.search.lowlevel import SearchLimits
    from planner.search.spacetime import FOREVER_S, SegmentSet

    grid, env, _ = family.get(1)
    task = scale_task(env, 8, seed=8001)
    sol = plan(grid, task, deadline_s=20.0, env=env)
    config, limits = PlannerConfig(), SearchLimits()
    seed = sol.paths[0]
    args = (env.field, task.speed_m_s, config.cdps_layer_points, config.chord_margin)
    prepared = LayerProblem(seed.name, seed.xy_m, *args)
    found = 0
    for others in (sol.paths[1:], sol.paths[2:], sol.paths[1:4]):  # the same problem, new obstacles each time
        obstacles = SegmentSet.from_trajectories([(k, p.t_s, p.xy_m, 0.0, FOREVER_S) for k, p in enumerate(others)])
        common = (env.field, obstacles, task.speed_m_s, task.d_min_m, config.cdps_layer_points, config.chord_margin,
                  limits)
        a, b = optimise_path(seed, *common), optimise_path(prepared, *common)
        assert (a is None) == (b is None)
        if a is not None:
            found += 1
            assert a.t_s.tolist() == b.t_s.tolist() and a.xy_m.tolist() == b.xy_m.tolist()
    assert found > 0
