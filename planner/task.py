"""A planning task: the UAVs, their starts and goals, separation and speed (``task.toml``)."""
from __future__ import annotations

import collections
import difflib
import math
import numbers
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import TaskError
from .files import TEXT_CAP_BYTES, UnreadableFile, read_capped

# sane bounds of a task's numbers (speed is > its lower bound, the others >=)
TASK_RANGES = {"d_min_m": (0.0, 100.0), "speed_m_s": (0.0, 100.0), "uav_radius_m": (0.0, 10.0)}
SPACING_ROWS = 256  # rows of the pairwise distance matrix checked at a time (memory: 256 x M)


#: a UAV's name is a plain identifier: it names files (uav1.plan), folders and log lines, so no
#: path separators, dots, spaces or control characters; at most 64 characters
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
NAME_RULE = "letters, digits, '-' and '_' (starting with a letter or digit, at most 64)"


def name_problem(name) -> str | None:
    """Why a UAV or vehicle name cannot be used, or None for a good one."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        return f"must be a plain name of {NAME_RULE}, got {name!r}"[:200]
    return None


def bodies_overlap_message(d_min_m: float, uav_radius_m: float, n_uavs: int) -> str | None:
    """Why a separation lets two UAV bodies overlap (centres d_min apart, each of the radius), or
    None: with two or more UAVs d_min must be at least twice the radius."""
    if n_uavs > 1 and d_min_m < 2 * uav_radius_m:
        return (f"{d_min_m:g} m is less than twice uav_radius_m ({uav_radius_m:g} m): two UAVs d_min apart "
                f"would overlap; d_min_m is between centres")
    return None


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
    #: how much of ``uav_radius_m`` is a margin the caller added beyond the vehicle's own radius
    #: (a ground station plans with radius + obstacle margin): only for messages, which then name
    #: the two apart
    obstacle_margin_m: float = 0.0

    def __post_init__(self) -> None:
        for key, (lo, hi) in TASK_RANGES.items():
            value = getattr(self, key)
            if not is_number(value):
                raise TaskError(f"{self.source}: {key}: must be a finite number, got {value!r}")
            if not (lo < value <= hi if key == "speed_m_s" else lo <= value <= hi):
                bounds = f"> {lo} and <= {hi}" if key == "speed_m_s" else f"between {lo} and {hi}"
                raise TaskError(f"{self.source}: {key}: must be {bounds}, got {value!r}")
        if not self.uavs:
            raise TaskError(f"{self.source}: the task has no UAVs (M = 0)")
        touching = bodies_overlap_message(self.d_min_m, self.uav_radius_m, len(self.uavs))
        if touching:
            raise TaskError(f"{self.source}: d_min_m: {touching}")
        for u in self.uavs:
            bad = name_problem(u.name)
            if bad:
                raise TaskError(f"{self.source}: uav.name: {bad}")
        counts = collections.Counter(u.name for u in self.uavs)
        dup = {n for n, c in counts.items() if c > 1}
        if dup:
            raise TaskError(f"{self.source}: uav.name: UAV names must be unique, repeated: {sorted(dup)}")
        for u in self.uavs:
            for what in ("start", "goal"):
                p = getattr(u, what)
                if len(p) != 2 or not all(is_number(v) for v in p):
                    raise TaskError(f"{self.source}: UAV {u.name!r}: {what}: must be two finite numbers, got {p!r}")
        self._check_spacing("start")
        self._check_spacing("goal")

    def _check_spacing(self, what: str) -> None:
        """The first pair (i < j, in that order) of starts (or goals) closer than d_min; the
        distances of a block of rows at a time (a Python loop over the pairs took 3 s for 500 UAVs)."""
        pts = np.array([getattr(u, what) for u in self.uavs], dtype=float).reshape(-1, 2)
        n = len(pts)
        for i0 in range(0, n, SPACING_ROWS):
            rows = pts[i0:i0 + SPACING_ROWS]
            d = np.hypot(rows[:, None, 0] - pts[None, :, 0], rows[:, None, 1] - pts[None, :, 1])
            close = (d < self.d_min_m) & (np.arange(n)[None, :] > np.arange(i0, i0 + len(rows))[:, None])
            if close.any():
                r, j = np.unravel_index(int(np.argmax(close)), close.shape)  # row-major: the loop's order
                a, b = self.uavs[i0 + r].name, self.uavs[j].name
                raise TaskError(f"{self.source}: {what}s of UAV {a!r} and UAV {b!r} are {float(d[r, j]):.3f} m "
                                f"apart, closer than d_min_m = {self.d_min_m}")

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


TASK_KEYS = ("d_min_m", "speed_m_s", "uav_radius_m", "land_at_goal", "uav")
UAV_KEYS = ("name", "start", "goal")


def unknown_key_message(key: str, known) -> str:
    """'unknown key' with the closest known key as a hint (a typo such as ``d_mni_m``)."""
    close = difflib.get_close_matches(str(key), list(known), n=1)
    hint = f"did you mean {close[0]!r}?" if close else f"known keys: {', '.join(sorted(known))}"
    return f"unknown key; {hint}"


def is_number(v) -> bool:
    """A finite real number; a bool is not a number (TOML ``true`` is not 1)."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)


