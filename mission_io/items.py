"""Mission items as MAVLink's MISSION_ITEM_INT carries them, and a mission."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT  # 16
NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME  # 19
NAV_RETURN_TO_LAUNCH = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH  # 20
NAV_LAND = mavlink.MAV_CMD_NAV_LAND  # 21
NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF  # 22
NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY  # 93
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED  # 178

FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # 0: absolute altitude (home)
FRAME_MISSION = mavlink.MAV_FRAME_MISSION  # 2: no position
FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3: QGC's convention
FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6
MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
FENCE_VERTEX_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # 5001

#: commands that carry a position in x/y/z
POSITIONAL = {NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF}
COMMAND_NAMES = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_TIME: "NAV_LOITER_TIME",
                 NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH", NAV_LAND: "NAV_LAND", NAV_TAKEOFF: "NAV_TAKEOFF",
                 NAV_DELAY: "NAV_DELAY", DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
                 FENCE_VERTEX_INCLUSION: "FENCE_POLYGON_VERTEX_INCLUSION"}


def deg_to_e7(deg: float) -> int:
    return int(round(deg * 1e7))


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT: x/y are latitude/longitude in degrees x 1e7, z metres."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, f"MAV_CMD {self.command}")

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=seq)

    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def same_as(self, other: "MissionItem", tol: float = 1e-4) -> bool:
        """Equal field by field (NaN equals NaN; floats within tol)."""
        def eq(a, b):
            if isinstance(a, float) or isinstance(b, float):
                if math.isnan(a) and math.isnan(b):
                    return True
                return abs(a - b) <= tol * max(1.0, abs(a), abs(b))
            return a == b
        return all(eq(getattr(self, f), getattr(other, f)) for f in
                   ("seq", "frame", "command", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z",
                    "mission_type"))


@dataclass
class Mission:
    """A vehicle's mission: item 0 is home (ArduPilot's convention), then the mission proper."""

    name: str
    items: list[MissionItem]
    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    cruise_speed_m_s: float = 1.0
    meta: dict = field(default_factory=dict)


def fence_items(polygon_latlon: list[tuple[float, float]]) -> list[MissionItem]:
    """An inclusion polygon as the items of a FENCE upload (mission_type FENCE): one
    NAV_FENCE_POLYGON_VERTEX_INCLUSION per vertex, param1 the vertex count, in MAV_FRAME_GLOBAL
    (no altitude: the altitude limit is the parameter FENCE_ALT_MAX), autocontinue 0 (ArduCopter
    reads fence items back with 0 whatever was sent: seen on SITL 4.7)."""
    n = len(polygon_latlon)
    if n < 3:
        raise ValueError(f"a fence polygon needs at least 3 vertices, got {n}")
    return [MissionItem(k, FRAME_GLOBAL, FENCE_VERTEX_INCLUSION, 0, 0, float(n), x=deg_to_e7(lat), y=deg_to_e7(lon),
                        mission_type=MISSION_TYPE_FENCE)
            for k, (lat, lon) in enumerate(polygon_latlon)]
