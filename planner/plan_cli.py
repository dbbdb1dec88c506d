"""``python -m planner plan``: plan a task on a map, print a summary, write solution.json and a PNG."""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from . import api
from .api import PlannerConfig, compile_line, plan, warm_up
from .cli_help import HelpFormatter
from .maps.mapio import load_map
from .task import load_task

STAGE_NAMES = {"environment": "distance field, GVD and LRCG", "attach": "joining starts and goals",
               "shortcuts": "shortcut-path embedding", "hcbs": "LRCG-HCBS search", "cdps": "CDPS post-processing",
               "anytime": "improving the plan (anytime search)", "straighten": "straightening the paths"}


class TerminalProgress:
    """A ``progress`` callback for ``planner.api.plan``: on a terminal, one status line rewritten
    in place (the stage, seconds since planning began, what the stage before gave), refreshed
    while a long stage runs; off a terminal it writes nothing (``-v`` logs the stages instead)."""

    def __init__(self, stream=None, enabled: bool | None = None, interval_s: float = 0.5):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.interval_s = interval_s
        self._stage, self._detail, self._t0 = "", "", time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._width = 0

    def __call__(self, stage: str, elapsed_s: float, detail: str) -> None:
        with self._lock:
            self._stage, self._detail = stage, detail
            self._t0 = time.monotonic() - elapsed_s
        if not self.enabled:
            return
        if stage == "done":
            self.close()
            return
        if self._thread is None:
            self._thread = threading.Thread(target=self._tick, name="plan-progress", daemon=True)
            self._thread.start()
        self._draw()

    def line(self) -> str:
        with self._lock:
            stage, detail, t0 = self._stage, self._detail, self._t0
        last = f" | {detail}" if detail else ""
        return f"planning: {STAGE_NAMES.get(stage, stage)}, {time.monotonic() - t0:.1f} s elapsed{last}"

    def _draw(self) -> None:
        text = self.line()
        pad = max(0, self._width - len(text))
        self._width = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def _tick(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._draw()

    def close(self) -> None:
        """Stop refreshing and clear the status line."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()


def add_plan_parser(sub) -> None:
    p = sub.add_parser("plan", help="plan deconflicted timed paths for a task",
                       formatter_class=HelpFormatter,
                       description="Plan deconflicted timed paths (LRCG-HCBS + CDPS); print each UAV's arrival "
                                   "time and path length; exit 0 when solved and verified, 1 otherwise.")
    p.add_argument("--map", type=Path, required=True, help="map file: ROS map_server .yaml or Moving AI .map")
    p.add_argument("--task", type=Path, required=True, help="task.toml: d_min, speed, UAV radius, starts and goals")
    p.add_argument("--out", type=Path, help="write the solution here (solution.json format); none when not given")
    p.add_argument("--png", type=Path, help="draw the planned paths on the map into this PNG; none when not given")
    p.add_argument("--resolution", type=float, default=0.5,
                   help="metres per cell of a Moving AI .map (ROS maps carry their own)")
    p.add_argument("--time-limit", type=float, default=30.0,
                   help="counted from the command's start to its answer, start-up and verification included "
                        "(not a first run's one-off compile, not drawing --png): the planning deadline, seconds")
    p.add_argument("--max-ct-nodes", type=int, default=PlannerConfig.max_ct_nodes,
                   help="constraint-tree node limit of LRCG-HCBS")
    p.add_argument("--lam", type=float, default=0.6, help="simplification coefficient lambda of eq. (14), in (0, 1]")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (same seed, same plan)")
    p.add_argument("--no-shortcuts", action="store_true", help="ablation NSE: no shortcut-path embedding")
    p.add_argument("--no-post", action="store_true", help="ablation NPP: no CDPS post-processing")
    p.add_argument("--anytime", action="store_true",
                   help="once a plan is found, keep shortening its sum of arrival times until --time-limit")
    p.add_argument("--progress", choices=("auto", "always", "never"), default="auto",
                   help="status line of the planning stages on stderr (auto: only on a terminal and without -v)")
    p.set_defaults(func=run_plan)


#: what ``plan --time-limit T`` keeps back from planning for the work after it: verifying the
#: plan (``verify``: every UAV's segments and every pair of UAVs) and printing it, plus the
#: step a planning stage cannot interrupt (``tests/deadlines.py``). ``after_planning_s``.
AFTER_PLANNING_S = 0.2
VERIFY_S_PER_UAV = 0.004
VERIFY_S_PER_PAIR = 1.0e-4


def after_planning_s(n_uavs: int) -> float:
    """Seconds kept back from ``--time-limit`` for what follows planning (see ``AFTER_PLANNING_S``)."""
    return AFTER_PLANNING_S + VERIFY_S_PER_UAV * n_uavs + VERIFY_S_PER_PAIR * n_uavs * (n_uavs - 1) / 2


def timeout_reason(sol, time_limit_s: float, max_ct_nodes: int, spent_s: float | None = None) -> str:
    """Which limit ran out (``stats['ran_out']``), with the option that sets it; ``spent_s``: the
    command's seconds so far (start-up included), else the planning time."""
    what = sol.stats.get("ran_out", "")
    stage = sol.stats.get("timeout_stage", "the search")
    parts = []
    for w in what.split(","):
        if w == "time":
            spent = f"{spent_s:.1f} s with start-up" if spent_s is not None else f"{sol.planning_time_s:.1f} s"
            parts.append(f"the time limit ran out ({spent} of {time_limit_s:g} s, --time-limit)")
        elif w == "ct_nodes":
            parts.append(f"the constraint-tree node limit ran out ({sol.stats.get('ct_nodes')} of {max_ct_nodes} "
                         f"nodes, --max-ct-nodes)")
        elif w == "expansions":
            parts.append(f"a low-level search ran out of expansions ({sol.stats.get('expansions', 0)} in all)")
        elif w == "horizon":
            parts.append("a low-level search reached its time horizon or retry cap")
    if not parts:
        return "the solution does not say which limit ran out"
    return "; ".join(parts) + f" during {stage}"


def run_plan(args) -> int:
    """``--time-limit`` counts from the command's start (``args.started``: the process start when
    run as ``python -m planner``): start-up, loading the files, planning and verifying. Planning
    gets what is left after start-up less ``after_planning_s`` for verifying and printing; a
    first run's compile of the kernels (a minute, said on stderr) restarts the count."""
    started = getattr(args, "started", None)
    started = time.perf_counter() if started is None else started
    # the input files first (numpy, YAML, OpenCV: a bad file is said in well under a second), then
    # the planner: its imports and compiled kernels, compiled once on a first run
    grid = load_map(args.map, args.resolution)
    task = load_task(args.task)
    config = PlannerConfig(lam=args.lam, seed=args.seed, shortcut_embedding=not args.no_shortcuts,
                           post_processing=not args.no_post, max_ct_nodes=args.max_ct_nodes)
    warm_up(compile_line())
    if api.compiled_at_warm_up:
        started = time.perf_counter()  # a one-off compile is not the planner's time
    from .verify import verify
    mode = getattr(args, "progress", "auto")
    if mode == "auto":  # -v logs every stage on its own line; a status line rewritten in place would garble them
        enabled = None if not getattr(args, "verbose", False) else False
    else:
        enabled = mode == "always"
    progress = TerminalProgress(enabled=enabled)
    start_up_s = time.perf_counter() - started
    budget_s = max(0.0, args.time_limit - start_up_s - after_planning_s(len(task.uavs)))
    try:
        sol = plan(grid, task, config, deadline_s=budget_s, progress=progress,
                   anytime=getattr(args, "anytime", False))
    finally:
        progress.close()
    print(f"status: {sol.status}" + (f" ({sol.message})" if sol.message else ""))
    if sol.status == "timeout":
        print(f"timeout: {timeout_reason(sol, args.time_limit, args.max_ct_nodes, time.perf_counter() - started)}")
    print(f"planning time: {sol.planning_time_s:.3f} s")
    code = 0 if sol.status == "solved" else 1
    verify_s = None
    if sol.paths:
        t0 = time.perf_counter()
        report = verify(grid, task, sol)
        verify_s = time.perf_counter() - t0
        print(f"sum of arrival times: {sol.sum_of_arrival_times_s:.2f} s")
        if "anytime_first_cost_s" in sol.stats:
            print(f"anytime: first plan {sol.stats['anytime_first_cost_s']:.2f} s, "
                  f"{sol.stats.get('anytime_improved_rounds', 0)} of {sol.stats.get('anytime_rounds', 0)} rounds improved it")
        print(f"minimum separation: {report.min_separation_m:.3f} m (d_min {task.d_min_m} m)")
        if not report.ok:
            print(f"verifier: {report.summary()}")
            code = 1
        for p in sol.paths:
            print(f"  {p.name}: arrives at {p.arrival_s:.2f} s, path {p.length_m:.2f} m")
    checked = f", verification {verify_s:.2f} s" if verify_s is not None else ""
    print(f"wall time: {time.perf_counter() - started:.2f} s of --time-limit {args.time_limit:g} s "
          f"(start-up {start_up_s:.2f} s, planning {sol.planning_time_s:.2f} s{checked})")
    if args.out:
        sol.save(args.out, task)
        print(f"wrote {args.out}")
    if args.png and sol.paths:
        from .draw import draw_plan

        draw_plan(grid, sol.paths, task).save(args.png)
        print(f"wrote {args.png}")
    return code
