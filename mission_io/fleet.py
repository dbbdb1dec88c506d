"""The fleet file (``fleet.toml``): a task plus where the map sits on Earth and how each
vehicle is reached. Validated on load; every error names the file, the key and the vehicle.

```toml
map = "scenario1.yaml"        # relative to this file
d_min_m = 0.5
speed_m_s = 1.0               # planning (cruise) ground speed
max_speed_m_s = 1.05          # the vehicles' limit (the mission check refuses faster legs)
uav_radius_m = 0.15
[geo]
lat_deg = 47.397742
lon_deg = 8.545594
alt_amsl_m = 488.0
yaw_deg = 0.0                 # direction of the map's +x axis, counter-clockwise from east
[planner]                     # optional: lam, seed, time_limit_s, wait_s, shortcut_embedding, post_processing
lam = 0.6
tracking_margin_m = 0.2       # how far a flying vehicle may be off its trajectory: kept from obstacles,
                              # twice from other UAVs (planned separation d_min + 2 x this)
obstacle_margin_m = 0.1       # how far sideways: kept from obstacles beyond the UAV radius
[flight]                      # optional: how the fleet is flown (every key of FlightSettings)
accel_m_s2 = 2.5              # the vehicles' acceleration limit; the trajectories use trajectory_share of it
[[uav]]
name = "uav1"
url = "udpin:127.0.0.1:14550" # a pymavlink connection string: udpin:, udpout:, tcp:, or a serial device
sysid = 1
alt_rel_m = 3.0
start = [1.0, 1.0]            # or "telemetry": the vehicle's current position
goal = [14.0, 14.0]
end = "hover"                 # hover, land or rtl
```
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .build import END_ACTIONS
from .errors import MissionFormatError
from .geo import GeoFrame

PLANNER_KEYS = {"lam": float, "seed": int, "time_limit_s": float, "wait_s": float, "shortcut_embedding": bool,
                "post_processing": bool, "max_ct_nodes": int, "tracking_margin_m": float, "obstacle_margin_m": float}
URL_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "/dev/", "com", "COM")


@dataclass(frozen=True)
class FlightSettings:
    """``[flight]``: how the fleet is flown on its one clock. ArduCopter's defaults where it has one."""

    accel_m_s2: float = 2.5  # the vehicle's acceleration limit (WPNAV_ACCEL 250 cm/s^2)
    jerk_m_s3: float = 5.0  # and jerk limit (PSC_JERK_XY 5 m/s^3)
    trajectory_share: float = 0.4  # of those limits the flown trajectories use; the rest corrects errors
    start_tolerance_m: float = 0.3  # a vehicle further than this from its planned start is not armed
    min_battery_pct: float = 30.0  # nor one with less charge
    guid_timeout_s: float = 0.5  # GUID_TIMEOUT while flying: how long a vehicle flies on if targets stop
    target_rate_hz: float = 10.0  # GUIDED targets per second of vehicle time
    takeoff_timeout_s: float = 40.0  # vehicle seconds to reach the altitude layer
    land_if_takeoff_fails: bool = True  # when one fails take-off, the others land in place (else they hover)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type == "float" and not (v > 0 and math.isfinite(v)):
                raise MissionFormatError("flight settings", f.name, f"must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class VehicleSpec:
    name: str
    url: str
    sysid: int
    alt_rel_m: float
    start: tuple[float, float] | None  # None: from telemetry
    goal: tuple[float, float]
    end: str = "hover"


@dataclass
class Fleet:
    source: Path
    map_path: Path
    geo: GeoFrame
    vehicles: list[VehicleSpec]
    d_min_m: float = 0.5
    speed_m_s: float = 1.0
    max_speed_m_s: float = 1.05
    uav_radius_m: float = 0.15
    planner: dict = field(default_factory=dict)
    flight: FlightSettings = field(default_factory=FlightSettings)


def _number(data: dict, key: str, where: str, src: str, default=None, positive=False) -> float:
    v = data.get(key, default)
    if v is None:
        raise MissionFormatError(src, where + key, "required key is missing")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MissionFormatError(src, where + key, f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise MissionFormatError(src, where + key, f"must be > 0, got {v!r}")
    return float(v)


def _point(v, where: str, src: str) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                                         and math.isfinite(c) for c in v)):
        raise MissionFormatError(src, where, f"must be [x, y] in metres, got {v!r}")
    return float(v[0]), float(v[1])


