"""Inputs a careless user or an attacker gives every command (issue 27, items 3, 4 and 7).

Devices, FIFOs, folders and symlink loops where a file belongs, values that overflow or are
meaningless, and vehicle names that are paths: each is one line on stderr naming what was wrong,
exit code 2, no traceback, and nothing written (least of all outside the output folder). Each
command runs in a daemon thread with a time limit, so a reader that blocks on a FIFO or reads
/dev/zero for ever fails the test instead of hanging it.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import threading
from pathlib import Path

import pytest

from tests.test_inputs import FLEET, GOOD, TASK, _free_map, _paths_doc

COMMAND_LIMIT_S = 60.0  # a generous bound for one refused command on a loaded machine: a hang is far beyond


def _run(main, argv) -> tuple[int, str]:
    """(exit code, stderr) of a CLI's main(argv) run in-process; argparse's exit counts as a code."""
    result: dict = {}

    def target():
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                try:
                    result["code"] = main(argv)
                except SystemExit as exc:
                    result["code"] = exc.code
        except BaseException as exc:  # noqa: BLE001: the test reports it
            result["raised"] = exc
        result["err"] = err.getvalue()

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    worker.join(COMMAND_LIMIT_S)
    assert not worker.is_alive(), f"{argv[0]} did not return within {COMMAND_LIMIT_S} s (blocked or reading forever)"
    assert "raised" not in result, f"{argv[0]} raised {result.get('raised')!r}"
    return result["code"], result["err"]


def _refused(main, argv, *fragments) -> str:
    code, err = _run(main, argv)
    assert code == 2, (argv, code, err)
    # argparse's own refusals come after its usage lines, as every command line tool's do
    lines = [x for x in err.strip().splitlines() if not x.startswith(("usage:", " "))]
    assert len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    return err


def _gcs(argv):
    from gcs.cli import main

    return main(argv)


def _convert(argv):
    from mission_io.__main__ import main

    return main(argv)


def _planner(argv):
    from planner.cli import main

    return main(argv)


def _sim(argv):
    from sim.__main__ import main

    return main(argv)


@pytest.fixture
def folder(tmp_path) -> Path:
    _free_map(tmp_path)
    (tmp_path / "f.toml").write_text(FLEET)
    (tmp_path / "t.toml").write_text(TASK)
    (tmp_path / "s.json").write_text(json.dumps(_paths_doc(GOOD)))
    (tmp_path / "out").mkdir()
    return tmp_path


def _special(folder: Path, kind: str) -> Path:
    """A path that is not a regular file: a device, a FIFO, a folder or a symlink loop."""
    if kind in ("/dev/zero", "/dev/urandom"):
        return Path(kind)
    path = folder / f"special-{kind}"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "loop":
        os.symlink(path.name + "-b", path)
        os.symlink(path.name, folder / f"{path.name}-b")
    return path


SPECIALS = ["/dev/zero", "/dev/urandom", "fifo", "folder", "loop"]


def _fleet_with(folder: Path, **replace) -> Path:
    text = FLEET
    for old, new in replace.items():
        text = text.replace(old, new)
    (folder / "f.toml").write_text(text)
    return folder / "f.toml"


def _export(folder: Path, *extra) -> list[str]:
    return ["export", "--fleet", str(folder / "f.toml"), "--out", str(folder / "out"), *extra]


def _convert_argv(folder: Path) -> list[str]:
    return ["convert", str(folder / "s.json"), "--frame", str(folder / "f.toml"), "--out", str(folder / "out")]


@pytest.mark.parametrize("kind", SPECIALS)
def test_a_signing_key_that_is_no_regular_file_is_one_line_for_every_command(folder, kind):
    key = _special(folder, kind)
    _fleet_with(folder, **{'sysid = 1\n': f'sysid = 1\nsigning_key_file = "{key}"\n'})
    for main, argv in ((_gcs, _export(folder)), (_convert, _convert_argv(folder)),
                       (_sim, ["--fleet", str(folder / "f.toml")])):
        _refused(main, argv, "signing key file", str(key))
    assert list((folder / "out").iterdir()) == []


@pytest.mark.parametrize("kind", SPECIALS)
def test_a_task_or_map_that_is_no_regular_file_is_one_line(folder, kind):
    special = _special(folder, kind)
    _refused(_planner, ["plan", "--map", str(folder / "m.yaml"), "--task", str(special),
                        "--out", str(folder / "out" / "s.json")], str(special))
    _refused(_planner, ["plan", "--map", str(special), "--task", str(folder / "t.toml"),
                        "--out", str(folder / "out" / "s.json")], str(special))
    _fleet_with(folder, **{'map = "m.yaml"': f'map = "{special}"'})
    _refused(_gcs, _export(folder), str(special))
    _fleet_with(folder)
    (folder / "m.yaml").write_text(f"image: {special}\nresolution: 0.05\norigin: [0, 0, 0]\n")
    _refused(_gcs, _export(folder), "image", str(special))
    assert list((folder / "out").iterdir()) == []


def test_a_fleet_file_that_is_a_fifo_is_one_line(folder):
    fifo = _special(folder, "fifo")
    _refused(_gcs, ["export", "--fleet", str(fifo), "--out", str(folder / "out")], str(fifo), "FIFO")
    _refused(_sim, ["--fleet", str(fifo)], str(fifo))


@pytest.mark.parametrize("old,new,key", [
    ("lon_deg = 8.0\n", "lon_deg = 8.0\nalt_amsl_m = 1e308\n", "alt_amsl_m"),
    ("lon_deg = 8.0\n", "lon_deg = 8.0\nyaw_deg = 1e308\n", "yaw_deg"),
    ('map = "m.yaml"\n', 'map = "m.yaml"\n[flight]\naccel_m_s2 = 1e-300\n', "flight.accel_m_s2"),
    ('map = "m.yaml"\n', 'map = "m.yaml"\n[flight]\ntarget_rate_hz = 1e-300\n', "flight.target_rate_hz"),
    ('map = "m.yaml"\n', 'map = "m.yaml"\n[flight]\nguid_timeout_s = 1e308\n', "flight.guid_timeout_s"),
    ('map = "m.yaml"\n', 'map = "m.yaml"\nd_min_m = 0.2\nuav_radius_m = 0.15\n', "d_min_m"),
])
def test_values_beyond_what_a_flight_can_be_are_refused_naming_the_key(folder, old, new, key):
    _fleet_with(folder, **{old: new})
    err = _refused(_gcs, _export(folder), key)
    assert str(folder / "f.toml") in err
    _refused(_convert, _convert_argv(folder), key)
    assert list((folder / "out").iterdir()) == []


def test_a_map_resolution_of_1e308_is_refused(folder):
    (folder / "m.yaml").write_text("image: m.pgm\nresolution: 1e308\norigin: [0, 0, 0]\n")
    _refused(_gcs, _export(folder), "resolution", "m.yaml")


@pytest.mark.parametrize("delay", ["-5", "nan", "1e308", "inf"])
def test_a_start_delay_that_is_no_delay_is_refused_by_both_clis(folder, delay):
    _refused(_gcs, _export(folder, f"--start-delay={delay}"), "--start-delay")
    _refused(_convert, _convert_argv(folder) + [f"--start-delay={delay}"], "--start-delay")
    assert list((folder / "out").iterdir()) == []


def test_a_solution_time_of_1e308_is_refused_not_encoded_as_a_crawl(folder):
    doc = _paths_doc([("a", [0.0, 1e308], [[1.0, 1.0], [2.0, 2.0]]), GOOD[1]])
    (folder / "s.json").write_text(json.dumps(doc))
    _refused(_convert, _convert_argv(folder), "s.json", "t_s")
    assert list((folder / "out").iterdir()) == []


@pytest.mark.parametrize("name", ["{abs}", "..", "a/b", "a\\u0000b", "a b", "-", ""])
def test_a_vehicle_name_that_is_no_plain_name_is_one_line_and_writes_nothing(folder, name):
    outside = folder / "outside" / "X"
    toml_name = name.replace("{abs}", str(outside))
    _fleet_with(folder, **{'name = "a"': f'name = "{toml_name}"'})
    _refused(_gcs, _export(folder), "uav[0].name", "plain name")
    assert list((folder / "out").iterdir()) == [] and not (folder / "outside").exists()
    assert not list(folder.glob("*.plan"))
