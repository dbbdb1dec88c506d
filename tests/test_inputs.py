"""Bad inputs: task, fleet, solution and map files, convert's checks and the one-set export."""
from __future__ import annotations

import json
import os
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from mission_io.__main__ import main as mission_main
from mission_io.convert import check_solution, write_files
from mission_io.errors import MissionFormatError
from mission_io.fleet import load_fleet
from planner.errors import MapError, PlannerError, TaskError
from planner.maps.mapio import load_ros_map
from planner.solution import Solution, TimedPath, load_solution
from planner.task import load_task

from .test_mission_io import FLEET as ONE_VEHICLE_FLEET

TASK = '[[uav]]\nname = "a"\nstart = [1.0, 1.0]\ngoal = [2.0, 2.0]\n'
# the one-vehicle fleet of the mission_io tests, with a second vehicle
FLEET = ONE_VEHICLE_FLEET + """[[uav]]
name = "b"
url = "udpout:127.0.0.1:14561"
sysid = 2
alt_rel_m = 3.0
start = [3.0, 1.0]
goal = [4.0, 2.0]
"""


@pytest.mark.parametrize("text,msg", [
    ("d_mni_m = 0.1\n" + TASK, r"d_mni_m: unknown key; did you mean 'd_min_m'\?"),
    (TASK.replace("goal", "gaol"), r"uav\[0\].gaol: unknown key; did you mean 'goal'\?"),
    (TASK.replace("[1.0, 1.0]", "[true, 1.0]"), r"uav\[0\] 'a': start: must be \[x, y\]"),
    (TASK.replace('"a"', "5"), r"uav\[0\].name: must be a plain name of letters, .*, got 5"),
    (TASK.replace('"a"', '""'), r"uav\[0\].name: must be a plain name"),
    (TASK.replace('"a"', '"../x"'), r"uav\[0\].name: must be a plain name of .*, got '../x'"),
    (TASK.replace('"a"', '"/abs/path/X"'), r"uav\[0\].name: must be a plain name of .*, got '/abs/path/X'"),
    ("uav = [1, 2]\n", r"uav: must be \[\[uav\]\] tables"),
    ("speed_m_s = true\n" + TASK, "speed_m_s: must be a finite number, got True"),
    ("speed_m_s = 1e9\n" + TASK, "speed_m_s: must be > 0.0 and <= 100.0"),
    ("d_min_m = nan\n" + TASK, "d_min_m: must be a finite number"),
    ("land_at_goal = 1\n" + TASK, "land_at_goal: must be true or false"),
    (TASK + TASK.replace("[1.0, 1.0]", "[5.0, 5.0]").replace("[2.0, 2.0]", "[6.0, 6.0]"), "must be unique"),
    ("x = \n", "not valid TOML"),
])
def test_task_file_errors(tmp_path, text, msg):
    (tmp_path / "t.toml").write_text(text)
    with pytest.raises(TaskError, match=msg) as err:
        load_task(tmp_path / "t.toml")
    assert str(tmp_path / "t.toml") in str(err.value)


