"""``python -m mission_io convert solution.json --frame fleet.toml --format plan|waypoints --out DIR``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from planner.errors import PlannerError
from planner.solution import load_solution

from .convert import fleet_missions, map_fence, write_files
from .errors import MissionFormatError
from .fleet import load_fleet


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mission_io", description="mission files from plans")
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("convert", help="write one mission file per UAV of a solution")
    c.add_argument("solution", type=Path)
    c.add_argument("--frame", type=Path, required=True, help="fleet.toml: geodetic frame, altitudes, end actions")
    c.add_argument("--format", choices=("plan", "waypoints"), default="plan")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--start-delay", type=float, default=None,
                   help="relative NAV_DELAY seconds after takeoff (default: none; the GCS sets a time of day)")
    args = parser.parse_args(argv)
    try:
        fleet = load_fleet(args.frame)
        solution = load_solution(args.solution)
        if solution.status != "solved":
            print(f"error: {args.solution}: status is {solution.status!r}; nothing to convert", file=sys.stderr)
            return 1
        missions = fleet_missions(solution, fleet, start_delay_s=args.start_delay)
        fence = map_fence(fleet) if args.format == "plan" else None
        for p in write_files(missions, args.out, args.format, fence):
            print(f"wrote {p}")
        return 0
    except (MissionFormatError, PlannerError, KeyError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
