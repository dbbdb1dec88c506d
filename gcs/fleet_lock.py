"""One ground station per fleet at a time.

Two ground stations talking to the same vehicles fight: their uploads interleave (each reports
read-back failures, the vehicles keep missions from both), and since a vehicle answers whoever
spoke to it last, a second process that only asks for status takes the telemetry of the one
that flies (that one then sees its vehicles fall silent and holds). So every process that would
change missions or fly (``plan-and-upload``, ``upload``, ``start``, ``demo``, the daemon) first
holds the fleet: an exclusive ``flock`` on one lock file per vehicle endpoint, taken for all
vehicles or none. The kernel drops the locks when the process ends, however it ends (``kill -9``
too), so a crash never leaves a fleet locked.

The holder writes who it is into each lock file (pid, command, since when) and, while it holds
the fleet, publishes its view of the vehicles every second (``status.json`` beside the locks).
A second process that would change missions is refused with a line naming the holder; a
read-only one (``gcs status``) shows the holder's published view instead of opening links of
its own, and says whose view it is and how old.

The lock files live in ``$LRCG_GCS_RUN_DIR``, else ``$XDG_RUNTIME_DIR/lrcg-gcs``, else
``/tmp/lrcg-gcs-UID`` (a folder only its user may enter). Locks are per endpoint, not per fleet
file: two fleet files that name the same vehicle share its lock.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from mission_io.fleet import Fleet, parse_endpoint
from planner.files import atomic_write_bytes

from .errors import GcsError

log = logging.getLogger(__name__)
RUN_DIR_ENV = "LRCG_GCS_RUN_DIR"
PUBLISH_EVERY_S = 1.0  # how often a holder publishes its view of the vehicles
HOLDER_INFO_CAP_BYTES = 64 * 1024
STATUS_CAP_BYTES = 16 * 1024 * 1024


class FleetHeld(GcsError):
    """Another ground station holds (some of) the fleet's vehicles."""

    def __init__(self, vehicle: str, url: str, holder: "Holder | None"):
        self.vehicle, self.url, self.holder = vehicle, url, holder
        who = holder.describe() if holder else "another process (it did not say which)"
        super().__init__(f"vehicle {vehicle!r} ({url}) is held by another ground station: {who}; one ground "
                         f"station per fleet at a time: let it finish, or stop it (Ctrl-C), then run this again",
                         vehicles=(vehicle,))


@dataclass(frozen=True)
class Holder:
    """Who holds a vehicle, as its lock file says."""

    pid: int
    command: str
    since_s: float  # UNIX time it took the fleet
    status_file: str | None = None

    def describe(self) -> str:
        since = time.strftime("%H:%M:%S", time.localtime(self.since_s))
        return f"pid {self.pid} ({self.command}), since {since}"

    def alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True  # another user's process
        return True


def run_dir() -> Path:
    """The folder of the lock files (made, private to this user)."""
    chosen = os.environ.get(RUN_DIR_ENV) or (
        os.path.join(os.environ["XDG_RUNTIME_DIR"], "lrcg-gcs") if os.environ.get("XDG_RUNTIME_DIR")
        else os.path.join(tempfile.gettempdir(), f"lrcg-gcs-{os.getuid()}"))
    path = Path(chosen)
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = path.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise GcsError(f"{path}: the ground station's lock folder must be this user's and writable by no one "
                       f"else (owner uid {st.st_uid}, mode {st.st_mode & 0o777:o}); remove it or set {RUN_DIR_ENV}")
    return path


def endpoint_key(url: str) -> str:
    """What two URLs share when they reach the same vehicle: the local port a ``udpin``/``tcpin``
    binds (any address), the remote address otherwise, the device of a serial link."""
    e = parse_endpoint(url)
    if e.scheme == "serial":
        return f"serial:{os.path.realpath(e.device)}"
    if e.scheme in ("udpin", "tcpin"):
        return f"{e.scheme}:{e.port}"
    return f"{e.scheme}:{e.host}:{e.port}"


def _lock_path(folder: Path, url: str) -> Path:
    digest = hashlib.sha256(endpoint_key(url).encode()).hexdigest()[:20]
    return folder / f"vehicle-{digest}.lock"


