"""A mission folder is one set: its manifest names the plan and every file, a reader refuses a
folder whose files are not all of that set, the judge times every mission from its own start,
and a kill -9 at any moment of an export leaves the old set or the new one (issue 27)."""
from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import multiprocessing
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from mission_io.build import MissionOptions, build_mission, start_of, start_offsets, trajectories_of
from mission_io.convert import write_files
from mission_io.errors import MissionFormatError
from mission_io.fleet import Fleet, VehicleSpec, load_fleet
from mission_io.geo import GeoFrame
from mission_io.mission_set import (
    COMMIT,
    MANIFEST,
    STAGE_PREFIX,
    STEP_ENV,
    plan_identity,
    read_set,
    sha256_hex,
)
from planner.maps.mapgen import DATA_DIR
from planner.solution import SOLVED, Solution, TimedPath

FRAME = GeoFrame(47.397742, 8.545594, 488.0, 0.0)
NAMES = tuple(f"v{k}" for k in range(10))  # 10 vehicles: more files, a wider window to kill in


def _fleet(names=NAMES) -> Fleet:
    vehicles = [VehicleSpec(n, f"udpout:127.0.0.1:{14560 + k}", k + 1, 3.0, (2.0 * k, 0.0), (2.0 * k, 5.0))
                for k, n in enumerate(names)]
    return Fleet(Path("fleet.toml"), Path("map.yaml"), FRAME, vehicles)


def _solution(names=NAMES) -> Solution:
    return Solution(SOLVED, [TimedPath(n, np.array([0.0, 5.0]), np.array([[2.0 * k, 0.0], [2.0 * k, 5.0]]))
                             for k, n in enumerate(names)])


@functools.lru_cache(maxsize=None)
def _set(delay_s: float, names=NAMES):
    """The missions and identity of one export of the synthetic plan, starting ``delay_s`` after take-off."""
    fleet, sol = _fleet(names), _solution(names)
    missions = {p.name: build_mission(p, FRAME, MissionOptions(alt_rel_m=3.0, start_delay_s=delay_s))
                for p in sol.paths}
    return missions, plan_identity(sol, fleet, start_delay_s=delay_s)


def _export(folder: Path, delay_s: float, names=NAMES) -> list[Path]:
    missions, identity = _set(delay_s, names)
    return write_files(missions, folder, "plan", identity=identity)


def _contents(folder: Path, names=NAMES) -> dict[str, bytes]:
    return {n: (folder / f"{n}.plan").read_bytes() for n in names}


# --- the manifest -----------------------------------------------------------------------------

