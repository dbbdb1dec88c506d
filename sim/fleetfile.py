"""Vehicles from a fleet file (``fleet.toml``), read here with tomllib (sim knows no mission_io).

What the simulator needs of a fleet: ``[geo]`` (lat_deg, lon_deg, alt_amsl_m, yaw_deg: where the
map frame sits on Earth) and per ``[[uav]]`` its ``name``, ``sysid``, ``url`` and ``start``.
The map frame is the local East-North-Up frame at the geo origin rotated counter-clockwise by
yaw_deg, converted by ``mission_io.geo.GeoFrame`` (the one home of that rule; sim may import that
small module, never the planner or the GCS). A vehicle stands at
its start (home, at the origin's altitude) and serves the UDP port of its url
(``udpout:127.0.0.1:PORT``: the GCS sends to the port, so the vehicle binds it). A vehicle whose
start is ``"telemetry"`` stands in a row near the origin, at map (1 + k, 1) for the k-th such.
A ``signing_key_file`` (relative to the fleet file; 32 bytes or 64 hex digits) makes the vehicle
sign and refuse unsigned packets, with the key the GCS reads from the same file.
The other keys are the planner's and the GCS's business, but a key that is no key of a fleet
file at all is an error with the closest known key as a hint (a typo would be one in the GCS too).
"""
from __future__ import annotations

import difflib
import math
import os
import stat
import tomllib
from dataclasses import replace
from pathlib import Path

from mission_io.errors import MissionFormatError
from mission_io.geo import GeoFrame
from mission_io.signing_key import decode_signing_key

from .errors import FleetFileError, SimError
from .vehicle import VehicleConfig

FLEET_FILE_CAP_BYTES = 16 * 1024 * 1024
SIGNING_KEY_CAP_BYTES = 4096
TELEMETRY_ROW = ((1.0, 1.0), (1.0, 0.0))  # first spot and step, map metres
LOCAL_HOSTS = ("127.0.0.1", "localhost")
#: the keys of a fleet file (the same as mission_io.fleet's: a test holds them equal); the
#: [planner] and [flight] tables are checked by the GCS
TOP_KEYS = ("map", "d_min_m", "speed_m_s", "max_speed_m_s", "uav_radius_m", "geo", "planner", "flight", "uav")
GEO_KEYS = ("lat_deg", "lon_deg", "alt_amsl_m", "yaw_deg")
UAV_KEYS = ("name", "url", "sysid", "alt_rel_m", "start", "goal", "end", "signing_key_file")