def load_fleet(path) -> Fleet:
    """Read and validate a fleet file."""
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise MissionFormatError(src, None, f"cannot read the fleet file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise MissionFormatError(src, None, f"not valid TOML: {exc}") from None
    if "map" not in data or not isinstance(data["map"], str):
        raise MissionFormatError(src, "map", "required key is missing (the map file, relative to the fleet file)")
    map_path = (path.parent / data["map"]).resolve() if not Path(data["map"]).is_absolute() else Path(data["map"])
    geo = data.get("geo")
    if not isinstance(geo, dict):
        raise MissionFormatError(src, "geo", "required table is missing ([geo] with lat_deg, lon_deg, alt_amsl_m, yaw_deg)")
    try:
        frame = GeoFrame(_number(geo, "lat_deg", "geo.", src), _number(geo, "lon_deg", "geo.", src),
                         _number(geo, "alt_amsl_m", "geo.", src, 0.0), _number(geo, "yaw_deg", "geo.", src, 0.0))
    except MissionFormatError as exc:
        raise MissionFormatError(src, f"geo.{exc.where}", str(exc).split(": ", 2)[-1]) from None
    planner = data.get("planner", {})
    if not isinstance(planner, dict):
        raise MissionFormatError(src, "planner", "must be a table")
    for key, value in planner.items():
        kind = PLANNER_KEYS.get(key)
        if kind is None:
            raise MissionFormatError(src, f"planner.{key}", f"unknown key; known: {sorted(PLANNER_KEYS)}")
        ok = isinstance(value, kind) if kind is not float else isinstance(value, (int, float)) and not isinstance(value, bool)
        if not ok:
            raise MissionFormatError(src, f"planner.{key}", f"must be {kind.__name__}, got {value!r}")
    flight = _flight_settings(data.get("flight", {}), src)
    uavs = data.get("uav")
    if not isinstance(uavs, list) or not uavs:
        raise MissionFormatError(src, "uav", "no [[uav]] entries")
    vehicles, names, sysids = [], set(), set()
    for i, u in enumerate(uavs):
        name = u.get("name")
        if not isinstance(name, str) or not name:
            raise MissionFormatError(src, f"uav[{i}].name", "required: a non-empty string")
        where = f"uav[{i}] {name!r}: "
        if name in names:
            raise MissionFormatError(src, where + "name", "repeats another vehicle's name")
        names.add(name)
        url = u.get("url")
        if not isinstance(url, str) or not url.startswith(URL_PREFIXES):
            raise MissionFormatError(src, where + "url", f"must be a pymavlink connection string (udpin:HOST:PORT, "
                                                         f"udpout:HOST:PORT, tcp:HOST:PORT or a serial device), got {url!r}")
        sysid = u.get("sysid")
        if not isinstance(sysid, int) or isinstance(sysid, bool) or not 1 <= sysid <= 254:
            raise MissionFormatError(src, where + "sysid", f"must be a whole number 1-254, got {sysid!r}")
        if sysid in sysids:
            raise MissionFormatError(src, where + "sysid", f"{sysid} is used by another vehicle")
        sysids.add(sysid)
        alt = _number(u, "alt_rel_m", where, src, None, positive=True)
        start = None if u.get("start") == "telemetry" else _point(u.get("start"), where + "start", src)
        goal = _point(u.get("goal"), where + "goal", src)
        end = u.get("end", "hover")
        if end not in END_ACTIONS:
            raise MissionFormatError(src, where + "end", f"must be one of {END_ACTIONS}, got {end!r}")
        vehicles.append(VehicleSpec(name, url, sysid, alt, start, goal, end))
    return Fleet(path, map_path, frame, vehicles, _number(data, "d_min_m", "", src, 0.5),
                 _number(data, "speed_m_s", "", src, 1.0, positive=True),
                 _number(data, "max_speed_m_s", "", src, 1.05, positive=True),
                 _number(data, "uav_radius_m", "", src, 0.15), dict(planner), flight)


def _flight_settings(table, src: str) -> FlightSettings:
    """The [flight] table, checked key by key against ``FlightSettings``."""
    if not isinstance(table, dict):
        raise MissionFormatError(src, "flight", "must be a table")
    fields = {f.name: f for f in dataclasses.fields(FlightSettings)}
    values = {}
    for key, value in table.items():
        f = fields.get(key)
        if f is None:
            raise MissionFormatError(src, f"flight.{key}", f"unknown key; known: {sorted(fields)}")
        if f.type == "bool":
            if not isinstance(value, bool):
                raise MissionFormatError(src, f"flight.{key}", f"must be true or false, got {value!r}")
            values[key] = value
        else:
            values[key] = _number(table, key, "flight.", src, positive=True)
    return FlightSettings(**values)


def fleet_task(fleet: Fleet, starts: dict[str, tuple[float, float]] | None = None):
    """The planning task of a fleet; ``starts`` fills in vehicles whose start is from telemetry."""
    from planner.task import Task, UavTask

    uavs = []
    for v in fleet.vehicles:
        start = v.start if v.start is not None else (starts or {}).get(v.name)
        if start is None:
            raise MissionFormatError(str(fleet.source), f"vehicle {v.name!r}: start",
                                     "comes from telemetry, but no position is known for it")
        uavs.append(UavTask(v.name, start, v.goal))
    return Task(tuple(uavs), fleet.d_min_m, fleet.speed_m_s, fleet.uav_radius_m, False, str(fleet.source))
