"""``python -m gcs.bench startup``: what a process start costs (issue 24).

Each command runs in a fresh subprocess, a few times; the CPU time (user + sys, from
``getrusage(RUSAGE_CHILDREN)`` around each run) is the number to read on a shared machine, the
wall time is printed beside it. One more run of each command, with ``NUMBA_DEBUG_CACHE=1`` and a
listener on numba's ``numba:compile`` event (installed only if the command imports numba
itself), says whether numba was imported at all, how many functions it compiled (a load from
its cache is not a compilation) and how many cache files it saved.

Commands: ``import planner.api``; the planner's warm-up (``planner.api.warm_up``: every module a
plan uses and every kernel, what a planning process pays once before its first plan); ``gcs
--help``; ``python -m planner plan`` with a map file that does not exist (how fast a bad input is
reported); ``gcs export`` with a fleet file that does not exist.
"""
from __future__ import annotations

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent.parent / "planner" / "data"

#: run before the command in the probe run: registers a listener on numba's compile event as
#: soon as the command itself imports ``numba.core.event`` (never imports numba on its own), and
#: at exit prints one JSON line with what it saw
PROBE = r'''
import atexit, importlib.abc, importlib.machinery, json, sys
_seen = {"compiled": []}
class _Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != "numba.core.event":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        run = spec.loader.exec_module
        def exec_module(module):
            run(module)
            class Seen(module.Listener):
                def on_start(self, ev):
                    d = ev.data["dispatcher"]
                    _seen["compiled"].append(getattr(getattr(d, "py_func", None), "__qualname__", None) or str(d))
                def on_end(self, ev):
                    pass
            module.register("numba:compile", Seen())
        spec.loader.exec_module = exec_module
        return spec
sys.meta_path.insert(0, _Hook())
@atexit.register
def _report():
    sys.__stderr__.write("\nSTARTUP-PROBE " + json.dumps({"numba_imported": "numba" in sys.modules,
                                                        "compiled": _seen["compiled"]}) + "\n")
'''


#: what a process that plans pays before its first plan: the planner's imports and every kernel
#: loaded from numba's cache (before issue 24's fix ``import planner.api`` did all of it)
WARM_UP = "import planner.api as a; getattr(a, 'warm_up', lambda: None)()"


def _gcs_command() -> list[str]:
    """The installed ``gcs`` script beside this interpreter, else ``python -m gcs``."""
    script = Path(sys.executable).with_name("gcs")
    if script.exists():
        return [str(script)]
    found = shutil.which("gcs")
    return [found] if found else [sys.executable, "-m", "gcs"]


def commands(tmp: Path) -> list[tuple[str, list[str], list[str]]]:
    """(label, command, the same as Python code for the probe run: argv after ``-c``)."""
    missing_map = tmp / "no-such-map.yaml"
    missing_fleet = tmp / "no-such-fleet.toml"
    task = DATA / "scenario1_8uav.toml"
    plan_args = ["plan", "--map", str(missing_map), "--task", str(task)]
    gcs_export = ["export", "--fleet", str(missing_fleet), "--out", str(tmp / "out")]
    fleet = tmp / "fleet-with-no-map.toml"  # the bundled fleet, its map file missing
    fleet.write_text((DATA / "scenario1_fleet.toml").read_text().replace('map = "scenario1.yaml"',
                                                                         f'map = "{missing_map}"'))
    gcs_no_map = ["export", "--fleet", str(fleet), "--out", str(tmp / "out")]
    return [
        ("import planner.api", [sys.executable, "-c", "import planner.api"], ["-c", "import planner.api"]),
        ("planner warm-up (every kernel)", [sys.executable, "-c", WARM_UP], ["-c", WARM_UP]),
        ("gcs --help", _gcs_command() + ["--help"],
         ["-c", "import sys; sys.argv = ['gcs', '--help']; from gcs.cli import main; sys.exit(main())"]),
        ("planner plan, missing map", [sys.executable, "-m", "planner"] + plan_args,
         ["-c", "import runpy, sys; sys.argv = ['planner'] + sys.argv[1:]; runpy.run_module('planner', run_name='__main__')"]
         + plan_args),
        ("gcs export, missing fleet", _gcs_command() + gcs_export,
         ["-c", "import sys; from gcs.cli import main; sys.exit(main(sys.argv[1:]))"] + gcs_export),
        ("gcs export, missing map", _gcs_command() + gcs_no_map,
         ["-c", "import sys; from gcs.cli import main; sys.exit(main(sys.argv[1:]))"] + gcs_no_map),
    ]


