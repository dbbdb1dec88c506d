"""What ArduCopter keeps of a mission item: the one model of it, for the ground station's
read-back check (``gcs.protocol.compare``) and for the simulated vehicle's store
(``sim.mission_store``), which may import this module (it needs no planner and no sockets).

ArduPilot converts each MISSION_ITEM_INT into its own ``AP_Mission::Mission_Command`` and back
(``mavlink_int_to_mission_cmd`` / ``mission_cmd_to_mavlink_int`` in ``AP_Mission.cpp``), so a
read-back returns what that command can hold, not what was sent:

- the read-back starts from an all-zero packet: a command "not stored in location" (NAV_DELAY,
  DO_CHANGE_SPEED, NAV_RETURN_TO_LAUNCH, DO_JUMP) comes back in frame 0 (MAV_FRAME_GLOBAL) at
  x = y = 0, z = 0;
- NAV_WAYPOINT's hold (param1) is a whole number of seconds (``cmd.p1``, uint16), its
  acceptance radius (param2) is dropped on a copter;
- NAV_LAND's param4 reads back as 1 (observed on 4.7); a NaN yaw (param4) of TAKEOFF and
  WAYPOINT as 0 (observed);
- NAV_DELAY keeps its seconds as a float and the UTC hour, minute and second as int8;
- DO_JUMP keeps its target (uint16) and repeat count (int16) as whole numbers, nothing else.
"""
from __future__ import annotations

import math
from dataclasses import replace

from pymavlink.dialects.v20 import ardupilotmega as mav

#: commands ArduPilot stores without a location (not in ``AP_Mission::stored_in_location``)
NO_LOCATION = frozenset({mav.MAV_CMD_NAV_DELAY, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_DO_CHANGE_SPEED,
                         mav.MAV_CMD_DO_JUMP})


def _whole(x: float) -> float:
    """A float parameter stored in an integer field (C truncation; NaN has no integer: 0)."""
    return float(int(x)) if math.isfinite(x) else 0.0


def as_stored(item):
    """The item as ArduCopter keeps it: what a read-back of it returns. ``item`` is any dataclass
    with MISSION_ITEM_INT's fields (frame, command, param1-4, x, y, z); the same type comes back."""
    c = item.command
    if c in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF) and math.isnan(item.param4):
        item = replace(item, param4=0.0)
    if c == mav.MAV_CMD_NAV_WAYPOINT:
        item = replace(item, param1=float(int(max(0.0, item.param1))), param2=0.0)
    elif c == mav.MAV_CMD_NAV_LAND:
        item = replace(item, param4=1.0)
    elif c == mav.MAV_CMD_NAV_DELAY:
        item = replace(item, param2=_whole(item.param2), param3=_whole(item.param3), param4=_whole(item.param4))
    elif c == mav.MAV_CMD_DO_JUMP:
        item = replace(item, param1=_whole(item.param1), param2=_whole(item.param2), param3=0.0, param4=0.0)
    if c in NO_LOCATION:
        item = replace(item, frame=mav.MAV_FRAME_GLOBAL, x=0, y=0, z=0.0)
    return item
