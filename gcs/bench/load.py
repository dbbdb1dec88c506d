"""``python -m gcs.bench.load``: a bounded CPU load beside a command, as on a busy laptop.

A ground-station laptop is never idle (video, QGroundControl, a browser, a build). This starts
N CPU-bound processes (busy loops of real floating-point and integer arithmetic, nothing the
interpreter can skip) for at most S seconds, beside the command given after ``--``, and exits
with the command's exit code::

    python -m gcs.bench.load --procs 2 --seconds 300 -- gcs demo
    python -m gcs.bench.load --procs 2 --seconds 900 -- python -m pytest -m "not flight" -x -q

Without a command it burns for S seconds (or until Ctrl-C). From Python and tests::

    with cpu_load(procs=2, seconds=60):
        ...  # the code under load

Bounded and clean, whatever happens: every burner runs in one process group of its own (a
Ctrl-C at the terminal reaches the command, not the burners) and is killed (SIGKILL to the group)
when the ``with`` block or the command ends, on an exception, on SIGTERM of this process; each
burner also stops by itself after S seconds and as soon as its parent is gone (it watches its
parent's pid), so a killed test run leaves nothing behind.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time

#: the burner, run as ``python -c``: arithmetic until its deadline or until its parent is gone
BURNER = r"""
import math, os, sys, time
deadline = time.monotonic() + float(sys.argv[1])
parent = int(sys.argv[2])
x, n = 0.5, 1
while True:
    for _ in range(20000):
        x = math.sqrt(x * 3.7 + n) % 1000.0
        n = (n * 1103515245 + 12345) & 0x7FFFFFFF
    if time.monotonic() > deadline or os.getppid() != parent:
        break
"""


class CpuLoad:
    """N burner processes for at most ``seconds``; ``start()``, ``stop()`` (idempotent), or use
    it as a context manager."""

    def __init__(self, procs: int = 2, seconds: float = 60.0):
        if procs < 0:
            raise ValueError(f"procs must be >= 0, got {procs}")
        if not seconds > 0:
            raise ValueError(f"seconds must be > 0, got {seconds}")
        self.procs, self.seconds = int(procs), float(seconds)
        self.children: list[subprocess.Popen] = []
        self.pgid: int | None = None
        self.started_at: float | None = None

    def start(self) -> "CpuLoad":
        self.started_at = time.monotonic()
        try:
            for _ in range(self.procs):
                # the first burner leads a new process group; the others join it
                child = subprocess.Popen([sys.executable, "-c", BURNER, repr(self.seconds), str(os.getpid())],
                                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                         process_group=0 if self.pgid is None else self.pgid)
                self.children.append(child)
                if self.pgid is None:
                    self.pgid = child.pid
        except BaseException:
            self.stop()
            raise
        return self

    @property
    def running(self) -> int:
        """How many burners are still running."""
        return sum(c.poll() is None for c in self.children)

    def stop(self) -> None:
        """Kill every burner (the whole group) and reap them."""
        if self.pgid is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pgid, signal.SIGKILL)
        for c in self.children:
            with contextlib.suppress(ProcessLookupError):
                c.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.wait(5.0)
        self.children = []
        self.pgid = None

    def __enter__(self) -> "CpuLoad":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def cpu_load(procs: int = 2, seconds: float = 60.0) -> CpuLoad:
    """A context manager: ``procs`` CPU-bound processes for at most ``seconds``, killed on exit."""
    return CpuLoad(procs, seconds)


def load_average() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


def _run_beside(command: list[str], say) -> int:
    """Run the command in this process group (a Ctrl-C at the terminal reaches it, not the
    burners) and wait for it, through Ctrl-Cs: the command decides what an interrupt means."""
    try:
        child = subprocess.Popen(command)
    except FileNotFoundError:
        say(f"no such command: {command[0]}")
        return 127
    while True:
        try:
            code = child.wait()
            return 128 - code if code < 0 else code  # killed by signal N: 128 + N, as a shell says
        except KeyboardInterrupt:
            continue
        except SystemExit:  # SIGTERM of this process: pass it on, then the burners go
            child.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.wait(10.0)
            raise


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command: list[str] = []
    if "--" in argv:
        k = argv.index("--")
        argv, command = argv[:k], argv[k + 1:]
    p = argparse.ArgumentParser(prog="python -m gcs.bench.load", description=__doc__.split("\n\n")[0],
                                usage="%(prog)s [--procs N] [--seconds S] [-- CMD ...]",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--procs", type=int, default=2, help="CPU-bound processes to run")
    p.add_argument("--seconds", type=float, default=300.0,
                   help="the load stops after this many seconds, even if the command still runs")
    args = p.parse_args(argv)
    if args.procs < 0 or not args.seconds > 0:
        p.error("--procs must be >= 0 and --seconds > 0")
    signal.signal(signal.SIGTERM, _terminated)
    say = lambda text: print(f"load: {text}", file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.monotonic()
    code = 0
    with cpu_load(args.procs, args.seconds) as load:
        say(f"{args.procs} CPU-bound process(es) for at most {args.seconds:g} s (load average {load_average()})")
        if command:
            code = _run_beside(command, say)
        else:
            with contextlib.suppress(KeyboardInterrupt):
                while load.running and time.monotonic() - t0 < args.seconds:
                    time.sleep(0.2)
        ran = time.monotonic() - t0
    over = "" if not command or ran <= args.seconds else f"; the load stopped at {args.seconds:g} s, before the command"
    say(f"done after {ran:.1f} s (load average {load_average()}{over})" + (f"; the command exited {code}" if command else ""))
    return code


if __name__ == "__main__":
    raise SystemExit(main())
