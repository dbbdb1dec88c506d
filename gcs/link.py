"""One link per vehicle (pymavlink, MAVLink 2, GCS system 255 / component 190).

A reader thread parses everything the vehicle sends, keeps a telemetry cache and hands
messages to whoever waits for them; sends go out under the link's own lock; a heartbeat (and a
TIMESYNC, whose answer measures the round trip: ``RoundTrips``) goes out every second; a
watchdog marks the vehicle lost when its heartbeats stop. GUIDED targets go through a mailbox
(``offer_target``) that the link's own sender thread empties: the supervisor never waits on a
socket, so a dead, blocked or reconnecting link delays no other vehicle's targets. Nothing is
shared across links.

ArduCopter sends nothing but HEARTBEAT (and TIMESYNC, PARAM_VALUE) on a GCS link until asked
(shared/ARDUCOPTER.md). So every second the link asks, with MAV_CMD_SET_MESSAGE_INTERVAL, for
each message of ``STREAMS`` that has not arrived for three of its intervals: at the start, after
a reboot (which forgets the rates) and when a request was lost.

A link believes only its own vehicle: packets from another system id, from a component other
than the autopilot (1; other components of the vehicle may only send STATUSTEXT) and, on UDP,
datagrams from any address but the vehicle's are dropped and counted in ``dropped`` by reason.
On UDP the link reads the socket itself, one datagram at a time, so that every packet is
attributed to the address it came from: for ``udpout`` the vehicle's address is the one
dialled; for ``udpin``/``udpbcast`` it is the address the vehicle first spoke from, and sends
go only there (pymavlink would send to every client that ever spoke, or follow the last one).
A vehicle may come back from another address (a restarted radio bridge, mavlink-router or
companion computer takes a new source port): with signing, once its address has been silent for
``REPEER_SILENT_S``, the first packet from another address that is signed with the vehicle's
key, carries its system id and a timestamp newer than everything accepted from it makes that
address the vehicle's (``peer_changes`` counts it). Without signing a new address is never
believed: the address is then the only proof of who speaks, and anyone on the network can send
from a new port; such a vehicle stays lost (``describe_state`` says why) until the link is
opened again (the ground station restarted).

On TCP (``tcp:``) the link reads and writes the socket itself too: pymavlink's own reconnect
prints to stdout twice a second, sleeps under the send lock and leaves a socket of None behind
for ``close``. A connection the vehicle closed is dialled again quietly, backing off
(``TCP_REDIAL_S``); meanwhile the vehicle is LOST like any silent one and CONNECTED again when
its heartbeat returns. A reader loop that meets an error (a serial device unplugged) backs off
the same way instead of spinning.

With a ``signing_key`` the link signs what it sends (MAVLink 2 signing, pymavlink's
``setup_signing``) and refuses every packet that is unsigned or whose signature or timestamp is
wrong; they are counted as ``unsigned``, ``signature`` and ``replayed``. A forged signature is
found before pymavlink's timestamp check sees it (pymavlink would store a forged packet's
timestamp first, and a forger could then make it refuse the vehicle's genuine packets).
The last accepted timestamp of every stream, and the one the link signs with, outlive the
process (``gcs.signing_state``): a ground station that restarts refuses what it accepted before.

The endpoint is checked by ``mission_io.fleet.parse_endpoint``; serial links
(``serial:/dev/ttyUSB0:57600``) are opened by pymavlink through pyserial.

``state`` is computed from live traffic (``LinkState``): WAITING until the first HEARTBEAT,
CONNECTED, LOST when heartbeats stop for ``lost_after_s`` (``age_s("HEARTBEAT")`` says how
long), REBOOTED for REBOOTED_SHOWN_S after the vehicle's boot time went back; a vehicle that
appears late, or comes back, is CONNECTED again as soon as its heartbeat arrives.

With ``tlog_path`` every packet received from the vehicle and every packet sent to it is
recorded as MAVProxy's .tlog: an 8-byte big-endian microsecond UNIX time, then the raw packet
(``mavutil.mavlink_connection(path)`` reads it back).
"""
from __future__ import annotations

import enum
import hashlib
import logging
import math
import os
import queue
import select
import socket
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # pymavlink reads this when it loads its dialect
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from mission_io.fleet import parse_endpoint  # noqa: E402

from .errors import LinkError  # noqa: E402
from .signing_state import SigningMemory, SigningStateError  # noqa: E402

log = logging.getLogger(__name__)
GCS_SYSID, GCS_COMPID = 255, 190
HEARTBEAT_PERIOD_S = 1.0  # this ground station's heartbeat (real seconds), as MAVLink asks of a GCS
#: ArduCopter's flight modes (custom mode numbers), from pymavlink's mapping (GUIDED 4, LOITER 5,
#: LAND 9, BRAKE 17, ...): an IntEnum, so a HEARTBEAT's number compares equal to its mode
FlightMode = enum.IntEnum("FlightMode", {name: number for number, name in mavutil.mode_mapping_acm.items()})
COPTER_MODES = {mode.name: mode for mode in FlightMode}  # by name, as the fleet file and messages spell them


def mode_name(number, unknown: str | None = "mode {}") -> str | None:
    """The name of a HEARTBEAT's custom mode (``FlightMode``); one pymavlink does not know is
    ``unknown`` formatted with its number (None: None)."""
    try:
        return FlightMode(number).name
    except ValueError:
        return None if unknown is None else unknown.format(number)