def _known(table: dict, known, where: str, src: str) -> None:
    for key in table:
        if key not in known:
            close = difflib.get_close_matches(str(key), list(known), n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"known keys: {', '.join(sorted(known))}"
            raise FleetFileError(src, where + str(key), f"unknown key; {hint}")


def _read_regular(path, cap_bytes: int, what: str) -> bytes:
    """A regular file of at most cap_bytes (planner.files.read_capped's rule; sim imports no
    planner): a FIFO would hang the vehicle's start, /dev/zero would fill the memory."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise SimError(f"cannot read {what} {str(path)!r} ({exc.strerror})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise SimError(f"{what} {str(path)!r} is not a regular file")
        data = os.read(fd, cap_bytes + 1)
        if len(data) > cap_bytes:
            raise SimError(f"{what} {str(path)!r} is larger than {cap_bytes} bytes")
        return data
    except OSError as exc:
        raise SimError(f"cannot read {what} {str(path)!r} ({exc.strerror})") from None
    finally:
        os.close(fd)


def read_signing_key(path) -> bytes:
    """A MAVLink 2 signing key from a file: 32 raw bytes or 64 hexadecimal digits (SimError if not)."""
    data = _read_regular(path, SIGNING_KEY_CAP_BYTES, "the signing key file")
    try:
        return decode_signing_key(data, path)
    except ValueError as exc:
        raise SimError(str(exc)) from None


def _signing_key(uav: dict, fleet_path: Path, where: str, src: str) -> bytes | None:
    name = uav.get("signing_key_file")
    if name is None:
        return None
    if not isinstance(name, str) or not name.strip() or "\0" in name:
        raise FleetFileError(src, where + "signing_key_file", f"must be a file name, got {name!r}")
    path = Path(name) if Path(name).is_absolute() else fleet_path.parent / name
    try:
        return read_signing_key(path)
    except SimError as exc:
        raise FleetFileError(src, where + "signing_key_file", str(exc)) from None


def _number(table: dict, key: str, where: str, src: str, default: float | None = None) -> float:
    value = table.get(key, default)
    if value is None:
        raise FleetFileError(src, where + key, "required key is missing")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FleetFileError(src, where + key, f"must be a finite number, got {value!r}")
    return float(value)


def _port(url, where: str, src: str) -> int:
    if not isinstance(url, str):
        raise FleetFileError(src, where, f"must be a string like 'udpout:127.0.0.1:14550', got {url!r}")
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udpout" or host not in LOCAL_HOSTS or not port.isdigit() or not 0 < int(port) < 65536:
        raise FleetFileError(src, where, "the simulator serves udpout:127.0.0.1:PORT (the GCS sends to the "
                                         f"vehicle's port), got {url!r}")
    return int(port)


def configs_for_fleet(path, **vehicle_options) -> tuple[list[VehicleConfig], tuple[float, float, float, float]]:
    """One VehicleConfig per [[uav]] of the fleet file (vehicle_options go to every one, e.g.
    readiness_s=0.5), and the log origin (lat_deg, lon_deg, alt_amsl_m, yaw_deg) for SimServer."""
    src = str(path)
    try:
        data = tomllib.loads(_read_regular(path, FLEET_FILE_CAP_BYTES, "the fleet file").decode("utf-8"))
    except SimError as exc:
        raise FleetFileError(src, None, str(exc)) from None
    except UnicodeDecodeError:
        raise FleetFileError(src, None, "not valid TOML: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise FleetFileError(src, None, f"not valid TOML: {exc}") from None
    _known(data, TOP_KEYS, "", src)
    geo = data.get("geo")
    if not isinstance(geo, dict):
        raise FleetFileError(src, "geo", "required table is missing ([geo] with lat_deg, lon_deg, alt_amsl_m, yaw_deg)")
    _known(geo, GEO_KEYS, "geo.", src)
    lat0, lon0 = _number(geo, "lat_deg", "geo.", src), _number(geo, "lon_deg", "geo.", src)
    alt0, yaw = _number(geo, "alt_amsl_m", "geo.", src, 0.0), _number(geo, "yaw_deg", "geo.", src, 0.0)
    if abs(lat0) > 90 or abs(lon0) > 180:
        raise FleetFileError(src, "geo", f"lat_deg, lon_deg must be within +-90, +-180, got {lat0}, {lon0}")
    uavs = data.get("uav")
    if not isinstance(uavs, list) or not uavs or not all(isinstance(u, dict) for u in uavs):
        raise FleetFileError(src, "uav", "no [[uav]] entries")
    try:
        frame = GeoFrame(lat0, lon0, alt0, yaw)  # mission_io.geo: the one map <-> WGS84 rule
    except MissionFormatError as exc:
        raise FleetFileError(src, f"geo.{exc.where}", str(exc).split(": ", 2)[-1]) from None
    configs, names, sysids, ports = [], set(), set(), set()
    telemetry_k = 0
    for k, uav in enumerate(uavs):
        where = f"uav[{k}]."
        _known(uav, UAV_KEYS, where, src)
        name = uav.get("name")
        if not isinstance(name, str) or not name:
            raise FleetFileError(src, where + "name", f"must be a non-empty string, got {name!r}")
        where = f"uav[{k}] ({name})."
        sysid = uav.get("sysid")
        if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
            raise FleetFileError(src, where + "sysid", f"must be an integer 1-255, got {sysid!r}")
        port = _port(uav.get("url"), where + "url", src)
        for seen, value, key in ((names, name, "name"), (sysids, sysid, "sysid"), (ports, port, "url")):
            if value in seen:
                raise FleetFileError(src, where + key, f"{value!r} is used by another vehicle")
            seen.add(value)
        start = uav.get("start")
        if start == "telemetry":
            (x0, y0), (dx, dy) = TELEMETRY_ROW
            x, y = x0 + telemetry_k * dx, y0 + telemetry_k * dy
            telemetry_k += 1
        elif (isinstance(start, list) and len(start) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in start)):
            x, y = float(start[0]), float(start[1])
        else:
            raise FleetFileError(src, where + "start", f'must be [x, y] in metres or "telemetry", got {start!r}')
        lat, lon, _ = frame.to_wgs84((x, y))
        options = dict(vehicle_options)
        key = _signing_key(uav, Path(path), where, src)
        if key is not None:
            options["signing_key"] = key  # the vehicle's own key before one given to all
        configs.append(replace(VehicleConfig(sysid, port, float(lat), float(lon), alt0), name=name, **options))
    return configs, (lat0, lon0, alt0, yaw)
