"""A planning task: the UAVs, their starts and goals, separation and speed (``task.toml``)."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import TaskError


@dataclass(frozen=True)
class UavTask:
    """One UAV: a name, a start and a goal in the map frame (metres)."""

    name: str
    start: tuple[float, float]
    goal: tuple[float, float]


@dataclass(frozen=True)
class Task:
    """Everything a plan must honour (paper section 3). Lengths in metres, speeds in m/s."""

    uavs: tuple[UavTask, ...]
    d_min_m: float = 0.5
    speed_m_s: float = 1.0
    uav_radius_m: float = 0.15
    land_at_goal: bool = False  # if True a UAV stops occupying its goal once it has arrived
    source: str = "<task>"

    def __post_init__(self) -> None:
        for key in ("d_min_m", "speed_m_s", "uav_radius_m"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise TaskError(f"{self.source}: {key} must be a finite number, got {value!r}")
        if self.speed_m_s <= 0:
            raise TaskError(f"{self.source}: speed_m_s must be > 0, got {self.speed_m_s}")
        if self.d_min_m < 0 or self.uav_radius_m < 0:
            raise TaskError(f"{self.source}: d_min_m and uav_radius_m must be >= 0")
        if not self.uavs:
            raise TaskError(f"{self.source}: the task has no UAVs (M = 0)")
        names = [u.name for u in self.uavs]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise TaskError(f"{self.source}: UAV names must be unique, repeated: {sorted(dup)}")
        for u in self.uavs:
            for what in ("start", "goal"):
                p = getattr(u, what)
                if len(p) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in p):
                    raise TaskError(f"{self.source}: UAV {u.name!r}: {what} must be two finite numbers, got {p!r}")
        self._check_spacing("start")
        self._check_spacing("goal")

    def _check_spacing(self, what: str) -> None:
        pts = np.array([getattr(u, what) for u in self.uavs], dtype=float)
        for i in range(len(pts)):
            for j in range(i + 1, len(pts)):
                d = float(np.hypot(*(pts[i] - pts[j])))
                if d < self.d_min_m:
                    a, b = self.uavs[i].name, self.uavs[j].name
                    raise TaskError(f"{self.source}: {what}s of UAV {a!r} and UAV {b!r} are {d:.3f} m apart, "
                                    f"closer than d_min_m = {self.d_min_m}")

    @property
    def starts(self) -> np.ndarray:
        return np.array([u.start for u in self.uavs], dtype=float)

    @property
    def goals(self) -> np.ndarray:
        return np.array([u.goal for u in self.uavs], dtype=float)

    @classmethod
    def from_points(cls, starts, goals, names=None, **kw) -> "Task":
        names = names or [f"uav{i + 1}" for i in range(len(starts))]
        uavs = tuple(UavTask(n, (float(s[0]), float(s[1])), (float(g[0]), float(g[1])))
                     for n, s, g in zip(names, starts, goals))
        return cls(uavs, **kw)


def task_from_mapping(data: dict, source: str) -> Task:
    """A task from parsed TOML (the ``task.toml`` layout of DESIGN.md)."""
    uavs = data.get("uav")
    if not isinstance(uavs, list) or not uavs:
        raise TaskError(f"{source}: no [[uav]] entries (M = 0)")
    out = []
    for i, u in enumerate(uavs):
        name = u.get("name", f"uav{i + 1}")
        for key in ("start", "goal"):
            if key not in u:
                raise TaskError(f"{source}: UAV {name!r}: missing key {key!r}")
            v = u[key]
            if not (isinstance(v, list) and len(v) == 2 and all(isinstance(c, (int, float)) for c in v)):
                raise TaskError(f"{source}: UAV {name!r}: {key} must be [x, y] in metres, got {v!r}")
        out.append(UavTask(str(name), tuple(map(float, u["start"])), tuple(map(float, u["goal"]))))
    kw = {}
    for key in ("d_min_m", "speed_m_s", "uav_radius_m"):
        if key in data:
            if not isinstance(data[key], (int, float)):
                raise TaskError(f"{source}: {key} must be a number, got {data[key]!r}")
            kw[key] = float(data[key])
    if "land_at_goal" in data:
        kw["land_at_goal"] = bool(data["land_at_goal"])
    return Task(tuple(out), source=source, **kw)


def load_task(path) -> Task:
    """Read and validate a ``task.toml``; errors name the file, the UAV and the key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise TaskError(f"{path}: cannot read the task file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from None
    return task_from_mapping(data, str(path))
