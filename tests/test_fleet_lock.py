"""One ground station per fleet (issue 27, item 6), shown with real processes: a daemon holds the
fleet; a second ground station that would change missions or fly is refused with a line naming
the daemon; `gcs status` shows the daemon's view without opening links of its own (which would
take the daemon's telemetry); once the holder is killed (-9), the fleet is free again."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from gcs.fleet_lock import FleetHeld, FleetLock, endpoint_key, holder_of, published_status
from mission_io.fleet import load_fleet
from tests.test_cli import FLEET4, _fleet_file

pytestmark = pytest.mark.slow


@pytest.fixture
def run_dir(tmp_path, monkeypatch):
    folder = tmp_path / "run"
    monkeypatch.setenv("LRCG_GCS_RUN_DIR", str(folder))
    return folder


def _gcs(*argv, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs", *argv], capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ))


def _wait(cond, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError("timed out")


def test_a_second_ground_station_is_refused_while_one_holds_the_fleet(tmp_path, run_dir):
    from gcs.demo import sim_for_fleet

    server = sim_for_fleet(load_fleet(FLEET4), speedup=10.0).start()
    daemon = None
    try:
        fleet_file = _fleet_file(tmp_path, server)
        fleet = load_fleet(fleet_file)
        daemon = subprocess.Popen([sys.executable, "-m", "gcs", "daemon", "--fleet", fleet_file, "--port", "0"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
        holder = _wait(lambda: holder_of(fleet))
        assert holder.pid == daemon.pid and "daemon" in holder.command
        # the daemon's view, once its links have heard every vehicle
        _wait(lambda: (published_status(holder) or ([], 0))[0] and all(
            r["connected"] for r in published_status(holder)[0]))

        for argv in (["plan-and-upload", "--fleet", fleet_file], ["start", "--fleet", fleet_file]):
            p = _gcs(*argv)
            assert p.returncode == 2, (argv, p.stdout, p.stderr)
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
            assert "held by another ground station" in lines[0] and f"pid {daemon.pid}" in lines[0], lines
            assert "connecting" not in p.stdout and "plan:" not in p.stdout  # refused before doing anything
        with pytest.raises(FleetHeld, match=f"pid {daemon.pid}"):  # in-process, as the daemon of a test would
            FleetLock(fleet).acquire()

        p = _gcs("status", "--fleet", fleet_file, "--json")
        assert p.returncode == 0, p.stderr
        rows = json.loads(p.stdout)
        assert [r["name"] for r in rows] == [v.name for v in fleet.vehicles]
        assert all(r["connected"] and r["heartbeat_age_s"] is not None for r in rows)
        assert f"held by pid {daemon.pid}" in p.stderr and "its view of the vehicles" in p.stderr

        daemon.send_signal(signal.SIGKILL)  # the kernel drops its locks however it ends
        daemon.wait(10)
        assert holder_of(fleet) is None
        with FleetLock(fleet):
            assert holder_of(fleet) is None  # our own process is no other holder
        p = _gcs("status", "--fleet", fleet_file, "--json")
        assert p.returncode == 0 and "held by" not in p.stderr, p.stderr
    finally:
        if daemon is not None and daemon.poll() is None:
            daemon.kill()
        server.stop()


def test_locks_are_all_or_nothing_and_per_endpoint(run_dir):
    fleet = load_fleet(FLEET4)
    first = dataclasses.replace(fleet, vehicles=fleet.vehicles[:2])
    overlapping = dataclasses.replace(fleet, vehicles=fleet.vehicles[1:])
    with FleetLock(first):
        with pytest.raises(FleetHeld, match=fleet.vehicles[1].name):
            FleetLock(overlapping).acquire()
        rest = dataclasses.replace(fleet, vehicles=fleet.vehicles[2:])
        with FleetLock(rest):  # nothing of the refused attempt stayed locked
            pass
    with FleetLock(overlapping):
        pass
    assert endpoint_key("udpin:0.0.0.0:14550") == endpoint_key("udpin:127.0.0.1:14550")
    assert endpoint_key("udpout:127.0.0.1:14550") != endpoint_key("udpout:127.0.0.1:14551")
