"""What MAVLink 2 signing must not forget when the ground station restarts (issue 27).

A receiver refuses a signed packet whose timestamp is not newer than the last one it accepted on
the packet's stream (link id, system, component); but a stream it has not seen yet is accepted
with any timestamp less than a minute behind its own clock. A ground station that has just
started has seen no stream: it would take a replay of anything the vehicle sent in the last
minute (a mode, an ACK, a mission read-back). Its own timestamps must never go back either
(MAVLink's rule: the vehicle would refuse them, rightly, as replays), and pymavlink starts them
from the wall clock, which can be set back (a machine without a battery-backed clock, NTP).

So each signing key has a small JSON file, ``<state folder>/signing/<key id>.json`` (the key id
is a hash of the key, never the key itself): the last accepted timestamp of every stream, and the
timestamp this ground station signs with next. A link loads it when it opens (``load``) and merges
its own into it every second while it runs and when it closes (``save``): several links and
processes on one key each take the larger value of every stream, under a lock, and the file is
replaced atomically. A crash (not a close) loses at most the last second: a replay of what the
vehicle sent in that second would be accepted once after the restart, where MAVLink alone
accepts a minute. A vehicle whose own timestamps went back (a reboot with an old stored
timestamp) is refused until they pass the stored ones, as it would be by a ground station that
had kept running.

The state folder is ``$LRCG_GCS_STATE_DIR`` if set, else ``$XDG_STATE_HOME/lrcg-gcs``, else
``~/.local/state/lrcg-gcs`` (the XDG base directory rule for state that survives restarts).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import threading
from pathlib import Path

from planner.files import UnreadableFile, atomic_write_bytes, read_capped

STATE_DIR_ENV = "LRCG_GCS_STATE_DIR"
VERSION = 1
STATE_FILE_CAP_BYTES = 1024 * 1024  # a few streams per key: kilobytes
MAX_TIMESTAMP = (1 << 48) - 1  # a signing timestamp is 48 bits
#: a stream is (link id, system id, component id), as pymavlink's ``stream_timestamps`` keys it
Stream = tuple[int, int, int]

try:
    import fcntl
except ImportError:  # not POSIX: the merge is then unlocked (a race loses one second's progress, no more)
    fcntl = None


class SigningStateError(ValueError):
    """The state file exists but cannot be read or is damaged (the message names it)."""


def state_dir(environ=None) -> Path:
    """The folder this ground station keeps its state in (see the module's docstring)."""
    env = os.environ if environ is None else environ
    if env.get(STATE_DIR_ENV):
        return Path(env[STATE_DIR_ENV])
    xdg = env.get("XDG_STATE_HOME", "")
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".local" / "state"  # XDG: relative values are ignored
    return base / "lrcg-gcs"


def key_id(key: bytes) -> str:
    """A name for a signing key that does not reveal it (a hash of it, in a domain of its own)."""
    return hashlib.sha256(b"lrcg-gcs signing state\0" + key).hexdigest()[:32]


class SigningMemory:
    """The signing state of one key, in ``folder`` (``state_dir()`` if None)."""

    def __init__(self, key: bytes, folder: str | os.PathLike | None = None):
        self.path = Path(state_dir() if folder is None else folder) / "signing" / f"{key_id(key)}.json"
        self._saved: tuple[dict[Stream, int], int] | None = None
        self._lock = threading.Lock()  # a link saves from its heartbeat thread and when it closes

    def load(self) -> tuple[dict[Stream, int], int]:
        """(last accepted timestamp per stream, next timestamp to sign with); empty if there is no
        file yet. SigningStateError if there is one that cannot be read or is damaged."""
        if not self.path.exists() and not self.path.is_symlink():
            return {}, 0  # none yet (a file where a folder would be: save says so)
        try:
            data = read_capped(self.path, STATE_FILE_CAP_BYTES, "the signing state file")
        except UnreadableFile as exc:
            if exc.why in ("No such file or directory", "Not a directory"):
                return {}, 0
            raise SigningStateError(str(exc)) from None
        try:
            return _decode(data)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise SigningStateError(f"the signing state file {self.path} is damaged ({exc}); delete it to start "
                                    "over (replay protection then starts afresh)") from None

    def save(self, streams: dict[Stream, int], sent: int) -> None:
        """Merge these into the file (the larger value of each wins); nothing is written if nothing
        changed since the last save. OSError if the folder cannot be written."""
        mine = ({s: t for s, t in streams.items() if _valid_stream(s) and 0 <= t <= MAX_TIMESTAMP},
                min(max(0, sent), MAX_TIMESTAMP))
        with self._lock:
            if mine != self._saved:
                self._merge(mine)
                self._saved = mine

    def _merge(self, mine: tuple[dict[Stream, int], int]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._locked():
            try:
                theirs, their_sent = self.load()
            except SigningStateError:
                theirs, their_sent = {}, 0  # damaged: what this link holds replaces it
            merged = dict(theirs)
            for stream, t in mine[0].items():
                merged[stream] = max(t, merged.get(stream, 0))
            atomic_write_bytes(self.path, _encode(merged, max(mine[1], their_sent)))

    @contextlib.contextmanager
    def _locked(self):
        if fcntl is None:
            yield
            return
        with open(self.path.with_suffix(".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)


def _valid_stream(stream) -> bool:
    link_id, system, component = stream
    return 0 <= link_id <= 255 and 0 <= system <= 255 and 0 <= component <= 255


def _encode(streams: dict[Stream, int], sent: int) -> bytes:
    text = {"version": VERSION, "sent": sent,
            "streams": {f"{a},{b},{c}": t for (a, b, c), t in sorted(streams.items())}}
    return (json.dumps(text, indent=1) + "\n").encode()


def _decode(data: bytes) -> tuple[dict[Stream, int], int]:
    doc = json.loads(data)
    if not isinstance(doc, dict) or doc.get("version") != VERSION:
        raise ValueError(f"not a version {VERSION} signing state")
    sent = _timestamp(doc["sent"], "sent")
    streams = {}
    for name, t in doc["streams"].items():
        parts = name.split(",")
        stream = tuple(int(p) for p in parts)
        if len(parts) != 3 or not _valid_stream(stream):
            raise ValueError(f"stream {name!r} is not 'link id,system,component'")
        streams[stream] = _timestamp(t, f"stream {name}")
    return streams, sent


def _timestamp(value, what: str) -> int:
    if type(value) is not int or not 0 <= value <= MAX_TIMESTAMP:
        raise ValueError(f"{what}: {value!r} is not a 48-bit timestamp")
    return value