def _read_holder(path: Path) -> Holder | None:
    try:
        with open(path, "rb") as f:
            doc = json.loads(f.read(HOLDER_INFO_CAP_BYTES).decode("utf-8"))
        return Holder(int(doc["pid"]), str(doc["command"]), float(doc["since_s"]), doc.get("status_file"))
    except (OSError, ValueError, KeyError, TypeError):
        return None  # no such file, or being written


def holder_of(fleet: Fleet) -> Holder | None:
    """The live process that holds any of the fleet's vehicles, read from the lock files (no
    lock is taken, so asking never gets in the way of a process taking the fleet)."""
    folder = run_dir()
    for v in fleet.vehicles:
        holder = _read_holder(_lock_path(folder, v.url))
        if holder is not None and holder.pid != os.getpid() and holder.alive():
            return holder
    return None


def this_command() -> str:
    """How this process was started, for the holder's line (``gcs plan-and-upload --fleet f``)."""
    argv = [os.path.basename(sys.argv[0]) if sys.argv else "python", *sys.argv[1:]]
    if argv[0] in ("__main__.py", "-m", "-c"):
        argv[0] = "gcs"
    return " ".join(argv)[:200]


class FleetLock:
    """Holds every vehicle of a fleet for this process (``with FleetLock(fleet): ...``), or
    raises FleetHeld naming the holder. ``publish(rows_fn)`` then writes ``rows_fn()`` (the
    status rows of ``gcs status --json``) every PUBLISH_EVERY_S for read-only commands."""

    def __init__(self, fleet: Fleet, command: str | None = None):
        self.fleet = fleet
        self.command = command or this_command()
        self._files: list = []
        self._stop = threading.Event()
        self._publisher: threading.Thread | None = None
        self.status_path: Path | None = None

    def acquire(self) -> "FleetLock":
        folder = run_dir()
        self.status_path = folder / f"status-{os.getpid()}-{id(self):x}.json"
        info = json.dumps({"pid": os.getpid(), "command": self.command, "since_s": time.time(),
                           "status_file": str(self.status_path)}).encode()
        # a fixed order (by lock file) so that two processes taking overlapping fleets cannot
        # each hold a part and wait for the other's
        try:
            for path, v in sorted((_lock_path(folder, v.url), v) for v in self.fleet.vehicles):
                f = open(path, "a+b")
                try:
                    fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    f.close()
                    raise FleetHeld(v.name, v.url, _read_holder(path)) from None
                self._files.append(f)
                f.seek(0)
                f.truncate()
                f.write(info)
                f.flush()
        except BaseException:
            self.release()
            raise
        return self

    def publish(self, rows_fn) -> None:
        """Publish ``rows_fn()`` now and then every PUBLISH_EVERY_S until released."""
        def loop():
            while not self._stop.is_set():
                try:
                    doc = {"pid": os.getpid(), "command": self.command, "at_s": time.time(), "vehicles": rows_fn()}
                    atomic_write_bytes(self.status_path, json.dumps(doc).encode())
                except Exception:  # noqa: BLE001: a status for others must never stop the flight
                    log.debug("publishing the fleet's status failed", exc_info=True)
                self._stop.wait(PUBLISH_EVERY_S)
        self._publisher = threading.Thread(target=loop, name="fleet-status", daemon=True)
        self._publisher.start()

    def release(self) -> None:
        self._stop.set()
        if self._publisher is not None:
            self._publisher.join(2.0)
            self._publisher = None
        for f in self._files:
            try:
                f.seek(0)
                f.truncate()  # nobody holds it now
            except OSError:
                pass
            f.close()  # drops the flock
        self._files = []
        if self.status_path is not None:
            try:
                self.status_path.unlink()
            except OSError:
                pass

    def __enter__(self) -> "FleetLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def published_status(holder: Holder) -> tuple[list[dict], float] | None:
    """The holder's last published status rows and their age in seconds, or None."""
    if not holder.status_file:
        return None
    try:
        with open(holder.status_file, "rb") as f:
            doc = json.loads(f.read(STATUS_CAP_BYTES).decode("utf-8"))
        return list(doc["vehicles"]), max(0.0, time.time() - float(doc["at_s"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None
