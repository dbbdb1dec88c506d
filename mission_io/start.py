"""The common start a fleet's missions are written with: a UTC time of day (``--start-at``) or a
delay after each vehicle's own take-off (``--start-delay``), or none; one home for both CLIs
(``gcs export`` and ``python -m mission_io convert``)."""
from __future__ import annotations

import argparse
import calendar
import math
import time

from .errors import MissionFormatError

MAX_START_DELAY_S = 86400.0  # a relative start NAV_DELAY of a day or more is a typo, not a plan


def start_delay_problem(delay_s) -> str | None:
    """Why a start delay cannot be written, or None (NaN, negative and huge values are refused)."""
    if not isinstance(delay_s, (int, float)) or isinstance(delay_s, bool) or not math.isfinite(delay_s) \
            or not 0 <= delay_s < MAX_START_DELAY_S:
        return f"expected seconds in (0, {MAX_START_DELAY_S:.0f}), got {delay_s!r}"
    if delay_s == 0:  # ArduCopter's NAV_DELAY reads param1 <= 0 as a wait for a UTC time of day
        return "0 is no delay to ArduCopter (a NAV_DELAY of 0 s waits for the next whole UTC second): leave it out"
    return None


def start_delay_arg(text: str) -> float:
    """``--start-delay``'s argparse type: one rule for every command that writes missions."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    problem = start_delay_problem(value)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return value


def parse_start_at(text: str, now_s: float | None = None) -> float:
    """The UNIX time of the next ``HH:MM:SS`` UTC at or after now (today, else tomorrow: a
    time-of-day NAV_DELAY waits for the next such time)."""
    try:
        h, m, sec = (int(x) for x in text.split(":"))
        if not (0 <= h < 24 and 0 <= m < 60 and 0 <= sec < 60):
            raise ValueError
    except ValueError:
        raise MissionFormatError("--start-at", None, f"expected a UTC time of day HH:MM:SS, got {text!r}") from None
    now_s = time.time() if now_s is None else now_s
    day = time.gmtime(now_s)
    t = float(calendar.timegm((day.tm_year, day.tm_mon, day.tm_mday, h, m, sec)))
    return t if t >= now_s else t + 86400.0


def describe_start(start_utc_s: float | None, start_delay_s: float | None, now_s: float | None = None) -> str:
    """One line on the start the missions were written with."""
    if start_utc_s is not None:
        now_s = time.time() if now_s is None else now_s
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(start_utc_s))
        return (f"start: every mission waits after take-off until {when} UTC (NAV_DELAY to that time of day; "
                f"UNIX time {start_utc_s:.0f}, {start_utc_s - now_s:.0f} s from now)")
    if start_delay_s is not None:
        return (f"start: every mission waits {start_delay_s:g} s after its own take-off (relative NAV_DELAY): "
                "a common start only if the vehicles take off together")
    return ("start: none: the missions have no common start (no start NAV_DELAY; each vehicle begins its path "
            "as soon as it has taken off); give --start-at HH:MM:SS or --start-delay S for one")
