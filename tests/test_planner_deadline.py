"""Issue 26: the planner's deadline on a big map, end to end.

A 224 m map read at 1 m per cell has a 4482 x 4482 distance field (5 cm cells): the grid
shortcut for small fleets used to search all of it, 0.5-1.5 s per UAV that no deadline could
interrupt, and ``plan --time-limit T`` counted neither its start-up nor the verification after
planning. Tests assert the deadline contract (``tests/deadlines.py``: the planner's own clock
and status), never a speed.
"""
from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.api import PlannerConfig, plan, warm_up
from planner.bench.scale import scale_task
from planner.graph.environment import Environment
from planner.maps.freespace import FreeSpaceChecker
from planner.maps.mapgen import ClutterSpec, clutter
from planner.search import anytime
from planner.search.shortcut import SearchGrid, grid_shortcut, search_grid

from .deadlines import SLACK_S, kept

BIG = ClutterSpec(size_m=224.0, resolution_m=1.0, side_range_m=(2.0, 12.0), corridor_m=2.0, seed=3)


@pytest.fixture(scope="module")
def big():
    warm_up()
    grid = clutter(BIG)
    return grid, Environment.build(grid, 0.25)


def write_movingai(grid, path) -> None:
    rows = ["".join("@" if o else "." for o in row) for row in grid.occupied]
    path.write_text(f"type octile\nheight {grid.height}\nwidth {grid.width}\nmap\n" + "\n".join(rows) + "\n")


def write_task(task, path) -> None:
    lines = [f"d_min_m = {task.d_min_m}", f"speed_m_s = {task.speed_m_s}", f"uav_radius_m = {task.uav_radius_m}"]
    for u in task.uavs:
        lines += ["[[uav]]", f'name = "{u.name}"', f"start = [{u.start[0]!r}, {u.start[1]!r}]",
                  f"goal = [{u.goal[0]!r}, {u.goal[1]!r}]"]
    path.write_text("\n".join(lines) + "\n")


def test_a_small_fleet_on_a_big_map_keeps_a_short_deadline(big):
    grid, env = big
    assert search_grid(env.field).k > 1  # the field is too big to search cell by cell
    task = scale_task(env, 8, seed=0)
    t0 = time.perf_counter()
    sol = plan(grid, task, deadline_s=1.0, env=env)
    kept(sol, 1.0, grid, task, wall_s=time.perf_counter() - t0)


def test_a_small_fleet_on_a_big_map_is_solved_and_judged_valid(big):
    grid, env = big
    task = scale_task(env, 4, seed=1)
    sol = plan(grid, task, deadline_s=60.0, env=env)
    assert kept(sol, 60.0, grid, task), sol.message  # 60 s is far more than it needs: a timeout is a failure


@settings(max_examples=12, deadline=None)
@given(i=st.integers(0, 10**6), j=st.integers(0, 10**6), k=st.sampled_from([2, 3, 5]))
def test_a_grid_shortcut_on_blocks_is_free_by_the_exact_judge(big, i, j, k):
    grid, env = big
    field = env.field
    sg = SearchGrid(field, max_cells=int(np.prod(field.mask.shape) / (k * k - 0.5)))
    assert sg.k == k
    rows, cols = np.nonzero(sg.mask)
    a = sg.centres(rows[i % len(rows)], cols[i % len(rows)])
    b = sg.centres(rows[j % len(rows)], cols[j % len(rows)])
    path = grid_shortcut(field, a, b, np.inf, grid=sg)
    if path is None:
        return  # another free region, or no certified cell near an end
    assert np.allclose(path[0], a) and np.allclose(path[-1], b)
    exact = FreeSpaceChecker(grid, field.uav_radius_m)
    for p, q in zip(path[:-1], path[1:]):
        assert exact.segment_clearance(p, q) >= -1e-9, (p, q)


def test_the_improvement_stops_once_it_stops_finding_gains():
    """With no time allowed for rounds without a gain, the bounded improvement stops after
    ``improve_min_stall_rounds`` of them, whatever ``improve_stall_rounds`` says."""
    from planner.bench.scale import Family

    fam = Family()
    grid, env, _ = fam.get(0)
    task = scale_task(env, 24, seed=5)
    config = PlannerConfig(improve_min_stall_rounds=3, improve_stall_share=0.0, improve_stall_rounds=1000)
    sol = plan(grid, task, config, deadline_s=60.0, env=env)
    assert sol.status == "solved", sol.message
    st_ = sol.stats
    assert st_["anytime_rounds"] - st_["anytime_last_improved_round"] <= 3
    assert kept(sol, 60.0, grid, task)


def test_the_stall_rule():
    assert anytime.stalled(16, 0.0, 16, None)
    assert not anytime.stalled(15, 99.0, 16, None)
    assert anytime.stalled(4, 1.0, 16, (4, 1.0))
    assert not anytime.stalled(3, 99.0, 16, (4, 1.0))  # a few rounds are always given
    assert not anytime.stalled(10, 0.5, 16, (4, 1.0))  # cheap rounds go on to the round count
    assert not anytime.stalled(10 ** 6, 10 ** 6, None, None)  # anytime mode: only the deadline


def test_the_command_answers_within_its_time_limit(big, tmp_path):
    """``python -m planner plan --time-limit T`` answers (status, verification, wall time) within
    T of its own start plus the step planning cannot interrupt, start-up and verification
    included; when start-up alone takes longer than T (a loaded machine) it answers at once
    after it. Judged on the command's own clock (it prints it), with the process' wall time
    as a looser check."""
    grid, env = big
    map_path, task_path = tmp_path / "big.map", tmp_path / "task.toml"
    write_movingai(grid, map_path)
    write_task(scale_task(env, 8, seed=0), task_path)
    limit = 4.0
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "planner", "plan", "--map", str(map_path), "--resolution", "1",
                          "--task", str(task_path), "--time-limit", str(limit)],
                         capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t0
    assert out.returncode in (0, 1), out.stderr
    assert re.search(r"^status: (solved|timeout)", out.stdout, re.M), out.stdout
    m = re.search(r"^wall time: ([0-9.]+) s of --time-limit .* \(start-up ([0-9.]+) s, planning ([0-9.]+) s", out.stdout, re.M)
    assert m, out.stdout
    own, start_up, planning = map(float, m.groups())
    if start_up < limit:
        assert own <= limit + SLACK_S, out.stdout
    else:  # nothing left for planning: it gives up at once
        assert planning <= SLACK_S, out.stdout
    if "status: timeout" in out.stdout:
        assert "timeout: the time limit ran out" in out.stdout
    assert wall <= max(limit, start_up) + SLACK_S + 2.0, f"the process took {wall:.1f} s\n{out.stdout}"
