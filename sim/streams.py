"""Which telemetry a vehicle sends and how often: nothing but HEARTBEAT until the GCS asks.

ArduCopter's GCS port with default parameters streams nothing; a GCS asks with
MAV_CMD_SET_MESSAGE_INTERVAL (per message, microseconds; 0 = the message's default rate,
-1 = stop) or REQUEST_DATA_STREAM (per group of messages, in Hz; MAV_DATA_STREAM_ALL sets every
group). Intervals run on the vehicle's clock (a sped-up vehicle streams faster in real time),
and a reboot forgets them. ``unasked`` restores the old convenience of streaming the default
rates from boot.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

M = mav
#: ArduCopter's stream groups (GCS_MAVLink_Copter.cpp), as far as the simulator has the messages
STREAM_GROUPS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                               M.MAVLINK_MSG_ID_BATTERY_STATUS),
}

#: what "0 = default rate" means per message, and what ``unasked`` streams (microseconds)
DEFAULT_INTERVALS_US = {
    M.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000, M.MAVLINK_MSG_ID_GPS_RAW_INT: 1_000_000,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 500_000, M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 500_000,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 200_000, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 200_000,
    M.MAVLINK_MSG_ID_ATTITUDE: 250_000, M.MAVLINK_MSG_ID_VFR_HUD: 500_000,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 500_000, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1_000_000,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1_000_000,
}
#: messages that may also be given an interval, but are not streamed unasked
OTHER_STREAMABLE = (M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
HEARTBEAT_INTERVAL_S = 1.0
MIN_REAL_INTERVAL_S = 0.02  # never more than one message of a kind per 20 ms of real time


class Streams:
    """Per-message intervals (vehicle microseconds) and when each is next due."""

    def __init__(self, unasked: bool = False):
        self.unasked = unasked
        self.reset()

    def reset(self) -> None:
        """Boot: the default rates if streaming unasked, else nothing."""
        self.intervals_us: dict[int, float] = dict(DEFAULT_INTERVALS_US) if self.unasked else {}
        self._due: dict[int, tuple[float, float]] = {}  # id -> (vehicle time, real time)
        self._heartbeat_due_s = -1.0

    @staticmethod
    def streamable(msg_id: int) -> bool:
        return msg_id in DEFAULT_INTERVALS_US or msg_id in OTHER_STREAMABLE

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL; False for a message the vehicle cannot stream."""
        if not self.streamable(msg_id):
            return False
        if interval_us < 0:
            self.intervals_us.pop(msg_id, None)
        elif interval_us == 0:
            self.intervals_us[msg_id] = DEFAULT_INTERVALS_US.get(msg_id, 1_000_000)
        else:
            self.intervals_us[msg_id] = float(interval_us)
        self._due.pop(msg_id, None)  # the new rate starts now
        return True

    def interval_us(self, msg_id: int) -> float:
        """MESSAGE_INTERVAL's answer: the interval, -1 when not streamed, 0 when not available."""
        if not self.streamable(msg_id):
            return 0
        return self.intervals_us.get(msg_id, -1)

    def request_stream(self, stream_id: int, rate_hz: float, start: bool) -> None:
        """REQUEST_DATA_STREAM: a rate for a group (all groups for MAV_DATA_STREAM_ALL); 0 Hz stops it."""
        groups = STREAM_GROUPS.values() if stream_id == M.MAV_DATA_STREAM_ALL else [STREAM_GROUPS.get(stream_id, ())]
        for group in groups:
            for msg_id in group:
                self.set_interval(msg_id, 1e6 / rate_hz if start and rate_hz > 0 else -1)

    def due(self, now_s: float, real_s: float) -> list[int]:
        """The messages to send now (HEARTBEAT first, whenever its second has come)."""
        out = []
        if now_s >= self._heartbeat_due_s:
            out.append(M.MAVLINK_MSG_ID_HEARTBEAT)
            self._heartbeat_due_s = now_s + HEARTBEAT_INTERVAL_S
        for msg_id, interval_us in self.intervals_us.items():
            t_due, real_due = self._due.get(msg_id, (-1.0, -1.0))
            if now_s >= t_due and real_s >= real_due:
                out.append(msg_id)
                self._due[msg_id] = (now_s + interval_us / 1e6, real_s + MIN_REAL_INTERVAL_S)
        return out
