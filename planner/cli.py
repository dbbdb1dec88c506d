"""``python -m planner show|plan``: look at a map's LRCG, plan a task."""
from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

from .cli_help import HelpFormatter  # noqa: F401 (planner.cli.HelpFormatter: the gcs CLI uses it too)
from .errors import PlannerError


def _cmd_show(args) -> int:
    from .maps.mapio import load_map

    grid = load_map(args.map, args.resolution)  # a bad map file is said before the planner is imported
    from .api import compile_line, warm_up
    from .graph.environment import Environment
    from .graph.refine import GraphView, RefinementCache

    warm_up(compile_line())
    env = Environment.build(grid, args.uav_radius, args.lam)
    view = None
    if args.refine_all:
        view = GraphView(env.lrcg, RefinementCache(env.lrcg)).refine(
            {e: args.refine_all for e in range(len(env.lrcg.edges))})
    from .draw import draw_environment

    draw_environment(env, view).save(args.out)
    sizes = env.sizes()
    refined = f", {len(view.refined)} edges refined into {args.refine_all}" if view else ""
    print(f"{args.map}: {sizes['vertices']} vertices, {sizes['edges']} edges, {sizes['circles']} circles"
          f"{refined}; wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    fmt = HelpFormatter
    parser = argparse.ArgumentParser(prog="python -m planner", description="LRCG multi-UAV planner", formatter_class=fmt)
    parser.add_argument("-v", "--verbose", action="store_true", help="log each planning stage as it begins")
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="draw a map's GVD and LRCG to a PNG", formatter_class=fmt)
    show.add_argument("map", type=Path, help="map file: ROS map_server .yaml or Moving AI .map")
    show.add_argument("--out", type=Path, default=Path("lrcg.png"), help="the PNG to write")
    show.add_argument("--refine-all", type=int, default=0, metavar="L",
                      help="refine every edge into L sub-paths (0: none)")
    show.add_argument("--resolution", type=float, default=0.5,
                      help="metres per cell of a Moving AI .map (ROS maps carry their own)")
    show.add_argument("--uav-radius", type=float, default=0.15, help="obstacle inflation, metres")
    show.add_argument("--lam", type=float, default=0.6, help="simplification coefficient lambda of eq. (14), in (0, 1]")
    show.set_defaults(func=_cmd_show)
    _add_plan_parser(sub)
    return parser


def _add_plan_parser(sub) -> None:
    try:
        from .plan_cli import add_plan_parser
    except ImportError:  # planning not built yet
        return
    add_plan_parser(sub)


def quiet_on_closed_pipe(run) -> int:
    """``run()``'s exit code; when the reader of stdout has gone (``| head``), stop quietly with
    141 (128 + SIGPIPE, what a shell reports for a killed writer) instead of an error."""
    try:
        code = run()
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        try:  # the interpreter flushes stdout again at exit: point it at /dev/null first
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141


def process_age_s() -> float | None:
    """Seconds since this process started (Linux: its start time in ``/proc/self/stat`` against
    ``/proc/uptime``, to the clock tick, 10 ms), or None where that cannot be read."""
    try:
        with open("/proc/self/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # the command name may hold spaces
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - int(fields[19]) / os.sysconf("SC_CLK_TCK"))  # field 22: starttime
    except (OSError, ValueError, IndexError):
        return None


def process_started() -> float:
    """The ``time.perf_counter()`` value at which this process started (interpreter start-up
    and imports included; now, where that cannot be read): ``python -m planner plan`` counts
    its ``--time-limit`` from there."""
    age = process_age_s()
    return time.perf_counter() - (age or 0.0)


def main(argv=None, started: float | None = None) -> int:
    """The command line; ``started`` (a ``time.perf_counter()`` value, default now) is when the
    command began, from which ``plan --time-limit`` counts."""
    started = time.perf_counter() if started is None else started
    args = build_parser().parse_args(argv)
    args.started = started
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    return quiet_on_closed_pipe(lambda: _run(args))


def _run(args) -> int:
    try:
        return args.func(args)
    except BrokenPipeError:
        raise
    except (PlannerError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
