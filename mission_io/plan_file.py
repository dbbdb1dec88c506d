"""QGroundControl ``.plan`` files (JSON; mission version 2, geoFence and rallyPoints version 2).

Written as QGC writes them: the home item (item 0) becomes ``plannedHomePosition``, the other
items are ``SimpleItem``s numbered by ``doJumpId`` from 1, NaN params are ``null``, items with a
position carry ``Altitude``/``AltitudeMode``/``AMSLAltAboveTerrain``. The geofence is the map's
bounds as one inclusion polygon. Reading accepts what QGC writes and rejects complex items
(surveys, structure scans) by name, since they need QGC to expand them into simple items.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from planner.files import TEXT_CAP_BYTES, UnreadableFile, atomic_write_bytes, read_capped

from .errors import MissionFormatError
from .items import (
    FRAME_GLOBAL,
    FRAME_MISSION,
    NAV_WAYPOINT,
    POSITIONAL,
    Mission,
    MissionItem,
    deg_to_e7,
)

FIRMWARE = {"ardupilot": 3, "px4": 12}
VEHICLE_MULTIROTOR = 2
ALT_MODE_RELATIVE = 1


def _num(v: float):
    return None if isinstance(v, float) and math.isnan(v) else v


def plan_json(mission: Mission, fence_latlon: list[tuple[float, float]] | None = None,
              firmware: str = "ardupilot", hover_speed_m_s: float | None = None) -> dict:
    """The .plan document of a mission (item 0 is its home)."""
    items = []
    for k, it in enumerate(mission.items[1:], start=1):
        positional = it.command in POSITIONAL
        entry = {"autoContinue": bool(it.autocontinue), "command": it.command, "doJumpId": k, "frame": it.frame,
                 "params": [_num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                            it.lat_deg if positional else 0, it.lon_deg if positional else 0,
                            it.z if positional else 0],
                 "type": "SimpleItem"}
        if positional:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": it.z, "AltitudeMode": ALT_MODE_RELATIVE})
        items.append(entry)
    polygons = []
    if fence_latlon:
        polygons.append({"inclusion": True, "polygon": [[lat, lon] for lat, lon in fence_latlon], "version": 1})
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "lrcg-gcs",
        "mission": {"cruiseSpeed": mission.cruise_speed_m_s, "firmwareType": FIRMWARE[firmware],
                    "globalPlanAltitudeMode": ALT_MODE_RELATIVE,
                    "hoverSpeed": hover_speed_m_s or mission.cruise_speed_m_s, "items": items,
                    "plannedHomePosition": [mission.home_lat_deg, mission.home_lon_deg, mission.home_alt_amsl_m],
                    "vehicleType": VEHICLE_MULTIROTOR, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def write_plan(path, mission: Mission, fence_latlon=None, firmware: str = "ardupilot") -> None:
    """Write a .plan file atomically."""
    doc = plan_json(mission, fence_latlon, firmware)
    atomic_write_bytes(Path(path), (json.dumps(doc, indent=4, allow_nan=False) + "\n").encode())


def _need(obj, key, where, src, kind=None):
    if not isinstance(obj, dict) or key not in obj:
        raise MissionFormatError(src, where, f"expected a key {key!r}")
    v = obj[key]
    if kind is not None and not isinstance(v, kind):
        raise MissionFormatError(src, f"{where}.{key}", f"expected {kind.__name__ if isinstance(kind, type) else 'a number'}, got {v!r}")
    return v


def _xy(v: float, scaled: bool) -> int:
    if not math.isfinite(v):
        return 0
    return deg_to_e7(v) if scaled else int(v)


def read_plan(path) -> Mission:
    """Read a .plan file into a Mission (home as item 0)."""
    path = Path(path)
    src = str(path)
    try:
        doc = json.loads(read_capped(path, TEXT_CAP_BYTES, "mission file").decode("utf-8"))
    except UnreadableFile as exc:
        raise MissionFormatError(src, None, f"cannot read ({exc.why})") from None
    except UnicodeDecodeError:
        raise MissionFormatError(src, None, "not valid JSON: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise MissionFormatError(src, f"line {exc.lineno}", f"not valid JSON ({exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFormatError(src, "fileType", "expected 'Plan'")
    if doc.get("version") != 1:
        raise MissionFormatError(src, "version", f"expected 1, got {doc.get('version')!r}")
    mission = _need(doc, "mission", "$", src, dict)
    if mission.get("version") != 2:
        raise MissionFormatError(src, "mission.version", f"expected 2, got {mission.get('version')!r}")
    home = _need(mission, "plannedHomePosition", "mission", src, list)
    if len(home) != 3 or not all(isinstance(v, (int, float)) for v in home):
        raise MissionFormatError(src, "mission.plannedHomePosition", f"expected [lat, lon, alt], got {home!r}")
    raw = _need(mission, "items", "mission", src, list)
    items = [MissionItem(0, FRAME_GLOBAL, NAV_WAYPOINT, x=deg_to_e7(home[0]), y=deg_to_e7(home[1]), z=float(home[2]))]
    for k, entry in enumerate(raw):
        where = f"mission.items[{k}]"
        kind = entry.get("type") if isinstance(entry, dict) else None
        if kind == "ComplexItem":
            raise MissionFormatError(src, where, f"complex item {entry.get('complexItemType', '?')!r} is not "
                                                 "supported: expand it into simple items in QGroundControl first")
        if kind != "SimpleItem":
            raise MissionFormatError(src, f"{where}.type", f"expected 'SimpleItem', got {kind!r}")
        command = _need(entry, "command", where, src, int)
        frame = _need(entry, "frame", where, src, int)
        params = _need(entry, "params", where, src, list)
        if len(params) != 7 or not all(p is None or isinstance(p, (int, float)) for p in params):
            raise MissionFormatError(src, f"{where}.params", f"expected 7 numbers or nulls, got {params!r}")
        p = [math.nan if v is None else float(v) for v in params]
        scaled = frame != FRAME_MISSION  # MAV_FRAME_MISSION carries raw numbers, not degrees
        items.append(MissionItem(len(items), frame, command, 0, int(bool(entry.get("autoContinue", True))),
                                 p[0], p[1], p[2], p[3], _xy(p[4], scaled), _xy(p[5], scaled),
                                 p[6] if math.isfinite(p[6]) else 0.0))
    return Mission(path.stem, items, float(home[0]), float(home[1]), float(home[2]),
                   float(mission.get("cruiseSpeed", 1.0)))
