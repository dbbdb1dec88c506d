"""``python -m planner.bench paper``: the paper's section 6, rerun on this machine.

LRCG against PBS, LNS, CBS (occupancy-grid lattice) and CBS-MP (per-UAV PRMs) on the bundled
scenario maps and the public maps: Tables 1-3 and Figures 9-13 of the paper, as a Markdown
report with PNG box plots and the raw JSON of every run. Every plan is verified; failures,
timeouts and invalid plans are counted and shown.

``--quick`` runs a small subset (two instances per group, 2 and 4 UAVs, a 0.2 m lattice, short
deadlines, one public map) in under two minutes; the tests run it.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from ..files import atomic_write_bytes
from .common import machine
from .experiments import (
    ALL_PLANNERS,
    GRID_PLANNERS,
    Job,
    Maps,
    params,
    public_maps,
    run_job,
)
from .report import TABLE_REPEATS, write_report

TABLE_SECTIONS = ("table", "table-coarse")


@dataclass(frozen=True)
class Settings:
    """What the report runs (defaults: the paper's, within what a 2-core machine does in an hour)."""

    instances: int = 16  # seeded random instances / repetitions per group (paper: 16)
    counts: tuple[int, ...] = (2, 4, 8, 16)  # UAV counts of Figure 9
    grid_counts: tuple[int, ...] = (2, 4, 8)  # ... at which the grid baselines run too
    prm_sizes: tuple[int, ...] = (100, 200, 500, 1000, 2000)  # N_V of Figure 10
    lams: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)  # lambda of Figure 11
    lam_uavs: int = 8
    ablation_uavs: int = 4  # Figure 12 (paper: four UAVs)
    deadline_s: float = 60.0  # tables and public maps
    figure_deadline_s: float = 20.0  # figures
    grid_spacing_m: float = 0.0  # lattice of the grid baselines; 0 = the map's own cells (as the paper)
    coarse_spacing_m: float = 0.2  # a second, coarser lattice for the tables (0: none)
    table_maps: tuple[str, ...] = ("scenario1", "scenario2")
    table_tasks: tuple[tuple, ...] = (("swap", 1), ("swap", 2), ("edge", 8))
    eight_uav_maps: tuple[str, ...] = ("scenario1", "scenario2")
    public_uavs: int = 4
    public_only: tuple[str, ...] = ()  # restrict the public maps to these names (empty: all)


QUICK = Settings(instances=2, counts=(2, 4), grid_counts=(2,), prm_sizes=(100, 500), lams=(0.2, 1.0), lam_uavs=4,
                 deadline_s=3.0, figure_deadline_s=3.0, grid_spacing_m=0.2, coarse_spacing_m=0.0,
                 table_tasks=(("swap", 1), ("swap", 2), ("edge", 8)), eight_uav_maps=("scenario1",),
                 public_uavs=2, public_only=("movingai/room-64-64-8",))


def grid_params(planner: str, spacing: float, **kw) -> tuple:
    return params(grid_spacing_m=spacing, **kw) if planner in GRID_PLANNERS else params(**kw)


def build_jobs(s: Settings) -> list[Job]:
    jobs: list[Job] = []
    for m in s.table_maps:
        for spec in s.table_tasks:
            if spec[0] == "edge" and m not in s.eight_uav_maps:
                continue
            for p in ALL_PLANNERS:
                jobs.append(Job("table", p, m, spec, s.deadline_s, grid_params(p, s.grid_spacing_m)))
            if s.coarse_spacing_m and s.coarse_spacing_m != s.grid_spacing_m:
                for p in GRID_PLANNERS:
                    jobs.append(Job("table-coarse", p, m, spec, s.deadline_s, params(grid_spacing_m=s.coarse_spacing_m)))
    seeds = range(s.instances)
    for n in s.counts:
        for k in seeds:
            for p in ALL_PLANNERS:
                if p in GRID_PLANNERS and n not in s.grid_counts:
                    continue
                jobs.append(Job("fig9", p, "scenario1", ("random", n, k), s.figure_deadline_s,
                                grid_params(p, s.grid_spacing_m)))
    for pairs in (1, 2):
        for nv in s.prm_sizes:
            for k in seeds:
                jobs.append(Job("fig10", "cbs-mp", "scenario1", ("swap", pairs), s.figure_deadline_s,
                                params(prm_vertices=nv, seed=k)))
    for lam in s.lams:
        for k in seeds:
            jobs.append(Job("fig11", "lrcg", "scenario1", ("random", s.lam_uavs, k), s.figure_deadline_s, params(lam=lam)))
    for variant in ({}, {"shortcut_embedding": False}, {"post_processing": False}):
        for k in seeds:
            jobs.append(Job("fig12", "lrcg", "scenario1", ("random", s.ablation_uavs, k), s.figure_deadline_s,
                            params(**variant)))
    for spec in (("swap", 1), ("swap", 2), ("edge", 8)):
        for k in seeds:  # Figure 13; its 2- and 4-UAV runs are also Figure 10's LRCG reference
            jobs.append(Job("fig13", "lrcg", "scenario1", spec, s.figure_deadline_s, params(seed=k)))
    for m in public_maps():
        if s.public_only and m not in s.public_only:
            continue
        spec = ("scen", s.public_uavs) if m.startswith("movingai/") else ("random", s.public_uavs, 0)
        for p in ALL_PLANNERS:
            jobs.append(Job("public", p, m, spec, s.deadline_s, grid_params(p, s.grid_spacing_m)))
    return jobs