@pytest.mark.parametrize("old,new,msg", [
    ("map =", 'mapp = "x"\nmap =', r"mapp: unknown key; did you mean 'map'\?"),
    ("lon_deg", "lon_dge", r"geo.lon_dge: unknown key; did you mean 'lon_deg'\?"),
    ("[geo]", "[planner]\nlamm = 0.5\n[geo]", r"planner.lamm: unknown key; did you mean 'lam'\?"),
    ("[geo]", "[planner]\nlam = 5.0\n[geo]", "planner.lam: must be > 0.0 and <= 1.0"),
    ("[geo]", "[flight]\naccel_m_s = 2.0\n[geo]", r"flight.accel_m_s: unknown key; did you mean 'accel_m_s2'\?"),
    ("[geo]", "[flight]\ntrajectory_share = 3.0\n[geo]", "flight.trajectory_share: must be > 0 and <= 1"),
    ("[geo]", "[flight]\naccel_lead_s = -0.1\n[geo]", "flight.accel_lead_s: must be >= 0, got -0.1"),
    ("[geo]", "[flight]\naccel_lead_s = 2.0\n[geo]", "flight.accel_lead_s: must be <= 1"),
    ("sysid = 1", "sysid = 1\nsysdi = 3", r"uav\[0\].sysdi: unknown key; did you mean 'sysid'\?"),
    ("alt_rel_m = 3.0\nstart = [1.0", "alt_rel_m = 1e9\nstart = [1.0", r"uav\[0\] 'a': alt_rel_m: must be > 0 and <= 120"),
    ('name = "a"', "name = 5", r"uav\[0\].name: must be a plain name of .*, got 5"),
    ('name = "a"', 'name = ".."', r"uav\[0\].name: must be a plain name of .*, got '\.\.'"),
    ('name = "a"', 'name = "/abs/path/X"', r"uav\[0\].name: must be a plain name of .*, got '/abs/path/X'"),
    ('name = "a"', 'name = "a\\u0000b"', r"uav\[0\].name: must be a plain name of .*, got 'a\\x00b'"),
    ("start = [1.0, 1.0]", "start = [true, 1.0]", r"uav\[0\] 'a': start: must be \[x, y\]"),
    ("14561", "14560", r"uav\[1\] 'b': url: 'udpout:127.0.0.1:14560' is used by another vehicle"),
    ("sysid = 2", "sysid = 1", r"uav\[1\] 'b': sysid: 1 is used by another vehicle"),
    ('name = "b"', 'name = "a"', r"uav\[1\] 'a': name: repeats another vehicle's name"),
    ("14561", "99999", r"uav\[1\] 'b': url: needs HOST:PORT with a port 1-65535"),
    ("sysid = 1", "sysid = true", r"uav\[0\] 'a': sysid: must be a whole number"),
    ("speed_m_s", "speed_m_s", ""),
])
def test_fleet_file_errors(tmp_path, old, new, msg):
    (tmp_path / "f.toml").write_text(FLEET.replace(old, new, 1))
    if not msg:
        assert load_fleet(tmp_path / "f.toml").vehicles[1].name == "b"
        return
    with pytest.raises(MissionFormatError, match=msg) as err:
        load_fleet(tmp_path / "f.toml")
    assert str(tmp_path / "f.toml") in str(err.value)


def test_fleet_uav_wrong_shape(tmp_path):
    (tmp_path / "f.toml").write_text("uav = [1, 2]\n" + FLEET.split("[[uav]]")[0])
    with pytest.raises(MissionFormatError, match=r"uav: must be \[\[uav\]\] tables"):
        load_fleet(tmp_path / "f.toml")


SOLUTION = {"format": "lrcg-solution", "version": 1, "status": "solved",
            "paths": [{"name": "a", "t_s": [0.0, 1.0], "xy_m": [[1.0, 1.0], [1.5, 1.0]]}]}


@pytest.mark.parametrize("change,msg", [
    (lambda d: d.update(pahts=[]), r"pahts: unknown key; did you mean 'paths'\?"),
    (lambda d: d["paths"][0].update(nmae="a"), r"paths\[0\].nmae: unknown key; did you mean 'name'\?"),
    (lambda d: d["paths"][0].update(name=5), r"paths\[0\].name: must be a plain name"),
    (lambda d: d["paths"][0].update(name="../../etc/x"), r"paths\[0\].name: must be a plain name"),
    (lambda d: d["paths"].append(dict(d["paths"][0])), r"paths\[1\].name: 'a' repeats"),
    (lambda d: d["paths"][0].update(t_s=[True, 1.0]), r"paths\[0\] 'a': t_s: must be a non-empty list of numbers"),
    (lambda d: d["paths"][0].update(xy_m=[[1.0, 1.0]]), r"paths\[0\] 'a': xy_m: must be 2 points"),
    (lambda d: d.update(paths=[1, 2]), r"paths\[0\]: must be \{name, t_s, xy_m\}"),
    (lambda d: d.update(paths={"a": 1}), "paths: must be a list"),
    (lambda d: d.update(planning_time_s="fast"), "planning_time_s: must be a finite number"),
])
def test_solution_file_errors(tmp_path, change, msg):
    data = json.loads(json.dumps(SOLUTION))
    change(data)
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(PlannerError, match=msg) as err:
        load_solution(tmp_path / "s.json")
    assert str(tmp_path / "s.json") in str(err.value)


