"""Named checks every vehicle must pass before anybody arms (all or nothing for the fleet)."""
from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.fleet import FlightSettings
from mission_io.geo import GeoFrame
from mission_io.items import Mission

from . import protocol
from .errors import GcsError

#: what the EKF must provide before a vehicle can hold a planned path (EKF_STATUS_REPORT.flags)
EKF_NEEDED = mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS


def ekf_ok(flags: int | None) -> bool | None:
    """Whether the EKF gives what a planned path needs (EKF_NEEDED, not in constant position
    mode); None before an EKF_STATUS_REPORT."""
    return None if flags is None else flags & EKF_NEEDED == EKF_NEEDED and not flags & mav.EKF_CONST_POS_MODE


class Check(enum.Enum):
    LINK = "link"
    POSITION = "position at its planned start"
    GPS = "GPS fix"
    EKF = "EKF healthy"
    BATTERY = "battery"
    MISSION = "verified mission on board"
    CLOCK = "clock offset known"
    LOCAL_FRAME = "local frame known"


#: checks that can come good by waiting (a fresh vehicle needs about 40 s for GPS and EKF)
SETTLES = {Check.LINK, Check.GPS, Check.EKF, Check.CLOCK, Check.LOCAL_FRAME}


@dataclass(frozen=True)
class CheckResult:
    vehicle: str
    check: Check
    ok: bool
    detail: str
    settles: bool = False  # a failure that waiting can mend (the check is in SETTLES, or no position yet)

    def __str__(self) -> str:
        return f"{self.vehicle}: {self.check.value}: {'ok' if self.ok else 'FAILED'} ({self.detail})"


def check_vehicle(link, start_xy, mission: Mission | None, geo: GeoFrame, settings: FlightSettings,
                  skip: frozenset = frozenset()) -> list[CheckResult]:
    """Every check of one vehicle (``skip``: checks already passed, not repeated)."""
    t = link.telemetry
    out = []

    def add(check, ok, detail, settles=None):
        out.append(CheckResult(link.name, check, bool(ok), detail, check in SETTLES if settles is None else settles))

    add(Check.LINK, not link.lost, "heartbeat fresh" if not link.lost else "no HEARTBEAT for 3 s")
    if t.lat_deg is None or (t.lat_deg == 0.0 and t.lon_deg == 0.0):
        add(Check.POSITION, False, "no position from the vehicle yet", settles=True)
    else:
        off = float(np.hypot(*(geo.to_map(t.lat_deg, t.lon_deg) - np.asarray(start_xy))))
        add(Check.POSITION, off <= settings.start_tolerance_m,
            f"{off:.2f} m from its start, tolerance {settings.start_tolerance_m} m")
    fix = t.gps_fix
    add(Check.GPS, fix is not None and fix >= mav.GPS_FIX_TYPE_3D_FIX,
        "no GPS_RAW_INT" if fix is None else f"fix type {fix}, {t.satellites} satellites")
    flags = t.ekf_flags
    add(Check.EKF, ekf_ok(flags) is True,
        "no EKF_STATUS_REPORT" if flags is None else f"flags 0x{flags:x}, needs 0x{EKF_NEEDED:x}")
    pct = t.battery_pct
    add(Check.BATTERY, pct is not None and pct >= settings.min_battery_pct,
        "not reported" if pct is None or pct < 0 else f"{pct} %, needs {settings.min_battery_pct:g} %")
    clock_ok = t.vehicle_utc_s is not None and link.clock_rate_known
    add(Check.CLOCK, clock_ok, f"SYSTEM_TIME runs at {link.clock_rate:.2f} x wall time" if clock_ok
        else "SYSTEM_TIME not yet seen for a second")
    pairs = len(t.local_pairs)
    add(Check.LOCAL_FRAME, pairs >= 3, f"EKF origin located from {pairs} LOCAL_POSITION_NED/GLOBAL_POSITION_INT pairs"
        if pairs >= 3 else "no LOCAL_POSITION_NED beside GLOBAL_POSITION_INT yet (GUIDED targets go in that frame)")
    if Check.MISSION in skip:
        add(Check.MISSION, True, "checked before")
    elif mission is None:
        add(Check.MISSION, False, "no mission was uploaded by this ground station")
    else:
        try:
            got = protocol.download(link)
            why = protocol.compare(_with_start_time_of(mission.items, got), got)
        except GcsError as exc:
            why = str(exc)
        add(Check.MISSION, why is None, "read back item by item" if why is None else why)
    return out


def failures(results: list[CheckResult]) -> list[CheckResult]:
    return [r for r in results if not r.ok]


def settled(results: list[CheckResult]) -> bool:
    """True when waiting cannot help any more: every failure is of a check that does not settle,
    and the position is one the vehicle has (lat = lon = 0 is ArduPilot's "none yet")."""
    return not any(r.settles for r in failures(results))



def _with_start_time_of(expected, got):
    """The expected items with the vehicle's own start time: the flight runs on the fleet clock,
    so the time of day written into the mission's start NAV_DELAY (mission mode's start) may be
    from another upload of the same plan."""
    first = next((k for k, it in enumerate(expected) if it.command == mav.MAV_CMD_NAV_DELAY), None)
    if first is None or first >= len(got) or got[first].command != mav.MAV_CMD_NAV_DELAY:
        return expected
    g = got[first]
    return [replace(it, param1=g.param1, param2=g.param2, param3=g.param3, param4=g.param4) if k == first else it
            for k, it in enumerate(expected)]
