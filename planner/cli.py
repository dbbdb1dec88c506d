"""``python -m planner show|plan``: look at a map's LRCG, plan a task."""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .environment import Environment
from .errors import PlannerError
from .mapio import load_map
from .refine import GraphView, RefinementCache


def _cmd_show(args) -> int:
    grid = load_map(args.map, args.resolution)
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
    parser = argparse.ArgumentParser(prog="python -m planner", description="LRCG multi-UAV planner")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="draw a map's GVD and LRCG to a PNG")
    show.add_argument("map", type=Path, help="ROS .yaml or Moving AI .map")
    show.add_argument("--out", type=Path, default=Path("lrcg.png"))
    show.add_argument("--refine-all", type=int, default=0, metavar="L", help="refine every edge into L sub-paths")
    show.add_argument("--resolution", type=float, default=0.5, help="metres per cell of a Moving AI map")
    show.add_argument("--uav-radius", type=float, default=0.15, help="obstacle inflation (m)")
    show.add_argument("--lam", type=float, default=0.6, help="simplification coefficient lambda")
    show.set_defaults(func=_cmd_show)
    _add_plan_parser(sub)
    return parser


def _add_plan_parser(sub) -> None:
    try:
        from .plan_cli import add_plan_parser
    except ImportError:  # planning not built yet
        return
    add_plan_parser(sub)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        return args.func(args)
    except PlannerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