def test_an_export_writes_a_manifest_naming_the_plan_and_every_file(tmp_path):
    paths = _export(tmp_path / "out", 5.0)
    doc = json.loads((tmp_path / "out" / MANIFEST).read_text())
    assert doc["format"] == "lrcg-mission-set" and doc["version"] == 1 and doc["mission_format"] == "plan"
    assert doc["plan"]["start"] == {"delay_s": 5.0} and doc["plan"]["vehicles"] == list(NAMES)
    assert [(e["vehicle"], e["file"]) for e in doc["files"]] == [(n, f"{n}.plan") for n in NAMES]
    for e, p in zip(doc["files"], paths):
        assert e["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    got = read_set(tmp_path / "out", _fleet())
    assert list(got.missions) == list(NAMES) and got.edited == [] and "every file as mission-set.json lists it" in got.describe()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted([*(p.name for p in paths), MANIFEST])


def test_the_plan_identity_changes_with_the_start_the_paths_and_the_frame():
    ident = _set(5.0)[1]["sha256"]
    assert _set(5.0)[1]["sha256"] == ident
    assert _set(9.0)[1]["sha256"] != ident
    moved = _solution()
    moved.paths[3].xy_m[1, 0] += 0.001
    assert plan_identity(moved, _fleet(), start_delay_s=5.0)["sha256"] != ident
    other = _fleet()
    other.geo = GeoFrame(47.397742, 8.545594, 488.0, 30.0)
    assert plan_identity(_solution(), other, start_delay_s=5.0)["sha256"] != ident


# --- a folder that is not one set is refused, naming the files ---------------------------------

def test_a_file_of_another_export_is_refused_naming_it(tmp_path):
    _export(tmp_path / "a", 5.0)
    _export(tmp_path / "b", 9.0)
    for n in ("v6", "v8"):
        (tmp_path / "a" / f"{n}.plan").write_bytes((tmp_path / "b" / f"{n}.plan").read_bytes())
    with pytest.raises(MissionFormatError) as err:
        read_set(tmp_path / "a", _fleet())
    msg = str(err.value)
    assert "v6.plan, v8.plan: contents differ from the manifest" in msg and "re-export" in msg
    assert "--edited v6,v8" in msg and "v1.plan" not in msg
    got = read_set(tmp_path / "a", _fleet(), edited=["v6", "v8", "v2"])  # v2 named but unchanged: no warning
    assert got.edited == ["v6", "v8"] and "WARNING" in got.describe() and "v6, v8" in got.describe()


@pytest.mark.parametrize("damage,says", [
    (lambda d: (d / "v3.plan").unlink(), "v3.plan: missing (the manifest lists them)"),
    (lambda d: (d / "v12.plan").write_text("{}"), "v12.plan: not in the manifest"),
    (lambda d: (d / MANIFEST).write_text("{"), "mission-set.json: not valid JSON"),
    (lambda d: (d / MANIFEST).write_text(json.dumps({**json.loads((d / MANIFEST).read_text()), "version": 7})),
     "mission-set.json: version: expected 1, got 7"),
])
def test_a_damaged_set_is_refused_with_what_is_wrong(tmp_path, damage, says):
    _export(tmp_path, 5.0)
    damage(tmp_path)
    with pytest.raises(MissionFormatError, match="re-export") as err:
        read_set(tmp_path, _fleet())
    assert says in str(err.value)


def test_a_set_for_another_fleet_is_refused(tmp_path):
    _export(tmp_path, 5.0, NAMES[:8])
    with pytest.raises(MissionFormatError, match=r"no file for vehicle\(s\) v8, v9 .* exported for another fleet"):
        read_set(tmp_path, _fleet())
    with pytest.raises(MissionFormatError, match=r"the set has vehicle\(s\) v7 that the fleet"):
        read_set(tmp_path, _fleet(NAMES[:7]))
    moved = _fleet(NAMES[:8])
    moved.geo = GeoFrame(47.0, 8.0, 488.0, 0.0)
    with pytest.raises(MissionFormatError, match="exported in the geodetic frame"):
        read_set(tmp_path, moved)


def test_a_folder_without_a_manifest_is_refused_unless_every_file_is_named_as_made_by_hand(tmp_path):
    """Refused, not warned about: without the manifest nothing says the files are one plan's
    (the mixed folders of the earlier writer had none), and a warning scrolls by."""
    _export(tmp_path, 5.0)
    (tmp_path / MANIFEST).unlink()
    with pytest.raises(MissionFormatError) as err:
        read_set(tmp_path, _fleet())
    assert "mission-set.json: missing" in str(err.value) and "re-export it" in str(err.value)
    assert f"--edited {','.join(NAMES)}" in str(err.value)
    got = read_set(tmp_path, _fleet(), edited=NAMES)
    assert got.plan is None and "no mission-set.json" in got.describe()


# --- the judge times every mission from its own start ------------------------------------------

def test_start_offsets_are_the_real_differences_between_the_starts():
    a, _ = _set(5.0, ("a",))
    b, _ = _set(9.0, ("b",))
    assert start_of(a["a"]).seconds == 5.0 and not start_of(a["a"]).time_of_day
    assert start_offsets({**a, **b}) == {"a": 0.0, "b": 4.0}
    traj = trajectories_of({**a, **b}, FRAME)
    assert traj["b"].t_s[0] == 0.0 and traj["b"].t_s[1] == pytest.approx(4.0)
    assert np.allclose(traj["b"].xy_m[0], traj["b"].xy_m[1])  # hovering above its start meanwhile
    # time of day: 23:59:58 and 00:00:03 are 5 s apart, across midnight
    sol = _solution(["a", "b"])
    night = {p.name: build_mission(p, FRAME, MissionOptions(start_utc_s=t)) for p, t in
             zip(sol.paths, [86400.0 * 3 - 2, 86400.0 * 3 + 3])}
    assert start_offsets(night) == {"a": 0.0, "b": 5.0}
    with pytest.raises(MissionFormatError, match="no common start time"):
        start_offsets({"a": night["a"], "b": b["b"]})


@pytest.fixture(scope="module")
def two_exports(tmp_path_factory):
    """`gcs export` of the 8-UAV fleet twice, with --start-delay 5 and 9 (the finding's folders)."""
    from gcs.cli import main as gcs_main

    root = tmp_path_factory.mktemp("exports")
    fleet = str(DATA_DIR / "scenario1_fleet.toml")
    for delay in ("5", "9"):
        assert gcs_main(["export", "--fleet", fleet, "--out", str(root / delay), "--start-delay", delay]) == 0
    return root, fleet


def _mixed(root: Path, mixed: Path, forge: bool) -> Path:
    """uav1-4 from the --start-delay 5 export, uav5-8 from the 9 one; its manifest the first
    export's, or forged to match the files."""
    mixed.mkdir()
    for k in range(1, 9):
        src = root / ("5" if k <= 4 else "9") / f"uav{k}.plan"
        (mixed / src.name).write_bytes(src.read_bytes())
    doc = json.loads((root / "5" / MANIFEST).read_text())
    if forge:
        for e in doc["files"]:
            e["sha256"] = sha256_hex((mixed / e["file"]).read_bytes())
    (mixed / MANIFEST).write_text(json.dumps(doc))
    return mixed


@pytest.mark.slow  # two plannings of the 8-UAV fleet (its fixture)
def test_upload_refuses_the_mixed_folder_of_the_finding(two_exports, tmp_path, capsys):
    from gcs.cli import main as gcs_main

    root, fleet = two_exports
    capsys.readouterr()
    assert gcs_main(["upload", "--fleet", fleet, "--plan-dir", str(_mixed(root, tmp_path / "mixed", forge=False))]) == 2
    err = capsys.readouterr().err
    assert "uav5.plan, uav6.plan, uav7.plan, uav8.plan: contents differ from the manifest" in err
    assert "re-export" in err and "uav1.plan" not in err and "Traceback" not in err


@pytest.mark.slow  # two plannings of the 8-UAV fleet (its fixture)
@pytest.mark.parametrize("how", ["forged manifest", "--edited"])
def test_the_judge_refuses_the_mixed_folder_for_its_real_start_offsets(two_exports, tmp_path, capsys, how):
    """Every file of the mixed folder passes the set check (the manifest forged to match, or the
    files named as edited); the judge still refuses it: uav5-8 leave 4 s after uav1-4, and they
    meet (flown, planner.verify found 0.03 m; the judge that ignored the starts said 0.971 m)."""
    from gcs.cli import main as gcs_main

    root, fleet = two_exports
    mixed = _mixed(root, tmp_path / "mixed", forge=how == "forged manifest")
    extra = ["--edited", "uav5,uav6,uav7,uav8"] if how == "--edited" else []
    capsys.readouterr()
    assert gcs_main(["upload", "--fleet", fleet, "--plan-dir", str(mixed), *extra]) == 4
    out = capsys.readouterr().out
    assert "uav1, uav2, uav3, uav4 start 5 s after take-off; uav5, uav6, uav7, uav8 start 9 s after take-off" in out
    assert "upload refused" in out and "separation" in out and "uploading" not in out, out
    if how == "--edited":
        assert "WARNING: edited since the export" in out


@pytest.mark.slow  # two plannings of the 8-UAV fleet (its fixture)
def test_the_judge_accepts_either_export_whole(two_exports):
    import dataclasses

    from gcs.planning import judge_missions
    from mission_io.fleet import fleet_task
    from planner.maps.mapio import load_map

    root, fleet_file = two_exports
    fleet = load_fleet(fleet_file)
    task = dataclasses.replace(fleet_task(fleet), speed_m_s=fleet.max_speed_m_s)
    for delay in ("5", "9"):
        got = read_set(root / delay, fleet)
        assert got.plan["start"] == {"delay_s": float(delay)}
        report = judge_missions(load_map(fleet.map_path), task, got.missions, fleet)
        assert report.ok and report.min_separation_m > fleet.d_min_m, report.summary()


# --- kill -9 during an export: the old set or the new one --------------------------------------

def _export_child(folder: str, missions, identity, step_s: float, started) -> None:
    """An export in a child process: the new set written over ``folder``, slowed by the test
    hook so that a kill can land between any two of its steps."""
    os.environ[STEP_ENV] = str(step_s)
    started.set()
    write_files(missions, folder, "plan", identity=identity)


def _debris(folder: Path) -> set[str]:
    return {("commit" if p.name == COMMIT else "staging") for p in folder.iterdir()
            if p.name == COMMIT or p.name.startswith(STAGE_PREFIX)}


def test_kill_9_at_any_moment_of_an_export_leaves_the_old_set_or_the_new_one(tmp_path):
    ctx = multiprocessing.get_context("forkserver")  # a process per kill, started in milliseconds
    ctx.set_forkserver_preload(["mission_io.convert", "tests.test_mission_set"])
    folder, step_s = tmp_path / "out", 0.004
    fleet = _fleet()
    _export(folder, 5.0)
    old = _contents(folder)
    _export(tmp_path / "new", 9.0)
    new = _contents(tmp_path / "new")

    def run(kill_after_s: float | None) -> float:
        started = ctx.Event()
        child = ctx.Process(target=_export_child, args=(str(folder), *_set(9.0), step_s, started))
        child.start()
        assert started.wait(20), "the export child did not start"
        t0 = time.monotonic()
        if kill_after_s is None:
            child.join(20)
        else:
            time.sleep(kill_after_s)
            with contextlib.suppress(ProcessLookupError):  # it may have finished: then the new set
                os.kill(child.pid, signal.SIGKILL)
            child.join(5)
        assert child.exitcode is not None
        return time.monotonic() - t0

    window_s = run(None)  # a whole export, unkilled: how long its window is
    assert _contents(folder) == new
    outcomes, debris = [], set()
    for k in range(18):  # kills spread over the window, the last two after it
        _export(folder, 5.0)  # the old set again; also cleans up what the last kill left
        assert _debris(folder) == set() and _contents(folder) == old
        run(window_s * k / 16)
        debris |= _debris(folder)
        got = read_set(folder, fleet)  # the reader gcs upload --plan-dir uses (it rolls a commit forward)
        files = _contents(folder)
        assert files in (old, new), f"kill after {window_s * k / 16:.3f} s left a mixed folder"
        assert list(got.missions) == list(NAMES)
        outcomes.append("new" if files == new else "old")  # measured: 8 old, 10 new, a window of 0.2 s
    _export(folder, 5.0)
    assert _debris(folder) == set() and not list(tmp_path.glob(".out.*"))
    assert "old" in outcomes and "new" in outcomes, outcomes
    assert debris == {"staging", "commit"}, f"no kill landed inside the write window ({outcomes})"


def test_an_earlier_versions_folder_is_a_target_and_its_staging_left_behind_goes(tmp_path):
    out = tmp_path / "exp"
    out.mkdir()
    for n in NAMES:
        (out / f"{n}.plan").write_text("old, no manifest")
    (out / "paths.png").write_bytes(b"not ours")  # gcs demo keeps its pictures and logs in the folder
    left = tmp_path / ".exp.k2j_9xq1.new"  # what the earlier write_files left when killed
    left.mkdir()
    (left / "v1.plan").write_text("half")
    _export(out, 5.0)
    assert not left.exists() and (out / "paths.png").read_bytes() == b"not ours"
    assert list(read_set(out, _fleet()).missions) == list(NAMES)


def test_a_smaller_set_removes_the_old_sets_other_files(tmp_path):
    _export(tmp_path, 5.0)
    _export(tmp_path, 9.0, NAMES[:4])
    assert sorted(p.name for p in tmp_path.glob("*.plan")) == [f"{n}.plan" for n in NAMES[:4]]
    assert list(read_set(tmp_path, _fleet(NAMES[:4])).missions) == list(NAMES[:4])
