"""A folder of mission files, one per vehicle, written and read as one set.

The folder says which plan its files belong to: ``mission-set.json`` (the manifest) names the
format and its version, the plan's identity (a sha256 of what defines the plan: the solution's
timed paths, the geodetic frame, the start, the fleet's vehicles) and, for every file, its
vehicle and the sha256 of its bytes. A reader refuses a folder whose files are not all of
that one set (a file changed, missing, or not in the manifest), naming the files.

Writing is all or nothing even under ``kill -9`` (a journal with one atomic commit):

1. every file and the manifest are written and fsynced in a staging folder inside the target
   (``.mission-set.new.*``: same file system, so renames are atomic);
2. the commit point: the staging folder is renamed to ``.mission-set.commit`` (one rename(2));
3. roll forward: its files replace the folder's (manifest last), the old set's files that the
   new one lacks are removed, the commit folder goes.

Whoever finds a ``.commit`` folder (the next writer or any reader) rolls it forward first, so a
kill before step 2 leaves the old set, a kill after it the new one; staging folders of killed
runs are removed by the next run. One process at a time: writers and readers hold an flock on
the folder. A plain folder of files written by an earlier version is a valid target.
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from planner.files import TEXT_CAP_BYTES, UnreadableFile, atomic_write_bytes, read_capped

from .errors import MissionFormatError
from .items import Mission

MANIFEST = "mission-set.json"
FORMAT_NAME = "lrcg-mission-set"
FORMAT_VERSION = 1
FORMATS = ("plan", "waypoints")
MISSION_SUFFIXES = tuple(f".{f}" for f in FORMATS)
STAGE_PREFIX = ".mission-set.new."
COMMIT = ".mission-set.commit"
REPLACES = ".replaces"  # in the commit folder: the old set's files the new set has not
#: test only: seconds to sleep after every staged file and every rename, so that a test can
#: kill an export inside its write window (tests/test_mission_set.py)
STEP_ENV = "LRCG_TEST_MISSION_SET_STEP_S"


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def plan_identity(solution, fleet, start_utc_s: float | None = None, start_delay_s: float | None = None) -> dict:
    """What defines a plan, and its sha256: the solution's timed paths (every time and point),
    the geodetic frame, the start (a UTC time or a delay after take-off, or none) and the
    fleet's vehicles (name, system id, altitude layer, end action). Two exports of one plan with
    different starts are different plans."""
    geo = {k: float(getattr(fleet.geo, k)) for k in ("lat_deg", "lon_deg", "alt_amsl_m", "yaw_deg")}
    start = ({"utc_s": float(start_utc_s)} if start_utc_s is not None else
             {"delay_s": float(start_delay_s)} if start_delay_s is not None else None)
    vehicles = [{"name": v.name, "sysid": v.sysid, "alt_rel_m": float(v.alt_rel_m), "end": v.end}
                for v in fleet.vehicles]
    paths = [{"name": p.name, "t_s": [float(t) for t in p.t_s], "xy_m": [[float(a), float(b)] for a, b in p.xy_m]}
             for p in sorted(solution.paths, key=lambda p: p.name)]
    body = {"geo": geo, "start": start, "vehicles": vehicles, "paths": paths}
    return {"sha256": sha256_hex(_canonical(body)), "geo": geo, "start": start, "vehicles": [v.name for v in fleet.vehicles]}


def missions_identity(missions: dict[str, Mission]) -> dict:
    """The identity of a set known only by its missions (a caller without the solution): the
    sha256 of every vehicle's mission items."""
    body = {name: [[it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z]
                   for it in m.items] for name, m in sorted(missions.items())}
    text = json.dumps(body, sort_keys=True, separators=(",", ":")).encode()  # NaN params as NaN: stable
    return {"sha256": sha256_hex(text), "geo": None, "start": None, "vehicles": list(missions)}


# --- writing ------------------------------------------------------------------------------

