"""The Markdown report of ``python -m planner.bench paper``: tables, figures, and the paper's numbers.

Everything in it is computed from the result rows; the paper's values are quoted next to ours
for comparison. Runs that did not give a verified plan show their status in the tables and are
counted under each figure, never silently left out.
"""
from __future__ import annotations

import os
import platform
import statistics
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from ..graph.roadmap import grid_roadmap
from ..draw import draw_plan
from ..maps.mapgen import corridor_width_range
from ..files import atomic_write_bytes
from ..scenarios import swap_task
from ..solution import TimedPath
from . import plots
from .experiments import ALL_PLANNERS, GRID_PLANNERS

# the paper's Tables 1-3 (section 6), for comparison
PAPER_TABLE1 = {"scenario1": ("300 x 300", "15 x 15", 0.6417, 0.3583, "0.8-2.8"),
                "scenario2": ("300 x 300", "15 x 15", 0.7514, 0.2486, "1.4-4.9")}
PAPER_TABLE2 = {  # (map, UAVs): planner -> (planning time s, total path time s)
    ("scenario1", 2): {"pbs": (3.77, 41.36), "lns": (13.38, 41.54), "cbs": (3.73, 41.31), "cbs-mp": (2.28, 40.96),
                       "lrcg": (1.12, 41.22)},
    ("scenario1", 4): {"pbs": (14.85, 81.77), "lns": (32.19, 84.27), "cbs": (18.55, 81.67), "cbs-mp": (9.13, 81.68),
                       "lrcg": (4.67, 82.56)},
    ("scenario2", 2): {"pbs": (6.61, 41.60), "lns": (24.89, 41.60), "cbs": (9.27, 41.51), "cbs-mp": (3.87, 39.58),
                       "lrcg": (0.86, 40.39)},
    ("scenario2", 4): {"pbs": (18.41, 83.23), "lns": (57.21, 83.23), "cbs": (14.76, 83.15), "cbs-mp": (9.03, 79.31),
                       "lrcg": (2.65, 83.12)},
}
PAPER_TABLE3 = {"pbs": (712.26, 145.76), "lns": (104.30, 151.29), "cbs": (1310.56, 145.04), "cbs-mp": (108.29, 150.09),
                "lrcg": (38.90, 153.03)}
PAPER_RATIOS = {"pbs": "13.0-31.5 %", "lns": "3.5-14.5 %", "cbs": "9.3-30.0 %", "cbs-mp": "22.2-51.2 %"}
NAMES = {"pbs": "PBS", "lns": "LNS", "cbs": "CBS", "cbs-mp": "CBS-MP", "lrcg": "LRCG"}
OK = "solved"
TABLE_REPEATS = 3  # runs of each table task (``paper.run_table_job``): the median time is shown


def _ok(r: dict) -> bool:
    return r["status"] == OK and r.get("verified", False)


def _time_cell(r: dict | None) -> str:
    if r is None:
        return "-"
    if _ok(r):
        return f"{r['planning_time_s']:.3f}"
    if r["status"] == "timeout":
        return f"timeout ({r['deadline_s']:g} s)"
    return r["status"]


def _cost_cell(r: dict | None) -> str:
    return f"{r['total_path_time_s']:.2f}" if r is not None and _ok(r) else "-"


