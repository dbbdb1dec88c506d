"""The geofence as ArduCopter keeps and enforces it (mission_type FENCE and the FENCE_* parameters).

Stored: the items of a FENCE upload (MISSION_COUNT / MISSION_REQUEST / MISSION_ITEM_INT /
MISSION_ACK with mission_type FENCE), read back as sent; polygon inclusion vertices
(NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1 the vertex count) make the polygon. Enforced while
FENCE_ENABLE is 1 and the vehicle is armed and flying: above FENCE_ALT_MAX (FENCE_TYPE bit 1),
outside the inclusion polygon (bit 4) or further than FENCE_RADIUS from home (bit 2) is a breach:
'Polygon fence breached' (as SITL says it) and FENCE_ACTION: 0 report only, 1 RTL, 2 LAND, 4 BRAKE (ArduCopter's "brake or
land"; BRAKE needs a position, which a flying vehicle here has); the SmartRTL actions (3, 5) as RTL.
Once per breach: back inside clears it. Not modelled: ArduCopter's fence *avoidance*
(AVOID_ENABLE's default), which holds a GUIDED vehicle FENCE_MARGIN (2 m) inside its fence (SITL:
1.98 m short of a fence 4 m away) and breaches only where avoidance cannot hold it; the flights'
fence lies 2.5 m outside the map (``gcs.flight.FENCE_OUTSIDE_MAP_M``), beyond anything they fly.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from .modes import Mode

VERTEX_INCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE = mav.MAV_MISSION_TYPE_FENCE
ALT_MAX, CIRCLE, POLYGON = 1, 2, 4


def inside(p: complex, polygon: list[complex]) -> bool:
    """Whether p lies inside the polygon (even-odd rule)."""
    n, hit = len(polygon), False
    for k in range(n):
        a, b = polygon[k], polygon[(k + 1) % n]
        if (a.imag > p.imag) != (b.imag > p.imag):
            x = a.real + (p.imag - a.imag) * (b.real - a.real) / (b.imag - a.imag)
            if p.real < x:
                hit = not hit
    return hit


class FenceStore:
    def __init__(self, vehicle):
        self.v = vehicle
        self.items: list = []  # MISSION_ITEM_INT fields as received: (seq, frame, command, params..., x, y, z)
        self.upload: dict | None = None
        self.breached = False

    # --- the protocol ---------------------------------------------------------------------
    def handle(self, msg) -> None:
        kind, v = msg.get_type(), self.v
        if kind == "MISSION_COUNT":
            count = int(msg.count)
            self.items, self.upload = [], ({"count": count} if count else None)
            if count:
                self._request(0)
            else:
                self._ack(mav.MAV_MISSION_ACCEPTED)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.upload is not None:
            seq = int(msg.seq)
            if seq != len(self.items):
                self._ack(mav.MAV_MISSION_INVALID_SEQUENCE)
                self._request(len(self.items))
                return
            x, y = (int(round(msg.x * 1e7)), int(round(msg.y * 1e7))) if kind == "MISSION_ITEM" else (msg.x, msg.y)
            self.items.append((int(msg.frame), int(msg.command), float(msg.param1), float(msg.param2),
                               float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z)))
            if len(self.items) >= self.upload["count"]:
                self.upload = None
                self._ack(mav.MAV_MISSION_ACCEPTED)
            else:
                self._request(len(self.items))
        elif kind == "MISSION_REQUEST_LIST":
            v.send(v.mav.mission_count_encode(*v.gcs, len(self.items), FENCE))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                self._ack(mav.MAV_MISSION_INVALID_SEQUENCE)
                return
            frame, command, p1, p2, p3, p4, x, y, z = self.items[seq]
            # autocontinue 0 whatever was sent, as ArduCopter reads fence items back
            v.send(v.mav.mission_item_int_encode(*v.gcs, seq, frame, command, 0, 0, p1, p2, p3, p4, x, y, z, FENCE))
        elif kind == "MISSION_CLEAR_ALL":
            self.items, self.upload = [], None
            self._ack(mav.MAV_MISSION_ACCEPTED)

    def _ack(self, result: int) -> None:
        self.v.send(self.v.mav.mission_ack_encode(*self.v.gcs, result, FENCE))

    def _request(self, seq: int) -> None:
        self.v.send(self.v.mav.mission_request_int_encode(*self.v.gcs, seq, FENCE))

    # --- enforcement ----------------------------------------------------------------------
    def polygon(self) -> list[complex]:
        """The inclusion polygon (east + 1j north from the EKF origin), empty if none is stored."""
        return [self.v.enu_of_e7(x, y) for _, command, *_, x, y, _ in self.items if command == VERTEX_INCLUSION]

    def breach(self) -> str | None:
        """Why the vehicle is outside its fence now, or None."""
        p, v = self.v.params, self.v
        kinds = int(p["FENCE_TYPE"])
        here = v.here()
        if kinds & ALT_MAX and v.state.pos[2] > p.si("FENCE_ALT_MAX"):
            return "Max altitude"
        poly = self.polygon()
        if kinds & POLYGON and len(poly) >= 3 and not inside(here, poly):
            return "Polygon"
        if kinds & CIRCLE and abs(here) > p.si("FENCE_RADIUS"):
            return "Circle"
        return None

    def check(self) -> None:
        """Enforce the fence (the vehicle calls this every step)."""
        v = self.v
        if int(v.params["FENCE_ENABLE"]) != 1 or not v.armed or v.landed:
            self.breached = False
            return
        why = self.breach()
        if why is None:
            self.breached = False
            return
        if self.breached:
            return
        self.breached = True
        v.statustext(f"{why} fence breached", mav.MAV_SEVERITY_CRITICAL)  # SITL: "Polygon fence breached"
        action = int(v.params["FENCE_ACTION"])
        if action == 0:
            return
        v.set_mode({1: Mode.RTL, 2: Mode.LAND, 3: Mode.RTL, 4: Mode.BRAKE, 5: Mode.RTL}.get(action, Mode.LAND))
