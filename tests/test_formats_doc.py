"""mission_io/FORMATS.md documents the files users write: every key the readers know is on the
page, and the page's complete examples are read by the real readers without an error."""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

from mission_io import fleet as fleet_file
from planner import solution as solution_file
from planner import task as task_file

DOC = Path(fleet_file.__file__).with_name("FORMATS.md")
DATA = Path(task_file.__file__).parent / "data"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", DOC.read_text(), flags=re.S)


def test_every_key_the_readers_know_is_documented():
    text = DOC.read_text()
    keys = {*task_file.TASK_KEYS, *task_file.UAV_KEYS, *solution_file.SOLUTION_KEYS, *solution_file.PATH_KEYS,
            *fleet_file.TOP_KEYS, *fleet_file.GEO_KEYS, *fleet_file.PLANNER_KEYS, *fleet_file.UAV_KEYS,
            *(f.name for f in dataclasses.fields(fleet_file.FlightSettings))}
    missing = sorted(k for k in keys if not re.search(rf"\b{re.escape(k)}\b", text))
    assert not missing, f"FORMATS.md does not describe {missing}"


def test_the_complete_examples_are_read_by_the_real_readers(tmp_path):
    task_toml, fleet_toml = _blocks("toml")
    (tmp_path / "task.toml").write_text(task_toml)
    task = task_file.load_task(tmp_path / "task.toml")
    assert [u.name for u in task.uavs] == ["uav1", "uav2"]

    (tmp_path / "keys").mkdir()
    (tmp_path / "keys" / "uav1.key").write_text("ab" * 32 + "\n")
    (tmp_path / "fleet.toml").write_text(fleet_toml.replace('map = "scenario1.yaml"',
                                                            f'map = "{DATA / "scenario1.yaml"}"'))
    fleet = fleet_file.load_fleet(tmp_path / "fleet.toml")
    assert fleet.vehicles[0].signing_key == bytes.fromhex("ab" * 32)
    documented = {f.name for f in dataclasses.fields(fleet_file.FlightSettings)}
    assert set(re.findall(r"^(\w+) = ", fleet_toml.split("[flight]")[1].split("[[uav]]")[0], flags=re.M)) == documented
    assert fleet.flight == fleet_file.FlightSettings()  # the page shows the defaults

    solution_json, manifest_json = _blocks("json")
    (tmp_path / "solution.json").write_text(solution_json)
    assert solution_file.load_solution(tmp_path / "solution.json").paths[0].name == "uav1"
    manifest = json.loads(manifest_json)
    from mission_io import mission_set

    assert manifest["format"] == mission_set.FORMAT_NAME and manifest["version"] == mission_set.FORMAT_VERSION
