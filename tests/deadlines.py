"""What a planning deadline promises, for the tests that plan against one.

``plan(..., deadline_s)`` returns by the deadline plus the one step it cannot interrupt, with
status ``solved`` (a plan the verifier accepts) or ``timeout`` (``the time limit ran out during
<stage>``). It does not promise that a machine solves in time: a test that plans against a
deadline asserts the status and the time, and judges a plan only when there is one. What a test
counts of the work done by the deadline (rounds, straightened paths) depends on how fast the
machine ran and is not asserted exactly.

``SLACK_S``: the step the planner cannot interrupt, on a loaded machine. Measured beside two
CPU-bound processes (``python -m gcs.bench.load --procs 2``) with two planners at once and
other work, load average 7-9 on 2 cores: at most 0.64 s past a 2 s deadline (the stages
between the shortcut paths and the first search do not look at the clock).
"""
from __future__ import annotations

SLACK_S = 1.0


def kept(sol, deadline_s: float, grid=None, task=None, wall_s: float | None = None) -> bool:
    """Assert what the deadline promises of ``sol`` (time, status, a timeout that says so, a
    solved plan that ``grid`` and ``task`` verify, when given); True when it is solved."""
    from planner.verify import verify

    assert sol.planning_time_s <= deadline_s + SLACK_S, \
        f"planning took {sol.planning_time_s:.2f} s for a {deadline_s:g} s deadline"
    if wall_s is not None:
        assert wall_s <= deadline_s + SLACK_S, f"plan() returned after {wall_s:.2f} s for a {deadline_s:g} s deadline"
    assert sol.status in ("solved", "timeout"), f"{sol.status}: {sol.message}"
    if sol.status == "timeout":
        assert sol.stats.get("ran_out") == "time" and "time limit ran out" in sol.message, sol.message
        return False
    if grid is not None:
        assert verify(grid, task, sol).ok
    return True
