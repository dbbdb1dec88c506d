"""The simulator in a process of its own: ``SimServer``'s vehicles, ports and flight logs, served
to the process that started it over a pipe.

``gcs demo`` flies the simulator's vehicles from the same machine. In one Python process the
vehicles, a link thread per vehicle and the supervisor took turns on one interpreter lock: at 5x
with 8 UAVs a simulator pass now and then waited 0.1-0.2 s, the vehicles flew on stale targets
and the fleet held. A real vehicle does not wait for its ground station's interpreter, and in a
process of its own the simulated one does not either.
"""
from __future__ import annotations

import multiprocessing as mp
import signal
from pathlib import Path

from .clock import SimClock
from .link import Faults
from .server import SimServer
from .vehicle import VehicleConfig

START_TIMEOUT_S = 60.0  # a fresh interpreter imports numpy, pymavlink and the simulator first


def _serve(configs, speedup, faults, seed, log_origin, conn) -> None:
    # Ctrl-C at the terminal reaches the whole process group: it is the ground station's (hold the
    # fleet, then land it), and the vehicles must fly on through it; the parent stops this process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        server = SimServer(configs, SimClock(speedup), faults, seed=seed, log_origin=log_origin).start()
    except Exception as exc:  # a port in use, a bad configuration: said to the parent, which raises it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ports", server.ports))
    try:
        while True:
            command, arg = conn.recv()
            if command == "logs":
                conn.send([str(p) for p in server.write_logs(arg)])
            elif command == "stop":
                break
    except EOFError:  # the parent is gone
        pass
    finally:
        server.stop()


class SimProcess:
    """``SimServer(configs, SimClock(speedup), faults, seed, log_origin)``, started in a child
    process; ``ports``, ``write_logs`` and ``stop`` as on the server."""

    def __init__(self, configs: list[VehicleConfig], speedup: float, faults: dict[int, Faults] | None = None,
                 seed: int = 0, log_origin: tuple[float, float, float, float] | None = None):
        ctx = mp.get_context("spawn")  # not fork: the parent has threads (and numba's) running
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(configs, speedup, faults, seed, log_origin, child),
                                 name="simulator", daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT_S):
            self.stop()
            raise RuntimeError(f"the simulator process did not start within {START_TIMEOUT_S:g} s")
        try:
            kind, value = self._conn.recv()
        except EOFError:
            self.stop()
            raise RuntimeError(f"the simulator process ended at start (exit code {self._proc.exitcode})") from None
        if kind == "error":
            self.stop()
            raise OSError(value)
        self.ports: list[int] = value

    def write_logs(self, directory) -> list[Path]:
        """The vehicles' flight logs, as ``SimServer.write_logs`` writes them (in the child)."""
        self._conn.send(("logs", str(directory)))
        return [Path(p) for p in self._conn.recv()]

    def stop(self) -> None:
        if self._proc.is_alive():
            try:
                self._conn.send(("stop", None))
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(2.0)
        self._conn.close()
