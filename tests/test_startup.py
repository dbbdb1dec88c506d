"""Start-up (issue 24): a warm process start compiles nothing, light commands import nothing heavy,
the compiled search honours its deadline, a bad input file is said at once.

Speed is the benchmark's (``python -m gcs.bench startup``); these tests hold what must be true
whatever the machine's load: which modules a command imports, that numba loads and does not
compile, the TIME status of a search stopped at its deadline (with a generous "it returned").
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.bench.startup import PROBE

DATA = Path(__file__).resolve().parent.parent / "planner" / "data"
TASK = DATA / "scenario1_8uav.toml"
HEAVY = ("numba", "scipy", "cv2", "skimage", "fastapi", "uvicorn", "mavsdk", "pymavlink.mavutil", "gcs.operations")


def _python(code: str, *args: str, debug_cache: bool = False, timeout: float = 600.0) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("NUMBA_DEBUG_CACHE", None)
    if debug_cache:
        env["NUMBA_DEBUG_CACHE"] = "1"
    return subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def _probe(code: str) -> tuple[dict, str]:
    """Run code after the benchmark's probe (numba's compile event), with NUMBA_DEBUG_CACHE=1:
    what it compiled and numba's cache lines."""
    p = _python(PROBE + "\nexec(compile(sys.argv.pop(1), '<command>', 'exec'))", code, debug_cache=True)
    assert p.returncode == 0, p.stderr[-3000:]
    out = p.stdout + p.stderr
    seen = [json.loads(line.split(" ", 1)[1]) for line in out.splitlines() if line.startswith("STARTUP-PROBE ")]
    assert seen, out[-3000:]
    return seen[-1], out


def _modules_after(code: str, *args: str) -> tuple[set[str], subprocess.CompletedProcess]:
    """The heavy modules imported by code (run as a script; SystemExit is its exit code)."""
    wrapped = ("import atexit, sys\n"
               f"atexit.register(lambda: sys.__stderr__.write('\\nMODULES ' + ','.join(m for m in {HEAVY!r} "
               "if m in sys.modules) + '\\n'))\n" + code)
    p = _python(wrapped, *args)
    line = [x for x in p.stderr.splitlines() if x.startswith("MODULES")]
    assert line, p.stderr[-3000:]
    return {m for m in line[-1][len("MODULES "):].split(",") if m}, p


def test_warm_start_loads_kernels_and_compiles_nothing():
    """After a first start (which may compile: a fresh checkout), a start that imports the whole
    planner and loads every kernel compiles nothing (numba's compile event never fires; an
    ``objmode`` block in a cached kernel used to recompile its callees at every load without a
    cache save to show for it) and saves nothing to numba's cache."""
    code = "import planner.api as a; a.warm_up()"
    first = _python(code)
    assert first.returncode == 0, first.stderr[-3000:]
    seen, out = _probe(code)
    assert seen["numba_imported"]
    assert seen["compiled"] == [], f"numba compiled on a warm start: {seen['compiled']}"
    cache = [line for line in out.splitlines() if line.startswith("[cache]")]
    assert any("data loaded" in line for line in cache), out[-3000:]
    assert not [line for line in cache if "saved" in line], [line for line in cache if "saved" in line]


def test_import_planner_api_is_light():
    heavy, p = _modules_after("import planner.api")
    assert p.returncode == 0, p.stderr
    assert heavy == set(), f"import planner.api imported {sorted(heavy)}"


def test_gcs_help_is_light():
    heavy, p = _modules_after("import sys; from gcs.cli import main; sys.exit(main(['--help']))")
    assert p.returncode == 0, p.stderr
    assert "plan-and-upload" in p.stdout
    assert heavy == set(), f"gcs --help imported {sorted(heavy)}"


def test_planner_help_is_light():
    heavy, p = _modules_after("import sys; from planner.cli import main; sys.exit(main(['plan', '--help']))")
    assert p.returncode == 0, p.stderr
    assert heavy == set(), f"python -m planner plan --help imported {sorted(heavy)}"