def _step() -> None:
    delay = os.environ.get(STEP_ENV)
    if delay:
        time.sleep(float(delay))


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def _locked(folder: Path):
    """An exclusive flock on the folder itself for the duration (released by the kernel if the
    process dies; a folder opened read-only can be locked, so a reader needs no write access)."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # a file system without flock (some network ones): the lock only keeps two runs apart
            pass
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _legacy_stage(folder: Path) -> re.Pattern:
    """Staging folders the earlier ``write_files`` made beside the target (tempfile.mkdtemp's
    8 random characters) and left behind when it was killed."""
    return re.compile(rf"^\.{re.escape(folder.name)}\.[a-z0-9_]{{8}}\.new$")


def recover(folder: Path, writing: bool = True) -> None:
    """Finish what a killed writer left: roll a committed set forward, remove staging folders
    (ours inside the folder, and the earlier version's beside it). Call with the lock held."""
    if (folder / COMMIT).is_dir():
        _roll_forward(folder)
    leftovers = [p for p in folder.iterdir() if p.name.startswith(STAGE_PREFIX) and p.is_dir()]
    legacy = _legacy_stage(folder)
    with contextlib.suppress(OSError):
        leftovers += [p for p in folder.parent.iterdir() if legacy.match(p.name) and p.is_dir()]
    for p in leftovers:
        try:
            shutil.rmtree(p)
        except OSError:
            if writing:
                raise


def _roll_forward(folder: Path) -> None:
    """Move a committed set into the folder. Every step can be repeated after a kill: a file
    already moved is no longer in the commit folder, one already removed is gone."""
    commit = folder / COMMIT
    for p in sorted(commit.iterdir()):
        if p.name not in (MANIFEST, REPLACES):
            os.replace(p, folder / p.name)
            _step()
    replaces = commit / REPLACES
    if replaces.exists():
        for name in replaces.read_text().split("\n"):
            if _is_mission_file_name(name):
                with contextlib.suppress(FileNotFoundError):
                    (folder / name).unlink()
    if (commit / MANIFEST).exists():
        os.replace(commit / MANIFEST, folder / MANIFEST)
    with contextlib.suppress(FileNotFoundError):
        replaces.unlink()
    commit.rmdir()
    _fsync_dir(folder)


def _is_mission_file_name(name: str) -> bool:
    return bool(name) and Path(name).name == name and not name.startswith(".") and name.endswith(MISSION_SUFFIXES)


def write_set(folder, fmt: str, names: Iterable[str], write_one: Callable[[str, Path], None],
              identity: dict) -> list[Path]:
    """Write one file per vehicle (``write_one(name, path)`` writes ``name``'s file at ``path``)
    and the manifest into ``folder`` as one set (see the module docstring). Returns the paths."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}: plan or waypoints")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = list(names)
    files = {name: f"{name}.{fmt}" for name in names}
    with _locked(folder):
        recover(folder)
        for name, file in files.items():
            if (folder / file).is_dir():
                raise MissionFormatError(str(folder / file), None, f"is a folder; cannot write vehicle {name!r}'s mission")
        old = _manifest_files(folder)
        stage = Path(tempfile.mkdtemp(dir=folder, prefix=STAGE_PREFIX))
        try:
            entries = []
            for name, file in files.items():
                write_one(name, stage / file)  # atomic_write_bytes: written and fsynced
                entries.append({"vehicle": name, "file": file, "sha256": sha256_hex((stage / file).read_bytes())})
                _step()
            manifest = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "mission_format": fmt, "plan": identity,
                        "files": entries}
            atomic_write_bytes(stage / MANIFEST, (json.dumps(manifest, indent=1) + "\n").encode())
            gone = sorted(set(old) - set(files.values()))
            atomic_write_bytes(stage / REPLACES, "\n".join(gone).encode())
            _fsync_dir(stage)
            os.rename(stage, folder / COMMIT)  # the commit point: from here on the new set is the folder's
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            raise
        _fsync_dir(folder)
        _step()
        _roll_forward(folder)
    return [folder / file for file in files.values()]


def _manifest_files(folder: Path) -> list[str]:
    """The files the folder's current manifest lists (none for an earlier version's folder, or
    a manifest that cannot be read: then nothing of the old set is removed)."""
    try:
        doc = json.loads((folder / MANIFEST).read_text())
        return [e["file"] for e in doc["files"] if _is_mission_file_name(e["file"])]
    except (OSError, ValueError, KeyError, TypeError):
        return []


# --- reading ------------------------------------------------------------------------------

@dataclass
class MissionSet:
    """The missions of a folder that holds one set, by vehicle."""

    folder: Path
    fmt: str
    missions: dict[str, Mission]
    plan: dict | None  # the manifest's plan identity; None: no manifest (every file named as edited)
    edited: list[str] = field(default_factory=list)  # vehicles whose files differ from the manifest, as allowed

    def describe(self) -> str:
        """One line: which set this is and whether its files are the manifest's."""
        if self.plan is None:
            return (f"mission set: {self.folder} has no {MANIFEST}; every file was named as made by hand and is "
                    "judged alone")
        line = f"mission set: {self.folder}: plan {self.plan.get('sha256', '?')[:12]}, {len(self.missions)} vehicle(s)"
        if self.edited:
            return line + f"; WARNING: edited since the export (sha256 not the manifest's): {', '.join(self.edited)}"
        return line + f", every file as {MANIFEST} lists it"


def _bad(folder: Path, what: str) -> MissionFormatError:
    return MissionFormatError(str(folder / MANIFEST), None, what)


def _load_manifest(folder: Path, fmt: str) -> dict | None:
    path = folder / MANIFEST
    if not path.exists():
        return None
    try:
        doc = json.loads(read_capped(path, TEXT_CAP_BYTES, "the mission set's manifest").decode("utf-8"))
    except UnreadableFile as exc:
        raise _bad(folder, f"cannot read ({exc.why})") from None
    except ValueError as exc:
        raise _bad(folder, f"not valid JSON ({exc}); re-export the folder") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        raise _bad(folder, f"format: expected {FORMAT_NAME!r}; re-export the folder")
    if doc.get("version") != FORMAT_VERSION:
        raise _bad(folder, f"version: expected {FORMAT_VERSION}, got {doc.get('version')!r}; re-export the folder")
    if doc.get("mission_format") != fmt:
        raise _bad(folder, f"mission_format: the set is of .{doc.get('mission_format')} files, .{fmt} files are "
                           f"read here; export with --format {fmt}")
    files = doc.get("files")
    if not isinstance(doc.get("plan"), dict) or not isinstance(files, list):
        raise _bad(folder, "plan, files: expected an object and a list; re-export the folder")
    for k, e in enumerate(files):
        ok = (isinstance(e, dict) and all(isinstance(e.get(key), str) for key in ("vehicle", "file", "sha256"))
              and _is_mission_file_name(e["file"]) and e["file"].endswith(f".{fmt}"))
        if not ok:
            raise _bad(folder, f"files[{k}]: expected vehicle, file (a .{fmt} file in the folder) and sha256, "
                               f"got {e!r}")
    return doc


