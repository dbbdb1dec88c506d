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
url = "udpin:127.0.0.1:14550" # udpin:HOST:PORT, udpout:HOST:PORT, udpbcast:, tcp:, tcpin:, or
                              # serial:DEVICE[:BAUD] (an absolute device path, a standard baud rate)
sysid = 1
signing_key_file = "uav1.key" # optional: MAVLink 2 signing with this key (32 bytes, or 64 hex digits),
                              # relative to this file; unsigned packets are then refused
alt_rel_m = 3.0
start = [1.0, 1.0]            # or "telemetry": the vehicle's current position
goal = [14.0, 14.0]
end = "hover"                 # hover, land or rtl
```
"""
from __future__ import annotations

import dataclasses
import ipaddress
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from planner.files import SIGNING_KEY_CAP_BYTES, TEXT_CAP_BYTES, UnreadableFile, read_capped
from planner.task import bodies_overlap_message, is_number, name_problem, unknown_key_message

from .build import END_ACTIONS, EndAction
from .errors import MissionFormatError
from .geo import GeoFrame
from .signing_key import decode_signing_key

# [planner]: kind and (low, high, low is allowed); numbers outside are refused on load
PLANNER_KEYS = {"lam": (float, (0.0, 1.0, False)), "seed": (int, (0, 2**63 - 1, True)),
                "time_limit_s": (float, (0.0, 86400.0, False)), "wait_s": (float, (0.0, 3600.0, False)),
                "shortcut_embedding": (bool, None), "post_processing": (bool, None),
                "max_ct_nodes": (int, (1, 10**9, True)), "tracking_margin_m": (float, (0.0, 100.0, True)),
                "obstacle_margin_m": (float, (0.0, 100.0, True))}
TOP_KEYS = ("map", "d_min_m", "speed_m_s", "max_speed_m_s", "uav_radius_m", "geo", "planner", "flight", "uav")
GEO_KEYS = ("lat_deg", "lon_deg", "alt_amsl_m", "yaw_deg")
UAV_KEYS = ("name", "url", "sysid", "alt_rel_m", "start", "goal", "end", "signing_key_file")
ALT_REL_RANGE_M = (0.0, 120.0)  # above ground: > 0 and within the usual 120 m ceiling for small UAVs
NETWORK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
#: ArduPilot's SERIALn_BAUD rates (bits per second)
STANDARD_BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 111100, 115200, 230400, 256000, 460800, 500000,
                  921600, 1500000, 2000000)
DEFAULT_BAUD = 57600  # a telemetry radio's (SiK) and ArduPilot's TELEM1 default
_HOST_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?\Z")
_WINDOWS_PORT = re.compile(r"COM[1-9][0-9]{0,2}\Z", re.IGNORECASE)
URL_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, udpbcast:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or " \
            "serial:DEVICE[:BAUD]"


@dataclass(frozen=True)
class Endpoint:
    """Where a vehicle is reached: a network scheme with host and port, or a serial device and baud."""

    scheme: str  # one of NETWORK_SCHEMES, or "serial"
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None

    @property
    def pymavlink_device(self) -> str:
        """The string pymavlink's mavlink_connection takes (the baud rate goes separately)."""
        return self.device if self.scheme == "serial" else f"{self.scheme}:{self.host}:{self.port}"


def valid_host(host: str) -> bool:
    try:
        ipaddress.IPv4Address(host)
        return True
    except ValueError:
        pass
    if host.replace(".", "").isdigit():
        return False  # looks like an IPv4 address but is not one (999.1.1.1)
    labels = host.rstrip(".").split(".")
    return len(host) <= 253 and all(_HOST_LABEL.match(label) for label in labels)


def parse_endpoint(url) -> Endpoint:
    """A vehicle's connection string, checked: the scheme, a host that is an IPv4 address or a
    hostname, a port 1-65535; for serial an absolute device path (or COMn) and a standard baud
    rate. A bare device path (``/dev/ttyUSB0``) is serial at DEFAULT_BAUD. ValueError says what is wrong."""
    if not isinstance(url, str) or not url or url != url.strip() or any(ord(c) < 32 for c in url):
        raise ValueError(f"must be a connection string ({URL_FORMS}), got {url!r}")
    if url.startswith("/") or _WINDOWS_PORT.match(url):
        url = f"serial:{url}"
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in (*NETWORK_SCHEMES, "serial"):
        raise ValueError(f"unknown scheme {scheme + sep!r}: must be one of {URL_FORMS}, got {url!r}")
    if scheme == "serial":
        device, _, baud_text = rest.rpartition(":")
        if not baud_text.isdigit():  # no baud rate given (device paths may hold colons: /dev/serial/by-path/...)
            device, baud_text = rest, str(DEFAULT_BAUD)
        if not (device.startswith("/") and len(device) > 1 or _WINDOWS_PORT.match(device)):
            raise ValueError(f"serial needs an absolute device path (serial:/dev/ttyUSB0:57600), got {url!r}")
        baud = int(baud_text)
        if baud not in STANDARD_BAUDS:
            raise ValueError(f"baud rate {baud} is not a standard rate ({', '.join(map(str, STANDARD_BAUDS))}), "
                             f"got {url!r}")
        return Endpoint("serial", device=device, baud=baud)
    host, _, port = rest.rpartition(":")
    if not host or not port:
        raise ValueError(f"needs {scheme}:HOST:PORT, got {url!r}")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"needs HOST:PORT with a port 1-65535, got {url!r}")
    if ":" in host or host.startswith("["):
        raise ValueError(f"host must be an IPv4 address or a hostname (pymavlink has no IPv6), got {url!r}")
    if not valid_host(host):
        raise ValueError(f"host {host!r} is not an IPv4 address or a hostname, in {url!r}")
    return Endpoint(scheme, host=host.lower(), port=int(port))


def read_signing_key(path) -> bytes:
    """A MAVLink 2 signing key from a file: 32 raw bytes, or 64 hexadecimal digits (whitespace
    around them allowed). ValueError says what is wrong with the file."""
    try:
        data = read_capped(path, SIGNING_KEY_CAP_BYTES, "the signing key file")
    except UnreadableFile as exc:
        raise ValueError(str(exc)) from None
    return decode_signing_key(data, path)


@dataclass(frozen=True)
class FlightSettings:
    """``[flight]``: how the fleet is flown on its one clock. ArduCopter's defaults where it has one."""

    #: ranges (metadata min/max) are ArduCopter's parameter ranges where it has the parameter, else
    #: what a flight can use: outside them a value is a typo, not a choice
    accel_m_s2: float = field(default=2.5, metadata={"min": 0.5, "max": 10.0})  # the vehicle's acceleration limit (WPNAV_ACCEL 250 cm/s^2; 50-500)
    jerk_m_s3: float = field(default=5.0, metadata={"min": 1.0, "max": 20.0})  # and jerk limit (PSC_JERK_XY 5 m/s^3; 1-20)
    trajectory_share: float = field(default=0.4, metadata={"max": 1.0})  # of those limits the flown trajectories use; the rest corrects errors
    start_tolerance_m: float = field(default=0.3, metadata={"max": 10.0})  # a vehicle further than this from its planned start is not armed
    min_battery_pct: float = field(default=30.0, metadata={"max": 100.0})  # nor one with less charge
    guid_timeout_s: float = field(default=0.5, metadata={"min": 0.1, "max": 5.0})  # GUID_TIMEOUT while flying: how long a vehicle flies on if targets stop
    target_rate_hz: float = field(default=10.0, metadata={"min": 1.0, "max": 50.0})  # GUIDED targets per second of vehicle time
    #: each target's acceleration feed-forward is the trajectory's this far ahead (vehicle seconds;
    #: 0: none): ArduCopter's attitude follows an acceleration with a lag (ATC_INPUT_TC 0.15 s), so
    #: it fell 0.10-0.12 m behind wherever its trajectory sped up. SITL, 8 UAVs: 19.6-19.9 s for
    #: the 18.9 s plan with 0, 19.0-19.1 s with 0.1 (0.080-0.112 m largest tracking errors, were
    #: 0.104-0.139 m), 19.1 s with 0.15 (bends cut 0.05 m closer to an obstacle)
    accel_lead_s: float = field(default=0.1, metadata={"max": 1.0, "zero_ok": True})
    takeoff_timeout_s: float = field(default=40.0, metadata={"min": 1.0, "max": 600.0})  # vehicle seconds to reach the altitude layer
    land_if_takeoff_fails: bool = True  # when one fails take-off, the others land in place (else they hover)
    #: the fleet clock runs only as fast as lets a vehicle whose targets stop (a stalled ground
    #: station, a silent link) stop clear of obstacles and of the others (gcs/stop_safe.py)
    stop_safe: bool = True
    #: a hold for trouble (a vehicle lost, out of GUIDED, off its path...) that has not cleared after
    #: this many vehicle seconds lands every vehicle in place (an operator's hold has no limit)
    hold_limit_s: float = field(default=30.0, metadata={"min": 1.0, "max": 3600.0})
    #: a vehicle that hears no heartbeat of this ground station for FS_GCS_TIMEOUT (set per flight:
    #: longer than the stalls the ground station rides out) lands in place (FS_GCS_ENABLE 5)
    gcs_failsafe_land: bool = True
    #: a vehicle held for by its own trouble (link lost, out of GUIDED, stuck off its path) this many
    #: vehicle seconds is lost: it is landed in place and the others are replanned from where they
    #: stand (``replan_on_loss``), or everyone lands (false)
    lost_after_s: float = field(default=5.0, metadata={"min": 0.5, "max": 3600.0})
    replan_on_loss: bool = True
    #: the map's bounds and a ceiling as every vehicle's geofence (uploaded, read back, enabled;
    #: a breach brakes the vehicle; restored after the flight)
    geofence: bool = True

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            zero_ok = f.metadata.get("zero_ok", False)
            if f.type == "float" and not ((v > 0 or (zero_ok and v == 0)) and math.isfinite(v)):
                raise MissionFormatError("flight settings", f.name,
                                         f"must be a finite number {'>=' if zero_ok else '>'} 0, got {v!r}")
            if f.type == "float" and v > f.metadata.get("max", math.inf):
                raise MissionFormatError("flight settings", f.name, f"must be <= {f.metadata['max']}, got {v!r}")
            if f.type == "float" and v < f.metadata.get("min", -math.inf):
                raise MissionFormatError("flight settings", f.name, f"must be >= {f.metadata['min']}, got {v!r}")


@dataclass(frozen=True)
class VehicleSpec:
    name: str
    url: str
    sysid: int
    alt_rel_m: float
    start: tuple[float, float] | None  # None: from telemetry
    goal: tuple[float, float]
    end: str = "hover"
    #: the MAVLink 2 signing key (None: no signing); kept out of repr so that it is never logged
    signing_key: bytes | None = field(default=None, repr=False)
    signing_key_file: Path | None = None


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


def _number(data: dict, key: str, where: str, src: str, default=None, positive=False,
            high: float = math.inf) -> float:
    v = data.get(key, default)
    if v is None:
        raise MissionFormatError(src, where + key, "required key is missing")
    if not is_number(v):
        raise MissionFormatError(src, where + key, f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise MissionFormatError(src, where + key, f"must be > 0" + (f" and <= {high:g}" if high < math.inf else "")
                                 + f", got {v!r}")
    if v > high:
        raise MissionFormatError(src, where + key, ("must be > 0 and " if positive else "must be ")
                                 + f"<= {high:g}, got {v!r}")
    return float(v)


def _known(table: dict, known, where: str, src: str) -> None:
    for key in table:
        if key not in known:
            raise MissionFormatError(src, f"{where}{key}", unknown_key_message(key, known))


def _url(url, where: str, src: str) -> Endpoint:
    """A vehicle's connection string, checked by parse_endpoint."""
    try:
        return parse_endpoint(url)
    except ValueError as exc:
        raise MissionFormatError(src, where, str(exc)) from None


def _signing_key(u: dict, fleet_path: Path, where: str, src: str) -> tuple[bytes | None, Path | None]:
    name = u.get("signing_key_file")
    if name is None:
        return None, None
    if not isinstance(name, str) or not name.strip() or "\0" in name:
        raise MissionFormatError(src, where + "signing_key_file", f"must be a file name, got {name!r}")
    path = _beside(fleet_path, name)
    try:
        return read_signing_key(path), path
    except ValueError as exc:
        raise MissionFormatError(src, where + "signing_key_file", str(exc)) from None


def _beside(fleet_path: Path, name: str) -> Path:
    """A file named in the fleet file: relative to the fleet file's folder, resolved where it can
    be (a symlink loop stays unresolved: reading it then says so in one line)."""
    if Path(name).is_absolute():
        return Path(name)
    try:
        return (fleet_path.parent / name).resolve()
    except (RuntimeError, OSError):  # Python 3.11 raises RuntimeError for a loop
        return fleet_path.parent / name


def _point(v, where: str, src: str) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(is_number(c) for c in v)):
        raise MissionFormatError(src, where, f"must be [x, y] in metres, got {v!r}")
    return float(v[0]), float(v[1])


def load_fleet(path) -> Fleet:
    """Read and validate a fleet file: unknown keys, wrong types, out-of-range values and
    repeated names, URLs or system ids are errors naming the file, the key and the vehicle."""
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(read_capped(path, TEXT_CAP_BYTES, "fleet file").decode("utf-8"))
    except UnreadableFile as exc:
        raise MissionFormatError(src, None, f"cannot read the fleet file ({exc.why})") from None
    except UnicodeDecodeError:
        raise MissionFormatError(src, None, "not valid TOML: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise MissionFormatError(src, None, f"not valid TOML: {exc}") from None
    _known(data, TOP_KEYS, "", src)
    if "map" not in data:
        raise MissionFormatError(src, "map", "required key is missing (the map file, relative to the fleet file)")
    if not isinstance(data["map"], str) or not data["map"].strip() or "\0" in data["map"]:
        raise MissionFormatError(src, "map", f"must be a file name, got {data['map']!r}")
    map_path = _beside(path, data["map"])
    geo = data.get("geo")
    if not isinstance(geo, dict):
        raise MissionFormatError(src, "geo", "required table is missing ([geo] with lat_deg, lon_deg, alt_amsl_m, yaw_deg)")
    _known(geo, GEO_KEYS, "geo.", src)
    try:
        frame = GeoFrame(_number(geo, "lat_deg", "geo.", src), _number(geo, "lon_deg", "geo.", src),
                         _number(geo, "alt_amsl_m", "geo.", src, 0.0), _number(geo, "yaw_deg", "geo.", src, 0.0))
    except MissionFormatError as exc:
        if exc.source == src:
            raise
        raise MissionFormatError(src, f"geo.{exc.where}", str(exc).split(": ", 2)[-1]) from None
    planner = data.get("planner", {})
    if not isinstance(planner, dict):
        raise MissionFormatError(src, "planner", "must be a table")
    _known(planner, PLANNER_KEYS, "planner.", src)
    for key, value in planner.items():
        kind, bounds = PLANNER_KEYS[key]
        ok = is_number(value) if kind is float else isinstance(value, kind) and not (
            kind is int and isinstance(value, bool))
        if not ok:
            raise MissionFormatError(src, f"planner.{key}", f"must be {kind.__name__}, got {value!r}")
        if bounds is not None:
            lo, hi, lo_ok = bounds
            if not ((lo <= value if lo_ok else lo < value) and value <= hi):
                raise MissionFormatError(src, f"planner.{key}", f"must be {'>=' if lo_ok else '>'} {lo} and "
                                                                f"<= {hi}, got {value!r}")
    flight = _flight_settings(data.get("flight", {}), src)
    uavs = data.get("uav")
    if uavs is None or uavs == []:
        raise MissionFormatError(src, "uav", "no [[uav]] entries")
    if not isinstance(uavs, list) or not all(isinstance(u, dict) for u in uavs):
        raise MissionFormatError(src, "uav", f"must be [[uav]] tables, got {uavs!r}"[:300])
    vehicles: list[VehicleSpec] = []
    names, sysids, endpoints = set(), set(), set()
    for i, u in enumerate(uavs):
        _known(u, UAV_KEYS, f"uav[{i}].", src)
        name = u.get("name")
        bad = name_problem(name)
        if bad:
            raise MissionFormatError(src, f"uav[{i}].name", bad)
        where = f"uav[{i}] {name!r}: "
        if name in names:
            raise MissionFormatError(src, where + "name", "repeats another vehicle's name")
        names.add(name)
        url = u.get("url")
        endpoint = _url(url, where + "url", src)
        if endpoint in endpoints:
            raise MissionFormatError(src, where + "url", f"{url!r} is used by another vehicle")
        endpoints.add(endpoint)
        sysid = u.get("sysid")
        if not isinstance(sysid, int) or isinstance(sysid, bool) or not 1 <= sysid <= 254:
            raise MissionFormatError(src, where + "sysid", f"must be a whole number 1-254, got {sysid!r}")
        if sysid in sysids:
            raise MissionFormatError(src, where + "sysid", f"{sysid} is used by another vehicle")
        sysids.add(sysid)
        alt = _number(u, "alt_rel_m", where, src, None, positive=True, high=ALT_REL_RANGE_M[1])
        start = None if u.get("start") == "telemetry" else _point(u.get("start"), where + "start", src)
        goal = _point(u.get("goal"), where + "goal", src)
        end = u.get("end", "hover")
        if not isinstance(end, str) or end not in END_ACTIONS:
            raise MissionFormatError(src, where + "end", f"must be one of {END_ACTIONS}, got {end!r}")
        key, key_file = _signing_key(u, path, where, src)
        vehicles.append(VehicleSpec(name, url, sysid, alt, start, goal, EndAction(end), key, key_file))
    speed = _number(data, "speed_m_s", "", src, 1.0, positive=True, high=100.0)
    max_speed = _number(data, "max_speed_m_s", "", src, max(1.05, speed), positive=True, high=100.0)
    if max_speed < speed:
        raise MissionFormatError(src, "max_speed_m_s", f"must be >= speed_m_s ({speed}), got {max_speed}")
    d_min = _number(data, "d_min_m", "", src, 0.5, high=100.0)
    radius = _number(data, "uav_radius_m", "", src, 0.15, high=10.0)
    for key, v in (("d_min_m", d_min), ("uav_radius_m", radius)):
        if v < 0:
            raise MissionFormatError(src, key, f"must be >= 0, got {v!r}")
    touching = bodies_overlap_message(d_min, radius, len(vehicles))
    if touching:
        raise MissionFormatError(src, "d_min_m", touching)
    return Fleet(path, map_path, frame, vehicles, d_min, speed, max_speed, radius, dict(planner), flight)


def _flight_settings(table, src: str) -> FlightSettings:
    """The [flight] table, checked key by key against ``FlightSettings``."""
    if not isinstance(table, dict):
        raise MissionFormatError(src, "flight", "must be a table")
    fields = {f.name: f for f in dataclasses.fields(FlightSettings)}
    values = {}
    for key, value in table.items():
        f = fields.get(key)
        if f is None:
            raise MissionFormatError(src, f"flight.{key}", unknown_key_message(key, fields))
        if f.type == "bool":
            if not isinstance(value, bool):
                raise MissionFormatError(src, f"flight.{key}", f"must be true or false, got {value!r}")
            values[key] = value
        else:
            zero_ok = f.metadata.get("zero_ok", False)
            values[key] = _number(table, key, "flight.", src, positive=not zero_ok, high=f.metadata.get("max", math.inf))
            low = f.metadata.get("min")
            if low is not None and values[key] < low:
                raise MissionFormatError(src, f"flight.{key}", f"must be >= {low:g}, got {value!r}")
            if zero_ok and values[key] < 0:
                raise MissionFormatError(src, f"flight.{key}", f"must be >= 0, got {value!r}")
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
