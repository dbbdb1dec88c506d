"""The paper's tasks on a map, and seeded random tasks: start/goal sets for tests and benchmarks."""
from __future__ import annotations

import numpy as np

from .graph.environment import Environment
from .task import Task


def _free(env: Environment, p, margin: float) -> bool:
    return bool(env.grid.contains(np.asarray(p)) and env.field.radius_at(np.asarray(p)) >= margin)


def nearest_free(env: Environment, p, margin: float = 0.1, max_r: float = 3.0) -> np.ndarray:
    """The free point nearest to p (searching rings of 0.05 m), with at least ``margin`` clearance."""
    p = np.asarray(p, dtype=float)
    if _free(env, p, margin):
        return p
    for r in np.arange(0.05, max_r, 0.05):
        for a in np.linspace(0, 2 * np.pi, max(8, int(2 * np.pi * r / 0.05)), endpoint=False):
            q = p + r * np.array([np.cos(a), np.sin(a)])
            if _free(env, q, margin):
                return q
    raise ValueError(f"no free point near {p}")


def swap_task(env: Environment, n_pairs: int, **kw) -> Task:
    """The paper's 2- and 4-UAV tasks: pairs starting at points symmetric about the centre and
    flying to each other's start (pair k on the diagonal k)."""
    x0, y0, x1, y1 = env.grid.bounds_m
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    half = min(x1 - x0, y1 - y0) / 2
    starts, goals = [], []
    for k in range(n_pairs):
        ang = np.pi / 4 + k * np.pi / 2 / max(n_pairs, 1)
        off = 0.85 * half * np.array([np.cos(ang), np.sin(ang)]) * np.sqrt(2) * 0.7
        a = nearest_free(env, c + off, 0.25)
        b = nearest_free(env, c - off, 0.25)
        starts += [a, b]
        goals += [b, a]
    return Task.from_points(starts, goals, **kw)


def edge_task(env: Environment, n: int = 8, **kw) -> Task:
    """The paper's 8-UAV task: UAVs spread along the map edges fly to the opposite side."""
    x0, y0, x1, y1 = env.grid.bounds_m
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    half = np.array([(x1 - x0) / 2, (y1 - y0) / 2]) * 0.9
    starts, goals = [], []
    for k in range(n):
        ang = 2 * np.pi * k / n + np.pi / n
        d = np.array([np.cos(ang), np.sin(ang)])
        edge = c + d * half / np.abs(d).max()
        starts.append(nearest_free(env, edge, 0.25))
    for k in range(n):
        goals.append(starts[(k + n // 2) % n])
    return Task.from_points(starts, goals, **kw)


def random_task(env: Environment, n: int, seed: int, d_min_m: float = 0.5, margin: float = 0.2, **kw) -> Task:
    """n UAVs with seeded random free starts and goals, pairwise at least 2 d_min apart."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = env.grid.bounds_m
    comp = env.lrcg.components()
    main = np.bincount(comp).argmax() if len(comp) else 0
    pts_main = np.array([p for p, k in zip(env.lrcg.points, comp) if k == main])

    def draw(existing):
        for _ in range(10000):
            p = rng.uniform([x0, y0], [x1, y1])
            if not _free(env, p, margin):
                continue
            if existing and np.min(np.hypot(*(np.array(existing) - p).T)) < 2 * d_min_m:
                continue
            # stay in the largest free region so that every goal is reachable
            near = np.argmin(np.hypot(*(pts_main - p).T))
            if np.hypot(*(pts_main[near] - p)) > 4.0:
                continue
            return p
        raise ValueError("map too crowded for the random task")

    starts, goals = [], []
    for _ in range(n):
        starts.append(draw(starts))
    for _ in range(n):
        goals.append(draw(goals))
    return Task.from_points(starts, goals, d_min_m=d_min_m, **kw)
