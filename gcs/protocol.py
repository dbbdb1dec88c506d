"""The GCS side of the MAVLink mission protocol and of commands, for one vehicle.

Upload: MISSION_COUNT, then answer every MISSION_REQUEST_INT *and* MISSION_REQUEST (ArduCopter
asks with the deprecated one) with MISSION_ITEM_INT, in any order and as often as asked, until
MISSION_ACK. Our last message is repeated when the vehicle stays silent for 0.25 s (at 20 %
loss that recovers four times faster than waiting for the vehicle's own re-request), and the
vehicle is given up on after ``retries`` (5) protocol timeouts of ``timeout_s`` (1.5 s) without
progress. If only the final ACK is missing, the mission is read back and accepted when it is
complete. NO_SPACE right after boot (ArduCopter is not ready) is retried after a pause; any
other result is an error that names it. INVALID_SEQUENCE during an upload is not fatal:
ArduCopter sends it for a duplicated item and then asks again.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT per item, a few
outstanding at a time (ArduPilot answers each request on its own), a lost one asked for again
after 0.3 s, the whole failing only when nothing arrives for the 1.5 s x 5 retries; then a
final MISSION_ACK. Verify compares the read-back with what was sent,
item by item, as the firmware normalises it (home at 0; whole-second holds; ArduCopter drops
the acceptance radius and stores LAND's param4 as 1). QGroundControl skips this check.
"""
from __future__ import annotations

import logging
import math
import queue
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.arducopter_storage import as_stored  # noqa: F401 (protocol.as_stored: read-back's model)
from mission_io.items import MissionItem

from .errors import CommandFailed, LinkError, MissionRejected, VerifyFailed
from .link import AUTOPILOT_COMPID, VehicleLink

log = logging.getLogger(__name__)
TIMEOUT_S = 1.5
RETRIES = 5
NO_SPACE_RETRIES = 20
WINDOW = 8  # download requests outstanding at once
RESEND_S = 0.25  # an unanswered message is sent again this soon
REREQUEST_S = 0.3
CAUSE_WAIT_S = 2.0  # a silent vehicle's cause (reboot, lost) may show this much after the silence
MISSION = mav.MAV_MISSION_TYPE_MISSION


