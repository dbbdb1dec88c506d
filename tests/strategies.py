"""Hypothesis strategies shared by the geometry tests."""
from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from planner.solution import TimedPath


@st.composite
def timed_paths(draw, max_points: int = 12, max_step_m: float = 20.0, max_wait_s: float = 5.0,
                min_speed_m_s: float = 0.3, name: str = "uav1"):
    """A timed path from the origin: straight legs at speeds up to 1 m/s, with waits between."""
    n = draw(st.integers(2, max_points))
    pts, ts = [np.zeros(2)], [0.0]
    for _ in range(n - 1):
        if draw(st.booleans()) and len(pts) > 1:
            ts.append(ts[-1] + draw(st.floats(0.1, max_wait_s)))  # a wait
            pts.append(pts[-1])
        else:
            step = np.array([draw(st.floats(-max_step_m, max_step_m)), draw(st.floats(-max_step_m, max_step_m))])
            length = float(np.hypot(*step))
            if length < 0.05:
                continue
            ts.append(ts[-1] + length / draw(st.floats(min_speed_m_s, 1.0)))
            pts.append(pts[-1] + step)
    return TimedPath(name, np.array(ts), np.array(pts))
