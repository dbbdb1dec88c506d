"""The verdict of a flight: one line, ``FLIGHT OK`` or ``FLIGHT FAILED: <first problem>``, its
exit code, and what the picture of the flight marks.

What is judged is what the vehicles did, by the one judge, ``planner.verify``: the separation
(d_min) of every pair and the obstacle clearance (the UAV radius) of every vehicle, exact
between samples. ``gcs demo`` judges the simulator's flight logs (true positions); ``gcs start``
and ``plan-and-upload --start`` judge the positions every vehicle's own telemetry reported during
the flight (``Supervisor.tracks``; on real vehicles the true positions are not known). Only
separation and obstacle violations count here: the flown speed, starts and goals are the
planner's business, judged before anything flew.

A track says nothing of its vehicle before its first sample or after its last one, and the
tracks of telemetry do not all begin and end at the same instant. So each vehicle's obstacle
clearance is judged over its whole track, and each pair's separation over the time both tracks
cover (``judge_tracks``): nothing is judged on a position made up by holding a track's end.

A flight that did not finish (failed, aborted, landed in place by a stall of the ground station)
or in which a vehicle did not arrive is FLIGHT FAILED too, with its reason. Exit codes: 0 ``FLIGHT
OK``; 6 a violation as flown or seen in telemetry; 5 no violation, but the flight did not finish
or a vehicle did not arrive.
"""
from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from planner.verify_kinds import ViolationKind

if TYPE_CHECKING:  # the planner is imported where it is used: ``gcs`` starts without it
    from planner.maps.freespace import FreeSpaceChecker
    from planner.solution import TimedPath
    from planner.verify import VerifyReport, Violation

EXIT_OK = 0
EXIT_NOT_FINISHED = 5
EXIT_VIOLATION = 6
#: what a flight can break (the rest of ``planner.verify``'s checks are about plans)
JUDGED_KINDS = (ViolationKind.SEPARATION, ViolationKind.OBSTACLE)
SOURCES = ("(flight logs)", "(telemetry)")  # what a violation was seen in, at the end of its problem
FLOWN_SPEED_M_S = 100.0  # the flown speed is not the question here (and a task must have a finite one)


def _window(p: TimedPath, t_from: float, t_to: float) -> TimedPath:
    """The part of ``p`` between t_from and t_to (inside its own span), shifted to start at 0."""
    import numpy as np

    from planner.solution import TimedPath

    inner = (p.t_s > t_from) & (p.t_s < t_to)
    t = np.concatenate([[t_from], p.t_s[inner], [t_to]]) if t_to > t_from else np.array([t_from])
    return TimedPath(p.name, t - t_from, p.position(t))


def _shifted(v: Violation, dt: float) -> Violation:
    return v if v.t_s is None else dataclasses.replace(v, t_s=v.t_s + dt)


def judge_tracks(grid, task, paths: list[TimedPath], checker: FreeSpaceChecker | None = None) -> VerifyReport:
    """``planner.verify`` on tracks of what was flown (times on one axis, in seconds): every
    vehicle's obstacle clearance over its whole track, every pair's separation over the time
    both tracks cover. The report's times are on the tracks' axis; only separation and obstacle
    violations are kept, sorted by time. ``task`` gives d_min, the UAV radius and the UAVs
    (starts and goals are not judged)."""
    from planner.maps.freespace import FreeSpaceChecker
    from planner.solution import SOLVED, Solution
    from planner.verify import VerifyReport, verify

    by_name = {p.name: p for p in paths}
    uavs = {u.name: u for u in task.uavs}
    task = dataclasses.replace(task, speed_m_s=FLOWN_SPEED_M_S)
    checker = checker or FreeSpaceChecker(grid, task.uav_radius_m)
    out = VerifyReport()

    def judge(names, cut):
        sub = dataclasses.replace(task, uavs=tuple(uavs[n] for n in names))
        return verify(grid, sub, Solution(SOLVED, cut, planner="flown"), checker, endpoint_tol_m=math.inf)

    spans = {(float(p.t_s[0]), float(p.t_s[-1])) for p in by_name.values()}
    if len(spans) == 1:  # every track covers the same time (the simulator's logs): one judgement
        (t_from, t_to), = spans
        rep = judge(list(by_name), [_window(p, t_from, t_to) for p in by_name.values()])
        rep.violations = sorted((_shifted(v, t_from) for v in rep.violations if v.kind in JUDGED_KINDS),
                                key=lambda v: (math.inf if v.t_s is None else v.t_s))
        if rep.min_separation_t_s is not None:
            rep.min_separation_t_s += t_from
        return rep
    for n, p in by_name.items():
        rep = judge([n], [_window(p, float(p.t_s[0]), float(p.t_s[-1]))])
        out.violations += [_shifted(v, float(p.t_s[0])) for v in rep.violations if v.kind == ViolationKind.OBSTACLE]
        if rep.min_clearance_m < out.min_clearance_m:
            out.min_clearance_m, out.min_clearance_uav = rep.min_clearance_m, rep.min_clearance_uav
    names = list(by_name)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            pa, pb = by_name[a], by_name[b]
            t_from, t_to = max(pa.t_s[0], pb.t_s[0]), min(pa.t_s[-1], pb.t_s[-1])
            if t_to < t_from:
                continue  # never both seen at once: nothing to judge
            rep = judge([a, b], [_window(pa, t_from, t_to), _window(pb, t_from, t_to)])
            out.violations += [_shifted(v, t_from) for v in rep.violations if v.kind == ViolationKind.SEPARATION]
            if rep.min_separation_m < out.min_separation_m:
                out.min_separation_m, out.min_separation_pair = rep.min_separation_m, rep.min_separation_pair
                out.min_separation_t_s = None if rep.min_separation_t_s is None else rep.min_separation_t_s + t_from
                out.min_separation_xy_m = rep.min_separation_xy_m
    out.violations.sort(key=lambda v: (math.inf if v.t_s is None else v.t_s))
    return out