def run_table_job(job: Job, maps: Maps) -> dict:
    """A table's run, repeated ``TABLE_REPEATS`` times while it solves: the row of the median
    planning time, with every run's time in ``planning_times_s``. One run of each table task
    varied by 10-80 % from run to run and from the run before it (the first run of a process
    also loads compiled kernels), which decided which planner looked faster on the 2-UAV tasks;
    the plans themselves are the same every time (seeded)."""
    runs = [run_job(job, maps)]
    while len(runs) < TABLE_REPEATS and runs[-1]["status"] == "solved":
        runs.append(run_job(job, maps))
    times = [r["planning_time_s"] for r in runs]
    row = sorted(runs, key=lambda r: r["planning_time_s"])[(len(runs) - 1) // 2]
    return {**row, "planning_times_s": times, "statuses": [r["status"] for r in runs]}


def run_all(jobs: list[Job], maps: Maps, log=print) -> list[dict]:
    rows = []
    t0 = time.perf_counter()
    for k, job in enumerate(jobs, 1):
        row = run_table_job(job, maps) if job.section in TABLE_SECTIONS else run_job(job, maps)
        rows.append(row)
        cost = f"  total path time {row['total_path_time_s']:8.2f} s" if "total_path_time_s" in row else ""
        note = f"  ({row['message'][:80]})" if row["status"] != "solved" and row.get("message") else ""
        log(f"[{k:4d}/{len(jobs)} {time.perf_counter() - t0:6.0f} s] {job.section:<12} {job.map:<22} "
            f"{job.task_label:<16} {job.planner:<6} {dict(job.params)!s:<36} {row['status']:<11} "
            f"{row['planning_time_s']:8.3f} s{cost}{note}", flush=True)
    return rows


def add_parser(sub) -> None:
    p = sub.add_parser("paper", help="the paper's Tables 1-3 and Figures 9-13 against the four baselines")
    p.add_argument("--out", type=Path, default=Path("paper-report"),
                   help="directory for the PNG figures and results.json (default ./paper-report)")
    p.add_argument("--report", type=Path, default=None, help="the Markdown report (default OUT/BENCHMARKS.md)")
    p.add_argument("--quick", action="store_true", help="a small subset in under two minutes")
    p.add_argument("--instances", type=int, default=None, help="random instances / repetitions per group")
    p.add_argument("--deadline", type=float, default=None, help="planning deadline of table and public-map runs (s)")
    p.add_argument("--figure-deadline", type=float, default=None, help="planning deadline of figure runs (s)")
    p.add_argument("--grid-spacing", type=float, default=None,
                   help="lattice of the grid baselines in metres (0: the map's own cells)")
    p.add_argument("--from-results", type=Path, default=None, metavar="JSON",
                   help="write the report again from an earlier results.json instead of running")
    p.set_defaults(func=run)


def rewrite(args) -> int:
    """The report again from a results.json (after changing the report, not the planners)."""
    data = json.loads(args.from_results.read_text())
    s = Settings(**{k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
                    for k, v in data["meta"]["settings"].items()})
    out = args.out if args.out != Path("paper-report") else args.from_results.parent
    report = args.report or out / "BENCHMARKS.md"
    write_report(report, out, data["rows"], data["meta"], Maps(), s)
    print(f"report: {report}")
    return 0


def run(args) -> int:
    if args.from_results is not None:
        return rewrite(args)
    s = QUICK if args.quick else Settings()
    for key, value in (("instances", args.instances), ("deadline_s", args.deadline),
                       ("figure_deadline_s", args.figure_deadline), ("grid_spacing_m", args.grid_spacing)):
        if value is not None:
            s = replace(s, **{key: value})
    jobs = build_jobs(s)
    print(f"{len(jobs)} runs; progress: [run/total elapsed] section map task planner parameters status time")
    t0 = time.perf_counter()
    maps = Maps()
    rows = run_all(jobs, maps)
    elapsed = time.perf_counter() - t0
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    report = args.report or out / "BENCHMARKS.md"
    meta = {"command": "python -m planner.bench paper" + (" --quick" if args.quick else "")
            + "".join(f" --{k} {v}" for k, v in (("instances", args.instances), ("deadline", args.deadline),
                                                 ("figure-deadline", args.figure_deadline),
                                                 ("grid-spacing", args.grid_spacing)) if v is not None)
            + (f" --out {args.out}" if args.out != Path("paper-report") else "")
            + (f" --report {args.report}" if args.report else ""),
            "machine": machine(), "settings": asdict(s), "elapsed_s": elapsed,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    atomic_write_bytes(out / "results.json", json.dumps({"meta": meta, "rows": rows}, indent=1, default=float).encode())
    write_report(report, out, rows, meta, maps, s)
    print(f"\nreport: {report}  figures and results.json: {out}  ({elapsed:.0f} s)")
    return 0


def main(argv=None) -> int:  # for tests: the same as ``python -m planner.bench paper ...``
    parser = argparse.ArgumentParser(prog="python -m planner.bench")
    add_parser(parser.add_subparsers(dest="which", required=True))
    args = parser.parse_args(["paper", *(argv or [])])
    return args.func(args)