def _first(q: queue.Queue, accept, timeout_s: float):
    """The first message from q that ``accept`` likes within timeout_s, or None."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        try:
            msg = q.get(timeout=left)
        except queue.Empty:
            return None
        if accept(msg):
            return msg


def cause(link: VehicleLink, reboots_before: int) -> str | None:
    """Why a vehicle stopped answering, if the link knows: it rebooted (its boot time went back),
    it is lost (no heartbeat), or signing keeps us apart (a wrong key, or a key on one side only)."""
    t = link.telemetry
    if t.reboots > reboots_before:
        return "rebooted (its boot time went back)"
    signing = link.signing_problem()
    if link.lost:
        hb = t.last_heartbeat
        why = "lost (no HEARTBEAT ever)" if hb is None else f"lost (no HEARTBEAT for {time.monotonic() - hb:.1f} s)"
        return f"{why}; {signing}" if signing else why
    return signing


def silent_cause(link: VehicleLink, reboots_before: int, wait_s: float = CAUSE_WAIT_S) -> str | None:
    """``cause`` of a vehicle that stopped answering, given up to ``wait_s`` to become known: the
    telemetry that shows a reboot (its boot time gone back) can arrive a little after the silence
    was noticed, later on a loaded machine; the error then still names it."""
    deadline = time.monotonic() + wait_s
    while True:
        why = cause(link, reboots_before)
        if why is not None or time.monotonic() >= deadline:
            return why
        time.sleep(0.05)


def _because(why: str | None) -> str:
    return f"{why}: " if why else ""


def upload(link: VehicleLink, items: list[MissionItem], timeout_s: float = TIMEOUT_S, retries: int = RETRIES,
           progress=None, mission_type: int = MISSION) -> None:
    """Upload a mission (item 0 is the home placeholder) or, with ``mission_type`` FENCE, a
    geofence's items; raises with the vehicle's result."""
    for attempt in range(NO_SPACE_RETRIES):
        try:
            return _upload_once(link, items, timeout_s, retries, progress, mission_type)
        except MissionRejected as exc:
            if exc.result != mav.MAV_MISSION_NO_SPACE or attempt == NO_SPACE_RETRIES - 1 or len(items) > 700:
                raise
            log.info("%s: vehicle not ready for a mission yet (NO_SPACE); retrying", link.name)
            time.sleep(1.0)


def _upload_once(link: VehicleLink, items, timeout_s, retries, progress, mission_type: int = MISSION) -> None:
    q = link.subscribe("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK")
    reboots = link.telemetry.reboots
    try:
        count = len(items)
        last = ("mission_count", link.sysid, AUTOPILOT_COMPID, count, mission_type)
        link.send(*last)
        sent_max = -1
        progress_at = time.monotonic()
        while True:
            # our last message may be lost: repeat it every RESEND_S; the vehicle is given up
            # on only when nothing new arrives for the protocol's timeout_s x retries
            try:
                msg = q.get(timeout=RESEND_S)
            except queue.Empty:
                if time.monotonic() - progress_at > timeout_s * (retries + 1):
                    if sent_max == count - 1 and compare(items, download(link, timeout_s, retries, mission_type),
                                                         mission_type) is None:
                        return  # every item went out and the vehicle holds them: only the ACK was lost
                    what = "MISSION_REQUEST" if sent_max < 0 else f"request after item {sent_max} or MISSION_ACK"
                    raise LinkError(link.name, link.url, f"{_because(silent_cause(link, reboots))}no {what} after {retries} "
                                                         f"retries of {timeout_s} s") from None
                link.send(*last)
                continue
            if getattr(msg, "mission_type", MISSION) != mission_type:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == mav.MAV_MISSION_ACCEPTED and sent_max >= count - 1:
                    if progress:
                        progress(count, count)
                    return
                if msg.type == mav.MAV_MISSION_INVALID_SEQUENCE:
                    continue  # a duplicate of ours arrived late; the vehicle asks again
                if msg.type == mav.MAV_MISSION_ACCEPTED:
                    continue  # a stale ACK of an earlier operation
                raise MissionRejected(link.name, link.url, msg.type, "mission upload", cause(link, reboots))
            seq = msg.seq
            if not 0 <= seq < count:
                continue
            if seq > sent_max:
                progress_at = time.monotonic()
            it = items[seq]
            current = 1 if seq == 0 and mission_type == MISSION else 0
            last = ("mission_item_int", link.sysid, AUTOPILOT_COMPID, seq, it.frame, it.command, current,
                    it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)
            link.send(*last)
            sent_max = max(sent_max, seq)
            if progress:
                progress(sent_max + 1, count)
    finally:
        link.unsubscribe(q)


def download(link: VehicleLink, timeout_s: float = TIMEOUT_S, retries: int = RETRIES,
             mission_type: int = MISSION) -> list[MissionItem]:
    """Read the vehicle's mission (or, with ``mission_type``, its fence) back."""
    q = link.subscribe("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK")
    reboots = link.telemetry.reboots
    try:
        count = None
        give_up = time.monotonic() + timeout_s * (retries + 1)
        while count is None and time.monotonic() < give_up:
            link.send("mission_request_list", link.sysid, AUTOPILOT_COMPID, mission_type)
            msg = _first(q, lambda m: m.get_type() == "MISSION_COUNT"
                         and getattr(m, "mission_type", MISSION) == mission_type, REREQUEST_S)
            if msg is not None:
                count = msg.count
        if count is None:
            raise LinkError(link.name, link.url, f"{_because(silent_cause(link, reboots))}no MISSION_COUNT after {retries} "
                                                 f"retries of {timeout_s} s")
        # requests go out WINDOW at a time; a missing item is asked for again after
        # REREQUEST_S, and the download fails when nothing new arrives for timeout_s x retries
        got: dict[int, object] = {}
        asked: dict[int, float] = {}
        last_progress = time.monotonic()
        while len(got) < count:
            now = time.monotonic()
            missing = [k for k in range(count) if k not in got]
            for k in missing[:WINDOW]:
                if now - asked.get(k, -1e9) > REREQUEST_S:
                    link.send("mission_request_int", link.sysid, AUTOPILOT_COMPID, k, mission_type)
                    asked[k] = now
            try:
                msg = q.get(timeout=REREQUEST_S)
            except queue.Empty:
                if time.monotonic() - last_progress > timeout_s * (retries + 1):
                    raise LinkError(link.name, link.url, f"{_because(silent_cause(link, reboots))}no MISSION_ITEM_INT "
                                                         f"{missing[0]} after {retries} retries of {timeout_s} s") from None
                continue
            if getattr(msg, "mission_type", MISSION) != mission_type:
                continue
            if msg.get_type() == "MISSION_ITEM_INT" and 0 <= msg.seq < count and msg.seq not in got:
                got[msg.seq] = msg
                last_progress = time.monotonic()
        items = [MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
                             m.param4, m.x, m.y, m.z, getattr(m, "mission_type", MISSION))
                 for m in (got[k] for k in range(count))]
        link.send("mission_ack", link.sysid, AUTOPILOT_COMPID, mav.MAV_MISSION_ACCEPTED, mission_type)
        return items
    finally:
        link.unsubscribe(q)


