"""Anytime improvement of a found plan (issue 12): large-neighbourhood search until the deadline.

Not in the paper. Once LRCG-HCBS (and CDPS) have a conflict-free plan, each round takes a small
neighbourhood of UAVs (``_neighbourhood``): the most delayed one (arrival time over its shortcut
path's time; every other round one drawn by delay), the lead, and those whose paths cross its
ideal flight (its shortcut path at full speed from t = 0), then others whose paths come near
it. It removes their paths and plans them again one after another, the lead first, the others
in a random order (``_replan``): CDPS on the shortcut seeds, else the LRCG view the plan was
found in (refinement kept) and the free-space lattice (the earlier arrival kept, as in the
prioritised fallback), each against all the other UAVs' paths. A round is given up as soon as
its new paths, with the others' own shortest times, can no longer beat the paths they replace.
The new paths replace the old ones only when every UAV found one and the sum of arrival times
went down, so the plan held is always conflict-free (and is judged again by the conflict check
of the search before it is kept). A round that would replan the same UAVs in the same order as a
round that already failed on the plan held is counted but not run: the searches are
deterministic, so it would fail the same way (small fleets draw few different neighbourhoods);
``REPEATS_TO_STOP`` such rounds in a row end the search, anytime mode included.
Rounds go on until the deadline; ``stats`` gets the first and final sum, how many rounds improved
it and how many were such repeats.

Measured on the fleet-scale bench (32 UAVs, instances 0-3, 5 s): the neighbourhood of UAVs near
the lead, in a random order, reached a mean 1.157 of the bound; with the blockers of its ideal
flight first and the lead replanned first, 1.139 (the round that can no longer win given up
early and the seeds polished before any search: 1.139, in 20-40 % more rounds).
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ..solution import TimedPath
from .stkernels import trajectories_clear

log = logging.getLogger(__name__)

NEIGHBOURHOOD = 4  # UAVs replanned per round
SKIP_REPEATS = True  # skip a round that failed already on the plan held (``improve``); tests turn it off
#: this many skipped rounds in a row end the search: the draws keep giving neighbourhoods that
#: failed on this plan (an anytime search of a small fleet would spin through them to its deadline)
REPEATS_TO_STOP = 100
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


def _ideal_path(p: TimedPath, seeds: list, speed: float) -> TimedPath:
    """The UAV's shortcut path (its first seed; else its current path's polyline) flown at full
    speed from t = 0: its flight if there were no other UAVs."""
    xy = np.asarray(seeds[0] if seeds else p.xy_m, dtype=float)
    steps = np.hypot(*np.diff(xy, axis=0).T)
    return TimedPath(p.name, np.concatenate([[0.0], np.cumsum(steps)]) / speed, xy)


def _neighbourhood(lead: int, paths: list[TimedPath], ideal: TimedPath, task, rng) -> list[int]:
    """The lead and up to ``NEIGHBOURHOOD - 1`` others: first those whose paths come within
    d_min of the lead's ideal flight (``_ideal_path``; they are why it is late), then others
    whose paths come near its own. The lead is replanned first, the others in a random order."""
    near = [j for j in range(len(paths)) if j != lead and _near(paths[lead], paths[j], task.d_min_m)]
    t_to = -1.0
    blockers = []
    for j in near:
        if task.land_at_goal:
            t_to = min(ideal.arrival_s, paths[j].arrival_s)
        if not trajectories_clear(ideal.t_s, ideal.xy_m, paths[j].t_s, paths[j].xy_m, task.d_min_m, t_to):
            blockers.append(j)
    k = min(NEIGHBOURHOOD - 1, len(blockers))
    picked = [int(j) for j in rng.choice(blockers, size=k, replace=False)] if k else []
    rest = [j for j in near if j not in picked]
    k = min(NEIGHBOURHOOD - 1 - len(picked), len(rest))
    if k > 0:
        picked += [int(j) for j in rng.choice(rest, size=k, replace=False)]
    rng.shuffle(picked)
    return [lead] + picked


def _replan(search, view, i: int, trial: list, waiting: list, free_s: float, budget: int,
            arrive_by: float) -> TimedPath | None:
    """UAV i's earliest path against the others of ``trial`` (and the ``waiting`` UAVs at their
    starts) arriving by ``arrive_by``, or None: CDPS on its shortcut seeds first
    (``Hcbs.polish``), since a seed flown without waiting leaves nothing shorter to find; else
    the better of that and the view and lattice searches (``Hcbs.plan_against``). The path a
    search finds is not polished again: on the fleet-scale bench (32 UAVs, 12 rounds) that CDPS
    ran on 60-120 lattice points and took 9 ms, and the plans were as short without it (1.1393
    against 1.1396 of the bound)."""
    obstacles = search.obstacles_for(i, (), trial, waiting)
    best = search.polish(i, None, obstacles, arrive_by=arrive_by) if search.polish is not None else None
    if best is not None and best.arrival_s <= free_s * (1 + 1e-3):
        return best
    by = arrive_by if best is None else min(arrive_by, best.arrival_s)
    r = search.plan_against(view, i, (), trial, waiting, budget, lattice=True, obstacles=obstacles, arrive_by=by)
    if r is not None and (best is None or r[1].arrival_s < best.arrival_s - 1e-9):
        return r[1]
    return best


def stalled(rounds_since_gain: int, spent_since_gain: float, stall_rounds: int | None, stall: tuple | None) -> bool:
    """The stopping rule of a bounded improvement (outside anytime mode): the stage stops once it
    stops finding gains, that is once ``stall_rounds`` rounds in a row found no better plan, or,
    with ``stall = (min_rounds, budget)``, once at least ``min_rounds`` rounds in a row found none
    and those rounds have spent ``budget`` low-level expansions
    (``PlannerConfig.improve_stall_share`` of the expansions the first plan took). The round count
    keeps cheap rounds of small fleets going (the paper's 8-UAV tasks gain after a gap of up to 7
    rounds); the work keeps a large fleet, whose rounds cost 0.1 s each, from paying a second or
    more for rounds that gain nothing (issue 26: at 32 UAVs the stage was 32 % of planning with
    no gain in 16 of 16 rounds). Work, not seconds: the rounds stay seeded and counted, so the
    plan is the same on every run and machine."""
    if stall_rounds is not None and rounds_since_gain >= stall_rounds:
        return True
    if stall is not None:
        min_rounds, budget = stall
        return rounds_since_gain >= min_rounds and spent_since_gain >= budget
    return False


def improve(paths: list[TimedPath], search, result, task, config, seeds: list, deadline: float,
            stats: dict, max_rounds: int | None = None, stall_rounds: int | None = None,
            stall: tuple[int, float] | None = None) -> list[TimedPath]:
    """The best plan found by deadline (or after ``max_rounds`` rounds, or once it stops finding
    gains: ``stalled`` with ``stall_rounds`` and ``stall``), starting from ``paths`` (see the
    module docstring)."""
    paths = list(paths)
    n = len(paths)
    rng = np.random.default_rng(config.seed + 7)
    view = result.view if result.view is not None else search.root_view
    first = float(sum(p.arrival_s for p in paths))
    stats["anytime_first_cost_s"] = first
    rounds = better = last_better = skipped = in_a_row = 0
    free = [_free_time_s(p, f, task.speed_m_s) for p, f in zip(paths, search.free_s)]
    tabu: dict[int, int] = {}
    ideal = [_ideal_path(p, s, task.speed_m_s) for p, s in zip(paths, seeds)]
    # the rounds that failed on the plan held now, as (lead, then the others in order): the same
    # searches against the same paths fail the same way (they are deterministic), so such a round
    # is counted and skipped, not run again. It leaves every plan as it was and the rounds as
    # many; it takes 6 of the 8 rounds of the paper's 2-UAV tasks, 5-9 of the 16 of its 4-UAV ones
    # (with the expansions each spent: a skipped round counts them again, as if it had run)
    failed: dict[tuple[int, ...], int] = {}
    spent = 0  # low-level expansions of the rounds since the last gain
    while n > 0 and time.perf_counter() < deadline - MARGIN_S and (max_rounds is None or rounds < max_rounds):
        if stalled(rounds - last_better, spent, stall_rounds, stall):
            stats["anytime_stopped"] = "no gain"
            break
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
        group = _neighbourhood(lead, paths, ideal[lead], task, rng)
        if SKIP_REPEATS and tuple(group) in failed:
            tabu[lead] = rounds + 3
            spent += failed[tuple(group)]
            skipped += 1
            in_a_row += 1
            if in_a_row >= REPEATS_TO_STOP:
                break
            continue
        in_a_row = 0
        before = search.low.expansions
        trial = list(paths)
        for i in group:
            trial[i] = None
        ok = True
        held_s = sum(paths[i].arrival_s for i in group)
        for k, i in enumerate(group):
            if time.perf_counter() > deadline:
                ok = False
                break
            waiting = [paths[j] if trial[j] is None and j != i else None for j in range(n)]
            # the arrival by which UAV i must arrive for the round to beat the paths it replaces,
            # the UAVs after it at their own shortest times (their shortcut paths': an estimate, a
            # lattice path can be a little shorter, so a round cut short could rarely have won)
            later_s = sum(free[j] for j in group[k + 1:])
            arrive_by = held_s - 1e-6 - sum(trial[j].arrival_s for j in group[:k]) - later_s
            trial[i] = _replan(search, view, i, trial, waiting, free[i], config.repair_expansions, arrive_by)
            if trial[i] is None or trial[i].arrival_s >= arrive_by:
                ok = False
                break
        if ok and sum(p.arrival_s for p in trial) < sum(p.arrival_s for p in paths) - 1e-6 \
                and _conflict_free(trial, group, task):
            paths = trial
            better += 1
            last_better = rounds
            spent = 0
            failed.clear()
        else:
            tabu[lead] = rounds + 3  # let others lead for a few rounds
            spent += search.low.expansions - before
            if time.perf_counter() <= deadline:  # not cut short by the deadline: it would fail again
                failed[tuple(group)] = search.low.expansions - before
    stats["anytime_rounds"] = rounds
    stats["anytime_improved_rounds"] = better
    stats["anytime_last_improved_round"] = last_better
    stats["anytime_repeated_rounds"] = skipped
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