def describe(v: Violation, task) -> str:
    """A violation in words: 'uav6 and uav8 0.407 m apart at t 12.3 s, d_min is 0.5 m'."""
    when = "" if v.t_s is None else f" at t {v.t_s:.1f} s"
    if v.kind == ViolationKind.SEPARATION:
        return f"{v.uav} and {v.other} {task.d_min_m - v.shortfall_m:.3f} m apart{when}, d_min is {task.d_min_m:g} m"
    if v.kind == ViolationKind.OBSTACLE:
        where = "" if v.xy_m is None else f" near ({v.xy_m[0]:.2f}, {v.xy_m[1]:.2f}) m"
        return (f"{v.uav} {task.uav_radius_m - v.shortfall_m:.3f} m from an obstacle{when}{where}, its radius is "
                f"{task.uav_radius_m:g} m")
    return str(v)


@dataclass
class Mark:
    """A violation on the picture: a label and the positions of the vehicles concerned."""

    label: str
    points: list[tuple[float, float]]


@dataclass
class Verdict:
    problems: list[str] = field(default_factory=list)  # the first is the verdict's
    exit_code: int = EXIT_OK
    report: VerifyReport | None = None  # what was judged (None: nothing flew)
    source: str = ""  # "flight logs" or "telemetry"
    marks: list[Mark] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def line(self) -> str:
        """``FLIGHT OK`` or ``FLIGHT FAILED: <first problem>`` (the count of the others after it)."""
        if self.ok:
            return "FLIGHT OK"
        more = f" (and {len(self.problems) - 1} more problem(s), above)" if len(self.problems) > 1 else ""
        return f"FLIGHT FAILED: {self.problems[0]}{more}"


def flight_verdict(flight, task, judged: VerifyReport | None, paths: list[TimedPath] | None,
                   source: str) -> Verdict:
    """The verdict of a flight (``gcs.flight.Flight``, run or failed) from what was judged of
    it (``judge_tracks`` of ``paths``; None: nothing was, e.g. nobody took off)."""
    from .flight import FlightState

    v = Verdict(report=judged, source=source)
    by_name = {p.name: p for p in paths or []}
    for x in (judged.violations if judged is not None else []):
        v.problems.append(f"{describe(x, task)} ({source})")
        v.marks.append(_mark(x, task, by_name))
    if v.problems:
        v.exit_code = EXIT_VIOLATION
    state = getattr(flight, "state", None)
    if state in (FlightState.FAILED, FlightState.ABORTED) or getattr(flight, "error", None):
        v.problems.append(f"the flight {state.value if state else 'failed'}: {flight.error}")
    elif state is not FlightState.DONE:
        v.problems.append(f"the flight did not finish (it is {state.value if state else 'not started'})")
    else:
        report = flight.report
        missing = [n for n in flight.names if report is None or n not in report.arrival_error_s]
        lost = getattr(flight, "lost", {})
        for n in (n for n in missing if n in lost):
            tau, why = lost[n]
            v.problems.append(f"{n} was lost at tau {tau:.1f} s ({why}) and landed in place; the others were "
                              "replanned round it")
        missing = [n for n in missing if n not in lost]
        if missing:
            v.problems.append(f"{', '.join(missing)} did not arrive")
        unseen = [n for n in flight.names if n not in by_name]
        if unseen:
            v.problems.append(f"no {source} of {', '.join(unseen)}: its flight was not judged")
    if v.problems and v.exit_code == EXIT_OK:
        v.exit_code = EXIT_NOT_FINISHED
    return v


