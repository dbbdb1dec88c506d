"""``python -m mission_io convert solution.json --frame fleet.toml --format plan|waypoints --out DIR``."""
from __future__ import annotations

import argparse
import calendar
import re
import sys
import time
from pathlib import Path

from planner.errors import PlannerError
from planner.mapio import load_map
from planner.solution import load_solution

from .convert import check_solution, fleet_missions, map_fence, write_files
from .errors import MissionFormatError
from .fleet import load_fleet


def _time_of_day(text: str) -> float:
    """``HH:MM:SS`` (UTC) as the UNIX time of that time of day, today; only the time of day is
    encoded (the NAV_DELAY item waits for it)."""
    m = re.fullmatch(r"(\d{1,2}):(\d{2}):(\d{2})", text)
    if not m or int(m[1]) > 23 or int(m[2]) > 59 or int(m[3]) > 59:
        raise argparse.ArgumentTypeError(f"expected HH:MM:SS in UTC, got {text!r}")
    day = time.gmtime()
    return float(calendar.timegm((day.tm_year, day.tm_mon, day.tm_mday, int(m[1]), int(m[2]), int(m[3]))))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mission_io", description="mission files from plans")
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("convert", help="write one mission file per UAV of a solution, as one set")
    c.add_argument("solution", type=Path)
    c.add_argument("--frame", type=Path, required=True, help="fleet.toml: geodetic frame, altitudes, end actions")
    c.add_argument("--format", choices=("plan", "waypoints"), default="plan")
    c.add_argument("--out", type=Path, required=True)
    start = c.add_mutually_exclusive_group()
    start.add_argument("--start-delay", type=float, default=None, metavar="S",
                       help="every mission waits S seconds after takeoff (relative NAV_DELAY)")
    start.add_argument("--start-at", type=_time_of_day, default=None, metavar="HH:MM:SS",
                       help="every mission waits until this time of day, UTC (time-of-day NAV_DELAY)")
    args = parser.parse_args(argv)
    if args.start_delay is not None and not 0 <= args.start_delay < 86400:
        parser.error(f"--start-delay: expected seconds in [0, 86400), got {args.start_delay}")
    try:
        fleet = load_fleet(args.frame)
        solution = load_solution(args.solution)
        grid = load_map(fleet.map_path, 0.5)
        check_solution(solution, fleet, args.solution, grid)
        missions = fleet_missions(solution, fleet, start_utc_s=args.start_at, start_delay_s=args.start_delay)
        fence = map_fence(fleet) if args.format == "plan" else None
        paths = write_files(missions, args.out, args.format, fence)
    except (MissionFormatError, PlannerError, KeyError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"wrote {p}")
    if args.start_at is not None:
        print(f"start: every mission waits until {time.strftime('%H:%M:%S', time.gmtime(args.start_at))} UTC")
    elif args.start_delay is not None:
        print(f"start: every mission waits {args.start_delay:g} s after its takeoff")
    else:
        print("start: none written; the missions have no common start (the vehicles must be started together, "
              "e.g. by gcs start)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
