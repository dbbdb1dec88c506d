"""Anytime improvement of a found plan (issue 12): large-neighbourhood search until the deadline.

Not in the paper. Once LRCG-HCBS (and CDPS) have a conflict-free plan, each round takes a small
neighbourhood of UAVs, the most delayed one (arrival time over its shortcut path's time) and
others picked at random among those whose paths come near it, removes their paths and plans
them again one after another, in a random order, in the LRCG view the plan was found in
(refinement kept) and on the free-space lattice (the earlier arrival kept, as in the
prioritised fallback), each against all the other UAVs' paths; CDPS then polishes each new path.
The new paths replace the old ones only when every UAV found one and the sum of arrival times
went down, so the plan held is always conflict-free (and is judged again by the conflict check
of the search before it is kept). Rounds go on until the deadline; ``stats`` gets the first
and final sum and how many rounds improved it.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ..solution import TimedPath
from .cdps import optimise_path, seed_paths
from .lowlevel import SearchLimits
from .spacetime import FOREVER_S, SegmentSet
from .stkernels import trajectories_clear

log = logging.getLogger(__name__)

NEIGHBOURHOOD = 4  # UAVs replanned per round
MARGIN_S = 0.05  # a round is not started this close to the deadline


def _free_time_s(p: TimedPath, own_s: float, speed: float) -> float:
    """A lower estimate of the UAV's own time: its shortcut path flown at full speed
    (``Hcbs.free_s``), or without one the straight line."""
    if own_s > 0:
        return own_s
    return float(np.hypot(*(p.xy_m[-1] - p.xy_m[0]))) / speed


def _near(a: TimedPath, b: TimedPath, reach: float) -> bool:
    lo_a, hi_a = a.xy_m.min(axis=0), a.xy_m.max(axis=0)
    lo_b, hi_b = b.xy_m.min(axis=0), b.xy_m.max(axis=0)
    return bool(np.all(lo_a - reach <= hi_b) and np.all(lo_b - reach <= hi_a))


def improve(paths: list[TimedPath], search, result, field_, task, config, seeds: list, deadline: float,
            stats: dict, max_rounds: int | None = None) -> list[TimedPath]:
    """The best plan found by deadline (or after ``max_rounds`` rounds), starting from ``paths``
    (see the module docstring)."""
    paths = list(paths)
    n = len(paths)
    rng = np.random.default_rng(config.seed + 7)
    view = result.view if result.view is not None else search.root_view
    first = float(sum(p.arrival_s for p in paths))
    stats["anytime_first_cost_s"] = first
    rounds = better = 0
    limits = SearchLimits(config.max_expansions, deadline, config.wait_s)
    forever = (lambda p: p.arrival_s) if task.land_at_goal else (lambda p: FOREVER_S)
    free = [_free_time_s(p, f, task.speed_m_s) for p, f in zip(paths, search.free_s)]
    tabu: dict[int, int] = {}
    while n > 0 and time.perf_counter() < deadline - MARGIN_S and (max_rounds is None or rounds < max_rounds):
        rounds += 1
        delay = np.array([p.arrival_s - f for p, f in zip(paths, free)])
        if delay.max() <= 1e-6:
            break  # every UAV flies its shortcut path without waiting: nothing left to gain
        resting = np.array([tabu.get(i, 0) > rounds for i in range(n)])
        if (delay[~resting] <= 1e-6).all():
            tabu.clear()  # only UAVs that just failed are delayed: try them again (new neighbours, order)
        else:
            delay = np.where(resting, -np.inf, delay)
        # the most delayed UAV (or, every other round, one drawn by delay) and some of its neighbours
        if rounds % 2 and delay.max() > 0:
            lead = int(np.argmax(delay))
        else:
            w = np.clip(delay, 0, None)
            lead = int(rng.choice(n, p=w / w.sum())) if w.sum() > 0 else int(np.argmax(delay))
        near = [j for j in range(n) if j != lead and _near(paths[lead], paths[j], task.d_min_m)]
        k = min(NEIGHBOURHOOD - 1, len(near))
        group = [lead] + [int(j) for j in rng.choice(near, size=k, replace=False)] if k else [lead]
        rng.shuffle(group)
        trial = list(paths)
        for i in group:
            trial[i] = None
        ok = True
        for i in group:
            if time.perf_counter() > deadline:
                ok = False
                break
            waiting = [paths[j] if trial[j] is None and j != i else None for j in range(n)]
            r = search.plan_against(view, i, (), trial, waiting, config.repair_expansions, lattice=True)
            if r is None:
                ok = False
                break
            cand = r[1]
            others = SegmentSet.from_trajectories([(j, p.t_s, p.xy_m, 0.0, forever(p))
                                                   for j, p in enumerate(trial) if p is not None and j != i])
            for seed in [cand] + seed_paths(cand.name, seeds[i]):
                polished = optimise_path(seed, field_, others, task.speed_m_s, task.d_min_m,
                                         config.cdps_layer_points, config.chord_margin, limits)
                if polished is not None and polished.arrival_s < cand.arrival_s - 1e-9:
                    cand = polished
            trial[i] = cand
        if ok and sum(p.arrival_s for p in trial) < sum(p.arrival_s for p in paths) - 1e-6 \
                and _conflict_free(trial, group, task):
            paths = trial
            better += 1
        else:
            tabu[lead] = rounds + 3  # let others lead for a few rounds
    stats["anytime_rounds"] = rounds
    stats["anytime_improved_rounds"] = better
    stats["anytime_final_cost_s"] = float(sum(p.arrival_s for p in paths))
    log.info("anytime: %d rounds, %d improved, sum of arrival times %.2f -> %.2f s", rounds, better, first,
             stats["anytime_final_cost_s"])
    return paths


def _conflict_free(paths: list[TimedPath], changed: list[int], task) -> bool:
    """Whether the changed paths keep d_min from every other path (compiled pre-filter; the
    search planned them so, this guards the bookkeeping)."""
    t_to = -1.0
    for i in changed:
        for j in range(len(paths)):
            if j == i:
                continue
            if task.land_at_goal:
                t_to = min(paths[i].arrival_s, paths[j].arrival_s)
            if not trajectories_clear(paths[i].t_s, paths[i].xy_m, paths[j].t_s, paths[j].xy_m, task.d_min_m, t_to):
                return False
    return True
