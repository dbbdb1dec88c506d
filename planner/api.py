"""``plan(grid, task, config, deadline)``: the whole LRCG method, one call, a Solution back.

Stages (timed in ``Solution.stats``): environment (distance field, GVD, LRCG; reused when an
``Environment`` is passed), joining starts and goals to the graph, shortcut-path embedding
(section 5.3), LRCG-HCBS (5.1), CDPS post-processing (5.2). Bad input raises ``TaskError``
naming the UAV and the coordinate; running out of time or nodes gives status ``timeout``,
an exhausted search ``no_solution``: never a hang.

Deadlines (issue 12): every stage looks at the deadline (between UAVs in the per-UAV stages,
every 64 expansions in the Python searches, every 16 in the compiled ones through a stop flag a
watchdog thread sets at the deadline: ``search.stop``), so a call returns within about half a
second of it whatever the number of UAVs; a timeout names what ran out in ``stats['ran_out']``
(``time``, ``ct_nodes``, ``expansions``, ``horizon``) and the stage in ``stats['timeout_stage']``.

Big maps (issue 26): the grid shortcut searches blocks of the field's cells on a map too big to
search cell by cell (``shortcut.SearchGrid``) and stops at the deadline; the free-space lattice is
built in chunks that look at it; the bounded improvement stops once it stops finding gains
(``anytime.stalled``). ``python -m planner plan --time-limit T`` counts T from the process start
and keeps time back for verifying (``plan_cli.after_planning_s``).

Start-up (issue 24): ``import planner.api`` imports no numba, scipy or OpenCV; ``warm_up`` imports
the planner and loads its compiled kernels (compiles them on the first run after an install,
saying so), and ``plan`` calls it before its deadline starts: a deadline counts planning only.
"""
from __future__ import annotations

import importlib
import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import PlannerError, PreparationStopped, TaskError

if TYPE_CHECKING:  # imported by ``warm_up`` (numba, scipy, the kernels): not for ``import planner.api``
    from .graph.environment import Environment
    from .maps.field import ClearanceField
    from .maps.freespace import FreeSpaceChecker
    from .maps.grid import OccupancyGrid
    from .solution import Solution
    from .task import Task

log = logging.getLogger(__name__)

#: every module ``plan`` uses, imported by ``warm_up``: importing one loads its numba kernels
#: (their signatures are given), on the first run after an install it compiles them
PLAN_MODULES = ("planner.pathkernels", "planner.solution", "planner.task", "planner.geometry", "planner.maps.grid",
                "planner.maps.field", "planner.maps.freespace", "planner.graph.thinning", "planner.graph.gvdtrace",
                "planner.graph.gvd", "planner.graph.lrcg", "planner.graph.environment", "planner.graph.refine",
                "planner.graph.attach", "planner.graph.roadmap", "planner.search.stkernels", "planner.search.spacetime",
                "planner.search.sipp", "planner.search.lowlevel", "planner.search.hcbs", "planner.search.prioritised",
                "planner.search.shortcut", "planner.search.cdps", "planner.search.anytime", "planner.search.straighten")

#: what the first run after an install spends compiling: 70 s of CPU (one core), 129 s wall on 2
#: cores shared at load 10 (``NUMBA_CACHE_DIR`` empty, ``python -m planner plan`` of the 8-UAV task)
COMPILE_ESTIMATE = "about 1-2 minutes"

_warm_lock = threading.Lock()
_warm_s: float | None = None
#: how many functions the first ``warm_up`` of this process compiled (0: all from numba's cache)
compiled_at_warm_up = 0


