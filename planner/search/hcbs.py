"""LRCG-HCBS, the high level (paper section 5.1, Algorithms 1 and 2).

A best-first search over a constraint tree. Every node holds its own LRCG view (an overlay,
``refine.GraphView``), its constraints, one path per UAV and the sum of arrival times. The
three stages of the paper:

1. exploratory search: the root plans every UAV alone on the initial LRCG;
2. conflict-oriented refinement (Algorithm 2): when a node is expanded, the unrefined initial
   edges that its conflicts run over are counted (conflict count matrix) and refined into
   count + 1 >= 2 sub-paths, and the UAVs in those conflicts are replanned in the refined view;
3. conflict-based search on the refined LRCG: the earliest conflict is split into two children,
   each forbidding one UAV the other's conflicting trajectory (eq. 35).

Where the paper is vague, we chose (and say so here):
* Replanning after refinement is a prioritised repair: the UAVs in no conflict are fixed, and
  the UAVs in conflicts (most conflicts first) are replanned one after another under the node's
  constraints, each treating the fixed UAVs and those already replanned as moving obstacles; a
  UAV for which no such path is found keeps its old one. The paper replans without the others,
  which in a refined graph mostly finds the same paths again. The order decides who gives way,
  so ``repair_orders`` repairs are tried (the heuristic order, then seeded random orders) and
  the one with the fewest conflicts, then the lowest cost, is kept.
* A constraint forbids the other UAV's trajectory over the whole edges it was on during the
  conflict (not just the instants of violation), so a child does not meet the same UAV a
  moment later; when the other UAV was standing at its goal, forever.
* Conflicts are found exactly over continuous time (``separation``), not on timestamps; a
  compiled pre-filter (``stkernels.trajectories_clear``) skips the pairs that keep d_min.
* Prioritised fallback (a departure from the paper, issue 12): when the repair after the root's
  refinement leaves conflicts (or the root has more than ``fallback_conflicts``, when the
  repair is skipped), every UAV is planned in priority order in the refined view, with every
  refinable edge refined into ``fallback_lanes`` sub-paths, against the UAVs planned before
  it, and polished by CDPS at once (``prioritised.plan_in_order``); a UAV that finds no path
  is promoted before the UAV that parks in its way and the round goes on from there. With
  dozens of UAVs the constraint tree would otherwise branch on a node with tens of conflicts,
  which no deadline survives. If the fallback fails too, the constraint-tree search goes on
  from the repaired node.
* Free-space lattice (a departure from the paper, issue 12): in the prioritised fallback and the
  anytime search, each UAV is also planned by the same SIPP on a 16-connected lattice of the
  free space (``PlannerConfig.lattice_m``, certified edges, ``graph.roadmap.grid_roadmap``),
  against the same obstacles and polished by the same CDPS, and the earlier arrival of the two
  is kept. The refined LRCG's sub-paths run the length of a channel, so a UAV can pass another
  or wait beside its way only where a lane lies; with dozens of UAVs most delays came from
  that (median cost/bound of the scale bench: 32 UAVs 1.448 with the LRCG view alone, 1.221
  with an 8-connected lattice beside it, 1.185 with the 16-connected one; 8 UAVs 1.055 -> 1.028
  -> 1.018). A UAV whose first path already flies its own shortest time skips the other
  space. The fallback searches the view first (its paths are compared once polished, the
  view's with the UAV's shortcut seeds); the anytime search compares unpolished paths, so it
  searches the lattice first and stops the view's search once it cannot arrive earlier
  (``arrive_by``). The constraint-tree search itself (constraints, refinement of conflicting
  edges) stays on the LRCG.
* Running out of time, nodes or low-level expansions gives ``timeout`` with ``ran_out`` in the
  statistics; ``no_solution`` only when the constraint tree is exhausted and no child was lost
  to a budget (every failed low-level search exhausted its view).
"""
from __future__ import annotations

import heapq
import itertools
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..graph.refine import GraphView, Vertex
from ..solution import TimedPath
from ..verify.separation import violation_intervals
from .ctnode import START_SLACK_S, Conflict, Constraint, CTNode  # noqa: F401 (their old home)
from .lowlevel import GraphPath, LowLevel, SearchEnd, to_timed_path
from .spacetime import FOREVER_S, SegmentSet
from .stkernels import trajectories_clear

_UNBUILT = object()


class OutOfTime(Exception):
    """The deadline passed inside a step that cannot return a partial answer."""

log = logging.getLogger(__name__)


