"""The prioritised fallback of LRCG-HCBS (a departure from the paper, issue 12).

When the repair after the root's conflict-oriented refinement still leaves conflicts, every UAV
is planned one after another in the refined LRCG view, each against the UAVs planned before it
(as moving obstacles, standing at their goals afterwards) and against those not planned yet
standing at their starts (until their current paths leave them). The low level is the same SIPP on
the same view, so the paper's refinement stays a space the UAVs fly in; only the way the
constraint tree would resolve dozens of conflicts one pair at a time is replaced. Each UAV is
also planned on the free-space lattice, and the earlier of the two arrivals is kept
(``Hcbs.plan_against``; the module docstring of ``hcbs`` says why). Each path is polished by
CDPS (``Hcbs.polish``) as soon as it is planned, against the same obstacles, so the UAVs planned
later fly round the shorter paths, not the graph ones.

Order: the UAVs in no conflict first (they keep their paths), then the conflicted ones with
those whose goal the others pass later planned last (``Hcbs.repair_order``). A UAV that finds
no path within the budget is moved in front of the first UAV planned before it that is in its
way (``promoted``): when even with the arrived UAVs gone it finds no path, it is boxed in at its
start, and the first UAV whose path passes through its start is in its way; otherwise the first
that parks within d_min of the path it would fly then. When there is none it goes to the
front. From round ``DEMOTE_AFTER_ROUNDS`` on, the UAV in the way is moved to just after the
failed one instead (a demotion): promotions keep the plan short but, on a crowded map, go on
without end, while a demotion changes only the one UAV's place. When the order comes round to
one tried before, the UAVs after the kept prefix are shuffled (a seeded random restart).

A UAV not planned yet stands at its start until its current path leaves it (in the first
round; later rounds add ``hcbs.START_SLACK_S``, see ``FIRST_ROUND_SLACK_S``). The next round
keeps the paths of the UAVs before the first changed place (nothing they were planned against
changed) and, after it, every path of an earlier round that still keeps d_min
from the paths of this round planned before it (``_still_stands``): planning all 64 UAVs of a
crowded map again each round cost about two seconds. Up to ``fallback_rounds`` rounds.

Measured on the 64-UAV scale family (instances 0-15, 20 s): promotions only, 5/16 solved;
demotions from round 8 on, 11/16; from round 4 on, 12/16 (median 7.7 s, cost/bound 2.35
against 2.1); from round 2 on, 11/16. At 48 UAVs, rounds 4 and 8 give the same median cost.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

#: rounds of promotions before the UAV in the way is moved after the failed one instead: a
#: promotion keeps the plan short but, on a crowded map, can go on without end (64 UAVs on the
#: scale family); a demotion changes less of the order (only the UAV in the way is planned again)
#: and the blocker waits, which costs time at its goal
DEMOTE_AFTER_ROUNDS = 4
#: a demotion moves every UAV in the failed one's way (parked on its path, or passing through
#: its start), not only the first: see ``promoted``
DEMOTE_ALL = True
#: how long after its current path leaves its start a UAV not planned yet is taken to stand
#: there, in the first round (``hcbs.START_SLACK_S`` from the second round on): measured on the
#: scale bench with the lattice, a first round without slack solved 16/16 instances of 48 UAVs
#: in one round (cost/bound 1.35 against 1.41) and 8/8 of 64 (1.48 against 1.54, same rounds);
#: a plan that fails it falls back to the slack that keeps crowded fleets complete
FIRST_ROUND_SLACK_S = 0.0

from .ctnode import START_SLACK_S, CTNode

if TYPE_CHECKING:  # annotations only: hcbs imports this module when its search falls back to it
    from .hcbs import Hcbs


def initial_order(h: Hcbs, node: CTNode) -> list[int]:
    """A priority order in which no UAV parks in the way of one planned after it, as far as
    the current paths tell: i goes before j when j's goal lies within d_min of i's path
    (Kahn's topological order of that relation; on a cycle, the UAV with the fewest UAVs
    still to go before it is taken next). Ties: the current repair order."""
    n = len(node.timed)
    rank = {a: k for k, a in enumerate(h.repair_order(node.conflicts, node.timed))}
    r = h.d_min + 1e-6
    before: list[set[int]] = [set() for _ in range(n)]  # before[j]: UAVs that must precede j
    for i in range(n):
        for j in range(n):
            if i != j and _near_path(node.timed[i], node.timed[j].xy_m[-1], r):
                before[j].add(i)
    order: list[int] = []
    left = set(range(n))
    while left:
        ready = [j for j in left if not (before[j] & left)]
        pool = ready or left
        j = min(pool, key=lambda a: (len(before[a] & left), rank.get(a, -1), a))
        order.append(j)
        left.discard(j)
    return order


def plan_in_order(h: Hcbs, node: CTNode) -> CTNode | None:
    """A conflict-free node from prioritised planning with promotion, or None."""
    try:
        return _plan_in_order(h, node, START_SLACK_S)
    finally:
        h.start_slack_s = START_SLACK_S


def _plan_in_order(h: Hcbs, node: CTNode, later_slack_s: float) -> CTNode | None:
    n = len(node.timed)
    order = initial_order(h, node)
    if h.fallback_lanes > 1:  # every refinable edge refined: lanes to pass and wait beside each other
        base = node.view.base
        view = node.view.refine({e: h.fallback_lanes for e in base.refinable if e not in node.view.refined},
                                should_stop=lambda: time.perf_counter() > h.deadline)
        node = CTNode(view, node.constraints, node.paths, node.timed, node.conflicts, True)
    paths: list = [None] * n  # this round's paths, in the order planned
    timed: list = [None] * n
    last_paths: list = [None] * n  # the previous round's: kept where they still stand
    last_timed: list = [None] * n
    keep = 0  # the first ``keep`` UAVs of the order are where they were: their paths stand
    tried = {tuple(order)}
    for round_ in range(h.fallback_rounds):
        h.stats["fallback_rounds"] = round_ + 1
        h.start_slack_s = FIRST_ROUND_SLACK_S if round_ == 0 else later_slack_s
        paths, timed = [None] * n, [None] * n
        failed = None
        for k, i in enumerate(order):
            h.check_time()
            if last_timed[i] is not None and (k < keep or _still_stands(h, i, order[:k], last_paths, last_timed,
                                                                        paths, timed)):
                paths[i], timed[i] = last_paths[i], last_timed[i]
                continue
            starting = [node.timed[j] if timed[j] is None else None for j in range(n)]
            r = h.plan_against(node.view, i, node.constraints, timed, starting, h.fallback_expansions, polish=True)
            if r is None:
                failed = i
                break
            paths[i], timed[i] = r
        if failed is None:
            conflicts = h.all_conflicts(paths, timed)
            if not conflicts:
                return CTNode(node.view, node.constraints, paths, timed, conflicts, refined_at_expansion=True)
            failed = h.repair_order(conflicts, timed)[0]
        if order[0] == failed:
            return None  # it finds no path even when planned first: priorities cannot help
        # the UAVs after the failed one keep the path of their last round
        last_paths = [p if p is not None else q for p, q in zip(paths, last_paths)]
        last_timed = [p if p is not None else q for p, q in zip(timed, last_timed)]
        last_paths[failed] = last_timed[failed] = None
        order, keep = promoted(h, node, order, failed, timed, demote=round_ + 1 >= DEMOTE_AFTER_ROUNDS)
        if tuple(order) in tried:  # the promotions go round in a circle: a random restart
            tail = [order[k] for k in h.rng.permutation(range(keep, n))]
            order = order[:keep] + tail
            h.stats["fallback_restarts"] = h.stats.get("fallback_restarts", 0) + 1
        tried.add(tuple(order))
    return None


def _still_stands(h: Hcbs, i: int, before: list[int], last_paths, last_timed, paths, timed) -> bool:
    """Whether UAV i's path of the previous round keeps d_min from the paths of this round of
    every UAV planned before it (then it need not be planned again: a promotion changes few)."""
    trial_paths, trial_timed = list(paths), list(timed)
    trial_paths[i], trial_timed[i] = last_paths[i], last_timed[i]
    return all(h.conflict_between(min(i, j), max(i, j), trial_paths, trial_timed) is None for j in before)


def _near_path(p, xy, r: float) -> bool:
    """Whether point xy is within r of the polyline of timed path p."""
    a, b = p.xy_m[:-1], p.xy_m[1:]
    if len(a) == 0:
        return bool(np.hypot(*(p.xy_m[0] - xy)) < r)
    ab = b - a
    ll = np.einsum("ij,ij->i", ab, ab)
    u = np.clip(np.einsum("ij,ij->i", xy - a, ab) / np.maximum(ll, 1e-18), 0.0, 1.0)
    d = np.hypot(*(a + u[:, None] * ab - xy).T)
    return bool(d.min() < r)


def promoted(h: Hcbs, node: CTNode, order: list[int], failed: int, timed: list,
             demote: bool = False) -> tuple[list[int], int]:
    """``order`` with ``failed`` moved before the first UAV in its way (or, with ``demote``, that
    UAV moved to just after ``failed``), and the first position that changed (the UAVs before it
    keep their paths). Who is in its way: when it finds no path even with the arrived UAVs gone,
    it is boxed in at its start, by the first UAV whose path passes through the start; otherwise
    the first UAV whose goal lies within d_min of the path it finds then (or, when there is no
    such path, of its current one). Nobody in its way: it goes to the front."""
    pos = order.index(failed)
    n = len(timed)
    starting = [node.timed[j] if timed[j] is None else None for j in range(n)]
    r = h.plan_against(node.view, failed, node.constraints, timed, starting, h.fallback_expansions, parked=False)
    reach = h.d_min + 1e-6
    in_way: list[int] = []
    if r is None:  # boxed in while still at its start: by the UAVs that pass through it
        start = node.timed[failed].xy_m[0]
        in_way = [k for k in range(pos) if timed[order[k]] is not None and _near_path(timed[order[k]], start, reach)]
    if not in_way:
        path = r[1] if r is not None else node.timed[failed]
        in_way = [k for k in range(pos) if _near_path(path, node.timed[order[k]].xy_m[-1], reach)]
    if not in_way:
        return [failed] + [j for j in order if j != failed], 0
    target = in_way[0]
    if demote:
        # every UAV in its way moves to just after it (one at a time took a UAV of a packed
        # 128-UAV fleet 8 rounds to get past its blockers)
        blockers = [order[k] for k in (in_way if DEMOTE_ALL else in_way[:1])]
        rest = [j for j in order if j not in blockers]
        at = rest.index(failed) + 1
        return rest[:at] + blockers + rest[at:], target
    rest = [j for j in order if j != failed]
    return rest[:target] + [failed] + rest[target:], target