def _compile_listener(say: Callable[[str], None] | None):
    """A numba ``numba:compile`` listener that tells ``say`` (or the log) what is compiled."""
    from numba.core import event

    class Notice(event.Listener):
        def __init__(self) -> None:
            self.compiled = 0
            self.t0 = time.perf_counter()
            self.last = ""

        def on_start(self, ev) -> None:
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            module = getattr(func, "__module__", "") or ""
            name = f"{module.rsplit('.', 1)[-1]}.{func.__qualname__}" if module.startswith("planner") else ""
            first = self.compiled == 0
            self.compiled += 1
            if not (first or name) or (name and name == self.last):
                return
            self.last = name or self.last
            text = (f"compiling the planner's kernels once (first run after install, {COMPILE_ESTIMATE}): "
                    f"{self.last or 'numba'}")
            if say is not None:
                say(text)
            elif first:
                log.warning("%s ...", text)

        def on_end(self, ev) -> None:
            pass

    return Notice()


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Import every module ``plan`` uses and load their numba kernels from numba's cache (about a
    second of CPU), or on the first run after an install compile them (``COMPILE_ESTIMATE``; the
    cache keeps them for every later process); returns the seconds it took (0 when done before
    in this process).

    ``plan`` calls it before its deadline starts, so a deadline counts planning only; a command
    calls it itself, after checking its input files and before it plans. While numba compiles,
    ``say(text)`` is told what ("compiling the planner's kernels once (...): sipp.search"), and
    once more when it is done; without ``say`` the first line and the end go to the log
    (warning). Nothing is said when everything came from the cache.
    """
    global _warm_s, compiled_at_warm_up
    with _warm_lock:
        if _warm_s is not None:
            return 0.0
        t0 = time.perf_counter()
        from numba.core import event

        notice = _compile_listener(say)
        with event.install_listener("numba:compile", notice):
            for name in PLAN_MODULES:
                importlib.import_module(name)
            from .graph.environment import warm_up as prepare_maps  # kernels typed at their first call

            prepare_maps()
        _warm_s = time.perf_counter() - t0
        compiled_at_warm_up = notice.compiled
        if notice.compiled:
            done = (f"compiled the planner's kernels in {_warm_s:.0f} s ({notice.compiled} functions); numba's cache "
                    f"keeps them for the next runs")
            if say is not None:
                say(done)
            else:
                log.warning("%s", done)
        return _warm_s


def compile_line(stream=None) -> Callable[[str], None]:
    """A ``say`` for ``warm_up``: on a terminal one line rewritten in place, off a terminal only
    the first line and the last."""
    stream = stream if stream is not None else sys.stderr
    tty = stream.isatty()
    state = {"width": 0, "lines": 0}

    def say(text: str) -> None:
        done = text.startswith("compiled ")
        if tty:
            pad = max(0, state["width"] - len(text))
            state["width"] = len(text)
            stream.write("\r" + text + " " * pad + ("\n" if done else ""))
        elif done or state["lines"] == 0:
            stream.write(text + "\n")
        state["lines"] += 1
        stream.flush()

    return say


@dataclass(frozen=True)
class PlannerConfig:
    """Planner parameters; the ablations of the paper are ``shortcut_embedding`` (NSE when off)
    and ``post_processing`` (NPP when off)."""

    lam: float = 0.6  # simplification coefficient lambda of eq. (14)
    fallback_lanes: int = 3  # sub-paths per refinable edge in the prioritised fallback (1: no refinement)
    fallback_conflicts: int = 12  # root conflicts above which HCBS skips the repair for the fallback
    split_m: float = 5.0  # waypoints about this far apart along longer moves (0: none; RefinementCache.split)
    wait_s: float = 0.5  # duration of a wait action in the low level
    chord_margin: float = 0.1  # sub-paths keep this share of a chord free at each end
    max_ct_nodes: int = 2000
    max_expansions: int = 40000  # per low-level search
    repair_expansions: int = 3000  # per replanning search against the other UAVs' paths
    repair_orders: int = 2  # prioritised repairs tried per refinement: the heuristic order + seeded random ones
    shortcut_embedding: bool = True
    shortcut_paths: int = 3  # bounded-suboptimal channel paths tried per UAV
    shortcut_suboptimality: float = 1.3
    grid_shortcut_uavs: int = 8  # up to this many UAVs, shortcut paths may also come from the grid (shortcut.py)
    post_processing: bool = True
    cdps_layer_points: int = 5  # points per common chord in CDPS
    # up to this many UAVs, CDPS is also seeded by each shortcut path as a chain of crossing discs
    # (``cdps.shortcut_seeds``; one more CDPS per UAV planned): 48 UAVs took a median 3.4 s with
    # it and 2.3 s without (6 instances), for 4 % of cost/bound
    chain_seed_uavs: int = 32
    # outside anytime mode, every plan is improved by a bounded number of rounds of the anytime
    # search (``improve_rounds``): a fleet of up to ``improve_uavs`` UAVs gets
    # ``improve_rounds_per_uav`` rounds per UAV; a larger one ``big_fleet_rounds_per_uav``
    # rounds per UAV, or n / ``big_fleet_uavs`` per UAV when that is more (the delayed UAVs
    # grow with the fleet and so do the UAVs in each one's way, while a round replans one
    # neighbourhood), at most ``improve_rounds``. The rounds are seeded, so the plan is the same
    # on every run and machine; ``improve_time_factor`` times the first plan's time (and the
    # deadline) only caps a slow round. Measured: the paper's 8-UAV tasks (sum of arrival
    # times) 126.16 / 128.87 s at first, 124.55 / 128.50 s after 32 rounds; the fleet-scale
    # family (16 instances, median cost/bound and time): 16 UAVs 1.129 / 0.24 s without rounds,
    # 1.051 / 0.41 s with 16, 1.048 / 0.51 s with 32; 32 UAVs 1.185 / 0.61 s without, 1.114 /
    # 1.07 s with 32, 1.100 / 1.34 s with up to 64 (``improve_stall_rounds``); 48 UAVs 1.241 /
    # 1.67 s with 48, 1.223 / 2.10 s with up to 64. Rounds per UAV keep small tasks fast (32
    # rounds took the paper's 2-UAV swap from 0.07 s to 0.5 s, 8 rounds take 0.1-0.2 s;
    # stopping after 8 rounds without a better plan instead cost the 8-UAV scenario2 task 2 %)
    improve_uavs: int = 8
    improve_time_factor: float = 20.0
    improve_rounds_per_uav: int = 4
    big_fleet_rounds_per_uav: float = 1.0
    big_fleet_uavs: int = 16
    improve_rounds: int = 64
    # ... and they stop once this many rounds in a row found no better plan (not in anytime
    # mode): on maze-32-32-4 a round of 32 UAVs takes 0.1-0.14 s and on some tasks none of 64
    # improved (11.5 s instead of 3.5 s); measured, 16 keeps every median cost (fleet-scale
    # 8 and 32 UAVs, maze 32 UAVs, the paper's 8-UAV tasks: their longest gap is 7 rounds)
    improve_stall_rounds: int = 16
    # ... or once at least ``improve_min_stall_rounds`` rounds in a row found none and they spent
    # ``improve_stall_share`` of the low-level expansions the first plan took (``anytime.stalled``:
    # the stage stops once it stops finding gains, whatever a round costs; work, not time, so
    # that the plan stays the same on every machine). Measured on the fleet-scale family (16
    # instances, median cost/bound, median seconds of the stage): 16 rounds alone, 16 UAVs 1.050,
    # 32 UAVs 1.100 / 1.3 s (load 2-3); (8, 0.5) 1.0505, 1.107 / 0.70 s; (6, 0.35) 1.0505, 1.115 /
    # 0.55 s; (4, 0.25) 1.068, 1.133 / 0.25 s
    improve_min_stall_rounds: int = 6
    improve_stall_share: float = 0.35
    # pull every planned path straight where a steady leg keeps clear of obstacles and UAVs
    # (``search.straighten``: fewer waypoints, the same arrival times)
    straighten: bool = True
    # the prioritised fallback and the anytime search also plan each UAV on a 16-connected
    # lattice of the free space this fine, and keep the earlier arrival (0: LRCG view only; see
    # ``search.hcbs``). Measured on the fleet-scale bench (median cost/bound, LRCG view alone ->
    # 8-connected lattice -> 16-connected): 8 UAVs 1.055 -> 1.028 -> 1.018, 32 UAVs 1.448 -> 1.221
    # -> 1.185, 64 UAVs 2.35 (11 of 16 solved) -> 1.51 -> 1.44 (16 of 16), the same times
    lattice_m: float = 0.2
    seed: int = 0
    max_cell_m: float = 0.05

    def __post_init__(self) -> None:
        if not 0 < self.lam <= 1:
            raise PlannerError(f"lam must be in (0, 1], got {self.lam}")
        if self.wait_s <= 0:
            raise PlannerError(f"wait_s must be > 0, got {self.wait_s}")


def radius_words(task: Task) -> str:
    """The UAV radius a task plans with, and what it is made of when a caller says so
    (``Task.radius_parts``: 'the UAV radius 0.15 m + obstacle margin 0.1 m')."""
    return task.describe_radius()


def too_close_message(field: ClearanceField, checker: FreeSpaceChecker, task: Task, p, where: str) -> str | None:
    """Why the point cannot be planned from, naming the real limit, or None when it can be as far
    as the free space goes: closer to an obstacle than the UAV radius (the exact judge), or free
    but not certified free by the planner's distance field, whose bound is up to about a cell
    below the true clearance: then it says the largest UAV radius the field certifies there."""
    import numpy as np

    p = np.asarray(p, dtype=float)
    clearance = float(checker.point_clearance(p)[0])
    away = clearance + task.uav_radius_m  # from the nearest obstacle
    if clearance < 0:
        return (f"{where} is in an obstacle once obstacles are inflated by {radius_words(task)}: it is "
                f"{max(away, 0.0):.3f} m from the nearest obstacle")
    if field.radius_at(p) > 0:
        return None
    most = task.uav_radius_m + field.margin_at(p) - 1e-6
    limit = (f"the field certifies this point only for a UAV radius under {most:.3f} m" if most > 0
             else "the field certifies no clearance here for any radius")
    return (f"{where} is {away:.3f} m from the nearest obstacle, {clearance:.3f} m beyond {radius_words(task)}, "
            f"but the planner's distance field ({field.cell_m:g} m cells, a lower bound of the clearance that can "
            f"be up to a cell short) certifies none of that margin, and a point is joined to the graph only by "
            f"certified segments: {limit}; move it about {field.cell_m:g} m further from the obstacle")


def validate_points(grid: OccupancyGrid, field: ClearanceField, task: Task, checker: FreeSpaceChecker) -> None:
    """Every start and goal inside the map, free after inflation, certifiably clear."""
    import numpy as np

    for u in task.uavs:
        for what in ("start", "goal"):
            p = np.array(getattr(u, what), dtype=float)
            where = f"UAV {u.name!r}: {what} ({p[0]:.3f}, {p[1]:.3f})"
            if not grid.contains(p):
                x0, y0, x1, y1 = grid.bounds_m
                raise TaskError(f"{where} is outside the map [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m", uavs=(u.name,))
            why = too_close_message(field, checker, task, p, where)
            if why is not None:
                raise TaskError(why, uavs=(u.name,))


def pocket_message(field: ClearanceField, checker: FreeSpaceChecker, task: Task, p, where: str) -> str:
    """Why a point the field certifies free cannot be joined to the graph: it lies in a pocket of
    certified free space that the field's resolution cuts off from the rest (a sliver along a
    wall, a slot barely wider than the UAV)."""
    import numpy as np

    clearance = float(checker.point_clearance(np.asarray(p, dtype=float))[0])
    return (f"{where} is {clearance + task.uav_radius_m:.3f} m from the nearest obstacle, {clearance:.3f} m beyond "
            f"{radius_words(task)}, in a pocket of free space that the planner's distance field ({field.cell_m:g} m "
            f"cells) cannot join to the rest of the map by certified segments; a point about {field.cell_m:g} m "
            f"further from the obstacles, or a smaller radius, can be planned from")


def improve_rounds(config: PlannerConfig, n: int) -> int:
    """Rounds of the anytime search a plan of n UAVs gets outside anytime mode (before the cap
    of ``config.improve_rounds``)."""
    if n <= config.improve_uavs:
        return config.improve_rounds_per_uav * n
    return math.ceil(n * max(config.big_fleet_rounds_per_uav, n / config.big_fleet_uavs))


STRAIGHTEN_S_PER_UAV = 0.005  # time an anytime plan keeps for ``straighten`` per UAV

#: lattice cells over the map; a larger map gets a coarser lattice (memory, build time)
LATTICE_MAX_POINTS = 250_000


def free_space_lattice(field: ClearanceField, task: Task, spacing_m: float, stats: dict,
                       deadline: float = math.inf):
    """The 16-connected lattice of the free space (``roadmap.grid_roadmap``) with every UAV's start
    and goal joined to it, for the prioritised fallback and the anytime search; None (logged, and
    said in ``stats['lattice']``) when a start or goal sees no lattice point, or when the deadline
    passes while it is built (on a 256 x 256 map that takes about a second). Its spacing grows on
    a large map so that the map holds at most ``LATTICE_MAX_POINTS`` lattice cells."""
    import numpy as np

    from .graph.roadmap import grid_roadmap

    x0, y0, x1, y1 = field.grid.bounds_m
    spacing = max(spacing_m, float(np.sqrt((x1 - x0) * (y1 - y0) / LATTICE_MAX_POINTS)))
    t0 = time.perf_counter()
    try:
        lattice = grid_roadmap(field, task, spacing, knight_moves=True,
                               should_stop=lambda: time.perf_counter() > deadline)
    except PreparationStopped:
        stats["lattice"] = "off: the time limit ran out while it was built"
        return None
    except TaskError as exc:
        log.warning("no free-space lattice: %s", exc)
        stats["lattice"] = f"off: {exc}"
        return None
    stats["lattice"] = f"{lattice[0].n_vertices} points, {spacing:g} m"
    stats["lattice_s"] = time.perf_counter() - t0
    return lattice


RAN_OUT_TEXT = {"time": "the time limit ran out", "ct_nodes": "the constraint-tree node limit ran out",
                "expansions": "a low-level search ran out of expansions",
                "horizon": "a low-level search reached its time horizon or retry cap"}


def _timeout(stats: dict, stage: str, what: str, t_begin: float, detail: str = "") -> Solution:
    from .solution import TIMEOUT, Solution

    stats["ran_out"], stats["timeout_stage"] = what, stage
    text = ", ".join(RAN_OUT_TEXT.get(w, w) for w in what.split(","))
    msg = f"{text} during {stage}" + (f" ({detail})" if detail else "")
    return Solution(TIMEOUT, [], time.perf_counter() - t_begin, stats, message=msg)


def plan(grid: OccupancyGrid, task: Task, config: PlannerConfig | None = None, deadline_s: float = 30.0,
         env: Environment | None = None, progress=None, anytime: bool = False) -> Solution:
    """Plan deconflicted timed paths for every UAV of ``task`` within ``deadline_s`` seconds.

    ``progress(stage, elapsed_s, detail)``, if given, is called as each stage begins
    (``environment``, ``attach``, ``shortcuts``, ``hcbs``, ``cdps``, ``anytime``, ``straighten``) and
    once more with ``done``;
    ``detail`` is a short text on what the stage before gave. It does not change the plan.

    ``anytime``: once a plan is found, keep improving its sum of arrival times until the
    deadline (``anytime.improve``) and return the best verified-by-construction plan. Without
    it, the plan still gets a bounded number of rounds of the same improvement (stage
    ``anytime``, ``improve_rounds``; capped by ``config.improve_time_factor`` times the time its
    first plan took)."""
    config = config or PlannerConfig()
    warm_up()  # imports and numba's kernels (a compile on a first run): before the deadline starts
    from .geometry import polyline_length
    from .graph.attach import CentreIndex, attach_point
    from .graph.environment import Environment
    from .graph.refine import GraphView, RefinementCache
    from .maps.freespace import FreeSpaceChecker
    from .search.hcbs import Hcbs
    from .search.lowlevel import LowLevel, SearchLimits
    from .solution import SOLVED, TIMEOUT, Solution

    t_begin = time.perf_counter()
    deadline = t_begin + deadline_s
    stats: dict = {}

    def stage(name: str, detail: str = "") -> None:
        elapsed = time.perf_counter() - t_begin
        log.info("planning: %s at %.3f s%s", name, elapsed, f" ({detail})" if detail else "")
        if progress is not None:
            progress(name, elapsed, detail)

    if env is None:
        stage("environment")
        try:
            env = Environment.build(grid, task.uav_radius_m, config.lam, config.max_cell_m,
                                    should_stop=lambda: time.perf_counter() > deadline)
        except PreparationStopped as exc:
            return _timeout(stats, "environment", "time", t_begin, str(exc))
        stats.update(env.timings_s)
        if time.perf_counter() > deadline:
            return _timeout(stats, "environment", "time", t_begin)
    elif abs(env.field.uav_radius_m - task.uav_radius_m) > 1e-12:
        raise TaskError(f"the environment was built for a UAV radius of {env.field.uav_radius_m} m, "
                        f"the task has {task.uav_radius_m} m")
    checker = FreeSpaceChecker(grid, task.uav_radius_m)
    validate_points(grid, env.field, task, checker)

    sizes = env.sizes()
    stage("attach", f"LRCG of {sizes['vertices']} vertices, {sizes['edges']} edges")
    t0 = time.perf_counter()
    base = env.lrcg.copy()
    index = CentreIndex(env.lrcg)
    starts, goals = [], []
    for u in task.uavs:
        if time.perf_counter() > deadline:
            return _timeout(stats, "attach", "time", t_begin)
        for what, out in (("start", starts), ("goal", goals)):
            p = getattr(u, what)
            try:
                out.append(attach_point(base, p, what, index))
            except PlannerError:
                raise TaskError(pocket_message(env.field, checker, task, p,
                                               f"UAV {u.name!r}: {what} ({p[0]:.3f}, {p[1]:.3f})"),
                                uavs=(u.name,)) from None
    import numpy as np

    comp = base.components()
    sizes = {}
    for c in comp:
        sizes[c] = sizes.get(c, 0) + 1
    for u, s, g in zip(task.uavs, starts, goals):
        if comp[s] != comp[g]:
            # a point in a few-vertex part of the graph is in a pocket the field cut off, not
            # in another room: say so, with its clearance
            small = [(w, v) for w, v in (("start", s), ("goal", g)) if sizes[comp[v]] <= 3
                     and float(checker.point_clearance(np.asarray(getattr(u, w), dtype=float))[0]) < 2 * env.field.cell_m]
            if small:
                w = small[0][0]
                p = getattr(u, w)
                raise TaskError(pocket_message(env.field, checker, task, p,
                                               f"UAV {u.name!r}: {w} ({p[0]:.3f}, {p[1]:.3f})"))
            raise TaskError(f"UAV {u.name!r}: goal ({u.goal[0]:.3f}, {u.goal[1]:.3f}) cannot be reached from "
                            f"start ({u.start[0]:.3f}, {u.start[1]:.3f}): they lie in different free regions",
                            uavs=(u.name,))
    stats["attach_s"] = time.perf_counter() - t0

    limits = SearchLimits(config.max_expansions, deadline, config.wait_s)
    low = LowLevel(task.speed_m_s, task.d_min_m, limits)
    shortcuts = [None] * len(starts)
    if config.shortcut_embedding:
        from .search.shortcut import embed_shortcuts

        stage("shortcuts")
        t0 = time.perf_counter()
        stats["shortcut_vertices"], shortcuts = embed_shortcuts(base, starts, goals, config, deadline)
        stats["shortcut_s"] = time.perf_counter() - t0
        if time.perf_counter() > deadline:
            return _timeout(stats, "shortcuts", "time", t_begin)

    stage("hcbs", f"{len(task.uavs)} UAVs attached")
    t0 = time.perf_counter()
    cache = RefinementCache(base, config.chord_margin, config.split_m)
    names = [u.name for u in task.uavs]
    search = Hcbs(GraphView(base, cache), starts, goals, names, task.speed_m_s, task.d_min_m, low,
                  config.max_ct_nodes, deadline, task.land_at_goal, config.repair_expansions,
                  repair_orders=config.repair_orders, seed=config.seed, fallback_lanes=config.fallback_lanes,
                  fallback_conflicts=config.fallback_conflicts)
    # each UAV's own shortest flight time where it has a shortcut path (else 0): what the
    # polish, the lattice and the anytime search cannot beat
    search.free_s = [polyline_length(s) / task.speed_m_s if s is not None and len(s) > 1 else 0.0 for s in shortcuts]
    seeds: list = [[] for _ in shortcuts]
    if config.post_processing:
        from .search.cdps import PreparedSeeds, polisher, shortcut_seeds

        with_chain = len(task.uavs) <= config.chain_seed_uavs
        seeds = [shortcut_seeds(env.field, s, config, with_chain) for s in shortcuts]
        prepared = PreparedSeeds(env.field, task, config, seeds)  # one set for CDPS and the polisher
        search.polish = polisher(env.field, task, config, prepared, search.free_s, deadline)
    if config.lattice_m > 0 and len(task.uavs) > 1:
        search.make_lattice = lambda: free_space_lattice(env.field, task, config.lattice_m, stats, deadline)
    result = search.run()
    stats["hcbs_s"] = time.perf_counter() - t0
    stats.update(result.stats)
    stats["expansions"] = low.expansions
    if result.status != SOLVED:
        who = f"no path for UAV {result.stats['failed_uav']!r}" if "failed_uav" in result.stats else ""
        if result.status == TIMEOUT:
            counts = f"{stats.get('ct_nodes', 0)} constraint-tree nodes, {low.expansions} expansions"
            sol = _timeout(stats, "hcbs", result.stats.get("ran_out", "time"), t_begin,
                           ", ".join(x for x in (who, counts) if x))
        else:
            msg = (f"{who}: " if who else "") + "the search space is exhausted"
            sol = Solution(result.status, [], time.perf_counter() - t_begin, stats, message=msg)
        stage("done", f"{sol.status}: {sol.message}")
        return sol
    paths = result.timed
    stats["cost_before_post_s"] = float(sum(p.arrival_s for p in paths))
    hcbs_detail = (f"{stats.get('ct_nodes', 0)} constraint-tree node(s), {stats.get('root_conflicts', 0)} conflicts at the root, "
                   f"sum of arrival times {stats['cost_before_post_s']:.2f} s")
    if config.post_processing and result.stats.get("fallback") == "prioritised":
        # the prioritised fallback polished every path by CDPS as it planned it (in hcbs_s)
        stage("cdps", hcbs_detail + "; paths already polished by the prioritised fallback")
        stats["cdps_s"] = 0.0
    elif config.post_processing:
        from .search.cdps import post_process

        stage("cdps", hcbs_detail)
        t0 = time.perf_counter()
        paths = post_process(paths, env.field, task, config, search.free_s, prepared, deadline)
        stats["cdps_s"] = time.perf_counter() - t0
        hcbs_detail = f"sum of arrival times {float(sum(p.arrival_s for p in paths)):.2f} s"
    # anytime mode stops improving early enough for the straightening after it (about 3 ms per UAV)
    reserve = min(STRAIGHTEN_S_PER_UAV * len(task.uavs), 0.25 * deadline_s) if config.straighten else 0.0
    until, rounds = (deadline - reserve if anytime else None), None
    if not anytime and config.improve_time_factor > 0 and improve_rounds(config, len(task.uavs)) > 0:
        # a bounded number of seeded rounds of the anytime search, time only a cap (see
        # ``PlannerConfig.improve_uavs``)
        until = min(deadline, time.perf_counter() + config.improve_time_factor * (time.perf_counter() - t_begin))
        rounds = min(config.improve_rounds, improve_rounds(config, len(task.uavs)))
    if until is not None:
        from .search.anytime import improve

        stage("anytime", hcbs_detail)
        t0 = time.perf_counter()
        first = low.expansions  # the first plan's low-level work
        paths = improve(paths, search, result, task, config, seeds, until, stats, rounds,
                        None if anytime else config.improve_stall_rounds,
                        None if anytime else (config.improve_min_stall_rounds, config.improve_stall_share * first))
        stats["anytime_s"] = time.perf_counter() - t0
        hcbs_detail = f"sum of arrival times {float(sum(p.arrival_s for p in paths)):.2f} s"
    if config.straighten:
        from .search.straighten import straighten

        stage("straighten", hcbs_detail)
        t0 = time.perf_counter()
        paths = straighten(paths, env.field, task, deadline, stats)
        stats["straighten_s"] = time.perf_counter() - t0
    stage("done", f"solved: {hcbs_detail}")
    return Solution(SOLVED, paths, time.perf_counter() - t_begin, stats)
