"""The CLIs explain themselves: option help with units and defaults, what each number is,
planning progress and which limit ran out, the start the missions were written with, a closed
pipe that ends quietly, and edited .plan files judged by the verifier before any upload."""
from __future__ import annotations

import argparse
import json
import logging
import re
import subprocess
import sys
import time

import pytest

from gcs.cli import build_parser as gcs_parser
from gcs.cli import main as gcs_main
from mission_io.start import describe_start, parse_start_at
from planner.api import PlannerConfig, plan
from planner.cli import build_parser as planner_parser
from planner.cli import main as planner_main
from planner.maps.mapgen import DATA_DIR, bundled_map_path
from planner.maps.mapio import load_map
from planner.task import load_task

MAP = str(bundled_map_path("scenario1"))
TASK8 = str(DATA_DIR / "scenario1_8uav.toml")
FLEET4 = DATA_DIR / "scenario1_4uav_fleet.toml"


def _options(parser: argparse.ArgumentParser):
    """(command, action) for every option of the parser and its sub-commands."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                for _, a in _options(sub):
                    yield name, a
        elif action.option_strings and action.dest != "help":
            yield parser.prog, action


def _sim_parser():
    from sim.__main__ import _parser
    return _parser()


def _mission_io_parser():
    from mission_io.__main__ import build_parser
    return build_parser()


@pytest.mark.parametrize("parser", [gcs_parser, planner_parser, _sim_parser, _mission_io_parser],
                         ids=["gcs", "planner", "sim", "mission_io"])
def test_every_option_has_help_and_shows_its_default(parser):
    p = parser()
    for command, action in _options(p):
        assert action.help, f"{command} {action.option_strings} has no help"
    commands = p._subparsers._group_actions[0].choices.items() if p._subparsers else [(p.prog, p)]
    for name, sub in commands:
        text = sub.format_help()
        for action in sub._actions:
            shown = action.default not in (None, False, argparse.SUPPRESS, [], ()) and not action.required
            if shown and action.option_strings and action.dest != "help":
                assert re.search(rf"default:? {re.escape(str(action.default))}\b", " ".join(text.split())), \
                    (name, action.dest)


def test_help_says_the_units():
    text = " ".join(planner_parser()._subparsers._group_actions[0].choices["plan"].format_help().split())
    assert "planning deadline, seconds (default: 30.0)" in text
    assert "metres per cell" in text and "(default: 0.5)" in text
    gcs = " ".join(gcs_parser()._subparsers._group_actions[0].choices["status"].format_help().split())
    assert "seconds to wait for every vehicle's first heartbeat (default: 10.0)" in gcs


def test_plan_says_what_each_number_is(capsys):
    assert planner_main(["plan", "--map", MAP, "--task", TASK8, "--progress", "never"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.strip().startswith("uav")]
    assert len(lines) == 8
    assert all(re.fullmatch(r"\s+uav\d: arrives at \d+\.\d\d s, path \d+\.\d\d m", ln) for ln in lines), lines


def test_plan_shows_its_stages_on_a_terminal(capsys):
    assert planner_main(["plan", "--map", MAP, "--task", TASK8, "--progress", "always"]) == 0
    err = capsys.readouterr().err
    for stage in ("distance field, GVD and LRCG", "LRCG-HCBS search", "CDPS post-processing"):
        assert f"planning: {stage}" in err
    assert "s elapsed" in err and err.endswith("\r")  # the status line is cleared at the end


def test_verbose_logs_each_stage(caplog):
    with caplog.at_level(logging.INFO, logger="planner.api"):
        assert planner_main(["-v", "plan", "--map", MAP, "--task", TASK8]) == 0
    stages = [r.getMessage().split()[1] for r in caplog.records if r.getMessage().startswith("planning: ")]
    # up to 8 UAVs, the first plan is improved (anytime) within twice its time
    assert stages == ["environment", "attach", "shortcuts", "hcbs", "cdps", "anytime", "straighten", "done"]


@pytest.mark.slow
def test_the_progress_callback_sees_every_stage_and_changes_nothing():
    grid, task = load_map(MAP), load_task(TASK8)
    seen = []
    fixed = PlannerConfig(improve_time_factor=0.0)  # no improvement for a share of time: the same plan twice
    with_cb = plan(grid, task, fixed, progress=lambda stage, t, detail: seen.append((stage, t, detail)))
    without = plan(grid, task, fixed)
    assert [s for s, _, _ in seen] == ["environment", "attach", "shortcuts", "hcbs", "cdps", "straighten", "done"]
    assert all(a[1] <= b[1] for a, b in zip(seen, seen[1:]))
    assert "constraint-tree node" in seen[4][2] and seen[-1][2].startswith("solved")
    assert with_cb.sum_of_arrival_times_s == without.sum_of_arrival_times_s
    assert all((a.xy_m == b.xy_m).all() for a, b in zip(with_cb.paths, without.paths))


def test_a_timeout_names_the_node_limit(capsys):
    assert planner_main(["plan", "--map", MAP, "--task", TASK8, "--max-ct-nodes", "1"]) == 1
    assert "timeout: the constraint-tree node limit ran out (1 of 1 nodes, --max-ct-nodes)" in capsys.readouterr().out


def test_a_timeout_names_the_time_limit(capsys):
    assert planner_main(["plan", "--map", MAP, "--task", TASK8, "--time-limit", "0.05"]) == 1
    assert "timeout: the time limit ran out" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["-m", "planner", "plan", "--map", MAP, "--task", TASK8],
    ["-m", "gcs.cli", "--help"],
], ids=["planner-plan", "gcs-help"])
def test_a_closed_pipe_ends_quietly(argv):
    proc = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader (| head) has gone before anything was written
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 141), err
    assert b"Broken pipe" not in err and b"Traceback" not in err, err


def test_start_at_is_the_next_such_time_of_day():
    now = 1_700_000_000.0  # 2023-11-14 22:13:20 UTC
    assert parse_start_at("22:30:00", now) == now + 16 * 60 + 40
    assert parse_start_at("22:00:00", now) == now - 13 * 60 - 20 + 86400
    with pytest.raises(Exception, match="HH:MM:SS"):
        parse_start_at("25:00:00", now)
    assert "2023-11-14 22:30:00 UTC" in describe_start(now + 1000, None, now)
    assert "no common start" in describe_start(None, None)


def _items(path):
    return json.loads(path.read_text())["mission"]["items"]


@pytest.mark.slow
def test_export_writes_and_prints_the_start(tmp_path, capsys):
    assert gcs_main(["export", "--fleet", str(FLEET4), "--out", str(tmp_path / "a"), "--start-delay", "12"]) == 0
    assert "start: every mission waits 12 s after its own take-off" in capsys.readouterr().out
    delay = _items(tmp_path / "a" / "uav1.plan")[1]
    assert delay["command"] == 93 and delay["params"][0] == 12
    assert gcs_main(["export", "--fleet", str(FLEET4), "--out", str(tmp_path / "b"), "--start-at", "23:59:59"]) == 0
    assert re.search(r"until \d{4}-\d\d-\d\d 23:59:59 UTC", capsys.readouterr().out)
    assert _items(tmp_path / "b" / "uav1.plan")[1]["params"][:4] == [-1, 23, 59, 59]


def test_export_without_a_start_says_there_is_none(tmp_path, capsys):
    assert gcs_main(["export", "--fleet", str(FLEET4), "--out", str(tmp_path)]) == 0
    assert "the missions have no common start" in capsys.readouterr().out
    assert _items(tmp_path / "uav1.plan")[1]["command"] != 93  # take-off, then the first leg


def test_export_takes_one_start_only(tmp_path, capsys):
    with pytest.raises(SystemExit):
        gcs_main(["export", "--fleet", str(FLEET4), "--out", str(tmp_path), "--start-at", "10:00:00",
                  "--start-delay", "5"])
    assert "not allowed with argument" in capsys.readouterr().err


# --- gcs upload --plan-dir: against the built-in simulator -----------------------------------

def _fleet_file(tmp_path, server, d_min_m=None) -> str:
    text = FLEET4.read_text().replace('map = "scenario1.yaml"', f'map = "{FLEET4.with_name("scenario1.yaml")}"')
    for v, port in zip(server.fleet.vehicles, server.ports):
        text = text.replace(f'url = "udpout:127.0.0.1:{14560 + v.sysid - 1}"', f'url = "udpout:127.0.0.1:{port}"')
    if d_min_m is not None:
        text = re.sub(r"^d_min_m = .*$", f"d_min_m = {d_min_m}", text, flags=re.M)
    path = tmp_path / f"fleet-{d_min_m}.toml"
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def sim4():
    from gcs.demo import sim_for_fleet
    from mission_io.fleet import load_fleet

    server = sim_for_fleet(load_fleet(FLEET4), speedup=20.0).start()
    yield server
    server.stop()


def test_upload_of_edited_plans_verifies_them_on_the_vehicles(tmp_path, capsys, sim4):
    from gcs.operations import FleetLinks
    from mission_io.plan_file import read_plan

    fleet = _fleet_file(tmp_path, sim4)
    assert gcs_main(["export", "--fleet", fleet, "--out", str(tmp_path / "plans"), "--start-delay", "2"]) == 0
    edited = tmp_path / "plans" / "uav3.plan"  # as QGroundControl saves it: re-indented, other key order
    edited.write_text(json.dumps(json.loads(edited.read_text()), indent=4, sort_keys=True))
    capsys.readouterr()
    assert gcs_main(["upload", "--fleet", fleet, "--plan-dir", str(tmp_path / "plans")]) == 2  # not the export's
    err = capsys.readouterr().err
    assert "uav3.plan: contents differ from the manifest" in err and "--edited uav3" in err, err
    assert gcs_main(["upload", "--fleet", fleet, "--plan-dir", str(tmp_path / "plans"), "--edited", "uav3"]) == 0
    out = capsys.readouterr().out
    assert "WARNING: edited since the export (sha256 not the manifest's): uav3" in out
    assert "keep the task" in out and out.count("holds the verified mission") == 4
    with FleetLinks(sim4.fleet) as fl:
        fl.connect(10.0)
        assert fl.holds_mission("uav3", read_plan(edited)) is None


def test_upload_refuses_plans_that_no_longer_keep_d_min(tmp_path, capsys, sim4):
    fleet = _fleet_file(tmp_path, sim4)
    assert gcs_main(["export", "--fleet", fleet, "--out", str(tmp_path / "plans"), "--start-delay", "2"]) == 0
    capsys.readouterr()
    t0 = time.monotonic()
    strict = _fleet_file(tmp_path, sim4, d_min_m=4.0)  # the fleet now asks for more room than they keep
    assert gcs_main(["upload", "--fleet", strict, "--plan-dir", str(tmp_path / "plans")]) == 4
    out = capsys.readouterr().out
    assert "upload refused" in out and "d_min 4.0 m" in out and "separation" in out, out
    assert "uploading" not in out and time.monotonic() - t0 < 30


def test_upload_names_a_missing_plan_file(tmp_path, capsys):
    assert gcs_main(["upload", "--fleet", str(FLEET4), "--plan-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "mission-set.json: missing" in err and "re-export" in err and "Traceback" not in err
    assert gcs_main(["upload", "--fleet", str(FLEET4), "--plan-dir", str(tmp_path), "--edited",
                     "uav1,uav2,uav3,uav4"]) == 2  # every file named as made by hand: then each must be there
    err = capsys.readouterr().err
    assert "uav1.plan" in err and "no .plan file for vehicle 'uav1'" in err and "Traceback" not in err


def test_a_programming_error_is_a_traceback_not_an_input_error(monkeypatch, capsys):
    """A KeyError inside a command is a bug: it escapes main (a traceback, exit 1), and is not
    turned into a one-line 'bad input' with exit 2; a flying command still says its verdict."""
    import gcs.cli

    def broken(args):
        return {}["no such key"]

    monkeypatch.setattr(gcs.cli, "cmd_export", broken)
    monkeypatch.setattr(gcs.cli, "cmd_start", broken)
    with pytest.raises(KeyError):
        gcs_main(["export", "--fleet", str(FLEET4), "--out", "unused"])
    with pytest.raises(KeyError):
        gcs_main(["start", "--fleet", str(FLEET4)])
    out = capsys.readouterr().out
    assert out.strip().splitlines()[-1].startswith("FLIGHT FAILED: the ground station failed (a bug")
    p = subprocess.run([sys.executable, "-c", "import sys, gcs.cli; gcs.cli.cmd_export = lambda a: {}['x']; "
                        "sys.exit(gcs.cli.main(sys.argv[1:]))", "export", "--fleet", str(FLEET4), "--out", "unused"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "Traceback" in p.stderr and "KeyError" in p.stderr
