"""The schedule keeper's speed corrections, against a fake link (no sockets, no threads)."""
from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.link import Telemetry
from gcs.operations import ScheduleKeeper
from mission_io.build import MissionOptions, build_mission
from mission_io.geo import GeoFrame
from planner.solution import TimedPath

GEO = GeoFrame(47.397742, 8.545594, 488.0)
T0 = 1_000_000.0


@dataclass
class FakeLink:
    telemetry: Telemetry = field(default_factory=Telemetry)
    sysid: int = 1
    clock_rate: float = 1.0
    lost: bool = False
    sent: list = field(default_factory=list)

    def send(self, kind, *args):
        self.sent.append((kind, args))

    def speeds(self) -> list[float]:
        return [a[5] for k, a in self.sent if k == "command_long" and a[2] == mav.MAV_CMD_DO_CHANGE_SPEED]


def keeper_with(link: FakeLink) -> ScheduleKeeper:
    path = TimedPath("uav1", np.array([0.0, 20.0]), np.array([[0.0, 0.0], [20.0, 0.0]]))  # 1 m/s along x
    mission = build_mission(path, GEO, MissionOptions(start_utc_s=T0))
    links = SimpleNamespace(links={"uav1": link}, fleet=SimpleNamespace(geo=GEO))
    return ScheduleKeeper(links, {"uav1": mission}, T0)


def be_at(link: FakeLink, x_m: float, t_s: float, seq: int) -> None:
    lat, lon, _ = GEO.to_wgs84(np.array([x_m, 0.0]))
    link.telemetry.lat_deg, link.telemetry.lon_deg = float(lat), float(lon)
    link.telemetry.position_utc_s = T0 + t_s
    link.telemetry.mission_seq = seq


def test_a_late_vehicle_is_asked_to_speed_up_and_an_early_one_to_slow_down():
    late, early = FakeLink(), FakeLink()
    for link, x in ((late, 4.0), (early, 6.0)):
        keeper = keeper_with(link)
        be_at(link, x, 5.0, seq=4)
        keeper.step()
    assert late.speeds()[0] > 1.05 and early.speeds()[0] < 0.95


def test_the_correction_is_sent_again_once_the_mission_moves_on():
    """A mission's own DO_CHANGE_SPEED item replaces the requested speed: a vehicle that was
    late and passes an item must be asked again, not left at the planned speed for good."""
    link = FakeLink()
    keeper = keeper_with(link)
    be_at(link, 4.0, 5.0, seq=4)
    keeper.step()
    be_at(link, 4.01, 5.01, seq=4)
    keeper.step()  # same error, same item: no new message
    assert len(link.speeds()) == 1
    be_at(link, 4.02, 5.02, seq=5)
    keeper.step()
    assert len(link.speeds()) == 2 and link.speeds()[1] > 1.05