def _table(headers: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def _median(xs):
    return statistics.median(xs) if xs else None


def _q(xs, q):
    return float(np.quantile(xs, q)) if xs else None


def _f(x, fmt=".3f"):
    return "-" if x is None else format(x, fmt)


def _by(rows, section):
    return [r for r in rows if r["section"] == section]


def _index(rows) -> dict:
    return {(r["map"], r["task"], r["planner"]): r for r in rows}


class Report:
    def __init__(self, path: Path, out: Path, rows: list[dict], meta: dict, maps, settings):
        self.path, self.out, self.rows, self.meta, self.maps, self.s = path, out, rows, meta, maps, settings
        self.lines: list[str] = []
        self.figures = plots.available()

    def rel(self, p: Path) -> str:
        return os.path.relpath(p, self.path.parent)

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    # --- sections ---------------------------------------------------------------------------
    def header(self) -> None:
        m = self.meta["machine"]
        cpu = _cpu_model()
        self.add("# Benchmarks: LRCG against the paper's baselines (paper section 6)", "",
                 f"Made by `{self.meta['command']}` on {self.meta['date']}, in {self.meta['elapsed_s'] / 60:.1f} min, "
                 f"on {cpu or platform.processor() or m['machine']} ({m['cpus']} cores), Python {m['python']}, "
                 f"numpy {m['numpy']}. One run at a time, single-threaded.", "",
                 f"Every run's plan is checked by `planner.verify` (exact, continuous time); a run counts as solved only "
                 f"if it passes. Task: UAV radius 0.15 m, d_min 0.5 m, 1 m/s (the paper's). Deadlines: "
                 f"{self.s.deadline_s:g} s for the tables and public maps, {self.s.figure_deadline_s:g} s for the "
                 f"figures. Grid baselines search "
                 + ("the map's own cells (5 cm on the scenario maps, as the paper's \"occupancy grid as the search "
                    "space\")" if not self.s.grid_spacing_m else f"a {self.s.grid_spacing_m:g} m lattice")
                 + f"; CBS-MP samples N_V = 500 per UAV. Raw rows: `{self.rel(self.out / 'results.json')}`.", "",
                 "Planning time is the time of the planning call. For LRCG it excludes building the map's distance "
                 "field, GVD and LRCG, which depend on the map only and are reused by every task (Table 1 gives that "
                 "time); for the baselines it includes building their lattice or roadmaps. In Tables 2 and 3 "
                 f"(and their 0.2 m lattice versions) each planner runs each task {TABLE_REPEATS} times and the "
                 "median time is shown (a run that does not solve is not repeated); every other run is one run.", "")
        if not self.figures:
            self.add("*matplotlib is not installed (`pip install -e .[bench]`): the box plots are left out; their "
                     "tables are below.*", "")

    def counts(self) -> None:
        self.add("## Every run", "")
        per = defaultdict(Counter)
        for r in self.rows:
            per[(r["section"], r["planner"])][r["status"] if r["status"] != OK or r.get("verified") else "invalid"] += 1
        statuses = ["solved", "timeout", "no_solution", "invalid", "error"]
        body = [[sec, NAMES[p], sum(c.values()), *[c.get(s, 0) for s in statuses]] for (sec, p), c in per.items()]
        self.add(*_table(["section", "planner", "runs", *statuses], body), "")
        errors = [r for r in self.rows if r["status"] in ("error", "invalid")]
        for r in errors[:20]:
            self.add(f"- {r['status']}: {r['section']} {r['map']} {r['task']} {NAMES[r['planner']]}: "
                     f"{r.get('message', '')[:300]}")
        if errors:
            self.add("")

    def headline(self) -> None:
        self.add("## Headline: LRCG planning time as a share of each baseline's", "")
        idx = _index(_by(self.rows, "table"))
        coarse = _index(_by(self.rows, "table-coarse"))
        tasks2 = [(m, t) for m in self.s.table_maps for t in ("2-UAV", "4-UAV")]
        tasks3 = [(m, "8-UAV edge") for m in self.s.eight_uav_maps]
        body = []
        for b in ("pbs", "lns", "cbs", "cbs-mp"):
            row = [NAMES[b], _share_range(idx, tasks2, b), _share_range(idx, tasks3, b)]
            if coarse and b in GRID_PLANNERS:
                row += [_share_range(coarse, tasks2, b, lrcg_index=idx), _share_range(coarse, tasks3, b, lrcg_index=idx)]
            elif coarse:
                row += ["", ""]
            row.append(PAPER_RATIOS[b])
            body.append(row)
        headers = ["baseline", "ours, 2- and 4-UAV tasks", "ours, 8-UAV tasks"]
        if coarse:
            headers += [f"ours, {self.s.coarse_spacing_m:g} m lattice, 2/4-UAV", f"{self.s.coarse_spacing_m:g} m lattice, 8-UAV"]
        self.add(*_table(headers + ["paper (Table 2)"], body), "",
                 "A share `< x %` means the baseline did not finish within the deadline, so LRCG's time is less than "
                 "x % of the baseline's.", "")

    def table1(self) -> None:
        self.add("## Table 1: the scenario maps", "")
        body = []
        for name in self.s.table_maps:
            grid = self.maps.grid(name)
            env = self.maps.env(name)
            lo, hi = corridor_width_range(grid)
            spacing = max(self.s.grid_spacing_m, grid.resolution_m)
            lattice, _, _ = grid_roadmap(env.field, swap_task(env, 1), spacing)
            sizes = env.sizes()
            build = sum(env.timings_s.values())
            paper = PAPER_TABLE1.get(name)
            w, h = grid.size_m
            body.append([name, f"{grid.width} x {grid.height}", f"{w:g} x {h:g}", f"{grid.free_ratio():.4f}",
                         f"{1 - grid.free_ratio():.4f}", f"{lo:.2f}-{hi:.2f}", sizes["vertices"], sizes["edges"],
                         sizes["circles"], f"{build:.3f}", lattice.n_vertices,
                         "" if paper is None else f"{paper[2]:.4f} / {paper[3]:.4f} / {paper[4]}"])
        self.add(*_table(["map", "cells", "size m", "free-space ratio", "obstacle density", "corridor width m",
                          "LRCG vertices", "LRCG edges", "LRCG discs", "LRCG build s", "grid lattice vertices",
                          "paper: free / density / widths"], body), "",
                 "Corridor widths are 2 r_M along the GVD between junctions; a one-cell GVD cannot sit on the centre "
                 "line of a corridor an even number of cells wide, so the measure can be one cell (5 cm) under the "
                 "true width.", "")

    def table2(self, section: str, title: str) -> None:
        rows = _by(self.rows, section)
        if not rows:
            return
        idx = _index(rows)
        lrcg = _index(_by(self.rows, "table"))
        planners = [p for p in ALL_PLANNERS if any(r["planner"] == p for r in rows)]
        tests = [(m, t) for m in self.s.table_maps for t in ("2-UAV", "4-UAV")]
        body = []
        for metric, cell in (("planning time s", _time_cell), ("total path time s", _cost_cell)):
            for m, t in tests:
                cells = [cell(idx.get((m, t, p))) for p in planners]
                if section != "table":
                    cells.append(cell(lrcg.get((m, t, "lrcg"))))
                body.append([metric, f"{m} {t}", *cells])
        names = [NAMES[p] for p in planners] + ([] if section == "table" else ["LRCG"])
        self.add(f"## {title}", "", *_table(["metric", "test", *names], body), "")
        if section == "table":
            pbody = []
            for k, metric in enumerate(("planning time s", "total path time s")):
                for (m, n), vals in PAPER_TABLE2.items():
                    pbody.append([metric, f"{m} {n}-UAV", *[f"{vals[p][k]:.2f}" for p in ALL_PLANNERS]])
            self.add("The paper's Table 2 (Python 3.8, its machine):", "",
                     *_table(["metric", "test", *[NAMES[p] for p in ALL_PLANNERS]], pbody), "")

    def table3(self, section: str, title: str) -> None:
        rows = _by(self.rows, section)
        idx = _index(rows)
        lrcg = _index(_by(self.rows, "table"))
        planners = [p for p in ALL_PLANNERS if any(r["planner"] == p and r["uavs"] == 8 for r in rows)]
        if not planners:
            return
        body = []
        for metric, cell in (("planning time s", _time_cell), ("total path time s", _cost_cell)):
            for m in self.s.eight_uav_maps:
                cells = [cell(idx.get((m, "8-UAV edge", p))) for p in planners]
                if section != "table":
                    cells.append(cell(lrcg.get((m, "8-UAV edge", "lrcg"))))
                body.append([metric, m, *cells])
        names = [NAMES[p] for p in planners] + ([] if section == "table" else ["LRCG"])
        self.add(f"## {title}", "", *_table(["metric", "map", *names], body), "")
        if section == "table":
            self.add("The paper's Table 3 (one 8-UAV task): "
                     + ", ".join(f"{NAMES[p]} {v[0]:g} s / {v[1]:g} s" for p, v in PAPER_TABLE3.items())
                     + " (planning time / total path time).", "")

    def pictures(self) -> None:
        rows = [r for r in _by(self.rows, "table") if r.get("paths")]
        if not rows:
            return
        self.add("## Planned paths (the paper's Figures 7 and 8)", "")
        for m, t in [(m, t) for m in self.s.table_maps for t in ("4-UAV", "8-UAV edge")]:
            cells, shown = [], []
            for p in ALL_PLANNERS:
                r = next((r for r in rows if r["map"] == m and r["task"] == t and r["planner"] == p), None)
                if r is None:
                    continue
                paths = [TimedPath(q["name"], q["t_s"], q["xy_m"]) for q in r["paths"]]
                file = self.out / f"paths-{m}-{t.replace(' ', '-')}-{p}.png"
                draw_plan(self.maps.grid(m), paths, max_side_px=360).save(file)
                cells.append(f"![{NAMES[p]}]({self.rel(file)})")
                shown.append(NAMES[p])
            if cells:
                self.add(f"{m}, {t}, left to right: {', '.join(shown)} (runs without a plan have no picture):", "",
                         " ".join(cells), "")

    def _groups(self, rows, key, groups, series_of):
        """values[name] = [time lists per group] + [cost lists per group], and the solved counts."""
        values, counts = {}, {}
        for name in series_of:
            times, costs, cnt = [], [], []
            for g in groups:
                rs = [r for r in rows if key(r) == g and series_of[name](r)]
                ok = [r for r in rs if _ok(r)]
                times.append([r["planning_time_s"] for r in ok])
                costs.append([r["total_path_time_s"] for r in ok])
                cnt.append(f"{len(ok)}/{len(rs)}")
            values[name], counts[name] = times + costs, cnt
        return values, counts

    def _summary(self, groups, labels, values, counts, group_name):
        body = []
        n = len(groups)
        for g in range(n):
            for name in values:
                t, c = values[name][g], values[name][n + g]
                if counts[name][g].endswith("/0"):
                    continue
                body.append([labels[g], name, counts[name][g], _f(_median(t)), f"{_f(_q(t, .25))}-{_f(_q(t, .75))}",
                             _f(_median(c), ".2f"), f"{_f(_q(c, .25), '.2f')}-{_f(_q(c, .75), '.2f')}"])
        return _table([group_name, "planner", "solved", "median time s", "IQR time s", "median total path time s",
                       "IQR total path time s"], body)

    def figure(self, file: str, title: str, labels, values, counts, log_first=True, reference=(None, None),
               ylabels=("planning time s", "total path time s")):
        if self.figures and any(v for vs in values.values() for v in vs):
            plots.box_figure(self.out / file, title, labels, values, ylabels, counts, log_first, reference)
            self.add(f"![{title}]({self.rel(self.out / file)})", "")

    def fig9(self) -> None:
        rows = _by(self.rows, "fig9")
        if not rows:
            return
        groups = sorted({r["uavs"] for r in rows})
        labels = [f"M={g}" for g in groups]
        series = {NAMES[p]: (lambda r, p=p: r["planner"] == p) for p in ALL_PLANNERS if any(r["planner"] == p for r in rows)}
        values, counts = self._groups(rows, lambda r: r["uavs"], groups, series)
        self.add("## Figure 9: random instances, LRCG against the baselines", "",
                 f"{self.s.instances} seeded random instances per UAV count on scenario1 (starts and goals drawn "
                 f"apart by 2 d_min); the grid baselines at M in {list(self.s.grid_counts)} only. Labels: solved "
                 f"runs per planner.", "")
        self.figure("fig9.png", "Figure 9: random instances on scenario1", labels, values, counts)
        self.add(*self._summary(groups, labels, values, counts, "UAVs"), "")
        self.add("The same instances paired: LRCG divided by each baseline, over the instances both solved "
                 "(a ratio under 1 is in LRCG's favour).", "", *_paired(rows, groups), "")

    def fig10(self) -> None:
        rows = _by(self.rows, "fig10")
        if not rows:
            return
        ref_rows = _by(self.rows, "fig13")
        self.add("## Figure 10: CBS-MP with N_V sampled vertices per UAV, against LRCG", "",
                 f"The paper's 2- and 4-UAV tasks on scenario1, {self.s.instances} PRM seeds per N_V; the dashed line "
                 f"is LRCG's mean over its {self.s.instances} post-processing seeds (Figure 13's runs).", "")
        for task in ("2-UAV", "4-UAV"):
            rs = [r for r in rows if r["task"] == task]
            groups = sorted({r["prm_vertices"] for r in rs})
            labels = [f"N_V={g}" for g in groups]
            values, counts = self._groups(rs, lambda r: r["prm_vertices"], groups, {"CBS-MP": lambda r: True})
            ref = [r for r in ref_rows if r["task"] == task and _ok(r)]
            reference = (_mean([r["planning_time_s"] for r in ref]), _mean([r["total_path_time_s"] for r in ref]))
            self.figure(f"fig10-{task}.png", f"Figure 10: CBS-MP vs N_V, scenario1 {task}", labels, values,
                        counts, reference=reference)
            self.add(*self._summary(groups, labels, values, counts, f"{task}: N_V"), "",
                     f"LRCG on the same task: mean planning time {_f(reference[0])} s, mean total path time "
                     f"{_f(reference[1], '.2f')} s ({len(ref)} runs).", "")

    def fig11(self) -> None:
        rows = _by(self.rows, "fig11")
        if not rows:
            return
        groups = sorted({r["lam"] for r in rows})
        labels = [f"lambda={g:g}" for g in groups]
        values, counts = self._groups(rows, lambda r: r["lam"], groups, {"LRCG": lambda r: True})
        self.add("## Figure 11: the simplification coefficient lambda", "",
                 f"{self.s.instances} random {self.s.lam_uavs}-UAV instances on scenario1 per lambda. Building the "
                 "LRCG (not in the planning time) takes: "
                 + ", ".join(f"lambda {lam:g}: {sum(self.maps.env('scenario1', lam).timings_s.values()):.3f} s, "
                             f"{self.maps.env('scenario1', lam).sizes()['circles']} discs" for lam in groups) + ".", "")
        self.figure("fig11.png", "Figure 11: lambda, scenario1", labels, values, counts)
        self.add(*self._summary(groups, labels, values, counts, "lambda"), "")

    def fig12(self) -> None:
        rows = _by(self.rows, "fig12")
        if not rows:
            return
        full = {r["task"]: r for r in rows if "shortcut_embedding" not in r and "post_processing" not in r}
        variants = {"LRCG-NSE": "shortcut_embedding", "LRCG-NPP": "post_processing"}
        values, counts, body = {}, {}, []
        for name, key in variants.items():
            rs = [r for r in rows if key in r]
            both = [(r, full[r["task"]]) for r in rs if _ok(r) and r["task"] in full and _ok(full[r["task"]])]
            t = [r["planning_time_s"] / f["planning_time_s"] for r, f in both]
            c = [r["total_path_time_s"] / f["total_path_time_s"] for r, f in both]
            values[name], counts[name] = [t, c], [f"{len(both)}/{len(rs)}"]
            body.append([name, f"{len(both)}/{len(rs)}", _f(_median(t)), f"{_f(_q(t, .25))}-{_f(_q(t, .75))}",
                         _f(_median(c), ".4f"), f"{_f(_q(c, .25), '.4f')}-{_f(_q(c, .75), '.4f')}",
                         sum(1 for x in c if x > 1 + 1e-9), sum(1 for x in c if x < 1 - 1e-9)])
        self.add("## Figure 12: ablations, normalised by the full method", "",
                 f"{self.s.instances} random {self.s.ablation_uavs}-UAV instances on scenario1. NSE: no shortcut-path "
                 "embedding; NPP: no CDPS post-processing. Each run divided by the full method's on the same instance "
                 f"(full method solved {sum(1 for r in full.values() if _ok(r))}/{len(full)}).", "")
        self.figure("fig12.png", "Figure 12: ablations / full method", ["ablation"], values, counts,
                    log_first=False, reference=(1.0, 1.0),
                    ylabels=("planning time / full method", "total path time / full method"))
        self.add(*_table(["variant", "both solved", "median time ratio", "IQR", "median total path time ratio", "IQR",
                          "instances worse", "instances better"], body), "")

    def fig13(self) -> None:
        rows = _by(self.rows, "fig13")
        if not rows:
            return
        tasks = [t for t in ("2-UAV", "4-UAV", "8-UAV edge") if any(r["task"] == t for r in rows)]
        values, counts, body = {"LRCG": [[] for _ in range(2 * len(tasks))]}, {"LRCG": []}, []
        for g, task in enumerate(tasks):
            rs = [r for r in rows if r["task"] == task]
            ok = [r for r in rs if _ok(r)]
            mt, mc = _mean([r["planning_time_s"] for r in ok]), _mean([r["total_path_time_s"] for r in ok])
            t = [r["planning_time_s"] / mt for r in ok] if ok else []
            c = [r["total_path_time_s"] / mc for r in ok] if ok else []
            values["LRCG"][g], values["LRCG"][len(tasks) + g] = t, c
            counts["LRCG"].append(f"{len(ok)}/{len(rs)}")
            dev_t = 100 * max(abs(x - 1) for x in t) if t else None
            dev_c = 100 * max(abs(x - 1) for x in c) if c else None
            body.append([task, f"{len(ok)}/{len(rs)}", _f(dev_t, ".1f"), _f(dev_c, ".2f"), _f(mc, ".2f")])
        self.add("## Figure 13: post-processing order, normalised by the mean", "",
                 f"{self.s.instances} repetitions of the paper's tasks on scenario1, each with another seed: it "
                 "drives CDPS's random processing order (the paper's subject here) and the second order of "
                 "LRCG-HCBS's prioritised repair (ours). The paper reports planning time within 10 % and total path "
                 "time within 0.5 % of the mean.", "")
        self.figure("fig13.png", "Figure 13: repetitions / mean", tasks, values, counts,
                    log_first=False, reference=(1.0, 1.0),
                    ylabels=("planning time / mean", "total path time / mean"))
        self.add(*_table(["task", "solved", "largest planning time deviation %", "largest total path time deviation %",
                          "mean total path time s"], body), "")

    def public(self) -> None:
        rows = _by(self.rows, "public")
        if not rows:
            self.add("## Public maps", "", "Not run: `../shared/maps` is not next to the repository.", "")
            return
        idx = _index(rows)
        body = []
        for m in dict.fromkeys(r["map"] for r in rows):
            task = next(r["task"] for r in rows if r["map"] == m)
            grid = self.maps.grid(m)
            body.append([m, f"{grid.width} x {grid.height} at {grid.resolution_m:g} m", task,
                         *[f"{_time_cell(idx.get((m, task, p)))} / {_cost_cell(idx.get((m, task, p)))}"
                           for p in ALL_PLANNERS]])
        self.add("## Public maps", "",
                 "Moving AI maps at 0.5 m per cell with the first pairs of their `-random-1.scen` files (kept 2 d_min "
                 "apart), ROS maps at their own resolution with seeded random pairs. Cells: planning time s / total "
                 "path time s.", "",
                 *_table(["map", "grid", "task", *[NAMES[p] for p in ALL_PLANNERS]], body), "")

    def write(self) -> None:
        self.header()
        self.headline()
        self.table1()
        self.table2("table", "Table 2: the 2- and 4-UAV tasks")
        self.table3("table", "Table 3: the 8-UAV tasks")
        if _by(self.rows, "table-coarse"):
            sp = self.s.coarse_spacing_m
            self.table2("table-coarse", f"Tables 2 and 3 with the grid baselines on a {sp:g} m lattice")
            self.table3("table-coarse", f"8-UAV tasks, grid baselines on a {sp:g} m lattice")
        self.pictures()
        self.fig9()
        self.fig10()
        self.fig11()
        self.fig12()
        self.fig13()
        self.public()
        self.counts()
        text = "\n".join(self.lines) + "\n"
        # sections other benchmarks keep in the same file (python -m planner.bench scale) survive
        if self.path.exists():
            old = self.path.read_text()
            if KEPT_MARK in old:
                text += "\n" + old[old.index(KEPT_MARK):]
        atomic_write_bytes(self.path, text.encode())


def _paired(rows: list[dict], groups: list[int]) -> list[str]:
    """Per baseline and UAV count: median LRCG/baseline time and total path time on common solved instances."""
    by = {(r["planner"], r["uavs"], r["task"]): r for r in rows}
    body = []
    for b in ALL_PLANNERS[:-1]:
        for m in groups:
            pairs = [(by[("lrcg", m, t)], r) for (p, mm, t), r in by.items() if p == b and mm == m
                     and ("lrcg", m, t) in by and _ok(r) and _ok(by[("lrcg", m, t)])]
            runs = sum(1 for (p, mm, _t) in by if p == b and mm == m)
            if not runs:
                continue
            t = [lr["planning_time_s"] / r["planning_time_s"] for lr, r in pairs]
            c = [lr["total_path_time_s"] / r["total_path_time_s"] for lr, r in pairs]
            body.append([f"M={m}", NAMES[b], f"{len(pairs)}/{runs}", _f(_median(t)), _f(_median(c)),
                         _f(min(c), ".3f") if c else "-", _f(max(c), ".3f") if c else "-"])
    return _table(["UAVs", "baseline", "both solved", "median time ratio", "median total path time ratio",
                   "min", "max"], body)


def _mean(xs):
    return sum(xs) / len(xs) if xs else None


def _share_range(idx: dict, tasks, baseline: str, lrcg_index: dict | None = None) -> str:
    """min-max over tasks of LRCG's time / the baseline's; ``< x %`` where the baseline timed out."""
    lrcg_index = lrcg_index or idx
    shares, bounds, missing = [], [], 0
    for m, t in tasks:
        lr, b = lrcg_index.get((m, t, "lrcg")), idx.get((m, t, baseline))
        if lr is None or b is None or not _ok(lr):
            missing += 1
            continue
        if _ok(b):
            shares.append(100 * lr["planning_time_s"] / b["planning_time_s"])
        elif b["status"] == "timeout":
            bounds.append(100 * lr["planning_time_s"] / b["deadline_s"])
        else:
            missing += 1
    parts = []
    if shares:
        lo, hi = f"{min(shares):.1f}", f"{max(shares):.1f}"
        parts.append(f"{lo}-{hi} %" if lo != hi else f"{lo} %")
    if bounds:
        parts.append(f"< {max(bounds):.1f} % ({len(bounds)} timed out)")
    if missing:
        parts.append(f"{missing} not comparable")
    return "; ".join(parts) or "-"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


KEPT_MARK = "<!-- kept by the paper report: fleet scale -->"


def write_report(path: Path, out: Path, rows, meta, maps, settings) -> None:
    Report(Path(path), Path(out), rows, meta, maps, settings).write()