LOST_AFTER_S = 3.0
#: a detected reboot is shown as the link's state this long (real seconds)
REBOOTED_SHOWN_S = 10.0
AUTOPILOT_COMPID = 1
#: why a packet was dropped: another system id, another component than the autopilot, another
#: address; with a signing key: no signature, a wrong one, an old timestamp (a replay)
DROP_REASONS = ("system", "component", "address", "unsigned", "signature", "replayed")
SIGNING_REASONS = ("unsigned", "signature", "replayed")
#: how long SYSTEM_TIME samples are kept for the vehicle's clock rate (real seconds)
CLOCK_RATE_WINDOW_S = 4.0
#: a signed vehicle's address silent this long (real seconds), another address may become its
#: own (see the module's docstring). Not at once: a packet forwarded by someone who overhears the
#: vehicle would otherwise win the race against the genuine copy and take its place; the vehicle
#: sends a HEARTBEAT every second, so its own address is never silent this long while it works,
#: and a restarted bridge is back before the watchdog (LOST_AFTER_S) calls it lost
REPEER_SILENT_S = 2.0
#: how often a signed link saves its signing state (real seconds): what a crash can lose
SIGNING_SAVE_S = 1.0
#: the waits between tries to dial a closed TCP connection again (real seconds), doubling
TCP_REDIAL_S = (0.25, 4.0)
TCP_CONNECT_TIMEOUT_S = 1.0
#: the waits after an error of a reader loop (a device unplugged), doubling
READ_RETRY_S = (0.05, 1.0)


class LinkState(enum.Enum):
    """What the link knows of its vehicle now (from live traffic, not remembered)."""

    WAITING = "waiting"  # no HEARTBEAT yet
    CONNECTED = "connected"  # heartbeats arrive
    LOST = "lost"  # heard before, no HEARTBEAT for lost_after_s
    REBOOTED = "rebooted"  # heartbeats arrive, and the boot time went back within REBOOTED_SHOWN_S


#: link states in which the vehicle can be commanded
USABLE_LINK = frozenset({LinkState.CONNECTED, LinkState.REBOOTED})

#: the MAVLink 2 signing link id of every GCS process on this machine (see
#: ``VehicleLink._setup_signing``): one per host, because the processes of one host share its clock
#: and a stream's timestamps must only go up, while another host's clock may be off by seconds
SIGNING_LINK_ID = zlib.crc32(socket.gethostname().encode()) % 255 + 1
SIGNING_EPOCH_S = 1420070400  # MAVLink signing timestamps count 10 us units from 2015-01-01 UTC


def signing_timestamp_now() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


#: messages other components of the vehicle's system may send (everything else must come from the autopilot)
OTHER_COMPONENTS_MAY_SEND = {"STATUSTEXT"}


#: a LOCAL_POSITION_NED this close to a GLOBAL_POSITION_INT (vehicle time) locates the local frame;
#: the local position is carried to the global fix's instant with its velocity (1 m/s^2 x 0.15 s^2 / 2 ~ 1 cm)
PAIR_WITHIN_MS = 150
#: the telemetry the GCS needs, with the rate it asks for (Hz of vehicle time)
STREAMS = {"GLOBAL_POSITION_INT": 10.0, "LOCAL_POSITION_NED": 10.0, "SYS_STATUS": 2.0, "GPS_RAW_INT": 2.0, "EKF_STATUS_REPORT": 2.0,
           "SYSTEM_TIME": 2.0, "MISSION_CURRENT": 2.0}


UINT16_UNKNOWN = 65535  # MAVLink's "not known" of a uint16 field (MISSION_CURRENT.total)


def enum_text(enum: str, value: int | None, prefix: str, upper=()) -> str | None:
    """A pymavlink enum value as an operator reads it: its name without ``prefix``, in words, lower
    case but for the words in ``upper`` (GPS_FIX_TYPE_3D_FIX -> '3D fix'); None for None."""
    if value is None:
        return None
    entry = mav.enums.get(enum, {}).get(value)
    if entry is None or not entry.name.startswith(prefix) or entry.name.endswith("_ENUM_END"):
        return f"{enum} {value}"
    words = entry.name.removeprefix(prefix).split("_")
    return " ".join(w if w in upper else w.lower() for w in words)


def gps_fix_name(fix: int | None) -> str | None:
    """GPS_FIX_TYPE in words, the one wording of the CLI and the page: '3D fix', 'no GPS', 'RTK float'."""
    return enum_text("GPS_FIX_TYPE", fix, "GPS_FIX_TYPE_", upper=("GPS", "2D", "3D", "DGPS", "RTK", "PPP"))


def system_status_name(state: int | None) -> str | None:
    """HEARTBEAT.system_status (MAV_STATE) in words: 'standby', 'active', 'critical'."""
    return enum_text("MAV_STATE", state, "MAV_STATE_")


class Backoff:
    """Waits that double from ``first_s`` to at most ``max_s`` while something keeps failing;
    ``reset`` after a success."""

    def __init__(self, first_s: float, max_s: float):
        self.first_s, self.max_s = first_s, max_s
        self._next = first_s

    def next_s(self) -> float:
        wait, self._next = self._next, min(self.max_s, self._next * 2.0)
        return wait

    def reset(self) -> None:
        self._next = self.first_s


def signing_timestamp_of(msgbuf) -> int:
    """The 48-bit timestamp of a signed MAVLink 2 packet (link id, timestamp, 6-byte signature end it)."""
    return int.from_bytes(bytes(msgbuf[-12:-6]), "little")