def test_plan_compiles_nothing_after_warm_up():
    """Whatever ``plan`` needs is imported and compiled by ``warm_up``, before the deadline starts:
    a plan after it triggers no compilation (numba's compile event)."""
    from numba.core import event

    from planner.api import PlannerConfig, plan, warm_up
    from planner.maps.mapio import load_map
    from planner.task import load_task

    warm_up()
    grid = load_map(DATA / "scenario1.yaml")
    task = load_task(TASK)

    class Seen(event.Listener):
        def __init__(self):
            self.names = []

        def on_start(self, ev):
            self.names.append(str(ev.data.get("dispatcher")))

        def on_end(self, ev):
            pass

    seen = Seen()
    with event.install_listener("numba:compile", seen):
        sol = plan(grid, task, PlannerConfig(), deadline_s=120.0)
    assert sol.status == "solved"
    assert seen.names == []


# --- the deadline inside the compiled search -------------------------------------------------


def test_stop_flag_is_set_at_its_deadline():
    from planner.search.stop import NEVER, stop_flag

    assert stop_flag(math.inf) is NEVER and NEVER[0] == 0
    assert stop_flag(time.perf_counter() - 1.0)[0] == 1  # passed already
    deadline = time.perf_counter() + 0.2
    flag = stop_flag(deadline)
    assert stop_flag(deadline) is flag  # one flag per deadline
    assert flag[0] == 0
    t_end = time.perf_counter() + 30.0  # generous: a loaded machine
    while flag[0] == 0 and time.perf_counter() < t_end:
        time.sleep(0.01)
    assert flag[0] == 1
    assert time.perf_counter() >= deadline


def _long_search_problem(n: int = 100, sweepers: int = 100, duration_s: float = 6000.0):
    """A lattice of n x n points 0.25 m apart, ``sweepers`` UAVs flying to and fro along its rows
    for ``duration_s`` (tens of thousands of segments near every move), and one UAV standing on
    the goal for ever: no path can end there, so the search ends only when its state space is
    exhausted (the default: about 10 000 expansions, 8 s on 2 loaded cores), or at its deadline."""
    from planner.graph.roadmap import Roadmap
    from planner.search.spacetime import SegmentSet

    spacing = 0.25
    idx = np.arange(n * n).reshape(n, n)
    edges = np.concatenate([np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()]),
                            np.column_stack([idx[:-1, :].ravel(), idx[1:, :].ravel()])])
    ys, xs = np.divmod(np.arange(n * n), n)
    points = np.column_stack([xs * spacing, ys * spacing]).astype(float)
    roadmap = Roadmap(points, edges, key="startup-test")
    width = (n - 1) * spacing
    items = []
    for k in range(sweepers):
        y = (k + 0.5) * width / sweepers
        legs = int(duration_s / width)
        t = np.arange(legs + 1) * width + 5.0 + 0.37 * k  # 1 m/s, staggered, none near the start at 0 s
        x = np.where(np.arange(legs + 1) % 2 == 0, 0.0, width)
        items.append((k, t, np.column_stack([x, np.full(legs + 1, y)]), 0.0, float(t[-1])))
    goal = int(idx[n - 1, n - 1])
    items.append((sweepers, np.array([0.0]), points[goal:goal + 1], 0.0, 1e7))
    return roadmap, SegmentSet.from_trajectories(items), int(idx[0, 0]), goal


def test_compiled_search_stops_at_its_deadline():
    """A compiled SIPP search that would run for a long time, given a deadline, ends with the
    TIME status soon after it (the watchdog's stop flag, read every few expansions inside the
    kernel); "soon" is only asserted generously (a loaded machine)."""
    from planner.search.lowlevel import LowLevel, SearchEnd, SearchLimits

    roadmap, obstacles, start, goal = _long_search_problem()
    low = LowLevel(1.0, 0.5, SearchLimits(max_expansions=10 ** 9, deadline=math.inf, wait_s=0.5))
    low.search(roadmap, start, goal, obstacles, max_expansions=1)  # build the compiled roadmap first
    assert low.last_reason == SearchEnd.EXPANSIONS
    low.expansions = 0
    budget_s = 0.3
    t0 = time.perf_counter()
    low.limits.deadline = t0 + budget_s
    path = low.search(roadmap, start, goal, obstacles)
    elapsed = time.perf_counter() - t0
    assert path is None
    assert low.last_reason == SearchEnd.TIME, low.last_reason
    assert low.expansions > 0  # the kernel ran and was stopped inside, not before it began
    assert elapsed < budget_s + 20.0, f"returned {elapsed:.1f} s after its start for a {budget_s} s deadline"


