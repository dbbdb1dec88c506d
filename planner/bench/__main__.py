import argparse
from pathlib import Path

from . import build


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m planner.bench", description="planner benchmarks")
    sub = parser.add_subparsers(dest="which", required=True)
    b = sub.add_parser("build", help="map load, distance field, GVD, graph and LRCG times and sizes")
    b.add_argument("--repeat", type=int, default=5)
    b.add_argument("--json", type=Path, default=None, help="also write the raw rows here")
    b.set_defaults(func=build.run)
    try:
        from . import plan
    except ImportError:
        plan = None
    if plan is not None:
        plan.add_parser(sub)
    from . import maze, packed, paper, scale

    paper.add_parser(sub)
    scale.add_parser(sub)
    maze.add_parser(sub)
    packed.add_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


raise SystemExit(main())