class SampleTimes:
    """When a vehicle took the samples it stamps with ``time_boot_ms``, on this machine's
    ``time.monotonic()`` clock.

    A message arrives some time after the vehicle took its sample: the link's transport and
    queues, and this process's own receive loop. Stamped with its arrival, a position flown at
    1 m/s reads 0.1 m behind for every 0.1 s of that delay, which the supervisor would take for
    tracking error (half its margin, where the fleet clock starts to slow). Over loopback SITL
    the delay beyond the least delayed message was 7 ms at the median and 100-130 ms now and
    then; over a telemetry radio such delays are the rule. So a sample's time is its
    ``time_boot_ms`` (at the vehicle clock's rate, ``rate`` vehicle seconds per second) plus
    the smallest (arrival - boot time) of the last ``WINDOW_S``: the least delayed message
    stands for the link's own latency, which is left in, and the rest is taken out. The window
    follows the two clocks' drift; a shift is never more than ``MAX_SHIFT_S``, and a reboot
    (``reset``) starts over."""

    WINDOW_S = 5.0
    MAX_SHIFT_S = 0.5
    #: the one-way latency (from TIMESYNC) taken out on top, at most this (a stalled link is not latency)
    MAX_ONE_WAY_S = 1.0

    def __init__(self) -> None:
        self._samples: list[tuple[float, float]] = []  # (arrival, vehicle boot seconds)

    def reset(self) -> None:
        self._samples.clear()

    def sampled_at(self, arrival: float, boot_s: float, rate: float = 1.0, one_way_s: float = 0.0) -> float:
        """The time the sample was taken; ``one_way_s`` is the link's least one-way delay (half
        the least TIMESYNC round trip), which the least delayed message still carried."""
        self._samples = [x for x in self._samples if arrival - x[0] <= self.WINDOW_S]
        self._samples.append((arrival, boot_s))
        base = min(a - b / rate for a, b in self._samples)
        one_way = min(max(0.0, one_way_s), self.MAX_ONE_WAY_S)
        return min(arrival, max(arrival - self.MAX_SHIFT_S - one_way, base + boot_s / rate - one_way))


class RoundTrips:
    """The link's round trip from TIMESYNC: the vehicle answers a TIMESYNC with tc1 = 0 at once,
    echoing our ts1 (ArduPilot's GCS_MAVLINK::handle_timesync; the simulator does the same). The
    least round trip of the last ``WINDOW_S`` stands for the link's own latency (queueing is
    left out); half of it is the one-way delay, assumed the same both ways."""

    WINDOW_S = 30.0

    def __init__(self) -> None:
        self._samples: list[tuple[float, float]] = []  # (arrival, round trip s)

    def add(self, arrival: float, rtt_s: float) -> None:
        if 0.0 <= rtt_s < 5.0:
            self._samples = [x for x in self._samples if arrival - x[0] <= self.WINDOW_S] + [(arrival, rtt_s)]

    @property
    def least_s(self) -> float | None:
        return min(r for _, r in self._samples) if self._samples else None

    @property
    def one_way_s(self) -> float:
        least = self.least_s
        return 0.0 if least is None else least / 2.0


