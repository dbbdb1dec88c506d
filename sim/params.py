"""The vehicle's parameters: ArduCopter's names, units and defaults (PARAM_* protocol values).

Values are kept in ArduCopter's own units (cm, cm/s, cm/s^2, m/s^3, s, ms) because that is
what a GCS reads and writes; ``si()`` converts to metres and seconds for the flight code, so
a PARAM_SET changes the behaviour at once. Like ArduCopter, which saves a set parameter, the
table outlives a reboot (the Vehicle keeps it; ``boot()`` does not reset it).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

#: unit -> factor to SI
_SCALE = {"cm": 0.01, "cm/s": 0.01, "cm/s/s": 0.01, "cm/s/s/s": 0.01, "m/s/s/s": 1.0, "s": 1.0, "ms": 0.001,
          "m": 1.0, "": 1.0}


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    unit: str
    floor: float = 0.0  # the flight code uses at least this (ArduCopter constrains some values in code)


SPECS = (
    ParamSpec("WPNAV_RADIUS", 200.0, "cm", 5.0),  # waypoint reached within this
    ParamSpec("WPNAV_SPEED", 1000.0, "cm/s", 10.0),  # AUTO cruise speed
    ParamSpec("WPNAV_SPEED_UP", 250.0, "cm/s", 10.0),
    ParamSpec("WPNAV_SPEED_DN", 150.0, "cm/s", 10.0),
    ParamSpec("WPNAV_ACCEL", 250.0, "cm/s/s", 50.0),
    ParamSpec("WPNAV_JERK", 1.0, "m/s/s/s", 1.0),  # AUTO S-curve jerk
    ParamSpec("PSC_JERK_XY", 5.0, "m/s/s/s", 1.0),  # GUIDED target shaping jerk
    ParamSpec("PSC_POSXY_P", 1.0, "", 0.5),
    ParamSpec("PSC_VELXY_P", 2.0, "", 0.1),
    ParamSpec("PSC_VELXY_I", 1.0, "", 0.0),
    ParamSpec("GUID_TIMEOUT", 3.0, "s", 0.1),  # GUIDED velocity targets expire after this
    ParamSpec("LOIT_SPEED", 1250.0, "cm/s", 20.0),
    ParamSpec("LOIT_ACC_MAX", 500.0, "cm/s/s", 100.0),
    ParamSpec("LOIT_BRK_ACCEL", 250.0, "cm/s/s", 25.0),
    ParamSpec("LOIT_BRK_JERK", 500.0, "cm/s/s/s", 500.0),
    ParamSpec("RTL_ALT", 1500.0, "cm", 30.0),
    ParamSpec("RTL_SPEED", 0.0, "cm/s", 0.0),  # 0: WPNAV_SPEED
    ParamSpec("RTL_LOIT_TIME", 5000.0, "ms", 0.0),
    ParamSpec("LAND_SPEED", 50.0, "cm/s", 30.0),
    ParamSpec("LAND_ALT_LOW", 1000.0, "cm", 100.0),  # below it LAND_SPEED, above WPNAV_SPEED_DN
    ParamSpec("MAV_SYSID", 1.0, "", 1.0),  # stored; a new id would take effect on a reboot
    ParamSpec("MAV_GCS_SYSID", 255.0, "", 1.0),  # whose heartbeats keep the GCS failsafe off
    ParamSpec("FS_GCS_ENABLE", 0.0, ""),  # ground-station-loss failsafe: 0 off, 1 RTL, 5 LAND (others: LAND)
    ParamSpec("FS_GCS_TIMEOUT", 5.0, "s", 1.0),  # ... after this long without its heartbeat
    ParamSpec("BATT_LOW_VOLT", 10.5, ""),  # volts: the battery failsafe's threshold (0: off)
    ParamSpec("BATT_LOW_TIMER", 10.0, "s"),  # ... held this long below it
    ParamSpec("BATT_FS_LOW_ACT", 0.0, ""),  # 0 warn only, 1 LAND, 2 RTL (others: LAND)
    ParamSpec("FENCE_ENABLE", 0.0, ""),  # the geofence (sim/fence.py)
    ParamSpec("FENCE_TYPE", 7.0, ""),  # bits: 1 altitude, 2 circle, 4 polygon
    ParamSpec("FENCE_ACTION", 1.0, ""),  # 0 report, 1 RTL, 2 LAND, 4 BRAKE (3, 5: RTL)
    ParamSpec("FENCE_ALT_MAX", 100.0, "m", 1.0),
    ParamSpec("FENCE_RADIUS", 300.0, "m", 30.0),
)


class Params(Mapping):
    """Name -> value in ArduCopter's unit (a read-only mapping, as the old dict was), in the
    order a PARAM_REQUEST_LIST reports them; ``set`` changes a value."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self._specs = {s.name: s for s in SPECS}
        self._values = {s.name: float(s.default) for s in SPECS}
        for name, value in (overrides or {}).items():
            self._values[name] = float(value)

    def names(self) -> list[str]:
        return list(self._values)

    def index(self, name: str) -> int:
        return self.names().index(name)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def value(self, name: str) -> float:
        """In ArduCopter's unit (what PARAM_VALUE carries)."""
        return self._values[name]

    def si(self, name: str) -> float:
        """In metres, seconds and their combinations, as the flight code uses it."""
        spec = self._specs[name]
        return max(self._values[name], spec.floor) * _SCALE[spec.unit]

    def set(self, name: str, value: float) -> bool:
        """Store a value (as sent: ArduPilot does not clamp PARAM_SET); False if unknown or not finite."""
        if name not in self._specs or not math.isfinite(value):
            return False
        self._values[name] = float(value)
        return True
