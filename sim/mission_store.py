"""The vehicle side of the MAVLink mission protocol, as ArduCopter does it.

Upload: MISSION_COUNT is answered with MISSION_REQUEST (the deprecated float form ArduCopter
still sends; MISSION_REQUEST_INT with ``request_int``), then one request per item; an item
with another seq than the one asked for gets MISSION_ACK INVALID_SEQUENCE and the right one is
asked for again; a silent GCS is asked again every ``RETRY_S``. Items are checked as they
arrive (UNSUPPORTED for an unknown command, UNSUPPORTED_FRAME for a local frame,
INVALID_PARAM1 for a NaN hold) and stored as they arrive, so a failed upload leaves a partial
mission, as on ArduPilot. Item 0 is always home. Download: MISSION_REQUEST_LIST ->
MISSION_COUNT, then items for MISSION_REQUEST_INT or MISSION_REQUEST. MISSION_CLEAR_ALL
keeps only home. Only mission_type MISSION is stored; fence and rally uploads get an ACK with
no items kept (ACCEPTED for a count of 0, else UNSUPPORTED).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.arducopter_storage import as_stored  # the one model of ArduCopter's storage

RETRY_S = 1.0  # real seconds before a missing item is asked for again
GIVE_UP_S = 8.0
SUPPORTED = {mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_DELAY,
             mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_DO_CHANGE_SPEED,
             mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_DO_JUMP}
GLOBAL_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_INT,
                 mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, mav.MAV_FRAME_MISSION}


@dataclass(frozen=True)
class Item:
    """A stored item, as MISSION_ITEM_INT carries it."""

    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


class MissionStore:
    def __init__(self, vehicle):
        self.v = vehicle
        self.items: list[Item] = []
        self.upload = None  # (count, next seq, last request time, started)
        self.completed: int | None = None  # item count of the last upload that was accepted

    def count(self) -> int:
        return len(self.items)

    def reset_home(self) -> None:
        self.items = [self._home()]

    def _home(self) -> Item:
        lat, lon = self.v.home_e7
        return Item(mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 1, 0, 0, 0, 0, lat, lon, self.v.cfg.alt_amsl_m)

    def _ack(self, result: int, mission_type: int = mav.MAV_MISSION_TYPE_MISSION) -> None:
        self.v.send(self.v.mav.mission_ack_encode(*self.v.gcs, result, mission_type))

    def _request(self, seq: int) -> None:
        m = self.v.mav
        if self.v.cfg.request_int:
            self.v.send(m.mission_request_int_encode(*self.v.gcs, seq, mav.MAV_MISSION_TYPE_MISSION))
        else:
            self.v.send(m.mission_request_encode(*self.v.gcs, seq, mav.MAV_MISSION_TYPE_MISSION))
        if self.upload:
            self.upload["asked"] = time.monotonic()

    def tick(self) -> None:
        """Re-ask for a missing item; give up on a GCS that went silent."""
        up = self.upload
        if up is None:
            return
        now = time.monotonic()
        if now - up["last_item"] > GIVE_UP_S:
            self.upload = None
            self._ack(mav.MAV_MISSION_OPERATION_CANCELLED)
        elif now - up["asked"] > RETRY_S:
            self._request(up["next"])

    def handle(self, msg) -> None:
        kind = msg.get_type()
        mission_type = getattr(msg, "mission_type", 0)
        if kind == "MISSION_COUNT":
            self._count(int(msg.count), mission_type)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(msg, kind == "MISSION_ITEM")
        elif kind == "MISSION_REQUEST_LIST":
            n = self.count() if mission_type == mav.MAV_MISSION_TYPE_MISSION else 0
            self.v.send(self.v.mav.mission_count_encode(*self.v.gcs, n, mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(int(msg.seq), kind == "MISSION_REQUEST", mission_type)
        elif kind == "MISSION_CLEAR_ALL":
            if mission_type in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_ALL):
                self.reset_home()
                self.v.goto_item(1)
            self._ack(mav.MAV_MISSION_ACCEPTED, mission_type)
        elif kind == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < self.count():
                self.v.goto_item(max(1, int(msg.seq)))
        elif kind == "MISSION_ACK":
            pass  # the end of a download

    def _count(self, count: int, mission_type: int) -> None:
        v = self.v
        if mission_type != mav.MAV_MISSION_TYPE_MISSION:
            self._ack(mav.MAV_MISSION_ACCEPTED if count == 0 else mav.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if v.clock.now() - v.boot_time < v.cfg.upload_grace_s:
            v.statustext("Only 0 items are supported")
            self._ack(mav.MAV_MISSION_NO_SPACE)
            return
        if count > v.cfg.capacity:
            self._ack(mav.MAV_MISSION_NO_SPACE)
            return
        if count == 0:
            self.reset_home()
            self._ack(mav.MAV_MISSION_ACCEPTED)
            return
        now = time.monotonic()
        self.completed = None
        self.upload = {"count": count, "next": 0, "asked": now, "last_item": now}
        self.items = [self._home()]
        self._request(0)

    def _item(self, msg, float_form: bool) -> None:
        up = self.upload
        if up is None:
            # the GCS did not hear our ACK and repeats the last item: ACK again (MAVLink spec)
            if self.completed is not None and int(msg.seq) == self.completed - 1:
                self._ack(mav.MAV_MISSION_ACCEPTED)
            return
        if getattr(msg, "mission_type", 0) != mav.MAV_MISSION_TYPE_MISSION:
            return
        seq = int(msg.seq)
        if seq != up["next"]:
            self._ack(mav.MAV_MISSION_INVALID_SEQUENCE)
            self._request(up["next"])
            return
        up["last_item"] = time.monotonic()
        x, y = msg.x, msg.y
        if float_form:
            x, y = int(round(x * 1e7)), int(round(y * 1e7))
        if msg.command not in SUPPORTED:
            self.upload = None
            self._ack(mav.MAV_MISSION_UNSUPPORTED)
            return
        if msg.frame not in GLOBAL_FRAMES:
            self.upload = None
            self._ack(mav.MAV_MISSION_UNSUPPORTED_FRAME)
            return
        p1 = float(msg.param1)
        if msg.command == mav.MAV_CMD_NAV_WAYPOINT and math.isnan(p1):
            self.upload = None
            self._ack(mav.MAV_MISSION_INVALID_PARAM1)
            return
        item = Item(int(msg.frame), int(msg.command), int(msg.autocontinue), p1, float(msg.param2),
                    float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z))
        item = as_stored(item)
        if seq > 0:  # item 0 is home whatever was sent
            self.items.append(item)
        up["next"] += 1
        if up["next"] >= up["count"]:
            self.upload = None
            self.completed = up["count"]
            self.v.goto_item(1)
            self._ack(mav.MAV_MISSION_ACCEPTED)
        else:
            self._request(up["next"])

    def _send_item(self, seq: int, float_form: bool, mission_type: int) -> None:
        m = self.v.mav
        if mission_type != mav.MAV_MISSION_TYPE_MISSION or not 0 <= seq < self.count():
            self._ack(mav.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        it = self.items[seq]
        cur = 1 if seq == self.v.seq else 0
        if float_form:
            self.v.send(m.mission_item_encode(*self.v.gcs, seq, it.frame, it.command, cur, it.autocontinue, it.param1,
                                              it.param2, it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z))
        else:
            self.v.send(m.mission_item_int_encode(*self.v.gcs, seq, it.frame, it.command, cur, it.autocontinue,
                                                  it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z))