def _timed(cmd: list[str], env: dict) -> tuple[float, float, int, str]:
    """(CPU s, wall s, exit code, stderr) of one run of cmd."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, p.returncode, p.stderr


def probe(code: list[str], env: dict) -> dict:
    """Whether the command imports numba, what numba compiled, and its cache saves and loads."""
    env = dict(env, NUMBA_DEBUG_CACHE="1")
    p = subprocess.run([sys.executable, "-c", PROBE + "\nexec(compile(sys.argv.pop(1), '<command>', 'exec'))"]
                       + code[1:], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out = p.stdout + p.stderr
    seen = {"numba_imported": None, "compiled": []}
    for line in out.splitlines():
        if line.startswith("STARTUP-PROBE "):
            seen = json.loads(line[len("STARTUP-PROBE "):])
    return {"numba_imported": seen["numba_imported"], "compiled": len(seen["compiled"]),
            "compiled_names": sorted(set(seen["compiled"])),
            "cache_saves": sum(1 for line in out.splitlines() if line.startswith("[cache]") and "saved" in line),
            "cache_loads": sum(1 for line in out.splitlines() if line.startswith("[cache] data loaded"))}


def run(repeats: int = 3) -> list[dict]:
    env = dict(os.environ)
    env.pop("NUMBA_DEBUG_CACHE", None)
    rows = []
    load0 = os.getloadavg()
    print(f"start-up cost, {repeats} fresh processes per command (CPU = user + sys); "
          f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} on {os.cpu_count()} CPUs\n")
    print("| command | CPU s median | CPU s min-max | wall s median | exit | numba imported | compiled | cache saves | cache loads |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for label, cmd, code in commands(Path(tmp)):
            p = probe(code, env)  # first: a cold cache compiles here, not in the timed runs
            runs = [_timed(cmd, env) for _ in range(repeats)]
            cpu = [r[0] for r in runs]
            wall = [r[1] for r in runs]
            row = {"command": label, "argv": cmd, "cpu_s": cpu, "wall_s": wall, "exit": runs[-1][2],
                   "stderr_last": runs[-1][3].strip().splitlines()[-1:] if runs[-1][3].strip() else [], **p}
            rows.append(row)
            print(f"| {label} | {statistics.median(cpu):.2f} | {min(cpu):.2f}-{max(cpu):.2f} | "
                  f"{statistics.median(wall):.2f} | {row['exit']} | {'yes' if p['numba_imported'] else 'no'} | "
                  f"{p['compiled']} | {p['cache_saves']} | {p['cache_loads']} |", flush=True)
    load1 = os.getloadavg()
    print(f"\nload average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    for row in rows:
        if row["compiled_names"]:
            print(f"{row['command']}: numba compiled {', '.join(row['compiled_names'])}")
    for row in rows:
        if row["stderr_last"]:
            print(f"{row['command']}: {row['stderr_last'][0]}")
    return rows, {"load_before": load0, "load_after": load1, "cpus": os.cpu_count()}


def main(args) -> int:
    rows, load = run(args.repeats)
    if args.json:
        args.json.write_text(json.dumps({"benchmark": "startup", **load, "rows": rows}, indent=1))
    return 0
