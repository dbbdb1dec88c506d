"""``python -m mission_io convert solution.json --frame fleet.toml --format plan|waypoints --out DIR``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from planner.errors import PlannerError
from planner.maps.mapio import load_map
from planner.solution import load_solution

from .convert import check_solution, fleet_missions, map_fence, write_files
from .errors import MissionFormatError
from .fleet import load_fleet
from .mission_set import plan_identity
from .start import describe_start, parse_start_at, start_delay_arg


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m mission_io", description="mission files from plans",
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("convert", help="write one mission file per UAV of a solution, as one set",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    c.add_argument("solution", type=Path, help="the planner's solution JSON (timed paths, metres and seconds)")
    c.add_argument("--frame", type=Path, required=True, help="fleet.toml: geodetic frame, altitudes, end actions")
    c.add_argument("--format", choices=("plan", "waypoints"), default="plan",
                   help="QGroundControl .plan (JSON) or .waypoints (QGC WPL 110 text)")
    c.add_argument("--out", type=Path, required=True, help="folder for the files, one per UAV (written as one set)")
    start = c.add_mutually_exclusive_group()
    start.add_argument("--start-delay", type=start_delay_arg, default=None, metavar="S",
                       help="every mission waits S seconds after takeoff (relative NAV_DELAY)")
    start.add_argument("--start-at", default=None, metavar="HH:MM:SS",
                       help="every mission waits until the next such time of day, UTC (time-of-day NAV_DELAY)")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        start_utc_s = None if args.start_at is None else parse_start_at(args.start_at)
        fleet = load_fleet(args.frame)
        solution = load_solution(args.solution)
        grid = load_map(fleet.map_path, 0.5)
        check_solution(solution, fleet, args.solution, grid)
        missions = fleet_missions(solution, fleet, start_utc_s=start_utc_s, start_delay_s=args.start_delay)
        fence = map_fence(fleet) if args.format == "plan" else None
        paths = write_files(missions, args.out, args.format, fence,
                            plan_identity(solution, fleet, start_utc_s, args.start_delay))
    except (MissionFormatError, PlannerError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"wrote {p}")
    print(describe_start(start_utc_s, args.start_delay))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