@dataclass
class Telemetry:
    """The latest of what the vehicle said about itself."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_rel_m: float | None = None
    mode: int | None = None
    armed: bool = False
    vel_ne_m_s: tuple[float, float] | None = None  # north, east ground velocity
    heading_deg: float | None = None  # GLOBAL_POSITION_INT.hdg, 0 = north, clockwise (None: unknown)
    position_at: float | None = None  # time.monotonic() the vehicle took the position (``SampleTimes``)
    #: (lat_deg, lon_deg, north m/s, east m/s, taken) of one GLOBAL_POSITION_INT, replaced as a
    #: whole so that a reader in another thread never mixes two messages
    fix: tuple[float, float, float, float, float] | None = None
    #: where the vehicle's local NED frame (its EKF origin) is: pairs of one GLOBAL_POSITION_INT
    #: and the LOCAL_POSITION_NED of the same instant, (lat_deg, lon_deg, relative alt m, north m,
    #: east m, down m), newest last
    local_pairs: list = field(default_factory=list)
    _global_for_pairing: tuple | None = None
    mission_seq: int | None = None
    mission_total: int | None = None  # MISSION_CURRENT.total: items after home (ArduPilot's count); None: not said
    last_reached: int | None = None
    system_status: int | None = None  # HEARTBEAT.system_status (MAV_STATE)
    sensors_present: int | None = None  # SYS_STATUS onboard_control_sensors_present / _health (MAV_SYS_STATUS_SENSOR)
    sensors_health: int | None = None
    gps_fix: int | None = None  # GPS_FIX_TYPE
    satellites: int | None = None
    ekf_flags: int | None = None  # EKF_STATUS_REPORT.flags
    battery_pct: int | None = None  # -1: not measured
    battery_v: float | None = None
    time_boot_s: float | None = None
    reboots: int = 0  # boot time went back
    last_heartbeat: float | None = None  # time.monotonic()
    vehicle_utc_s: float | None = None  # SYSTEM_TIME, with the local time it arrived
    vehicle_utc_at: float | None = None
    boot_utc_s: float | None = None  # vehicle UTC at its boot (SYSTEM_TIME unix time - boot time)
    position_utc_s: float | None = None  # vehicle UTC at which lat/lon/alt were measured
    status_texts: list[str] = field(default_factory=list)

    def position_deg(self) -> tuple[float, float] | None:
        """(lat, lon) where the vehicle says it is; None before it knows (ArduCopter sends
        GLOBAL_POSITION_INT with 0, 0 until its EKF has an origin)."""
        lat, lon = self.lat_deg, self.lon_deg
        return None if lat is None or lon is None or (lat, lon) == (0.0, 0.0) else (lat, lon)

    def vehicle_utc_now(self, rate: float = 1.0) -> float | None:
        """The vehicle's UTC now, extrapolated from its last SYSTEM_TIME at ``rate`` (its clock
        runs ``rate`` times wall time in a sped-up simulation)."""
        if self.vehicle_utc_s is None:
            return None
        return self.vehicle_utc_s + (time.monotonic() - self.vehicle_utc_at) * rate


class VehicleLink:
    """A connection to one vehicle, its reader thread and telemetry cache."""

    def __init__(self, name: str, url: str, sysid: int, tlog_path: str | os.PathLike | None = None,
                 signing_key: bytes | None = None, lost_after_s: float = LOST_AFTER_S,
                 state_dir: str | os.PathLike | None = None):
        """``state_dir``: where the signing state is kept (``gcs.signing_state.state_dir()`` if None)."""
        self.name, self.url, self.sysid = name, url, sysid
        self.lost_after_s = lost_after_s
        self.signing = signing_key is not None
        self._sig_verdict: str | None = None
        #: packets from the vehicle's address that carried a signature (counted also without a key:
        #: a vehicle that signs while we do not is named in the failure)
        self.signed_seen = 0
        self._rebooted_at: float | None = None
        #: packets not believed, by reason (DROP_REASONS)
        self.dropped: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        #: on UDP, the (ip, port) the vehicle speaks from once known
        self.peer: tuple[str, int] | None = None
        self.peer_changes = 0  # a signed vehicle came back from another address (see the module's docstring)
        self._peer_heard: float | None = None  # time.monotonic() of the last packet believed from ``peer``
        #: packets from another address refused since the vehicle's own fell silent, and the last such address
        self.strangers_refused = 0
        self._stranger: tuple[str, int] | None = None
        #: the newest signing timestamp accepted from the vehicle's autopilot (any link id): another of
        #: its components (a companion computer's STATUSTEXT) may sign on a clock of its own
        self._newest_signed = -1
        self._memory: SigningMemory | None = None
        self._memory_failed = False
        self._udp = self._tcp = False
        self._peer_learned = False  # udpin / udpbcast: the vehicle's address is learned, not dialled
        self._tlog = None
        self._tlog_lock = threading.Lock()
        self.telemetry = Telemetry()
        self._send_lock = threading.Lock()
        self._waiters: list[tuple[set, queue.Queue]] = []
        self._waiters_lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()  # the heartbeat thread's: a vehicle (re)appeared, ask for streams now
        self.clock_rate = 1.0
        self._utc_samples: list[tuple[float, float]] = []
        self._sample_times = SampleTimes()
        self.round_trips = RoundTrips()
        # the GUIDED target mailbox: the supervisor leaves the newest target here and never waits;
        # this link's own sender thread sends it (a blocked or reconnecting link delays no other)
        self._target: tuple | None = None
        self._target_lock = threading.Lock()
        self._target_ready = threading.Event()
        self.targets_sent = self.targets_replaced = 0
        #: time.monotonic() since which a target waits in the mailbox unsent (None: none waits)
        self.pending_since: float | None = None
        #: (time.monotonic() it went out, its tag) of the last target sent, or None
        self.last_target_sent: tuple[float, object] | None = None
        self._seen: dict[str, float] = {}  # message type -> time.monotonic() of the last one
        try:
            endpoint = parse_endpoint(url)
        except ValueError as exc:
            raise LinkError(name, url, str(exc)) from None
        if signing_key is not None and (not isinstance(signing_key, bytes) or len(signing_key) != 32):
            raise LinkError(name, url, "the signing key must be 32 bytes")
        self.endpoint = endpoint
        tcp = endpoint.scheme == "tcp"
        try:
            # TCP: one quiet try here (pymavlink prints and sleeps between its retries), and no
            # pymavlink reconnect later: the reader dials again itself (``_read_tcp``)
            self.conn = mavutil.mavlink_connection(endpoint.pymavlink_device, baud=endpoint.baud or 115200,
                                                   source_system=GCS_SYSID, source_component=GCS_COMPID,
                                                   autoreconnect=not tcp, retries=0 if tcp else 3,
                                                   dialect="ardupilotmega")
        except Exception as exc:  # pymavlink raises many kinds for a bad endpoint
            raise LinkError(name, url, f"cannot open the link ({exc})") from None
        self.conn.mav.robust_parsing = True
        if signing_key is not None:
            try:
                self._setup_signing(signing_key, SigningMemory(signing_key, state_dir))
            except SigningStateError as exc:
                self._close_conn()
                raise LinkError(name, url, str(exc)) from None
        if tcp:
            self._tcp = True
            self.conn.write = self._tcp_write  # pymavlink's mavfile writes via self.write
        if isinstance(self.conn, mavutil.mavudp):
            self._udp = True
            self._peer_learned = bool(self.conn.udp_server or self.conn.broadcast)
            if not self._peer_learned:
                host, port = self.conn.destination_addr
                try:
                    self.peer = (socket.gethostbyname(host), int(port))
                except OSError as exc:
                    self._close_conn()
                    raise LinkError(name, url, f"cannot resolve {host} ({exc})") from None
            self.conn.write = self._udp_write  # only ever to the vehicle (pymavlink's mavfile writes via self.write)
        if tlog_path is not None:
            try:
                Path(tlog_path).parent.mkdir(parents=True, exist_ok=True)
                self._tlog = open(tlog_path, "wb")
            except OSError as exc:
                self._close_conn()
                raise LinkError(name, url, f"cannot write the tlog {tlog_path} ({exc})") from None
            self.tlog_path = Path(tlog_path)
        else:
            self.tlog_path = None
        self.conn.mav.set_send_callback(self._record_sent)
        reader = self._read_udp if self._udp else self._read_tcp if self._tcp else self._read
        self._threads = [threading.Thread(target=self._guarded(reader),
                                          name=f"link-{name}", daemon=True),
                         threading.Thread(target=self._guarded(self._beat), name=f"hb-{name}", daemon=True),
                         threading.Thread(target=self._guarded(self._send_targets), name=f"tx-{name}", daemon=True)]
        if self._memory is not None:
            self._threads.append(threading.Thread(target=self._guarded(self._keep_signing_state), name=f"sg-{name}",
                                                  daemon=True))
        for t in self._threads:
            t.start()

    def _close_conn(self) -> None:
        if self._tcp:  # pymavlink's close calls port.close(), and port is None while the link dials again
            sock, self.conn.port = self.conn.port, None
            if sock is not None:
                sock.close()
            return
        try:
            self.conn.close()
        except (OSError, AttributeError):
            pass

    def _guarded(self, loop):
        """A thread's body that ends with one logged line, never a traceback, if the link breaks."""
        def run():
            try:
                loop()
            except Exception as exc:  # e.g. a serial device unplugged: the link goes LOST, the thread ends
                if not self._stop.is_set():
                    log.error("%s (%s): link thread %s stopped: %s", self.name, self.url, loop.__name__, exc)
        return run

    # --- signing ------------------------------------------------------------------------
    def _setup_signing(self, key: bytes, memory: SigningMemory) -> None:
        """Sign what we send; refuse what is unsigned, forged or replayed (counted by reason),
        replays of what a former run of the ground station accepted included (``memory``)."""
        parser = self.conn.mav
        # ArduPilot keeps 16 signing streams (link id, system, component) until it reboots and
        # ignores a 17th (seen on SITL: a link id per process locked out the 17th `gcs` command),
        # so every GCS process of this host signs on one link id, timestamps on its wall clock (``send``)
        self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=self._refuse,
                                link_id=SIGNING_LINK_ID)
        streams, sent = memory.load()
        signing = parser.signing
        signing.stream_timestamps.update(streams)  # pymavlink refuses a stream's timestamps that are not newer
        signing.timestamp = max(signing.timestamp, sent)  # ours never go back, whatever the wall clock did
        self._newest_signed = max((t for (_, system, component), t in streams.items()
                                   if (system, component) == (self.sysid, AUTOPILOT_COMPID)), default=-1)
        self._memory = memory
        check_timestamp_and_signature = parser.check_signature

        def check_signature(msgbuf, src_system, src_component) -> bool:
            # the signature first: pymavlink records a packet's timestamp before checking it
            if hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
                self._sig_verdict = "signature"
                return False
            if not check_timestamp_and_signature(msgbuf, src_system, src_component):
                self._sig_verdict = "replayed"
                return False
            return True

        parser.check_signature = check_signature

    def _keep_signing_state(self) -> None:
        """Save the signing state every second (a crash loses no more of it); in a thread of its
        own, as a slow disk (an SD card, a home on NFS) must not hold up the heartbeat."""
        while not self._stop.wait(SIGNING_SAVE_S):
            self._save_signing_state()

    def _save_signing_state(self) -> None:
        """Merge this link's signing timestamps into the state file (a warning, once, if it cannot)."""
        if self._memory is None:
            return
        signing = self.conn.mav.signing
        try:
            self._memory.save(dict(signing.stream_timestamps), signing.timestamp)
        except OSError as exc:
            if not self._memory_failed:
                self._memory_failed = True
                log.warning("%s: cannot keep the signing state in %s (%s): after a restart, replays of the "
                            "last minute would be accepted", self.name, self._memory.path, exc)

    def _refuse(self, _parser, _msg_id) -> bool:
        """pymavlink asks whether to accept a packet that is unsigned or failed the check: never."""
        self._drop(self._sig_verdict or "unsigned")
        self._sig_verdict = None
        return False

    def signing_problem(self) -> str | None:
        """Why the vehicle may not be heard, if signing explains it: packets of it were refused,
        or it signs and we have no key."""
        refused = {r: self.dropped[r] for r in SIGNING_REASONS if self.dropped[r]}
        if refused:
            what = ", ".join(f"{n} {r}" for r, n in refused.items())
            hint = "is the signing key the vehicle's?" if self.signing else "does the vehicle sign without a key here?"
            return f"signing: packets refused ({what}): {hint}"
        if not self.signing and self.signed_seen:
            return "signing: the vehicle signs its packets but no signing key is set for it (signing_key_file)"
        return None

    # --- sending ------------------------------------------------------------------------
    def send(self, builder, *args) -> None:
        """Send ``conn.mav.<builder>_send(*args)`` under the link's lock."""
        with self._send_lock:
            signing = self.conn.mav.signing
            if signing.sign_outgoing:
                # pymavlink counts on from the time the link opened; on the wall clock instead, two
                # GCS processes on one vehicle (the daemon and a `gcs status`) stay in order on the
                # stream they share, and neither is refused as a replay
                signing.timestamp = max(signing.timestamp, signing_timestamp_now())
            getattr(self.conn.mav, builder + "_send")(*args)

    def offer_target(self, tag, builder, *args) -> None:
        """Leave a message for this link's sender thread and return at once; a newer one replaces
        one not yet sent (only the newest target matters). ``tag`` comes back in
        ``last_target_sent`` once it went out."""
        with self._target_lock:
            if self._target is not None:
                self.targets_replaced += 1
            else:
                self.pending_since = time.monotonic()
            self._target = (tag, builder, args)
        self._target_ready.set()

    def _send_targets(self) -> None:
        while not self._stop.is_set():
            if not self._target_ready.wait(0.2):
                continue
            with self._target_lock:
                item, self._target = self._target, None
                self._target_ready.clear()
                self.pending_since = None
            if item is None:
                continue
            tag, builder, args = item
            try:
                self.send(builder, *args)
            except (OSError, ValueError, AttributeError) as exc:  # a closed or reconnecting link
                log.debug("%s: target not sent: %s", self.name, exc)
                continue
            self.targets_sent += 1
            self.last_target_sent = (time.monotonic(), tag)

    def _beat(self) -> None:
        while not self._stop.is_set():
            try:
                self.send("heartbeat", mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
                self.send("timesync", 0, time.monotonic_ns())  # the vehicle echoes it: the round trip
                if not self.lost:
                    self.request_missing_streams()
            except (OSError, ValueError) as exc:  # a closed socket or port
                log.debug("%s: heartbeat not sent: %s", self.name, exc)
            self._wake.wait(HEARTBEAT_PERIOD_S)
            self._wake.clear()

    def request_missing_streams(self) -> None:
        """Ask for every wanted message that has not arrived for three of its intervals."""
        now = time.monotonic()
        for kind, hz in STREAMS.items():
            age = now - self._seen.get(kind, -1e9)
            if age * self.clock_rate > 3.0 / hz + 0.5:
                msg_id = getattr(mav, f"MAVLINK_MSG_ID_{kind}")
                self.send("command_long", self.sysid, AUTOPILOT_COMPID, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz,
                          0, 0, 0, 0, 0)

    def _tcp_write(self, buf) -> None:
        """Whatever the TCP socket takes now; nothing while it is being dialled again (the vehicle
        is then lost anyway, and a heartbeat or target that waited would be stale)."""
        sock = self.conn.port
        if sock is None:
            return
        try:
            sock.send(buf)
        except OSError:
            pass  # closed by the vehicle: the reader finds out and dials again

    def _udp_write(self, buf) -> None:
        peer = self.peer
        if peer is None:
            if not self.conn.broadcast:
                return  # udpin: nobody to talk to until the vehicle speaks
            peer = self.conn.destination_addr
        try:
            self.conn.port.sendto(buf, peer)
        except OSError:
            pass

    # --- the tlog -----------------------------------------------------------------------
    def _record(self, packet: bytes) -> None:
        if self._tlog is None:
            return
        with self._tlog_lock:
            if self._tlog is not None and not self._tlog.closed:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(packet))

    def _record_sent(self, msg) -> None:
        self._record(msg.get_msgbuf())

    # --- receiving ----------------------------------------------------------------------
    def _drop(self, reason: str) -> None:
        self.dropped[reason] += 1

    def _believe(self, msg) -> bool:
        """True for a packet of our own vehicle's autopilot (counts the others)."""
        if msg.get_srcSystem() != self.sysid:
            self._drop("system")
            return False
        if msg.get_srcComponent() != AUTOPILOT_COMPID and msg.get_type() not in OTHER_COMPONENTS_MAY_SEND:
            self._drop("component")
            return False
        return True

    def _deliver(self, msg) -> None:
        self._record(msg.get_msgbuf())
        self._cache(msg)
        with self._waiters_lock:
            for types, q in self._waiters:
                if msg.get_type() in types:
                    q.put(msg)

    def _read_udp(self) -> None:
        """Datagram by datagram: from another address than the vehicle's, dropped unparsed
        (unless it may be the vehicle come back: ``_may_move``)."""
        sock, parser = self.conn.port, self.conn.mav
        backoff = Backoff(*READ_RETRY_S)
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([sock], [], [], 0.2)
                if not ready:
                    continue
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                continue
            except (OSError, ValueError) as exc:  # a closed socket
                if self._stop.is_set():
                    return
                log.debug("%s: read error: %s", self.name, exc)
                self._stop.wait(backoff.next_s())
                continue
            backoff.reset()
            addr = (addr[0], addr[1])
            stranger = self.peer is not None and addr != self.peer
            if stranger and not self._may_move():
                self._drop("address")
                if self._peer_silent():  # the vehicle may be there: ``describe_state`` says why it is refused
                    self.strangers_refused += 1
                    self._stranger = addr
                continue
            # a datagram holds whole packets: nothing of another datagram is parsed with it
            parser.buf, parser.buf_index, parser.expected_length = bytearray(), 0, mav.HEADER_LEN_V1 + 2
            newest_before = self._newest_signed
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception as exc:  # robust parsing returns BAD_DATA; anything else is a broken datagram
                log.debug("%s: unparsable datagram: %s", self.name, exc)
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA" or not self._believe(msg):
                    continue
                if stranger and not self._moved_here(msg, addr, newest_before):
                    continue
                stranger = False
                self._note_signed(msg)
                if self.peer is None:  # udpin / broadcast: the vehicle's autopilot spoke first from here
                    self.peer = addr
                    self.conn.last_address = addr
                    log.info("%s: vehicle speaks from %s:%d", self.name, *addr)
                self._peer_heard = time.monotonic()
                self.strangers_refused = 0
                self.conn.post_message(msg)
                self._deliver(msg)
            if stranger:  # nothing in it was the vehicle come back
                self.strangers_refused += 1
                self._stranger = addr

    def _peer_silent(self) -> bool:
        heard = self._peer_heard
        return heard is None or time.monotonic() - heard >= REPEER_SILENT_S

    def _may_move(self) -> bool:
        """Whether a datagram from another address is worth checking as the vehicle come back:
        only where its address was learned (udpin, udpbcast; on udpout it is the one dialled),
        only with signing (see the module's docstring), only once its own address is silent."""
        return self._peer_learned and self.signing and self._peer_silent()

    def _moved_here(self, msg, addr, newest_before: int) -> bool:
        """The vehicle speaks from ``addr`` now if ``msg``, of its autopilot, passed the signature
        check and is newer than all accepted from the autopilot before; else the packet is
        dropped as from another address."""
        if (msg.get_srcComponent() != AUTOPILOT_COMPID or not msg.get_signed()
                or signing_timestamp_of(msg.get_msgbuf()) <= newest_before):
            self._drop("address")
            return False
        old, self.peer = self.peer, addr
        self.conn.last_address = addr
        self.peer_changes += 1
        log.warning("%s: the vehicle speaks from %s:%d now (it spoke from %s:%d; its packets are signed)",
                    self.name, *addr, *old)
        return True

    def _read(self) -> None:
        """Serial and ``tcpin``: pymavlink reads; an error (a device unplugged) is retried, backing off."""
        backoff = Backoff(*READ_RETRY_S)
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:  # a broken datagram or a closed socket
                if self._stop.is_set():
                    return
                log.debug("%s: read error: %s", self.name, exc)
                self._stop.wait(backoff.next_s())
                continue
            backoff.reset()
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self._take(msg)

    def _take(self, msg) -> None:
        if self._believe(msg):
            self._note_signed(msg)
            self._deliver(msg)

    def _read_tcp(self) -> None:
        """The TCP byte stream, read here (see the module's docstring): a connection that ends is
        closed and dialled again, the waits doubling up to TCP_REDIAL_S[1] until the vehicle
        sends again."""
        parser = self.conn.mav
        redial = Backoff(*TCP_REDIAL_S)
        while not self._stop.is_set():
            sock = self.conn.port
            if sock is None:
                if not self._tcp_dial():
                    self._stop.wait(redial.next_s())
                continue
            try:
                ready, _, _ = select.select([sock], [], [], 0.2)
                if not ready:
                    continue
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except (OSError, ValueError) as exc:  # reset by the vehicle, or closed by ``close``
                if self._stop.is_set():
                    return
                log.debug("%s: read error: %s", self.name, exc)
                data = b""
            if not data:
                self._tcp_hang_up()
                self._stop.wait(redial.next_s())  # a vehicle that accepts and closes at once is not dialled in a loop
                continue
            redial.reset()
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception as exc:  # robust parsing returns BAD_DATA; anything else is broken bytes
                log.debug("%s: unparsable bytes: %s", self.name, exc)
                continue
            for msg in msgs:
                if msg.get_type() != "BAD_DATA":
                    self.conn.post_message(msg)
                    self._take(msg)

    def _tcp_hang_up(self) -> None:
        sock, self.conn.port = self.conn.port, None
        if sock is not None:
            sock.close()
        parser = self.conn.mav  # a packet cut off by the hang-up is not glued to the next connection's bytes
        parser.buf, parser.buf_index, parser.expected_length = bytearray(), 0, mav.HEADER_LEN_V1 + 2
        log.info("%s: the TCP connection to %s ended; dialling again", self.name, self.url)

    def _tcp_dial(self) -> bool:
        try:
            sock = socket.create_connection(self.conn.destination_addr, timeout=TCP_CONNECT_TIMEOUT_S)
        except OSError as exc:
            log.debug("%s: cannot dial %s again: %s", self.name, self.url, exc)
            return False
        if self._stop.is_set():  # ``close`` gave up waiting for this thread: leave nothing open
            sock.close()
            return False
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn.port, self.conn.fd = sock, sock.fileno()
        log.info("%s: the TCP connection to %s is open again", self.name, self.url)
        return True

    def _note_signed(self, msg) -> None:
        header = getattr(msg, "_header", None)
        if header is not None and header.incompat_flags & mav.MAVLINK_IFLAG_SIGNED:
            self.signed_seen += 1
        if msg.get_signed() and msg.get_srcComponent() == AUTOPILOT_COMPID:  # verified with our key
            self._newest_signed = max(self._newest_signed, signing_timestamp_of(msg.get_msgbuf()))

    def _cache(self, msg) -> None:
        t = self.telemetry
        kind = msg.get_type()
        self._seen[kind] = time.monotonic()
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            boot_s = boot_ms / 1000.0
            if t.time_boot_s is not None and boot_s < t.time_boot_s - 1.0:
                t.reboots += 1  # its clock went back: the vehicle rebooted (and forgot our streams)
                self._rebooted_at = time.monotonic()
                self._sample_times.reset()
                for stream in STREAMS:
                    self._seen.pop(stream, None)
            t.time_boot_s = boot_s
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            appeared = self.lost
            t.last_heartbeat = time.monotonic()
            t.mode = msg.custom_mode
            t.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            t.system_status = msg.system_status
            if appeared:
                self._wake.set()  # it (re)appeared: ask for its telemetry now, not at the next beat
        elif kind == "GLOBAL_POSITION_INT" and (msg.lat, msg.lon) == (0, 0):
            pass  # ArduPilot's "no position yet" (before its EKF has one): not a position at 0 N 0 E
        elif kind == "GLOBAL_POSITION_INT":
            t.lat_deg, t.lon_deg, t.alt_rel_m = msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0
            t.vel_ne_m_s = (msg.vx / 100.0, msg.vy / 100.0)
            t.heading_deg = None if msg.hdg == 65535 else msg.hdg / 100.0
            t.position_at = self._sample_times.sampled_at(time.monotonic(), msg.time_boot_ms / 1000.0, self.clock_rate,
                                                          self.round_trips.one_way_s)
            t.fix = (t.lat_deg, t.lon_deg, *t.vel_ne_m_s, t.position_at)
            t._global_for_pairing = (msg.time_boot_ms, t.lat_deg, t.lon_deg, t.alt_rel_m, *t.vel_ne_m_s)
        elif kind == "LOCAL_POSITION_NED":
            g = t._global_for_pairing
            if g is not None and abs(msg.time_boot_ms - g[0]) <= PAIR_WITHIN_MS and (g[1], g[2]) != (0.0, 0.0):
                dt = (msg.time_boot_ms - g[0]) / 1000.0  # carry the local position back to the global fix's instant
                pair = (g[1], g[2], g[3], msg.x - msg.vx * dt, msg.y - msg.vy * dt, msg.z - msg.vz * dt)
                t.local_pairs = (t.local_pairs + [pair])[-20:]
            if t.boot_utc_s is not None:
                t.position_utc_s = t.boot_utc_s + msg.time_boot_ms / 1000.0
        elif kind == "TIMESYNC" and msg.tc1 != 0:  # the answer to one of ours (tc1 = 0 is the vehicle asking)
            self.round_trips.add(time.monotonic(), (time.monotonic_ns() - msg.ts1) / 1e9)
        elif kind == "MISSION_CURRENT":
            t.mission_seq = msg.seq
            total = getattr(msg, "total", UINT16_UNKNOWN)  # a MAVLink 2 extension: 0 from a sender without it
            t.mission_total = None if total == UINT16_UNKNOWN else total
        elif kind == "MISSION_ITEM_REACHED":
            t.last_reached = msg.seq
        elif kind == "SYSTEM_TIME" and msg.time_unix_usec:
            now = time.monotonic()
            t.vehicle_utc_s, t.vehicle_utc_at = msg.time_unix_usec / 1e6, now
            t.boot_utc_s = t.vehicle_utc_s - msg.time_boot_ms / 1000.0
            # the rate from the samples of the last CLOCK_RATE_WINDOW_S (a fixed count of samples
            # would span less than a second at 2 Hz sped up 10x, and the rate would never be known)
            self._utc_samples = [s for s in self._utc_samples if now - s[0] <= CLOCK_RATE_WINDOW_S][-400:]
            self._utc_samples.append((now, t.vehicle_utc_s))
            (a0, u0), (a1, u1) = self._utc_samples[0], self._utc_samples[-1]
            if a1 - a0 > 1.0:
                self.clock_rate = max(0.01, (u1 - u0) / (a1 - a0))
        elif kind == "GPS_RAW_INT":
            t.gps_fix, t.satellites = msg.fix_type, msg.satellites_visible
        elif kind == "EKF_STATUS_REPORT":
            t.ekf_flags = msg.flags
        elif kind == "SYS_STATUS":
            t.battery_pct, t.battery_v = msg.battery_remaining, msg.voltage_battery / 1000.0
            t.sensors_present, t.sensors_health = msg.onboard_control_sensors_present, msg.onboard_control_sensors_health
        elif kind == "STATUSTEXT":
            t.status_texts = (t.status_texts + [msg.text])[-20:]

    def subscribe(self, *types: str) -> queue.Queue:
        q: queue.Queue = queue.Queue()
        with self._waiters_lock:
            self._waiters.append((set(types), q))
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        with self._waiters_lock:
            self._waiters = [(t, x) for t, x in self._waiters if x is not q]

    def age_s(self, kind: str) -> float:
        """Real seconds since the last message of a kind (inf: never)."""
        seen = self._seen.get(kind)
        return math.inf if seen is None else time.monotonic() - seen

    @property
    def lost(self) -> bool:
        """The watchdog: no heartbeat for lost_after_s (or none yet)."""
        hb = self.telemetry.last_heartbeat
        return hb is None or time.monotonic() - hb > self.lost_after_s

    @property
    def state(self) -> LinkState:
        """The link's state now, from live traffic (see LinkState)."""
        hb = self.telemetry.last_heartbeat
        now = time.monotonic()
        if hb is None:
            return LinkState.WAITING
        if now - hb > self.lost_after_s:
            return LinkState.LOST
        if self._rebooted_at is not None and now - self._rebooted_at <= REBOOTED_SHOWN_S:
            return LinkState.REBOOTED
        return LinkState.CONNECTED

    def describe_state(self) -> str:
        """The state in words, for a status line: 'lost (no HEARTBEAT for 4.2 s)'."""
        state = self.state
        if state is LinkState.LOST:
            why = ""
            if self.strangers_refused and self._peer_silent() and self._stranger is not None:
                why = (f"; {self.strangers_refused} packets from {self._stranger[0]}:{self._stranger[1]} refused: "
                       + ("signed with another key, replayed or from another system" if self.signing else
                          "without signing a new address is not believed; restart the ground station if it is "
                          "the vehicle"))
            return f"lost (no HEARTBEAT for {self.age_s('HEARTBEAT'):.1f} s{why})"
        if state is LinkState.WAITING:
            why = self.signing_problem()
            return "waiting (no HEARTBEAT yet" + (f"; {why})" if why else ")")
        return state.value

    def wait_heartbeat(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.lost:
                return
            time.sleep(0.05)
        why = self.signing_problem()
        raise LinkError(self.name, self.url, f"no HEARTBEAT from system {self.sysid} within {timeout_s:g} s"
                                             + (f" ({why})" if why else ""))

    def vehicle_utc_now(self) -> float | None:
        return self.telemetry.vehicle_utc_now(self.clock_rate)

    @property
    def clock_rate_known(self) -> bool:
        """True once SYSTEM_TIME has been seen for more than a second (the rate is measured)."""
        samples = self._utc_samples
        return len(samples) >= 2 and samples[-1][0] - samples[0][0] > 1.0

    def close(self) -> None:
        """Stop the threads, save the signing state, close the socket (safe on a TCP link whose
        connection is gone) and the tlog."""
        self._stop.set()
        self._wake.set()
        self._target_ready.set()
        for t in self._threads:
            t.join(1.0)
        self._save_signing_state()
        self._close_conn()
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.close()