def _float_eq(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= 1e-4 * max(1.0, abs(a))  # MAVLink carries float32


def compare(sent: list[MissionItem], got: list[MissionItem], mission_type: int = MISSION) -> str | None:
    """None if the vehicle holds the mission (or fence), else what differs first."""
    if len(sent) != len(got):
        return f"{len(got)} items on the vehicle, {len(sent)} sent"
    first = 1 if mission_type == MISSION else 0  # a mission's item 0 is the vehicle's home
    for a, b in zip(sent[first:], got[first:]):
        a = as_stored(a)  # what ArduCopter keeps of what was sent
        for f in ("command", "frame", "autocontinue", "x", "y"):
            if getattr(a, f) != getattr(b, f):
                return f"item {a.seq} ({a.name}): {f} is {getattr(b, f)}, sent {getattr(a, f)}"
        for f in ("param1", "param2", "param3", "param4", "z"):
            if not _float_eq(getattr(a, f), getattr(b, f)):
                return f"item {a.seq} ({a.name}): {f} is {getattr(b, f)}, sent {getattr(a, f)}"
    return None


def verify(link: VehicleLink, sent: list[MissionItem], reboots_before: int | None = None,
           mission_type: int = MISSION) -> None:
    """Read the mission (or fence) back and compare; a vehicle whose mission vanished (it holds
    no more than home) or whose boot time went back since ``reboots_before`` is named as rebooted."""
    got = download(link, mission_type=mission_type)
    diff = compare(sent, got, mission_type)
    if diff:
        rebooted = reboots_before is not None and link.telemetry.reboots > reboots_before
        if len(got) <= 1 < len(sent) or rebooted:
            diff = f"rebooted{' (its boot time went back)' if rebooted else ''}: its mission vanished ({diff})" \
                if len(got) <= 1 < len(sent) else f"rebooted (its boot time went back): {diff}"
        raise VerifyFailed(link.name, link.url, diff)


def clear(link: VehicleLink, timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> None:
    q = link.subscribe("MISSION_ACK")
    try:
        for _ in range(retries + 1):
            link.send("mission_clear_all", link.sysid, AUTOPILOT_COMPID, MISSION)
            msg = _first(q, lambda m: getattr(m, "mission_type", MISSION) == MISSION, timeout_s)
            if msg is None:
                continue
            if msg.type == mav.MAV_MISSION_ACCEPTED:
                return
            raise MissionRejected(link.name, link.url, msg.type, "mission clear")
        raise LinkError(link.name, link.url, f"no MISSION_ACK to MISSION_CLEAR_ALL after {retries} retries")
    finally:
        link.unsubscribe(q)


def command(link: VehicleLink, cmd: int, *params: float, name: str | None = None, timeout_s: float = TIMEOUT_S,
            retries: int = RETRIES) -> None:
    """COMMAND_LONG with retries until its COMMAND_ACK; raises unless ACCEPTED."""
    p = list(params) + [0.0] * (7 - len(params))
    label = name or f"MAV_CMD {cmd}"
    q = link.subscribe("COMMAND_ACK")
    try:
        for confirmation in range(retries + 1):
            link.send("command_long", link.sysid, AUTOPILOT_COMPID, cmd, confirmation, *p)
            msg = _first(q, lambda m: m.command == cmd and m.result != mav.MAV_RESULT_IN_PROGRESS, timeout_s)
            if msg is None:
                continue
            if msg.result == mav.MAV_RESULT_ACCEPTED:
                return
            raise CommandFailed(link.name, link.url, label, msg.result)
        raise CommandFailed(link.name, link.url, label, None)
    finally:
        link.unsubscribe(q)


def set_param(link: VehicleLink, name: str, value: float, timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> None:
    q = link.subscribe("PARAM_VALUE")
    try:
        def confirms(m) -> bool:
            return _param_name(m) == name and abs(m.param_value - value) < 1e-3 * max(1, abs(value))

        for _ in range(retries + 1):
            link.send("param_set", link.sysid, AUTOPILOT_COMPID, name.encode(), float(value), mav.MAV_PARAM_TYPE_REAL32)
            if _first(q, confirms, timeout_s) is not None:
                return
        raise LinkError(link.name, link.url, f"parameter {name} was not confirmed")
    finally:
        link.unsubscribe(q)


def get_param(link: VehicleLink, name: str, timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> float:
    """A parameter's value, read with PARAM_REQUEST_READ."""
    q = link.subscribe("PARAM_VALUE")
    try:
        for _ in range(retries + 1):
            link.send("param_request_read", link.sysid, AUTOPILOT_COMPID, name.encode(), -1)
            msg = _first(q, lambda m: _param_name(m) == name, timeout_s)
            if msg is not None:
                return float(msg.param_value)
        raise LinkError(link.name, link.url, f"parameter {name} could not be read")
    finally:
        link.unsubscribe(q)


def _param_name(msg) -> str:
    pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
    return pid.rstrip("\x00")
