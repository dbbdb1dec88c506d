"""The bounded CPU load of ``gcs.bench.load``: it burns, it stops, it cleans up; and a planning
deadline beside it is kept."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from gcs.bench.load import CpuLoad, cpu_load


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (not reaped yet) is dead for our purposes
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().split(")")[-1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def test_burners_use_the_cpu_in_a_group_of_their_own_and_are_gone_after_the_block():
    with cpu_load(procs=2, seconds=30) as load:
        pids = [c.pid for c in load.children]
        assert len(pids) == 2 and load.running == 2
        assert {os.getpgid(p) for p in pids} == {load.pgid} != os.getpgrp()
        # busy, not sleeping: each has used CPU time (how fast depends on what else runs)
        deadline = time.monotonic() + 30.0
        while not all(_cpu_seconds(p) >= 0.1 for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert all(_cpu_seconds(p) >= 0.1 for p in pids)
    assert not any(_alive(p) for p in pids)


def test_burners_are_killed_when_the_block_raises():
    load = CpuLoad(2, 30)
    with pytest.raises(RuntimeError):
        with load:
            pids = [c.pid for c in load.children]
            raise RuntimeError("the test failed")
    assert not any(_alive(p) for p in pids)


def test_a_burner_stops_by_itself_at_its_time_limit():
    with cpu_load(procs=1, seconds=0.5) as load:
        deadline = time.monotonic() + 10.0
        while load.running and time.monotonic() < deadline:
            time.sleep(0.05)
        assert load.running == 0


def test_a_burner_stops_when_its_parent_is_killed():
    # a parent that starts burners and is then killed with SIGKILL (nothing of it can clean up)
    code = ("import sys, time; from gcs.bench.load import CpuLoad; l = CpuLoad(1, 60).start(); "
            "print(l.children[0].pid, flush=True); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        burner = int(parent.stdout.readline())
        assert _alive(burner)
        parent.kill()
        parent.wait(5)
        deadline = time.monotonic() + 10.0
        while _alive(burner) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(burner)
    finally:
        parent.kill()
        parent.wait(5)


def test_the_command_runs_beside_the_load_and_its_exit_code_is_returned():
    out = subprocess.run([sys.executable, "-m", "gcs.bench.load", "--procs", "2", "--seconds", "20", "--",
                          sys.executable, "-c", "import sys; print('hello'); sys.exit(7)"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 7
    assert out.stdout == "hello\n"
    assert "2 CPU-bound process(es) for at most 20 s" in out.stderr and "the command exited 7" in out.stderr


def test_a_command_that_does_not_exist_is_named_with_exit_127():
    out = subprocess.run([sys.executable, "-m", "gcs.bench.load", "--procs", "1", "--seconds", "5", "--",
                          "no-such-command-here"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 127 and "no such command: no-such-command-here" in out.stderr


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        CpuLoad(-1, 5)
    with pytest.raises(ValueError):
        CpuLoad(1, 0)


@pytest.mark.slow
def test_a_planning_deadline_is_kept_beside_two_burners():
    """Two CPU-bound processes beside a 1 s anytime plan of 16 UAVs: the plan comes back by the
    deadline (plus the step it cannot interrupt) with a verified plan or a timeout that says so."""
    from planner.api import plan, warm_up
    from planner.bench.scale import Family, scale_task

    from .deadlines import kept

    warm_up()  # the kernels' load (or first compile) is not planning
    grid, env, _ = Family().get(1)
    task = scale_task(env, 16, seed=16001)
    with cpu_load(procs=2, seconds=60) as load:
        time.sleep(0.2)
        assert load.running == 2
        t0 = time.perf_counter()
        sol = plan(grid, task, deadline_s=1.0, env=env, anytime=True)
        wall = time.perf_counter() - t0
    kept(sol, 1.0, grid, task, wall_s=wall)
