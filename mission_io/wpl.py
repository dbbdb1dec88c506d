"""QGC WPL 110 ``.waypoints`` files (MAVProxy, Mission Planner): tab-separated, 12 columns.

Line 0 is home. Latitude and longitude are written with full double precision (``repr``), so
a file round-trips the 1e-7 degree integers of MISSION_ITEM_INT exactly.
"""
from __future__ import annotations

import math
from pathlib import Path

from planner.files import TEXT_CAP_BYTES, UnreadableFile, atomic_write_bytes, read_capped

from .errors import MissionFormatError
from .items import FRAME_MISSION, Mission, MissionItem, deg_to_e7

HEADER = "QGC WPL 110"


def _f(v: float) -> str:
    return "nan" if math.isnan(v) else repr(float(v))


def wpl_text(mission: Mission) -> str:
    lines = [HEADER]
    for k, it in enumerate(mission.items):
        lat = it.x / 1e7 if it.frame != FRAME_MISSION else float(it.x)
        lon = it.y / 1e7 if it.frame != FRAME_MISSION else float(it.y)
        lines.append("\t".join([str(k), "1" if k == 0 else "0", str(it.frame), str(it.command), _f(it.param1),
                                _f(it.param2), _f(it.param3), _f(it.param4), repr(lat), repr(lon), _f(it.z),
                                str(it.autocontinue)]))
    return "\n".join(lines) + "\n"


def write_waypoints(path, mission: Mission) -> None:
    """Write a .waypoints file atomically."""
    atomic_write_bytes(Path(path), wpl_text(mission).encode())


def read_waypoints(path) -> Mission:
    """Read a QGC WPL 110 file; errors name the line."""
    path = Path(path)
    src = str(path)
    try:
        lines = read_capped(path, TEXT_CAP_BYTES, "mission file").decode("utf-8").splitlines()
    except UnreadableFile as exc:
        raise MissionFormatError(src, None, f"cannot read ({exc.why})") from None
    except UnicodeDecodeError:
        raise MissionFormatError(src, None, "not a QGC WPL file: not UTF-8 text") from None
    if not lines or lines[0].strip() != HEADER:
        raise MissionFormatError(src, "line 1", f"expected {HEADER!r}")
    items = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.startswith("#"):
            continue
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) != 12:
            raise MissionFormatError(src, f"line {n}", f"expected 12 tab-separated columns, got {len(f)}")
        try:
            seq, cur, frame, cmd, auto = int(f[0]), int(f[1]), int(f[2]), int(f[3]), int(f[11])
            p1, p2, p3, p4, lat, lon, alt = (float(v) for v in f[4:11])
        except ValueError as exc:
            raise MissionFormatError(src, f"line {n}", f"expected numbers ({exc})") from None
        if seq != len(items):
            raise MissionFormatError(src, f"line {n}", f"expected sequence number {len(items)}, got {seq}")
        x = deg_to_e7(lat) if frame != FRAME_MISSION else int(lat)
        y = deg_to_e7(lon) if frame != FRAME_MISSION else int(lon)
        items.append(MissionItem(seq, frame, cmd, cur, auto, p1, p2, p3, p4, x, y, alt))
    if not items:
        raise MissionFormatError(src, "line 2", "no home line")
    home = items[0]
    return Mission(path.stem, items, home.lat_deg, home.lon_deg, home.z)
