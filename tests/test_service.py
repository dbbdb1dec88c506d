"""The fleet service (``gcs.service``) and the enums values cross rooms in, without a simulator:
what the CLI, the daemon and the demo rely on from the one workflow they share."""
from __future__ import annotations

import dataclasses
import json
import threading
from types import SimpleNamespace

import pytest

from gcs.errors import GcsError
from gcs.link import COPTER_MODES, FlightMode, mode_name
from gcs.operations import MissionBusy, NotConfirmed, Outcome, parallel
from gcs.service import FleetService, NoFlight, NoPlan
from mission_io.build import LANDS_AT_END, EndAction
from mission_io.fleet import load_fleet
from mission_io.items import Mission
from planner.maps.mapgen import DATA_DIR

FLEET4 = DATA_DIR / "scenario1_4uav_fleet.toml"


@pytest.fixture
def service(tmp_path, monkeypatch):
    monkeypatch.setenv("LRCG_GCS_RUN_DIR", str(tmp_path / "run"))
    with FleetService(load_fleet(FLEET4), hold=False) as s:
        yield s


def test_a_vehicle_in_a_mission_transaction_is_busy_for_another_and_the_others_are_not(service):
    held, release = threading.Event(), threading.Event()

    def upload_of_uav1():
        with service.links.transaction("uav1"):
            held.set()
            release.wait(5.0)
    t = threading.Thread(target=upload_of_uav1)
    t.start()
    try:
        assert held.wait(5.0)
        with pytest.raises(MissionBusy) as busy:
            service.links.holds_mission("uav1", Mission("uav1", [], 0.0, 0.0, 0.0), wait=False)
        assert busy.value.vehicles == ("uav1",)
        with service.links.transaction("uav2", wait=False):  # one lock per vehicle, not one for the fleet
            pass
    finally:
        release.set()
        t.join()
    with service.links.transaction("uav1", wait=False):  # released with its block
        pass


def test_results_say_their_outcome_as_an_enum_whose_json_is_its_word():
    def one(name):
        if name == "a":
            return "landed"
        if name == "b":
            raise NotConfirmed(name, "no heartbeat")
        raise GcsError(f"vehicle {name!r}: refused", vehicles=[name])
    out = parallel(one, ["a", "b", "c"])
    assert [out[n].outcome for n in "abc"] == [Outcome.OK, Outcome.NOT_CONFIRMED, Outcome.FAILED]
    assert out["a"].ok and out["a"].detail == "landed" and not out["b"].ok and not out["c"].ok
    assert json.dumps([r.outcome for r in out.values()]) == '["ok", "not confirmed", "failed"]'


def test_an_abort_with_no_vehicle_heard_confirms_none_of_them(service):
    """``gcs abort`` must never report a vehicle it cannot hear as landing."""
    flight, results = service.abort(landed_timeout_s=None)
    assert flight is None and set(results) == set(service.names)
    assert all(r.outcome is Outcome.NOT_CONFIRMED and "no heartbeat" in r.error for r in results.values())


def test_hold_and_resume_without_a_flight_and_upload_without_a_plan_are_refused(service):
    with pytest.raises(NoFlight, match="no flight is running"):
        service.hold()
    with pytest.raises(NoFlight, match="nothing to resume"):
        service.resume()
    with pytest.raises(NoPlan):
        service.upload()
    with pytest.raises(NoPlan):
        service.verify()


def test_a_start_from_telemetry_without_a_position_names_the_vehicle(service):
    fleet = service.fleet
    service.fleet = dataclasses.replace(fleet, vehicles=[dataclasses.replace(fleet.vehicles[1], start=None),
                                                         fleet.vehicles[0]])
    name = fleet.vehicles[1].name
    with pytest.raises(GcsError, match="its link is not open") as no_link:
        service.telemetry_starts(wait_s=0.0)
    assert no_link.value.vehicles == (name,)
    service.links.links[name] = SimpleNamespace(telemetry=SimpleNamespace(lat_deg=None))
    with pytest.raises(GcsError, match="no position has arrived") as no_position:
        service.telemetry_starts(wait_s=0.0)
    assert no_position.value.vehicles == (name,)
    del service.links.links[name]
    service.fleet = fleet
    assert service.telemetry_starts() is None  # every start is the fleet file's


def test_the_status_snapshot_has_a_row_per_vehicle_with_no_schedule_without_a_flight(service):
    rows = service.status()
    assert [r["name"] for r in rows] == service.names
    assert all(r["state"] == "unavailable" and not r["connected"] and r["schedule_error_m"] is None for r in rows)


def test_flight_modes_are_pymavlinks_and_their_numbers_compare_as_heartbeats_send_them():
    from pymavlink import mavutil

    assert {m.value: m.name for m in FlightMode} == mavutil.mode_mapping_acm
    assert FlightMode.LAND == 9 and COPTER_MODES["GUIDED"] is FlightMode.GUIDED
    assert mode_name(9) == "LAND" and mode_name(12) == "mode 12" and mode_name(12, None) is None
    assert mode_name(None, None) is None


def test_end_actions_are_an_enum_that_reads_and_writes_as_the_fleet_files_word():
    fleet = load_fleet(FLEET4)
    assert all(isinstance(v.end, EndAction) for v in fleet.vehicles)
    assert EndAction("rtl") is EndAction.RTL and EndAction.HOVER == "hover" and f"{EndAction.LAND}" == "land"
    assert json.dumps({"end": EndAction.RTL}) == '{"end": "rtl"}'
    assert LANDS_AT_END == {"land", "rtl"}
