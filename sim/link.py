"""A vehicle's UDP port on 127.0.0.1, with fault injection both ways.

The vehicle binds its port and answers whoever last sent to it (as ArduPilot SITL does with a
UDP server port), so a GCS connects with ``udpout:127.0.0.1:PORT``. A vehicle that signs does so
until a correctly signed packet arrives; from then on it answers only whoever last sent one
(the server clears ``follow_sender`` and moves ``peer``), so a forger cannot divert its replies,
while a GCS with a wrong key still hears signed packets and can say that signing is the problem. Faults: packet loss,
duplication and reordering (probabilities), latency (seconds), an outage (no packets either
way between two real times). All random choices come from one seeded generator.

``setup_signing`` makes a vehicle's codec sign what it sends and refuse what is not signed with
its key (MAVLink 2 signing, as ArduPilot does once a key is set).
"""
from __future__ import annotations

import hashlib
import heapq
import itertools
import random
import socket
import time
from dataclasses import dataclass

#: MAVLink signing timestamps count 10 microseconds since 2015-01-01 (UNIX time 1420070400)
SIGNING_EPOCH_S = 1420070400
#: why a vehicle refused a packet when signing: no signature, a wrong one, an old timestamp
#: or a new stream when the table of streams is full
SIGNING_REFUSALS = ("unsigned", "signature", "replayed", "streams full")
#: ArduPilot keeps this many signing streams (link id, system, component) until it reboots and
#: ignores the packets of any further stream (MAVLINK_MAX_SIGNING_STREAMS; seen on SITL)
MAX_SIGNING_STREAMS = 16


def setup_signing(parser, key: bytes, refused: dict[str, int], link_id: int = 0,
                  max_streams: int = MAX_SIGNING_STREAMS) -> None:
    """Sign everything ``parser`` (a pymavlink MAVLink codec) packs and refuse every packet it
    parses that is unsigned, forged, replayed or of a stream beyond the first ``max_streams``,
    counting them in ``refused`` by reason. The signature is checked before the timestamp:
    pymavlink stores a packet's timestamp before it checks the signature, so a forged packet
    with a late timestamp would lock the GCS out."""
    sig = parser.signing
    sig.secret_key, sig.sign_outgoing, sig.link_id = key, True, link_id
    sig.timestamp = int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)
    verdict: list[str] = []
    check_timestamp = parser.check_signature

    def check_signature(msgbuf, src_system, src_component) -> bool:
        if hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            verdict.append("signature")
            return False
        stream = (msgbuf[-13], src_system, src_component)  # the signature's link id byte
        if stream not in sig.stream_timestamps and len(sig.stream_timestamps) >= max_streams:
            verdict.append("streams full")
            return False
        if not check_timestamp(msgbuf, src_system, src_component):
            verdict.append("replayed")
            return False
        return True

    def refuse(_parser, _msg_id) -> bool:
        reason = verdict.pop() if verdict else "unsigned"
        verdict.clear()
        refused[reason] = refused.get(reason, 0) + 1
        return False

    parser.check_signature = check_signature
    sig.allow_unsigned_callback = refuse


@dataclass
class Faults:
    loss: float = 0.0  # probability a packet is lost, each way
    duplicate: float = 0.0  # probability a packet arrives twice
    reorder: float = 0.0  # probability a packet is held back behind the next one
    latency_s: float = 0.0
    outage: tuple[float, float] | None = None  # (start, end) in time.monotonic() seconds

    def in_outage(self, now: float) -> bool:
        return self.outage is not None and self.outage[0] <= now < self.outage[1]


class UdpLink:
    """One socket; ``recv()`` returns datagrams from the GCS, ``send()`` answers it."""

    def __init__(self, port: int, faults: Faults | None = None, seed: int = 0, host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # no SO_REUSEADDR: with it, Linux lets a second socket bind a port already taken, and the
        # two share its datagrams (the likely cause of a CI failure: a GCS heard a heartbeat from
        # a simulator never started, on a port another test's vehicle had taken too). A port in
        # use is an error that names the vehicle (SimServer).
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.peer = None
        self.follow_sender = True  # every datagram's sender becomes the peer (else the server decides)
        self.faults = faults or Faults()
        self.rng = random.Random(seed)
        self._out: list = []  # (due, n, data): delayed packets
        self._in: list = []
        self._held_out = None
        self._tie = itertools.count()
        self.sent = self.received = self.dropped = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def _faulty(self, queue: list, data: bytes, now: float, held_attr: str) -> None:
        f = self.faults
        if f.in_outage(now) or self.rng.random() < f.loss:
            self.dropped += 1
            return
        copies = 2 if self.rng.random() < f.duplicate else 1
        for _ in range(copies):
            held = getattr(self, held_attr, None)
            if held is None and self.rng.random() < f.reorder:
                setattr(self, held_attr, data)  # goes out after the next packet
                continue
            heapq.heappush(queue, (now + f.latency_s, next(self._tie), data))
            if held is not None:
                heapq.heappush(queue, (now + f.latency_s, next(self._tie), held))
                setattr(self, held_attr, None)

    def send(self, data: bytes) -> None:
        self._faulty(self._out, data, time.monotonic(), "_held_out")

    def flush(self) -> None:
        now = time.monotonic()
        while self._out and self._out[0][0] <= now:
            _, _, data = heapq.heappop(self._out)
            if self.peer is not None:
                try:
                    self.sock.sendto(data, self.peer)
                    self.sent += 1
                except OSError:
                    pass

    def recv(self) -> list[bytes]:
        """Datagrams from the GCS that are due (after the faults)."""
        return [data for data, _ in self.recv_from()]

    def recv_from(self) -> list[tuple[bytes, tuple]]:
        """Datagrams that are due, each with the address it came from."""
        now = time.monotonic()
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if self.faults.in_outage(now):
                self.dropped += 1
                continue
            if self.follow_sender:
                self.peer = addr
            self._faulty(self._in, (data, addr), now, "_held_in")
        out = []
        while self._in and self._in[0][0] <= now:
            out.append(heapq.heappop(self._in)[2])
            self.received += 1
        return out

    def close(self) -> None:
        self.sock.close()