def read_set(folder, fleet, fmt: str = "plan", edited: Iterable[str] = ()) -> MissionSet:
    """The missions of ``folder``, one per vehicle of ``fleet``, refused unless its files are
    exactly the set its manifest lists: each file's sha256 the manifest's, no vehicle's file
    missing, no mission file the manifest does not list, the manifest's vehicles and geodetic
    frame the fleet's. ``edited``: vehicles whose files were edited (or made) by hand after the
    export: their sha256 is not checked, and ``MissionSet.edited`` names them for a warning; a
    folder without a manifest is read only when every vehicle is named so."""
    from .plan_file import read_plan
    from .wpl import read_waypoints

    folder = Path(folder)
    if not folder.is_dir():
        raise MissionFormatError(str(folder), None, "no such folder")
    want = [v.name for v in fleet.vehicles]
    edited = list(dict.fromkeys(edited))
    unknown = [n for n in edited if n not in want]
    if unknown:
        raise MissionFormatError("--edited", None, f"no vehicle {', '.join(unknown)} in the fleet {fleet.source}")
    with _locked(folder):
        recover(folder, writing=False)
        doc = _load_manifest(folder, fmt)
        if doc is None and set(edited) != set(want):
            raise _bad(folder, f"missing: {folder} is not a mission set written by this version's export (no "
                               f"manifest says which plan its files belong to); re-export it, or, for files made "
                               f"by hand, name every vehicle as edited (gcs upload --edited {','.join(want)})")
        problems, changed, really_edited = _problems(folder, doc, fleet, set(edited)) if doc else ([], [], want)
        if problems:
            hint = f"; re-export the folder (gcs export --out {folder})"
            if changed:
                hint += f", or if you edited those files on purpose: gcs upload --edited {','.join(changed)}"
            raise MissionFormatError(str(folder), None, "not one mission set: " + "; ".join(problems) + hint)
        read = read_plan if fmt == "plan" else read_waypoints
        missions = {}
        for name in want:
            path = folder / f"{name}.{fmt}"
            if not path.is_file():
                raise MissionFormatError(str(path), None, f"no .{fmt} file for vehicle {name!r} in {folder}")
            missions[name] = dataclasses.replace(read(path), name=name)
    return MissionSet(folder, fmt, missions, doc["plan"] if doc else None, really_edited)


def _problems(folder: Path, doc: dict, fleet, edited: set[str]) -> tuple[list[str], list[str], list[str]]:
    """What keeps the folder from being the manifest's set, one phrase each; the vehicles whose
    files changed; those of them named as edited (allowed)."""
    problems, changed, allowed, missing = [], [], [], []
    listed = {e["vehicle"]: e for e in doc["files"]}
    want = [v.name for v in fleet.vehicles]
    not_listed = [n for n in want if n not in listed]
    if not_listed:
        problems.append(f"the manifest has no file for vehicle(s) {', '.join(not_listed)} of the fleet "
                        f"{fleet.source}: exported for another fleet")
    extra = [n for n in listed if n not in want]
    if extra:
        problems.append(f"the set has vehicle(s) {', '.join(extra)} that the fleet {fleet.source} has not: exported "
                        "for another fleet")
    geo = doc["plan"].get("geo")
    ours = {k: float(getattr(fleet.geo, k)) for k in ("lat_deg", "lon_deg", "alt_amsl_m", "yaw_deg")}
    if isinstance(geo, dict) and geo != ours:
        problems.append(f"exported in the geodetic frame {geo}, the fleet's is {ours}")
    for name in want:
        e = listed.get(name)
        if e is None:
            continue
        path = folder / e["file"]
        if not path.is_file():
            missing.append(e["file"])
        elif sha256_hex(read_capped(path, TEXT_CAP_BYTES, "mission file")) != e["sha256"]:
            (allowed if name in edited else changed).append(name)
    if missing:
        problems.append(f"{', '.join(missing)}: missing (the manifest lists them)")
    if changed:
        problems.append(f"{', '.join(listed[n]['file'] for n in changed)}: contents differ from the manifest "
                        f"(sha256): not the files of this export")
    files = {e["file"] for e in doc["files"]}
    strays = sorted(p.name for p in folder.iterdir() if _is_mission_file_name(p.name) and p.name not in files)
    if strays:
        problems.append(f"{', '.join(strays)}: not in the manifest (from another export?)")
    return problems, changed, allowed
