"""``gcs abort`` confirms every vehicle from its own telemetry: a HEARTBEAT after the command in
LAND, then disarmed (landed); a vehicle not heard from is NOT CONFIRMED (no heartbeat) and the
exit code is not 0."""
from __future__ import annotations

import dataclasses
import re
import time

import pytest

from gcs import protocol
from gcs.cli import main
from gcs.demo import DEMO_FLEET, sim_for_fleet
from gcs.errors import GcsError
from gcs.link import COPTER_MODES
from gcs.operations import FleetLinks
from mission_io.fleet import load_fleet
from pymavlink.dialects.v20 import ardupilotmega as mav

from .test_mavsdk_crosscheck import free_udp_port




def fleet_file(tmp_path, ports: list[int]) -> str:
    """The demo fleet file with its first len(ports) vehicles on these loopback ports."""
    text = DEMO_FLEET.read_text().replace('map = "scenario1.yaml"', f'map = "{DEMO_FLEET.with_name("scenario1.yaml")}"')
    head, *uavs = text.split("[[uav]]")
    uavs = [re.sub(r'url = "[^"]*"', f'url = "udpout:127.0.0.1:{port}"', u) for u, port in zip(uavs, ports)]
    path = tmp_path / "fleet.toml"
    path.write_text("[[uav]]".join([head, *uavs]))
    return str(path)


def test_abort_with_nothing_listening_confirms_nobody_and_fails(tmp_path, capsys):
    path = fleet_file(tmp_path, [free_udp_port(), free_udp_port()])
    t0 = time.monotonic()
    code = main(["abort", "--fleet", path, "--heartbeat-timeout", "0.5"])
    out = capsys.readouterr().out
    assert code != 0, out
    for name in ("uav1", "uav2"):
        assert re.search(rf"^  {name}: NOT CONFIRMED \(no heartbeat\)", out, re.M), out
    assert "landing in place" not in out and "0/2 confirmed" in out
    assert time.monotonic() - t0 < 15.0  # bounded


def _airborne(link, alt_m: float = 2.0, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:  # GUIDED once the vehicle has a position
        try:
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, COPTER_MODES["GUIDED"], name="set mode GUIDED")
            break
        except GcsError:
            assert time.monotonic() < deadline, "GUIDED was refused"
            time.sleep(0.2)
    protocol.command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, name="arm")
    protocol.command(link, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m, name="takeoff")
    while (link.telemetry.alt_rel_m or 0.0) < alt_m - 0.2:
        assert time.monotonic() < deadline, "the vehicle did not climb"
        time.sleep(0.05)


@pytest.mark.slow
def test_an_airborne_vehicles_abort_is_confirmed_by_its_land_mode_and_then_by_its_landing():
    fleet = dataclasses.replace(load_fleet(DEMO_FLEET), vehicles=load_fleet(DEMO_FLEET).vehicles[:2])
    server = sim_for_fleet(fleet, speedup=10.0, readiness_s=0.5).start()
    try:
        with FleetLinks(server.fleet) as fl:
            assert all(r.ok for r in fl.connect(10.0).values())
            _airborne(fl.links["uav1"])  # uav2 stays on the ground, disarmed
            vehicle = server.vehicle(fleet.vehicles[0].sysid)
            results = fl.abort()
        up, down = results["uav1"], results["uav2"]
        assert up.ok, up.error
        assert "LAND seen in its HEARTBEAT" in up.detail and "disarmed after" in up.detail
        assert not vehicle.armed and vehicle.state.pos[2] < 0.05  # landed, where it was
        assert down.ok and down.detail.startswith("on the ground, disarmed"), down
    finally:
        server.stop()


@pytest.mark.slow
def test_without_waiting_for_the_landing_the_abort_is_confirmed_by_land_in_the_heartbeat():
    fleet = dataclasses.replace(load_fleet(DEMO_FLEET), vehicles=load_fleet(DEMO_FLEET).vehicles[:1])
    server = sim_for_fleet(fleet, speedup=5.0, readiness_s=0.5).start()
    try:
        with FleetLinks(server.fleet) as fl:
            assert all(r.ok for r in fl.connect(10.0).values())
            link = fl.links["uav1"]
            _airborne(link)
            r = fl.abort(landed_timeout_s=None)["uav1"]
            assert r.ok, r.error
            assert r.detail.startswith("landing in place: LAND seen in its HEARTBEAT")
            assert link.telemetry.mode == COPTER_MODES["LAND"] and link.telemetry.armed  # still coming down
    finally:
        server.stop()


def test_a_vehicle_whose_heartbeat_never_shows_land_is_not_confirmed(monkeypatch):
    """A vehicle that acknowledges LAND but whose HEARTBEAT keeps another mode (a mode change
    refused later, a pilot's switch) is not confirmed, and the result says what it shows."""
    from gcs import operations

    class Tel:
        armed, alt_rel_m, mode, vel_ne_m_s = True, 2.0, COPTER_MODES["GUIDED"], (0.0, 0.0)
        last_heartbeat = None

    class Link:
        name, sysid, url, lost_after_s, clock_rate, lost = "uav1", 1, "udpout:x", 3.0, 1.0, False
        telemetry = Tel()

        def age_s(self, kind):
            return 0.1

    link = Link()

    def beating_command(lnk, cmd, *params, name=None, **kw):
        lnk.telemetry.last_heartbeat = time.monotonic() + 0.5  # a HEARTBEAT comes after it, still GUIDED

    monkeypatch.setattr(operations.protocol, "command", beating_command)
    monkeypatch.setattr(operations, "BRAKE_S", 0.0)
    with pytest.raises(operations.NotConfirmed) as err:
        operations.confirm_abort(link, mode_timeout_s=0.3)
    assert str(err.value).startswith("NOT CONFIRMED (its HEARTBEAT says GUIDED, not LAND)")