def _mark(x: Violation, task, paths: dict[str, TimedPath]) -> Mark:
    if x.kind == ViolationKind.SEPARATION and x.t_s is not None:
        pts = [tuple(map(float, paths[n].position(x.t_s))) for n in (x.uav, x.other) if n in paths]
        d = task.d_min_m - x.shortfall_m
        return Mark(f"{x.uav}-{x.other} {d:.3f} m at t {x.t_s:.1f} s", pts or ([x.xy_m] if x.xy_m else []))
    return Mark(f"{x.uav} {task.uav_radius_m - x.shortfall_m:.3f} m from an obstacle",
                [x.xy_m] if x.xy_m is not None else [])


def hold_positions(flight, plan) -> list[tuple[float, float]]:
    """Where the fleet was meant to be when each of its holds began: every vehicle's flyable
    trajectory at the fleet time of the hold (where the clock stopped them; they track it within
    the margin)."""
    import numpy as np

    report = getattr(flight, "report", None)
    if report is None or not report.holds:
        return []
    taus = np.array([tau for tau, _ in report.holds], dtype=float)
    out = []
    for p in plan.flyable.paths.values():
        out += [tuple(map(float, xy)) for xy in p.state(taus)[0]]
    return out


def judge_telemetry(flight, plan) -> Verdict:
    """The verdict of a flight flown by the ground station, from the tracks its supervisor
    recorded of every vehicle's telemetry (``Supervisor.telemetry_paths``)."""
    sup = getattr(flight, "supervisor", None)
    paths = sup.telemetry_paths() if sup is not None else []
    judged = judge_tracks(plan.grid, plan.task, paths) if paths else None
    return flight_verdict(flight, plan.task, judged, paths, "telemetry")


def describe_judged(rep: VerifyReport, what: str) -> str:
    """One line of what was judged: closest pair, smallest clearance, and the verdict on them."""
    pair = " and ".join(rep.min_separation_pair or ("-", "-"))
    clearance = "-" if rep.min_clearance_uav is None else f"{rep.min_clearance_m:.3f} m ({rep.min_clearance_uav})"
    return (f"{what}: minimum separation {rep.min_separation_m:.3f} m between {pair}; obstacle clearance beyond "
            f"the UAV radius {clearance}; {'no violation' if rep.ok else f'{len(rep.violations)} violation(s)'}")


def exit_code_of(line: str) -> int:
    """The exit code of a verdict line (as ``Verdict.exit_code``: a violation is named first,
    with what it was seen in)."""
    if line == "FLIGHT OK":
        return EXIT_OK
    first = line.removeprefix("FLIGHT FAILED: ").split(" (and ", 1)[0]
    return EXIT_VIOLATION if first.endswith(SOURCES) else EXIT_NOT_FINISHED


#: set once this process has printed a verdict line (``gcs.cli`` prints one for a flying command
#: that ended before it flew)
said = threading.Event()


def say_line(line: str, say=None) -> None:
    (say or (lambda text: print(text, flush=True)))(line)
    said.set()


def print_verdict(verdict: Verdict, say=None) -> None:
    """Every problem after the first (the first is in the verdict), then the verdict line, last."""
    say = say or (lambda text: print(text, flush=True))
    for p in verdict.problems[1:]:
        say(f"  also: {p}")
    say_line(verdict.line, say)


def picture(plan, verdict: Verdict, flown_tracks=None, holds=()):
    """``planner.draw.draw_plan`` of the plan with the flown tracks, the verdict as its title, a
    red marker at every vehicle of a violation where it was, and the holds' positions."""
    from planner.draw import draw_plan

    return draw_plan(plan.grid, plan.solution.paths, plan.task, flown_tracks, title=verdict.line,
                     title_ok=verdict.ok, violations=[(m.label, m.points) for m in verdict.marks], holds=list(holds))
