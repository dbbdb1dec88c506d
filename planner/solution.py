"""Timed paths and solutions, and the ``solution.json`` file format (version 1)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PlannerError
from .files import TEXT_CAP_BYTES, UnreadableFile, atomic_write_bytes, read_capped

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
        from .pathkernels import simplified_keep  # compiled: numba is imported only where paths are made

        keep = simplified_keep(self.t_s, self.xy_m, tol)
        return TimedPath(self.name, self.t_s[keep], self.xy_m[keep])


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


#: no flight lasts a day: a time beyond that (1e308) would be encoded as a crawl of 1e-307 m/s
MAX_PATH_TIME_S = 86400.0
SOLUTION_KEYS = ("format", "version", "status", "planner", "d_min_m", "speed_m_s", "uav_radius_m",
                 "planning_time_s", "stats", "message", "sum_of_arrival_times_s", "paths")
PATH_KEYS = ("name", "t_s", "xy_m")


def load_solution(path) -> Solution:
    """Read a ``solution.json`` (format lrcg-solution, version 1): unknown keys, wrong types and
    shapes, and repeated names are errors naming the file and the key."""
    from .task import is_number, name_problem, unknown_key_message

    path = Path(path)
    try:
        data = json.loads(read_capped(path, TEXT_CAP_BYTES, "solution file").decode("utf-8"))
    except UnreadableFile as exc:
        raise PlannerError(f"{path}: cannot read ({exc.why})") from None
    except UnicodeDecodeError:
        raise PlannerError(f"{path}: not valid JSON (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise PlannerError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise PlannerError(f"{path}: not valid JSON (nested too deeply)") from None
    if not isinstance(data, dict) or data.get("format") != "lrcg-solution":
        raise PlannerError(f"{path}: format: expected 'lrcg-solution'")
    for key in data:
        if key not in SOLUTION_KEYS:
            raise PlannerError(f"{path}: {key}: {unknown_key_message(key, SOLUTION_KEYS)}")
    if data.get("version") != 1 or isinstance(data.get("version"), bool):
        raise PlannerError(f"{path}: version: expected 1, got {data.get('version')!r}")
    if data.get("status") not in STATUSES:
        raise PlannerError(f"{path}: status: expected one of {STATUSES}, got {data.get('status')!r}")
    for key in ("d_min_m", "speed_m_s", "uav_radius_m", "planning_time_s", "sum_of_arrival_times_s"):
        if key in data and not (is_number(data[key]) and data[key] >= 0):
            raise PlannerError(f"{path}: {key}: must be a finite number >= 0, got {data[key]!r}")
    for key, kind in (("stats", dict), ("planner", str), ("message", str)):
        if key in data and not isinstance(data[key], kind):
            raise PlannerError(f"{path}: {key}: must be a {'table' if kind is dict else 'string'}, got {data[key]!r}")
    raw = data.get("paths", [])
    if not isinstance(raw, list):
        raise PlannerError(f"{path}: paths: must be a list of {{name, t_s, xy_m}}, got {raw!r}"[:300])
    paths, names = [], set()
    for i, p in enumerate(raw):
        where = f"{path}: paths[{i}]"
        if not isinstance(p, dict):
            raise PlannerError(f"{where}: must be {{name, t_s, xy_m}}, got {p!r}"[:300])
        for key in p:
            if key not in PATH_KEYS:
                raise PlannerError(f"{where}.{key}: {unknown_key_message(key, PATH_KEYS)}")
        for key in PATH_KEYS:
            if key not in p:
                raise PlannerError(f"{where}.{key}: required key is missing")
        name, t, xy = p["name"], p["t_s"], p["xy_m"]
        bad = name_problem(name)
        if bad:
            raise PlannerError(f"{where}.name: {bad}")
        if name in names:
            raise PlannerError(f"{where}.name: {name!r} repeats another path's name")
        names.add(name)
        if not (isinstance(t, list) and t and all(_is_float(v) for v in t)):
            raise PlannerError(f"{where} {name!r}: t_s: must be a non-empty list of numbers, got {t!r}"[:300])
        if any(math.isfinite(v) and abs(v) > MAX_PATH_TIME_S for v in t):
            raise PlannerError(f"{where} {name!r}: t_s: a time beyond {MAX_PATH_TIME_S:.0f} s (a day) is no flight, "
                               f"got {max(t, key=lambda v: abs(v) if math.isfinite(v) else 0)!r}")
        if not (isinstance(xy, list) and len(xy) == len(t) and all(
                isinstance(q, list) and len(q) == 2 and all(_is_float(v) for v in q) for q in xy)):
            raise PlannerError(f"{where} {name!r}: xy_m: must be {len(t)} points [x, y] (one per time), "
                               f"got {xy!r}"[:300])
        paths.append(TimedPath(name, t, xy))
    return Solution(data["status"], paths, float(data.get("planning_time_s", 0.0)), data.get("stats", {}),
                    data.get("planner", "lrcg"), data.get("message", ""))


def _is_float(v) -> bool:
    """A JSON number (NaN and infinities included: whoever uses the times judges them)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)