def test_compiled_search_with_a_set_flag_stops_at_once():
    """The kernel reads the flag every ``STOP_EVERY`` expansions: already set, the search stops there."""
    from planner.search import sipp
    from planner.search.lowlevel import MAX_DEPARTURE_TRIES, NO_TAIL
    from planner.search.spacetime import FOREVER_S

    roadmap, obstacles, start, goal = _long_search_problem(n=30, sweepers=10, duration_s=300.0)
    cv = sipp.CompiledRoadmap(roadmap, 1.0)
    h = cv.h_seconds(goal)
    stop = np.ones(1, dtype=np.int64)
    status, n, _ = sipp.search(start, goal, 0.0, h, cv.ptr, cv.mv_to, cv.mv_dur, cv.pptr, cv.pieces, cv.box, cv.pos,
                               obstacles.table, 0.5, 0.5, 1e4, 10 ** 9, MAX_DEPARTURE_TRIES, FOREVER_S, NO_TAIL, 1.0,
                               stop, math.inf)
    assert status == sipp.TIME
    assert n == sipp.STOP_EVERY
    stop[0] = 0
    status, n, _ = sipp.search(start, goal, 0.0, h, cv.ptr, cv.mv_to, cv.mv_dur, cv.pptr, cv.pieces, cv.box, cv.pos,
                               obstacles.table, 0.5, 0.5, 1e4, 10 ** 9, MAX_DEPARTURE_TRIES, FOREVER_S, NO_TAIL, 1.0,
                               stop, math.inf)
    assert status == sipp.EXHAUSTED and n > sipp.STOP_EVERY  # the same search, not stopped: no path to a taken goal


# --- bad input files, said before the planner is imported ------------------------------------


def test_planner_plan_with_a_missing_map_says_so_at_once(tmp_path):
    missing = tmp_path / "no-such-map.yaml"
    heavy, p = _modules_after("import sys; from planner.cli import main; sys.exit(main(sys.argv[1:]))",
                              "plan", "--map", str(missing), "--task", str(TASK))
    assert p.returncode == 2
    lines = [x for x in p.stderr.splitlines() if x.strip() and not x.startswith("MODULES")]
    assert lines == [f"error: {missing}: cannot read the map file (No such file or directory)"], p.stderr
    assert "Traceback" not in p.stderr
    assert heavy == set(), f"a missing map imported {sorted(heavy)} first"


def test_planner_plan_with_a_malformed_task_says_so_at_once(tmp_path):
    task = tmp_path / "task.toml"
    task.write_text("d_min_m = [\n")
    heavy, p = _modules_after("import sys; from planner.cli import main; sys.exit(main(sys.argv[1:]))",
                              "plan", "--map", str(DATA / "scenario1.yaml"), "--task", str(task))
    assert p.returncode == 2
    assert f"error: {task}: not valid TOML" in p.stderr
    assert not heavy & {"numba", "scipy"}, f"a malformed task imported {sorted(heavy)} first"


@pytest.mark.parametrize("what", ["fleet", "map", "malformed map"])
def test_gcs_with_a_bad_input_file_says_so_at_once(tmp_path, what):
    """``gcs export`` (and every command that plans) reads the fleet file and checks its map
    before it imports the planner or connects to a vehicle."""
    fleet = tmp_path / "fleet.toml"
    text = (DATA / "scenario1_fleet.toml").read_text()
    bad_map = tmp_path / "map.yaml"
    if what == "fleet":
        fleet = tmp_path / "no-such-fleet.toml"
        named = f"{fleet}: cannot read the fleet file"
    elif what == "map":
        fleet.write_text(text.replace('map = "scenario1.yaml"', f'map = "{tmp_path / "no-such-map.yaml"}"'))
        named = f"{tmp_path / 'no-such-map.yaml'}: cannot read the map file"
    else:
        bad_map.write_text("image: scenario1.png\nresolution: 0.05\n")  # no origin
        fleet.write_text(text.replace('map = "scenario1.yaml"', f'map = "{bad_map}"'))
        named = f"{bad_map}: origin: required key is missing"
    heavy, p = _modules_after("import sys; from gcs.cli import main; sys.exit(main(sys.argv[1:]))",
                              "export", "--fleet", str(fleet), "--out", str(tmp_path / "out"))
    assert p.returncode == 2, p.stderr
    assert f"error: {named}" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert not heavy & {"numba", "scipy", "cv2", "gcs.operations"}, f"a bad {what} imported {sorted(heavy)} first"
