"""Issue 26: a start or goal near a wall is planned from, or refused with the real limit named.

The planner joins a point to its graph only by segments its distance field certifies, and the
field's bound can be up to about a cell (5 cm) below the true clearance: a point within a cell of
the UAV radius from a wall can be free by the exact judge yet not certified. The refusal says so,
names the radius (and the obstacle margin in it, when the caller says how much), and gives the
largest radius the field certifies there; the tests hold the planner to that number.
"""
from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.api import plan
from planner.errors import TaskError
from planner.maps.grid import OccupancyGrid
from planner.task import Task
from planner.verify import verify


def racks() -> OccupancyGrid:
    """10 m x 6 m at 5 cm with one rack block from x 3-7 m, y 2-4 m."""
    occ = np.zeros((120, 200), dtype=bool)
    occ[40:80, 60:140] = True
    return OccupancyGrid(occ, 0.05)


GRID = racks()
START = (1.0, 5.5)


def goal_above_the_rack(gap_m: float, x: float = 5.0) -> tuple[float, float]:
    return (x, 4.0 + gap_m)


def test_a_goal_the_field_cannot_certify_names_the_largest_radius_it_can_and_that_radius_plans():
    goal = goal_above_the_rack(0.225)
    with pytest.raises(TaskError) as err:
        plan(GRID, Task.from_points([START], [goal], uav_radius_m=0.22), deadline_s=30)
    text = str(err.value)
    assert "0.225 m from the nearest obstacle" in text and "UAV radius 0.22 m" in text
    assert "distance field (0.05 m cells" in text
    most = float(re.search(r"only for a UAV radius under ([0-9.]+) m", text).group(1))
    assert 0.15 < most < 0.22
    task = Task.from_points([START], [goal], uav_radius_m=most - 0.005)
    sol = plan(GRID, task, deadline_s=30)
    assert sol.status == "solved" and verify(GRID, task, sol).ok


def test_the_radius_and_the_obstacle_margin_are_named_apart():
    goal = goal_above_the_rack(0.225)
    task = Task.from_points([START], [goal], uav_radius_m=0.25,
                            radius_parts=(("UAV radius", 0.15), ("obstacle margin", 0.1)))
    with pytest.raises(TaskError, match=r"in an obstacle once obstacles are inflated by 0\.25 m "
                                        r"\(the UAV radius 0\.15 m \+ obstacle margin 0\.1 m\): it is "
                                        r"0\.225 m from the nearest obstacle"):
        plan(GRID, task, deadline_s=30)


@settings(max_examples=20, deadline=None)
@given(gap=st.floats(0.0, 0.3), x=st.floats(3.2, 6.8), r=st.sampled_from([0.15, 0.2, 0.25]))
def test_a_goal_near_a_wall_is_planned_or_refused_with_the_limit(gap, x, r):
    """Planned when it is a cell clear beyond the radius; either way, never an unexplained refusal."""
    goal = goal_above_the_rack(gap, x)
    task = Task.from_points([START], [goal], uav_radius_m=r)
    try:
        sol = plan(GRID, task, deadline_s=30)
    except TaskError as exc:
        assert gap < r + 0.05 + 1e-9, f"a point {gap - r:.3f} m beyond the radius was refused: {exc}"
        assert "from the nearest obstacle" in str(exc)
        return
    assert sol.status == "solved" and verify(GRID, task, sol).ok
