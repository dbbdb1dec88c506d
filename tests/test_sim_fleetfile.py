"""Vehicles from a fleet file, and ``python -m sim --fleet``."""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pymap3d
import pytest
from pymavlink import mavutil

from sim.__main__ import _parser, main
from sim.errors import FleetFileError
from sim.fleetfile import configs_for_fleet

from .simtools import read_log_rows, recv

REPO = Path(__file__).resolve().parents[1]
GEO = "[geo]\nlat_deg = 47.397742\nlon_deg = 8.545594\nalt_amsl_m = 488.0\nyaw_deg = 90.0\n"


def free_udp_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def fleet_text(ports, starts=("[2.0, 0.0]", '"telemetry"')) -> str:
    uavs = "".join(f'[[uav]]\nname = "uav{k + 1}"\nurl = "udpout:127.0.0.1:{port}"\nsysid = {k + 11}\n'
                   f"alt_rel_m = 3.0\nstart = {start}\ngoal = [5.0, 5.0]\n" for k, (port, start) in
                   enumerate(zip(ports, starts)))
    return f'map = "map.yaml"\nd_min_m = 0.5\n{GEO}[planner]\nlam = 0.6\n{uavs}'


def enu_of(cfg):
    e, n, _ = pymap3d.geodetic2enu(cfg.lat_deg, cfg.lon_deg, 488.0, 47.397742, 8.545594, 488.0)
    return float(e), float(n)


def test_vehicles_stand_at_their_starts_in_the_rotated_map_frame(tmp_path):
    path = tmp_path / "fleet.toml"
    path.write_text(fleet_text([14561, 14562]))
    configs, origin = configs_for_fleet(path, readiness_s=0.5)
    assert origin == (47.397742, 8.545594, 488.0, 90.0)
    a, b = configs
    assert (a.name, a.sysid, a.port, a.readiness_s, a.alt_amsl_m) == ("uav1", 11, 14561, 0.5, 488.0)
    # yaw 90: map +x points north
    assert enu_of(a) == pytest.approx((0.0, 2.0), abs=1e-6)
    assert enu_of(b) == pytest.approx((-1.0, 1.0), abs=1e-6)  # "telemetry": map (1, 1)


@pytest.mark.parametrize("text,key", [
    ('[[uav]]\nname = "a"\nurl = "udpout:127.0.0.1:1"\nsysid = 1\nstart = [0, 0]\n', "geo"),
    (GEO.replace("lat_deg = 47.397742\n", ""), "geo.lat_deg"),
    (GEO + '[[uav]]\nname = "a"\nurl = "tcp:127.0.0.1:5760"\nsysid = 1\nstart = [0, 0]\n', "uav[0] (a).url"),
    (GEO + '[[uav]]\nname = "a"\nurl = "udpout:127.0.0.1:9"\nsysid = 1\nstart = [0, 0]\n'
           '[[uav]]\nname = "b"\nurl = "udpout:127.0.0.1:8"\nsysid = 1\nstart = [1, 0]\n', "uav[1] (b).sysid"),
    (GEO + '[[uav]]\nname = "a"\nurl = "udpout:127.0.0.1:9"\nsysid = 1\nstart = "here"\n', "uav[0] (a).start"),
    (GEO, "uav"),
    ("geo = [", None),
])
def test_a_bad_fleet_file_is_named_with_its_key(tmp_path, text, key):
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    with pytest.raises(FleetFileError) as err:
        configs_for_fleet(path)
    assert str(path) in str(err.value) and (key is None or f": {key}: " in str(err.value)), str(err.value)


def test_the_cli_says_what_is_wrong_in_one_line(tmp_path, capsys):
    path = tmp_path / "fleet.toml"
    path.write_text(GEO)
    assert main(["--fleet", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(path) in err and ": uav: " in err
    path.write_text(fleet_text([14563, 14564]))
    assert main(["--fleet", str(path), "--slow", "nobody=0.5"]) == 2
    assert "nobody" in capsys.readouterr().err


def test_every_option_says_its_default():
    for action in _parser()._actions:
        if action.dest != "help":
            assert "default" in (action.help or ""), action.dest


def test_python_m_sim_serves_a_fleet_and_writes_its_logs(tmp_path):
    ports = free_udp_ports(2)
    path = tmp_path / "fleet.toml"
    path.write_text(fleet_text(ports, starts=("[2.0, 0.0]", "[4.0, 0.0]")))
    logs = tmp_path / "logs"
    proc = subprocess.Popen([sys.executable, "-m", "sim", "--fleet", str(path), "--speedup", "10", "--readiness",
                             "0.5", "--slow", "uav2=0.5", "--fail-takeoff", "uav1", "--log-dir", str(logs)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert "uav1" in proc.stdout.readline()  # it is up
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports[1]}", source_system=255, source_component=190)
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        hb = recv(c, "HEARTBEAT", 5.0)
        assert hb is not None and hb.get_srcSystem() == 12
        deadline = time.monotonic() + 5.0
        home = None
        while home is None and time.monotonic() < deadline:  # no home until the EKF has a position
            c.mav.command_long_send(12, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                    mavutil.mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
            home = recv(c, "HOME_POSITION", 0.3)
        lat, lon, _ = pymap3d.enu2geodetic(0.0, 4.0, 0.0, 47.397742, 8.545594, 488.0)  # map (4, 0), yaw 90
        assert (home.latitude, home.longitude) == (round(lat * 1e7), round(lon * 1e7))
        c.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    rows = read_log_rows(logs / "vehicle12.jsonl")
    assert rows[0]["sysid"] == 12 and math.isclose(rows[0]["x_m"], 4.0, abs_tol=1e-3)
    assert (logs / "vehicle11.jsonl").exists()


@pytest.mark.parametrize("old,new,key,hint", [
    ("d_min_m", "d_mni_m", "d_mni_m", "did you mean 'd_min_m'?"),
    ("yaw_deg", "yaw_dge", "geo.yaw_dge", "did you mean 'yaw_deg'?"),
    ("sysid = 11", "sysdi = 11", "uav[0].sysdi", "did you mean 'sysid'?"),
    ("goal", "signing_key_flie = 'k'\ngoal", "uav[0].signing_key_flie", "did you mean 'signing_key_file'?"),
    ("[planner]", "[plan]", "plan", "did you mean 'planner'?"),
])
def test_an_unknown_key_is_an_error_with_the_closest_known_key(tmp_path, old, new, key, hint):
    path = tmp_path / "fleet.toml"
    path.write_text(fleet_text([14561, 14562]).replace(old, new, 1))
    with pytest.raises(FleetFileError) as err:
        configs_for_fleet(path)
    assert str(err.value) == f"{path}: {key}: unknown key; {hint}"


def test_the_simulator_knows_the_keys_the_gcs_knows():
    """The two readers of one fleet file agree on its keys (sim imports no mission_io)."""
    from mission_io import fleet as gcs_side
    from sim import fleetfile as sim_side

    for name in ("TOP_KEYS", "GEO_KEYS", "UAV_KEYS"):
        assert set(getattr(sim_side, name)) == set(getattr(gcs_side, name)), name
