"""``python -m planner plan``: plan a task on a map, print a summary, write solution.json and a PNG."""
from __future__ import annotations

from pathlib import Path

from .api import PlannerConfig, plan
from .mapio import load_map
from .task import load_task
from .verify import verify


def add_plan_parser(sub) -> None:
    p = sub.add_parser("plan", help="plan deconflicted timed paths for a task")
    p.add_argument("--map", type=Path, required=True, help="ROS .yaml or Moving AI .map")
    p.add_argument("--task", type=Path, required=True, help="task.toml")
    p.add_argument("--out", type=Path, help="write the solution here (solution.json format)")
    p.add_argument("--png", type=Path, help="draw the paths on the map")
    p.add_argument("--resolution", type=float, default=0.5, help="metres per cell of a Moving AI map")
    p.add_argument("--time-limit", type=float, default=30.0, help="planning deadline (s)")
    p.add_argument("--lam", type=float, default=0.6, help="simplification coefficient lambda")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-shortcuts", action="store_true", help="ablation NSE: no shortcut-path embedding")
    p.add_argument("--no-post", action="store_true", help="ablation NPP: no CDPS post-processing")
    p.set_defaults(func=run_plan)


def run_plan(args) -> int:
    grid = load_map(args.map, args.resolution)
    task = load_task(args.task)
    config = PlannerConfig(lam=args.lam, seed=args.seed, shortcut_embedding=not args.no_shortcuts,
                           post_processing=not args.no_post)
    sol = plan(grid, task, config, deadline_s=args.time_limit)
    print(f"status: {sol.status}" + (f" ({sol.message})" if sol.message else ""))
    print(f"planning time: {sol.planning_time_s:.3f} s")
    code = 0 if sol.status == "solved" else 1
    if sol.paths:
        report = verify(grid, task, sol)
        print(f"sum of arrival times: {sol.sum_of_arrival_times_s:.2f} s")
        print(f"minimum separation: {report.min_separation_m:.3f} m (d_min {task.d_min_m} m)")
        if not report.ok:
            print(f"verifier: {report.summary()}")
            code = 1
        for p in sol.paths:
            print(f"  {p.name}: arrives at {p.arrival_s:.2f} s, {p.length_m:.2f} m")
    if args.out:
        sol.save(args.out, task)
        print(f"wrote {args.out}")
    if args.png and sol.paths:
        from .draw import draw_plan

        draw_plan(grid, sol.paths, task).save(args.png)
        print(f"wrote {args.png}")
    return code
