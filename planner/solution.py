"""Timed paths and solutions, and the ``solution.json`` file format (version 1)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PlannerError
from .mapio import atomic_write_bytes

SOLVED, NO_SOLUTION, TIMEOUT = "solved", "no_solution", "timeout"
STATUSES = (SOLVED, NO_SOLUTION, TIMEOUT)


@dataclass(frozen=True, eq=False)
class TimedPath:
    """A piecewise-linear trajectory (paper eq. 6-8): position xy_m[k] at time t_s[k].

    Times strictly increase; a wait is two equal points. After the last time the UAV stays at
    the last point.
    """

    name: str
    t_s: np.ndarray
    xy_m: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float).reshape(-1)
        xy = np.asarray(self.xy_m, dtype=float).reshape(-1, 2)
        if len(t) != len(xy) or len(t) == 0:
            raise PlannerError(f"path of {self.name!r}: {len(t)} times for {len(xy)} points")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "xy_m", xy)

    @property
    def arrival_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def length_m(self) -> float:
        return float(np.hypot(*np.diff(self.xy_m, axis=0).T).sum()) if len(self.t_s) > 1 else 0.0

    def position(self, t) -> np.ndarray:
        """Position at time(s) t (held at the ends)."""
        t = np.asarray(t, dtype=float)
        return np.stack([np.interp(t, self.t_s, self.xy_m[:, 0]), np.interp(t, self.t_s, self.xy_m[:, 1])], axis=-1)

    def simplified(self, tol: float = 1e-9) -> "TimedPath":
        """Drop breakpoints where the motion neither turns nor changes speed, and repeated times."""
        t, xy = self.t_s, self.xy_m
        keep = [0]
        for k in range(1, len(t) - 1):
            i = keep[-1]
            if t[k] - t[i] <= tol:
                continue
            v1 = (xy[k] - xy[i]) / (t[k] - t[i])
            v2 = (xy[k + 1] - xy[k]) / max(t[k + 1] - t[k], tol)
            if np.abs(v1 - v2).max() > 1e-7:
                keep.append(k)
        if len(t) > 1:
            if t[-1] - t[keep[-1]] > tol:
                keep.append(len(t) - 1)
            else:
                keep[-1] = len(t) - 1
        return TimedPath(self.name, t[keep], xy[keep])


def merge_straight(path: TimedPath, tol_m: float = 0.01, speed_m_s: float = 1.0) -> TimedPath:
    """Drop breakpoints that lie within ``tol_m`` of the straight, constant-speed motion between
    their neighbours (Douglas-Peucker in space-time, time scaled by ``speed_m_s``): a planned
    path that follows many small channel discs would otherwise become dozens of waypoints, and
    every waypoint costs a real copter time. Positions and times move by at most tol_m (and
    tol_m / speed)."""
    t, xy = path.t_s, path.xy_m
    if len(t) < 3:
        return path
    pts = np.column_stack([xy, t * speed_m_s])
    keep = np.zeros(len(t), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(t) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = pts[b] - pts[a]
        rel = pts[a + 1:b] - pts[a]
        u = np.clip(rel @ seg / max(float(seg @ seg), 1e-18), 0.0, 1.0)
        dist = np.linalg.norm(rel - u[:, None] * seg, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tol_m:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return TimedPath(path.name, t[keep], xy[keep])


@dataclass
class Solution:
    """What ``plan`` returns: a status, one timed path per UAV, cost and statistics."""

    status: str
    paths: list[TimedPath] = field(default_factory=list)
    planning_time_s: float = 0.0
    stats: dict = field(default_factory=dict)
    planner: str = "lrcg"
    message: str = ""

    @property
    def sum_of_arrival_times_s(self) -> float:
        return float(sum(p.arrival_s for p in self.paths))

    def to_json(self, task) -> dict:
        out = {"format": "lrcg-solution", "version": 1, "status": self.status, "planner": self.planner,
               "d_min_m": task.d_min_m, "speed_m_s": task.speed_m_s, "uav_radius_m": task.uav_radius_m,
               "planning_time_s": round(self.planning_time_s, 6), "stats": _plain(self.stats)}
        if self.message:
            out["message"] = self.message
        if self.paths:
            out["sum_of_arrival_times_s"] = round(self.sum_of_arrival_times_s, 6)
            out["paths"] = [{"name": p.name, "t_s": p.t_s.tolist(), "xy_m": p.xy_m.tolist()} for p in self.paths]
        return out

    def save(self, path, task) -> None:
        atomic_write_bytes(Path(path), json.dumps(self.to_json(task), indent=1).encode())


def _plain(obj):
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    return obj


def load_solution(path) -> Solution:
    """Read a ``solution.json`` (format lrcg-solution, version 1)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise PlannerError(f"{path}: cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise PlannerError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict) or data.get("format") != "lrcg-solution":
        raise PlannerError(f"{path}: format: expected 'lrcg-solution'")
    if data.get("version") != 1:
        raise PlannerError(f"{path}: version: expected 1, got {data.get('version')!r}")
    if data.get("status") not in STATUSES:
        raise PlannerError(f"{path}: status: expected one of {STATUSES}, got {data.get('status')!r}")
    paths = []
    for i, p in enumerate(data.get("paths", [])):
        try:
            paths.append(TimedPath(str(p["name"]), p["t_s"], p["xy_m"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise PlannerError(f"{path}: paths[{i}]: expected name, t_s and xy_m ({exc})") from None
    return Solution(data["status"], paths, float(data.get("planning_time_s", 0.0)), data.get("stats", {}),
                    data.get("planner", "lrcg"))
