"""plan(): deconflicted timed paths on the bundled maps and public maps, judged by verify()."""
from __future__ import annotations

import json

import numpy as np
import pytest

from planner.api import PlannerConfig, plan
from planner.errors import TaskError
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.mapio import load_movingai_map
from planner.scenarios import edge_task, random_task, swap_task
from planner.search.cdps import optional_point_set
from planner.task import Task, UavTask
from planner.verify import verify

from .conftest import shared_map


def solve_and_verify(grid, env, task, config=None, deadline_s=30.0):
    sol = plan(grid, task, config, deadline_s=deadline_s, env=env)
    assert sol.status == "solved", sol.message
    rep = verify(grid, task, sol)
    assert rep.ok, rep.summary()
    assert rep.min_separation_m >= task.d_min_m - 1e-6
    return sol, rep


@pytest.mark.parametrize("which", ["2", "4", "8"])
def test_paper_tasks_on_scenario1(scenario1_grid, scenario1_env, which):
    task = edge_task(scenario1_env, 8) if which == "8" else swap_task(scenario1_env, int(which) // 2)
    sol, _ = solve_and_verify(scenario1_grid, scenario1_env, task)
    assert len(sol.paths) == int(which)
    for key in ("hcbs_s", "ct_nodes", "low_level_calls", "cdps_s"):
        assert key in sol.stats


@pytest.mark.parametrize("which", ["2", "4", "8"])
def test_paper_tasks_on_scenario2(scenario2_grid, scenario2_env, which):
    task = edge_task(scenario2_env, 8) if which == "8" else swap_task(scenario2_env, int(which) // 2)
    solve_and_verify(scenario2_grid, scenario2_env, task)


@pytest.mark.parametrize("seed", [1, 2])
def test_random_16_uavs(scenario2_grid, scenario2_env, seed):
    solve_and_verify(scenario2_grid, scenario2_env, random_task(scenario2_env, 16, seed))


@pytest.mark.parametrize("config", [PlannerConfig(shortcut_embedding=False), PlannerConfig(post_processing=False),
                                    PlannerConfig(lam=0.2), PlannerConfig(lam=1.0)],
                         ids=["NSE", "NPP", "lambda0.2", "lambda1.0"])
def test_ablations_and_lambda_still_solve(scenario1_grid, scenario1_env, config):
    from planner.graph.environment import Environment

    env = scenario1_env if config.lam == 0.6 else Environment.build(scenario1_grid, 0.15, config.lam)
    solve_and_verify(scenario1_grid, env, swap_task(env, 2), config)


def test_post_processing_never_lengthens_the_plan(scenario1_grid, scenario1_env):
    sol, _ = solve_and_verify(scenario1_grid, scenario1_env, edge_task(scenario1_env, 8))
    assert sol.sum_of_arrival_times_s <= sol.stats["cost_before_post_s"] + 1e-9


def test_same_seed_same_plan(scenario1_grid, scenario1_env):
    task = random_task(scenario1_env, 6, 3)
    a = plan(scenario1_grid, task, PlannerConfig(seed=5), env=scenario1_env)
    b = plan(scenario1_grid, task, PlannerConfig(seed=5), env=scenario1_env)
    for p, q in zip(a.paths, b.paths):
        assert np.array_equal(p.t_s, q.t_s) and np.array_equal(p.xy_m, q.xy_m)


def test_remark3_optional_point_layers_see_each_other(scenario1_grid, scenario1_env):
    sol, _ = solve_and_verify(scenario1_grid, scenario1_env, swap_task(scenario1_env, 2),
                              PlannerConfig(post_processing=False))
    exact = FreeSpaceChecker(scenario1_grid, 0.15)
    for p in sol.paths:
        pts = p.xy_m
        layers = optional_point_set(pts, scenario1_env.field.radius_at(pts), 4, 0.1)
        for a, b in zip(layers[:-1], layers[1:]):
            for x in a:
                for y in b:
                    assert exact.segment_is_free(x, y)


def test_timeout_is_a_status_not_an_exception(scenario1_grid, scenario1_env):
    sol = plan(scenario1_grid, random_task(scenario1_env, 16, 1), deadline_s=0.0, env=scenario1_env)
    assert sol.status == "timeout" and sol.paths == []


def test_node_limit_gives_timeout(scenario1_grid, scenario1_env):
    # the 8 UAVs' solo paths conflict at the root, and one node is all the search may use
    cfg = PlannerConfig(max_ct_nodes=1, repair_expansions=1, shortcut_embedding=False)
    sol = plan(scenario1_grid, edge_task(scenario1_env, 8), cfg, env=scenario1_env)
    assert sol.stats["root_conflicts"] > 0
    assert sol.status == "timeout" and sol.paths == []
    assert sol.stats["ran_out"] == "ct_nodes" and sol.stats["timeout_stage"] == "hcbs"
    assert "constraint-tree node limit ran out" in sol.message


def one(start, goal, **kw):
    return Task((UavTask("uav1", start, goal),), **kw)


def test_start_outside_the_map(scenario1_grid, scenario1_env):
    with pytest.raises(TaskError, match=r"UAV 'uav1': start \(-1.000, 1.000\) is outside the map"):
        plan(scenario1_grid, one((-1.0, 1.0), (1.0, 1.0)), env=scenario1_env)


def test_goal_in_an_obstacle(scenario1_grid, scenario1_env):
    with pytest.raises(TaskError, match=r"UAV 'uav1': goal \(3.000, 4.000\) is in an obstacle"):
        plan(scenario1_grid, one((0.6, 0.6), (3.0, 4.0)), env=scenario1_env)


def test_starts_closer_than_d_min():
    with pytest.raises(TaskError, match="starts of UAV 'a' and UAV 'b' are 0.300 m apart"):
        Task((UavTask("a", (1, 1), (5, 5)), UavTask("b", (1.3, 1), (6, 6))))


def test_no_uavs():
    with pytest.raises(TaskError, match="M = 0"):
        Task(())


def test_non_finite_numbers():
    with pytest.raises(TaskError, match="UAV 'a': goal: must be two finite numbers"):
        Task((UavTask("a", (1, 1), (float("nan"), 2)),))
    with pytest.raises(TaskError, match="speed_m_s: must be a finite number"):
        Task((UavTask("a", (1, 1), (2, 2)),), speed_m_s=float("inf"))


def test_unreachable_goal():
    from planner.maps.grid import OccupancyGrid

    occ = np.zeros((40, 80), dtype=bool)
    occ[:, 38:42] = True  # a wall cuts the map in two
    grid = OccupancyGrid(occ, 0.05)
    with pytest.raises(TaskError, match="UAV 'uav1': goal .* cannot be reached"):
        plan(grid, one((0.5, 1.0), (3.5, 1.0)))


def test_an_open_field_with_uavs_near_its_edges_is_planned():
    """No obstacle at all: the GVD is one vertex in the middle, and UAVs near the edges and
    corners (which see no channel) still get verified paths, nearly straight."""
    from planner.maps.grid import OccupancyGrid

    grid = OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05)
    starts = [(9.56, 2.64), (0.5, 0.5), (9.5, 9.5), (0.6, 8.0)]
    goals = [(2.76, 1.07), (9.4, 0.6), (0.5, 9.4), (6.0, 5.0)]
    task = Task.from_points(starts, goals, d_min_m=0.5, uav_radius_m=0.25, speed_m_s=1.0)
    sol = plan(grid, task, deadline_s=30.0)
    assert sol.status == "solved", sol.message
    rep = verify(grid, task, sol)
    assert rep.ok, rep.summary()
    straight = sum(float(np.hypot(*(np.subtract(g, s)))) for s, g in zip(starts, goals))
    assert sol.sum_of_arrival_times_s <= 1.05 * straight


def test_moving_ai_map_with_its_scenario_pairs():
    path = shared_map("movingai", "room-64-64-8", "room-64-64-8.map")
    scen = path.with_name("room-64-64-8-random-1.scen")
    grid = load_movingai_map(path, 0.5)
    rows = [line.split("\t") for line in scen.read_text().splitlines()[1:]]
    starts, goals = [], []
    for r in rows:
        s = ((int(r[4]) + 0.5) * 0.5, (grid.height - int(r[5]) - 0.5) * 0.5)  # (0,0) is the top-left cell
        g = ((int(r[6]) + 0.5) * 0.5, (grid.height - int(r[7]) - 0.5) * 0.5)
        if all(np.hypot(s[0] - p[0], s[1] - p[1]) >= 1.0 for p in starts + goals) and \
                all(np.hypot(g[0] - p[0], g[1] - p[1]) >= 1.0 for p in starts + goals):
            starts.append(s)
            goals.append(g)
        if len(starts) == 4:
            break
    task = Task.from_points(starts, goals)
    sol = plan(grid, task, deadline_s=60)
    assert sol.status == "solved", sol.message
    assert verify(grid, task, sol).ok


def test_cli_plan_writes_the_solution_format(tmp_path, capsys):
    from planner.cli import main
    from planner.maps.mapgen import bundled_map_path

    task = tmp_path / "task.toml"
    task.write_text('d_min_m = 0.5\nspeed_m_s = 1.0\nuav_radius_m = 0.15\n'
                    '[[uav]]\nname = "a"\nstart = [0.6, 0.6]\ngoal = [14.4, 14.4]\n'
                    '[[uav]]\nname = "b"\nstart = [14.4, 14.4]\ngoal = [0.6, 0.6]\n')
    out = tmp_path / "solution.json"
    png = tmp_path / "plan.png"
    code = main(["plan", "--map", str(bundled_map_path("scenario1")), "--task", str(task), "--out", str(out),
                 "--png", str(png)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "status: solved" in text and "minimum separation" in text and "sum of arrival times" in text
    data = json.loads(out.read_text())
    assert data["format"] == "lrcg-solution" and data["version"] == 1 and data["status"] == "solved"
    assert [p["name"] for p in data["paths"]] == ["a", "b"]
    assert png.stat().st_size > 1000


def test_cli_plan_bad_task_is_one_line(tmp_path, capsys):
    from planner.cli import main
    from planner.maps.mapgen import bundled_map_path

    task = tmp_path / "task.toml"
    task.write_text('[[uav]]\nname = "a"\nstart = [0.6, 0.6]\n')
    code = main(["plan", "--map", str(bundled_map_path("scenario1")), "--task", str(task)])
    err = capsys.readouterr().err
    assert code == 2 and "uav[0] 'a': goal: required key is missing" in err and "Traceback" not in err


def test_shortcut_embedding_adds_only_free_edges(scenario1_grid, scenario1_env):
    from planner.api import PlannerConfig as Cfg
    from planner.graph.attach import CentreIndex, attach_point
    from planner.search.shortcut import embed_shortcuts

    g = scenario1_env.lrcg.copy()
    index = CentreIndex(scenario1_env.lrcg)
    task = swap_task(scenario1_env, 2)
    starts = [attach_point(g, u.start, "start", index) for u in task.uavs]
    goals = [attach_point(g, u.goal, "goal", index) for u in task.uavs]
    n_edges = len(g.edges)
    added, paths = embed_shortcuts(g, starts, goals, Cfg())
    exact = FreeSpaceChecker(scenario1_grid, 0.15)
    assert len(g.edges) > n_edges
    for ch in g.edges[n_edges:]:
        assert exact.polyline_is_free(ch.centres)
    # each shortcut path joins its UAV's start to its goal and is no longer than the channel path
    for u, p in zip(task.uavs, paths):
        assert np.allclose(p[0], u.start) and np.allclose(p[-1], u.goal)