@dataclass
class HcbsResult:
    status: str  # solved, no_solution, timeout
    timed: list[TimedPath] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    paths: list[GraphPath] = field(default_factory=list)
    view: GraphView | None = None


class Hcbs:
    """One LRCG-HCBS run for a set of UAVs on a prepared graph."""

    def __init__(self, root_view: GraphView, starts: list[Vertex], goals: list[Vertex], names: list[str],
                 speed: float, d_min: float, lowlevel: LowLevel, max_nodes: int, deadline: float,
                 land_at_goal: bool = False, repair_expansions: int = 3000, refine: bool = True,
                 repair_orders: int = 2, seed: int = 0, fallback_rounds: int = 200,
                 fallback_expansions: int = 20000, fallback_lanes: int = 3, fallback_conflicts: int = 12):
        self.root_view = root_view
        self.starts, self.goals, self.names = starts, goals, names
        self.speed, self.d_min = speed, d_min
        self.low = lowlevel
        self.max_nodes = max_nodes
        self.deadline = deadline
        self.land_at_goal = land_at_goal
        self.repair_expansions = repair_expansions
        self.refine = refine  # False: stages 1 and 3 only, i.e. plain CBS (the baselines)
        self.repair_orders = max(1, repair_orders)
        self.rng = np.random.default_rng(seed)
        self.fallback_rounds = fallback_rounds
        self.fallback_expansions = fallback_expansions
        self.fallback_lanes = fallback_lanes
        self.fallback_conflicts = fallback_conflicts  # more root conflicts: no repair, the fallback at once
        #: ``polish(i, path, obstacles, with_seeds) -> TimedPath | None``: CDPS of a path the
        #: fallback planned, against what it was planned against (so later UAVs see the shorter path)
        self.polish = None
        #: ``make_lattice() -> (Roadmap, starts, goals) | None``: the free-space lattice the
        #: prioritised fallback and the anytime search also plan on (``api.free_space_lattice``)
        self.make_lattice = None
        self.start_slack_s = START_SLACK_S  # see START_SLACK_S; the prioritised fallback sets it per round
        #: each UAV's own shortest flight time, where known (its shortcut path at full speed), else 0
        self.free_s = [0.0] * len(starts)
        self._lattice = _UNBUILT
        self.stats = {"ct_nodes": 0, "expanded": 0, "refinements": 0, "refined_edges": 0, "low_level_calls": 0,
                      "repairs": 0}
        self.lost_to_budget: set[str] = set()  # why child nodes or repairs were lost (not proofs)
        self._segments: dict[tuple, tuple[TimedPath, SegmentSet]] = {}

    def check_time(self) -> None:
        if time.perf_counter() > self.deadline:
            raise OutOfTime

    def segments_of(self, j: int, p: TimedPath, until: float) -> SegmentSet:
        """The segments of UAV j's path up to ``until`` (cached per path object)."""
        key = (id(p), until)
        hit = self._segments.get(key)
        if hit is not None and hit[0] is p:
            return hit[1]
        seg = SegmentSet.from_trajectories([(1 + j, p.t_s, p.xy_m, 0.0, until)])
        self._segments[key] = (p, seg)
        return seg

    # --- helpers ---------------------------------------------------------------------------
    def standing_at_start(self, j: int, p: TimedPath) -> SegmentSet:
        """UAV j standing at its start until its path ``p`` leaves it (a UAV not replanned yet
        cannot be anywhere else at t = 0; its motion is not known yet, only where it waits)."""
        key = (id(p), "start", self.start_slack_s)
        hit = self._segments.get(key)
        if hit is not None and hit[0] is p:
            return hit[1]
        t_leave = _leaves_start(p, self.d_min) + self.start_slack_s
        seg = SegmentSet.from_trajectories([(1 + j, [0.0, t_leave], [p.xy_m[0], p.xy_m[0]], 0.0, t_leave)])
        self._segments[key] = (p, seg)
        return seg

    def _plan_one(self, view: GraphView, i: int, constraints, others: list[TimedPath] | None = None,
                  starting: list[TimedPath] | None = None):
        """Plan UAV i under its constraints; ``others`` are moving obstacles for their whole
        flight, ``starting`` only until they have left their start (they are replanned later,
        but cannot be anywhere else at t = 0)."""
        return self.plan_against(view, i, constraints, others, starting,
                                 self.repair_expansions if others else None)

    def obstacles_for(self, i: int, constraints, others, starting, parked: bool = True) -> SegmentSet:
        """What UAV i must keep d_min from: its constraints, the ``others``' paths (standing at
        their goals for ever after, unless ``parked=False`` or they land) and the ``starting``
        UAVs at their starts until their paths leave them."""
        items = [(0, c.t_s, c.xy_m, c.t_from, c.t_to) for c in constraints if c.agent == i]
        sets = [SegmentSet.from_trajectories(items)] if items else []
        if others:
            sets += [self.segments_of(j, p, p.arrival_s if self.land_at_goal or not parked else FOREVER_S)
                     for j, p in enumerate(others) if j != i and p is not None]
        for j, p in enumerate(starting or ()):
            if j != i and p is not None:
                sets.append(self.standing_at_start(j, p))
        return SegmentSet.concat(sets)

    def plan_against(self, view: GraphView, i: int, constraints, others, starting, budget, parked: bool = True,
                     polish: bool = False, lattice: bool | None = None, obstacles: SegmentSet | None = None,
                     arrive_by: float = math.inf):
        """``_plan_one`` with an explicit expansion budget (None: the low level's own);
        ``parked=False`` ignores the others once they have arrived (to see who is in the way);
        ``polish``: the timed path is then shortened by ``self.polish`` (CDPS) against the same
        obstacles, when one is set. ``lattice`` (default: as ``polish``): UAV i is also planned
        on the free-space lattice (``make_lattice``) against the same obstacles, polished
        likewise, and the earlier arrival of the two is kept (see the module docstring).
        ``obstacles``: ``obstacles_for``'s set for these arguments, when the caller has it;
        ``arrive_by``: only a path arriving by then is wanted (``LowLevel.search``)."""
        if obstacles is None:
            obstacles = self.obstacles_for(i, constraints, others, starting, parked)
        spaces = [(view, self.starts[i], self.goals[i], True)]
        on_grid = self.lattice_space() if (polish if lattice is None else lattice) and not constraints else None
        if on_grid is not None:
            roadmap, starts, goals = on_grid
            # paths compared as found (unpolished): the lattice's, the earlier one for most UAVs
            # of a crowd, goes first and bounds the view's search (5 % of a 32-UAV plan's time);
            # polished ones are compared polished, the view's first (its seeds are polished with it)
            on_lattice = (roadmap, starts[i], goals[i], False)
            spaces = spaces + [on_lattice] if polish else [on_lattice] + spaces
        best, best_space, reasons = None, None, []
        for space, start, goal, seeds in spaces:
            if best is not None and best[1].arrival_s <= self.free_s[i] * (1 + 1e-3):
                break  # it flies its own shortest time: no space can do better
            by = arrive_by if best is None or polish else min(arrive_by, best[1].arrival_s)
            found = self._candidate(space, start, goal, i, obstacles, budget, polish, seeds, by)
            reasons.append(self.low.last_reason)
            if found is not None and (best is None or found[1].arrival_s < best[1].arrival_s - 1e-9):
                best, best_space = found, space
        if best is not None and best_space is not view:
            self.stats["lattice_paths"] = self.stats.get("lattice_paths", 0) + 1
        if best is None:  # a budget that ran out in either space is no proof that there is no path
            self.low.last_reason = next((r for r in reasons if r is not SearchEnd.EXHAUSTED), SearchEnd.EXHAUSTED)
        return best

    def _candidate(self, space, start, goal, i: int, obstacles: SegmentSet, budget, polish: bool, seeds: bool,
                   arrive_by: float = math.inf):
        """UAV i's earliest path from start to goal in one search space (arriving by
        ``arrive_by``), CDPS-polished on request (``seeds``: also from UAV i's shortcut seeds)."""
        self.stats["low_level_calls"] += 1
        gp = self.low.search(space, start, goal, obstacles, max_expansions=budget, arrive_by=arrive_by)
        if gp is None:
            return None
        tp = to_timed_path(self.names[i], gp, space, self.speed)
        if polish and self.polish is not None:
            better = self.polish(i, tp, obstacles, seeds)
            if better is not None and better.arrival_s < tp.arrival_s - 1e-9:
                tp = better
        return gp, tp

    def lattice_space(self):
        """The free-space lattice (roadmap, start and goal vertex per UAV), built on first use by
        ``make_lattice`` (None: no lattice)."""
        if self._lattice is _UNBUILT:
            self._lattice = self.make_lattice() if self.make_lattice is not None else None
        return self._lattice

    def conflict_between(self, i: int, j: int, paths: list[GraphPath], timed: list[TimedPath]) -> Conflict | None:
        a, b = timed[i], timed[j]
        t_to = min(a.arrival_s, b.arrival_s) if self.land_at_goal else None
        if trajectories_clear(a.t_s, a.xy_m, b.t_s, b.xy_m, self.d_min, -1.0 if t_to is None else t_to):
            return None
        iv = violation_intervals(a.t_s, a.xy_m, b.t_s, b.xy_m, self.d_min, 0.0, t_to)
        if not iv:
            return None
        t0, t1 = iv[0]
        edges = tuple(e for gp in (paths[i], paths[j]) for e, s, f in gp.base_edges() if s <= t1 and f >= t0)
        return Conflict(i, j, t0, t1, edges)

    def all_conflicts(self, paths, timed) -> dict:
        out = {}
        for i in range(len(timed)):
            self.check_time()
            for j in range(i + 1, len(timed)):
                c = self.conflict_between(i, j, paths, timed)
                if c is not None:
                    out[(i, j)] = c
        return out

    def _update_conflicts(self, conflicts: dict, i: int, paths, timed) -> dict:
        self.check_time()
        out = {k: v for k, v in conflicts.items() if i not in k}
        for j in range(len(timed)):
            if j != i:
                c = self.conflict_between(min(i, j), max(i, j), paths, timed)
                if c is not None:
                    out[(min(i, j), max(i, j))] = c
        return out

    def _constraint_for(self, agent: int, other: int, conflict: Conflict, paths, timed) -> Constraint:
        """Forbid ``agent`` the other's trajectory over the edges it was on during the conflict."""
        gp, tp = paths[other], timed[other]
        t0, t1 = conflict.t_from, conflict.t_to
        lo, hi = t0, t1
        for k in range(len(gp.moves)):
            s, f = gp.times[k], gp.times[k + 1]
            if s <= t1 and f >= t0:
                lo, hi = min(lo, s), max(hi, f)
        if hi >= tp.arrival_s - 1e-9 and not self.land_at_goal:
            hi = FOREVER_S
        return Constraint(agent, tp.t_s, tp.xy_m, lo, hi)

    # --- the search ------------------------------------------------------------------------
    def run(self) -> HcbsResult:
        try:
            return self._run()
        except OutOfTime:
            return self._timeout("time")

    def _timeout(self, what: str) -> HcbsResult:
        self.stats["ran_out"] = what
        return HcbsResult("timeout", stats=self.stats)

    def _run(self) -> HcbsResult:
        n = len(self.starts)
        paths, timed = [], []
        for i in range(n):
            r = self._plan_one(self.root_view, i, ())
            if r is None:
                reason = self.low.last_reason
                self.stats["failed_uav"] = self.names[i]
                if reason is SearchEnd.EXHAUSTED:
                    return HcbsResult("no_solution", stats=self.stats)
                return self._timeout(reason.value)
            paths.append(r[0])
            timed.append(r[1])
        root = CTNode(self.root_view, (), paths, timed, self.all_conflicts(paths, timed))
        self.stats["root_conflicts"] = len(root.conflicts)
        tie = itertools.count()
        open_ = [(root.cost, len(root.conflicts), next(tie), root)]
        self.stats["ct_nodes"] = 1
        while open_:
            self.check_time()
            if self.stats["ct_nodes"] >= self.max_nodes:
                return self._timeout("ct_nodes")
            _, _, _, node = heapq.heappop(open_)
            if not node.conflicts:
                return self._done(node)
            self.stats["expanded"] += 1
            if self.refine and not node.refined_at_expansion:
                crowded = self.stats["expanded"] == 1 and len(node.conflicts) > self.fallback_conflicts
                node = self._refine_and_replan(node, repair=not crowded)
                if not node.conflicts:
                    return self._done(node)
                if self.stats["expanded"] == 1 and self.fallback_rounds > 0:
                    from .prioritised import plan_in_order

                    found = plan_in_order(self, node)
                    if found is not None:
                        self.stats["fallback"] = "prioritised"
                        return self._done(found)
            conflict = min(node.conflicts.values(), key=lambda c: c.t_from)
            for agent, other in ((conflict.a, conflict.b), (conflict.b, conflict.a)):
                c = self._constraint_for(agent, other, conflict, node.paths, node.timed)
                cons = node.constraints + (c,)
                r = self._plan_one(node.view, agent, cons)
                if r is None:
                    if self.low.last_reason is not SearchEnd.EXHAUSTED:
                        self.lost_to_budget.add(self.low.last_reason.value)
                    continue
                paths = list(node.paths)
                timed = list(node.timed)
                paths[agent], timed[agent] = r
                child = CTNode(node.view, cons, paths, timed, self._update_conflicts(node.conflicts, agent, paths, timed))
                self.stats["ct_nodes"] += 1
                heapq.heappush(open_, (child.cost, len(child.conflicts), next(tie), child))
        if self.lost_to_budget:
            return self._timeout(",".join(sorted(self.lost_to_budget)))
        return HcbsResult("no_solution", stats=self.stats)

    def _refine_and_replan(self, node: CTNode, repair: bool = True) -> CTNode:
        """Algorithm 2 on the node's conflicts, then replanning of the UAVs in them (unless
        ``repair`` is False: the prioritised fallback replans them all next)."""
        ccm: dict[int, int] = {}
        for c in node.conflicts.values():
            for e in set(c.edges):
                if e not in node.view.refined:
                    ccm[e] = ccm.get(e, 0) + 1
        view = node.view.refine({e: k + 1 for e, k in ccm.items()}, should_stop=lambda: time.perf_counter() > self.deadline)
        self.check_time()
        if view is not node.view:
            self.stats["refinements"] += 1
            self.stats["refined_edges"] = max(self.stats["refined_edges"], len(view.refined))
        # a second order shortened the total path time of random 8- and 16-UAV tasks for a
        # smaller share of planning time; an order already tried is not repaired again (two UAVs
        # have only two orders)
        if not repair:
            return CTNode(view, node.constraints, node.paths, node.timed, node.conflicts, refined_at_expansion=True)
        first = self.repair_order(node.conflicts, node.timed)
        orders = [first]
        for _ in range(self.repair_orders - 1):
            order = [int(i) for i in self.rng.permutation(first)]
            if order not in orders:
                orders.append(order)
        best = None
        for order in orders:
            paths, timed = self._repair(node, view, order)
            conflicts = self.all_conflicts(paths, timed)
            cand = CTNode(view, node.constraints, paths, timed, conflicts, refined_at_expansion=True)
            if best is None or (len(cand.conflicts), cand.cost) < (len(best.conflicts), best.cost):
                best = cand
            if time.perf_counter() > self.deadline:
                break
        return best

    def _repair(self, node: CTNode, view: GraphView, order: list[int]) -> tuple[list, list]:
        """Replan the UAVs of ``order`` one after another, each avoiding the UAVs not in it (fixed)
        and those replanned before it; a UAV for which no path is found keeps its old one."""
        paths, timed = list(node.paths), list(node.timed)
        pending = set(order)
        for i in order:
            self.check_time()
            pending.discard(i)
            others = [None if j in pending else p for j, p in enumerate(timed)]
            starting = [p if j in pending else None for j, p in enumerate(timed)]
            r = self._plan_one(view, i, node.constraints, others=others, starting=starting)
            if r is None:
                continue
            self.stats["repairs"] += 1
            paths[i], timed[i] = r
        return paths, timed

    def repair_order(self, conflicts: dict, timed: list[TimedPath]) -> list[int]:
        """UAVs in conflicts, those whose goal others still need to pass last (they are the ones
        that can wait before arriving), the most conflicted first among equals."""
        agents = _by_conflict_count(conflicts)
        rank = {a: k for k, a in enumerate(agents)}

        def blocks(i: int) -> int:
            goal, t_arr = timed[i].xy_m[-1], timed[i].arrival_s
            n = 0
            for j, p in enumerate(timed):
                if j == i:
                    continue
                later = p.t_s >= t_arr
                if later.any() and np.hypot(*(p.xy_m[later] - goal).T).min() < 2 * self.d_min:
                    n += 1
            return n

        return sorted(agents, key=lambda a: (blocks(a), rank[a]))

    def _done(self, node: CTNode) -> HcbsResult:
        self.stats["refined_edges"] = len(getattr(node.view, "refined", ()))
        return HcbsResult("solved", node.timed, self.stats, node.paths, node.view)


def _leaves_start(p: TimedPath, d_min: float) -> float:
    """When a UAV is first d_min away from its start (its arrival if it never is)."""
    away = np.nonzero(np.hypot(*(p.xy_m - p.xy_m[0]).T) >= d_min)[0]
    return float(p.t_s[away[0]]) if len(away) else p.arrival_s


def _by_conflict_count(conflicts: dict) -> list[int]:
    count: dict[int, int] = {}
    for a, b in conflicts:
        count[a] = count.get(a, 0) + 1
        count[b] = count.get(b, 0) + 1
    return sorted(count, key=lambda i: -count[i])