def _point(v, where: str) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(is_number(c) for c in v)):
        raise TaskError(f"{where} must be [x, y], two finite numbers in metres, got {v!r}")
    return float(v[0]), float(v[1])


def task_from_mapping(data: dict, source: str) -> Task:
    """A task from parsed TOML (the ``task.toml`` layout of DESIGN.md), every key checked."""
    for key in data:
        if key not in TASK_KEYS:
            raise TaskError(f"{source}: {key}: {unknown_key_message(key, TASK_KEYS)}")
    uavs = data.get("uav")
    if uavs is None or uavs == []:
        raise TaskError(f"{source}: uav: no [[uav]] entries (M = 0)")
    if not isinstance(uavs, list) or not all(isinstance(u, dict) for u in uavs):
        raise TaskError(f"{source}: uav: must be [[uav]] tables with name, start and goal, got {uavs!r}"[:300])
    out = []
    for i, u in enumerate(uavs):
        for key in u:
            if key not in UAV_KEYS:
                raise TaskError(f"{source}: uav[{i}].{key}: {unknown_key_message(key, UAV_KEYS)}")
        name = u.get("name", f"uav{i + 1}")
        bad = name_problem(name)
        if bad:
            raise TaskError(f"{source}: uav[{i}].name: {bad}")
        for key in ("start", "goal"):
            if key not in u:
                raise TaskError(f"{source}: uav[{i}] {name!r}: {key}: required key is missing")
        start = _point(u["start"], f"{source}: uav[{i}] {name!r}: start:")
        goal = _point(u["goal"], f"{source}: uav[{i}] {name!r}: goal:")
        out.append(UavTask(name, start, goal))
    kw = {}
    for key in ("d_min_m", "speed_m_s", "uav_radius_m"):
        if key in data:
            if not is_number(data[key]):
                raise TaskError(f"{source}: {key}: must be a finite number, got {data[key]!r}")
            kw[key] = float(data[key])
    if "land_at_goal" in data:
        if not isinstance(data["land_at_goal"], bool):
            raise TaskError(f"{source}: land_at_goal: must be true or false, got {data['land_at_goal']!r}")
        kw["land_at_goal"] = data["land_at_goal"]
    return Task(tuple(out), source=source, **kw)


def load_task(path) -> Task:
    """Read and validate a ``task.toml``; errors name the file, the UAV and the key."""
    path = Path(path)
    try:
        data = tomllib.loads(read_capped(path, TEXT_CAP_BYTES, "task file").decode("utf-8"))
    except UnreadableFile as exc:
        raise TaskError(f"{path}: cannot read the task file ({exc.why})") from None
    except UnicodeDecodeError:
        raise TaskError(f"{path}: not valid TOML: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from None
    return task_from_mapping(data, str(path))