def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk + struct.pack(">I", zlib.crc32(chunk))


@pytest.mark.parametrize("name,data", [
    ("m.pgm", b"P5\n# huge\n100000 100000\n255\n" + b"\0" * 64),
    ("m.png", _png_header(100000, 100000) + b"\0" * 64),
])
def test_map_image_with_absurd_dimensions_is_refused_before_decoding(tmp_path, name, data):
    (tmp_path / name).write_bytes(data)
    (tmp_path / "m.yaml").write_text(f"image: {name}\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match=r"image: .* claims 100000 x 100000 pixels"):
        load_ros_map(tmp_path / "m.yaml")


@pytest.mark.parametrize("yaml_text,msg", [
    ("image: m.pgm\nresolution: true\norigin: [0, 0, 0]\n", "resolution: must be a number"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: x\n", "negate: must be 0 or 1"),
    ("image: [1]\nresolution: 0.05\norigin: [0, 0, 0]\n", "image: must be an image file name"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: 3\n", "mode: must be trinary"),
    ("image: m.pgm\n  resolution: [\n", "not valid YAML"),
])
def test_broken_map_yaml_names_the_file(tmp_path, yaml_text, msg):
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n\0\0\0\0")
    (tmp_path / "m.yaml").write_text(yaml_text)
    with pytest.raises(MapError, match=msg) as err:
        load_ros_map(tmp_path / "m.yaml")
    assert str(tmp_path / "m.yaml") in str(err.value)


def test_truncated_pgm_names_the_file(tmp_path):
    (tmp_path / "m.pgm").write_bytes(b"P5\n20 20\n255\n\0\0")
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="m.yaml: image: .*m.pgm is not an image"):
        load_ros_map(tmp_path / "m.yaml")


# --- convert: the solution is checked against the fleet before anything is written -----------

def _free_map(folder: Path) -> None:
    (folder / "m.pgm").write_bytes(b"P5\n120 120\n255\n" + bytes([254]) * 120 * 120)
    (folder / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")


def _good_solution() -> Solution:
    return Solution("solved", [TimedPath("a", [0.0, 1.5], [[1.0, 1.0], [2.0, 2.0]]),
                               TimedPath("b", [0.0, 1.5], [[3.0, 1.0], [4.0, 2.0]])])


def _paths_doc(paths) -> dict:
    return {"format": "lrcg-solution", "version": 1, "status": "solved",
            "paths": [{"name": n, "t_s": t, "xy_m": xy} for n, t, xy in paths]}


GOOD = [("a", [0.0, 1.5], [[1.0, 1.0], [2.0, 2.0]]), ("b", [0.0, 1.5], [[3.0, 1.0], [4.0, 2.0]])]


@pytest.mark.parametrize("paths,msg", [
    ([("a", [0.0, 0.0], [[1.0, 1.0], [2.0, 2.0]]), GOOD[1]], r"UAV 'a': t_s: times must strictly increase"),
    ([("a", [1.5, 0.0], [[1.0, 1.0], [2.0, 2.0]]), GOOD[1]], r"UAV 'a': t_s: times must strictly increase"),
    ([("a", [0.0, float("nan")], [[1.0, 1.0], [2.0, 2.0]]), GOOD[1]], r"UAV 'a': t_s: times must be finite"),
    ([("a", [0.0, 0.1], [[1.0, 1.0], [2.0, 2.0]]), GOOD[1]], r"UAV 'a': leg 1 .* faster than max_speed_m_s"),
    ([GOOD[0]], r"paths: no path for vehicle\(s\) b"),
    ([GOOD[0], GOOD[1], ("c", [0.0], [[5.0, 5.0]])], r"paths: path\(s\) for c not in the fleet"),
    ([GOOD[0], ("b", [0.0, 1.5], [[3.0, 1.0], [3.5, 1.5]])], r"UAV 'b': goal: .*planner.verify"),
])
def test_convert_refuses_a_bad_solution_and_writes_nothing(tmp_path, capsys, paths, msg):
    _free_map(tmp_path)
    (tmp_path / "f.toml").write_text(FLEET)
    (tmp_path / "s.json").write_text(json.dumps(_paths_doc(paths)))
    out = tmp_path / "out"
    code = mission_main(["convert", str(tmp_path / "s.json"), "--frame", str(tmp_path / "f.toml"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(tmp_path / "s.json") in err
    import re

    assert re.search(msg, err), err
    assert not out.exists() or not any(out.iterdir())


def test_convert_prints_the_start_it_wrote(tmp_path, capsys):
    _free_map(tmp_path)
    (tmp_path / "f.toml").write_text(FLEET)
    (tmp_path / "s.json").write_text(json.dumps(_paths_doc(GOOD)))
    args = ["convert", str(tmp_path / "s.json"), "--frame", str(tmp_path / "f.toml"), "--out", str(tmp_path / "o")]
    assert mission_main(args) == 0
    out = capsys.readouterr().out
    assert "no common start" in out and f"wrote {tmp_path / 'o' / 'a.plan'}" in out
    assert mission_main(args + ["--start-at", "12:34:56"]) == 0
    assert re.search(r"until \d{4}-\d\d-\d\d 12:34:56 UTC", capsys.readouterr().out)
    doc = json.loads((tmp_path / "o" / "a.plan").read_text())
    delay = [it for it in doc["mission"]["items"] if it["command"] == 93][0]  # MAV_CMD_NAV_DELAY
    assert delay["params"][:4] == [-1.0, 12.0, 34.0, 56.0]
    assert mission_main(args + ["--start-delay", "5"]) == 0
    assert "waits 5 s after its own take-off" in capsys.readouterr().out
    assert mission_main(args + ["--start-at", "25:00:00"]) == 2  # one line, no file written
    assert "--start-at: expected a UTC time of day HH:MM:SS, got '25:00:00'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        mission_main(args + ["--start-delay", "5", "--start-at", "12:00:00"])


def test_check_solution_accepts_a_good_one(tmp_path):
    _free_map(tmp_path)
    (tmp_path / "f.toml").write_text(FLEET)
    from planner.maps.mapio import load_map

    check_solution(_good_solution(), load_fleet(tmp_path / "f.toml"), "s.json", load_map(tmp_path / "m.yaml"))


# --- write_files: all new files or none --------------------------------------------------------

def test_write_files_is_all_or_nothing(tmp_path, monkeypatch):
    from mission_io import convert
    from mission_io.convert import fleet_missions

    _free_map(tmp_path)
    (tmp_path / "f.toml").write_text(FLEET)
    fleet = load_fleet(tmp_path / "f.toml")
    out = tmp_path / "out"
    first = write_files(fleet_missions(_good_solution(), fleet), out, "plan")
    assert first == [out / "a.plan", out / "b.plan"]
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    later = Solution("solved", [TimedPath("a", [0.0, 2.0], [[1.0, 1.0], [2.0, 2.0]]),
                                TimedPath("b", [0.0, 2.0], [[3.0, 1.0], [4.0, 2.0]])])
    missions = fleet_missions(later, fleet)
    real, calls = convert.write_plan, []

    def failing(path, mission, fence=None):
        calls.append(path)
        if mission.name == "b" or len(calls) == 2:
            raise OSError(28, "No space left on device")
        real(path, mission, fence)

    monkeypatch.setattr(convert, "write_plan", failing)
    with pytest.raises(OSError):
        write_files(missions, out, "plan")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # uav a's file did not change
    assert sorted(os.listdir(tmp_path)) == ["f.toml", "m.pgm", "m.yaml", "out"]  # no staging folder left
    assert all(p.parent != out for p in calls)  # written beside the folder, not into it
    monkeypatch.setattr(convert, "write_plan", real)
    assert write_files(missions, out, "plan") == [out / "a.plan", out / "b.plan"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} != before


def test_atomic_write_has_one_home():
    import mission_io.plan_file
    import mission_io.wpl
    from planner.maps.mapio import atomic_write_bytes

    assert mission_io.plan_file.atomic_write_bytes is atomic_write_bytes
    assert mission_io.wpl.atomic_write_bytes is atomic_write_bytes
    assert np.isfinite(0.0)
