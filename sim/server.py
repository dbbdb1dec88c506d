"""N simulated vehicles in one process, each on its own UDP port, on one clock.

One thread does everything in order, so vehicles never race each other: step the physics up to
the clock in fixed steps, read the sockets, send HEARTBEAT and the telemetry the GCS
asked for (at their rates on the vehicle's clock, as an autopilot schedules them, but at most
one message of a kind every 20 ms of real time), retry mission requests, flush the links.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import select
import threading
import time
from pathlib import Path

import numpy as np
import pymap3d

from mission_io.geo import GeoFrame

from .clock import SimClock
from .link import Faults, UdpLink
from .vehicle import Vehicle, VehicleConfig

log = logging.getLogger(__name__)
PHYSICS_DT_S = 0.02  # the position controller's step (ArduCopter runs at 400 Hz; 50 Hz keeps its shape)


class SimServer:
    """Vehicles, their links and the loop that runs them (``start()`` / ``stop()``)."""

    def __init__(self, configs: list[VehicleConfig], clock: SimClock | None = None,
                 faults: dict[int, Faults] | None = None, seed: int = 0,
                 log_origin: tuple[float, float, float, float] | None = None):
        self.clock = clock or SimClock()
        self.vehicles: list[Vehicle] = []
        self.links: list[UdpLink] = []
        for k, cfg in enumerate(configs):
            try:
                link = UdpLink(cfg.port, (faults or {}).get(cfg.sysid), seed + k)
            except OSError as exc:
                for opened in self.links:
                    opened.close()
                raise OSError(exc.errno, f"vehicle {cfg.sysid}: cannot bind UDP 127.0.0.1:{cfg.port} "
                                         f"({exc.strerror})") from None
            cfg.port = link.port  # port 0 means: any free port
            v = Vehicle(cfg, self.clock, send=None, seed=seed * 1000 + k)
            v.send = self._sender(link, v)  # the vehicle's codec numbers and signs what it sends
            self.vehicles.append(v)
            self.links.append(link)
        self.log_origin = log_origin
        self._reboots: list[tuple[float, int]] = []  # (vehicle time, sysid), soonest first
        self._t_phys = self.clock.now()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @staticmethod
    def _sender(link: UdpLink, vehicle):
        def send(msg):
            link.send(msg.pack(vehicle.mav))
        return send

    @property
    def ports(self) -> list[int]:
        return [v.cfg.port for v in self.vehicles]

    def vehicle(self, sysid: int) -> Vehicle:
        return next(v for v in self.vehicles if v.cfg.sysid == sysid)

    def set_faults(self, sysid: int, faults: Faults) -> None:
        self.links[self.vehicles.index(self.vehicle(sysid))].faults = faults

    def silence(self, sysid: int, seconds: float = math.inf) -> None:
        """Start a link outage now: no packets either way for ``seconds`` of real time."""
        link = self.links[self.vehicles.index(self.vehicle(sysid))]
        now = time.monotonic()
        link.faults = dataclasses.replace(link.faults, outage=(now, now + seconds))

    def reboot(self, sysid: int) -> None:
        """Power-cycle a vehicle: its mission and state are lost."""
        with self._lock:
            self.vehicle(sysid).boot()

    def reboot_at(self, sysid: int, t_s: float) -> None:
        """Power-cycle a vehicle when the clock reaches t_s (vehicle seconds since the start)."""
        self.vehicle(sysid)  # StopIteration for an unknown system id, now rather than later
        with self._lock:
            self._reboots = sorted([*self._reboots, (float(t_s), sysid)])

    # --- the loop -------------------------------------------------------------------------
    def poll(self) -> None:
        """One pass of the loop (the thread calls this; tests with a stepped clock may too)."""
        with self._lock:
            # the physics first: messages that came in while this thread was held up are taken
            # now, not at the start of the hold-up, where the targets they carry would be moved
            # on by ArduCopter's forward integration for the whole hold-up and pull the vehicle ahead
            now = self.clock.now()
            while self._reboots and self._reboots[0][0] <= now:
                _, sysid = self._reboots.pop(0)
                log.info("vehicle %d: rebooting (scheduled)", sysid)
                self.vehicle(sysid).boot()
            while self._t_phys + PHYSICS_DT_S <= now:
                self._t_phys += PHYSICS_DT_S
                for v in self.vehicles:
                    v.step(PHYSICS_DT_S, self._t_phys)  # on physics time: the log's times match its positions
            for v, link in zip(self.vehicles, self.links):
                for data, addr in link.recv_from():
                    try:
                        msgs = v.mav.parse_buffer(data) or []
                    except Exception as exc:  # a corrupt datagram: a real vehicle drops it too
                        log.debug("vehicle %d: bad packet: %s", v.cfg.sysid, exc)
                        continue
                    for m in msgs:
                        if m.get_type() != "BAD_DATA":
                            if v.cfg.signing_key is not None:  # it signed with our key: from now on
                                link.peer, link.follow_sender = addr, False  # only who signs is answered
                            v.handle(m)
            real = time.monotonic()
            for v in self.vehicles:
                v.send_due_telemetry(real)
                v.store.tick()
            for link in self.links:
                link.flush()

    def _run(self) -> None:
        socks = [link.sock for link in self.links]
        while not self._stop.is_set():
            select.select(socks, [], [], 0.002)
            try:
                self.poll()
            except Exception:  # keep the vehicles alive; the error is logged
                log.exception("simulator loop error")

    def start(self) -> "SimServer":
        self._thread = threading.Thread(target=self._run, name="sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(5)
        for link in self.links:
            link.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # --- flight logs ----------------------------------------------------------------------
    def map_xy(self, lat, lon):
        """Map-frame position of points, for the log (mission_io.geo: the one map <-> WGS84 rule)."""
        if self.log_origin is None:
            nan = np.full(np.shape(lat), math.nan)
            return nan, nan
        xy = GeoFrame(*self.log_origin).to_map(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float))
        return xy[..., 0], xy[..., 1]

    def write_logs(self, directory) -> list[Path]:
        """One JSON Lines flight log per vehicle: ``vehicle<sysid>.jsonl`` (true positions)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        with self._lock:
            logs = [(v.cfg, list(v.log)) for v in self.vehicles]
        out = []
        for cfg, rows in logs:
            path = directory / f"vehicle{cfg.sysid}.jsonl"
            tmp = path.with_suffix(".jsonl.tmp")
            east, north = np.array([r[4] for r in rows]), np.array([r[5] for r in rows])
            # exactly, in one vectorised pymap3d call per vehicle
            lats, lons, _ = pymap3d.enu2geodetic(east, north, 0.0, cfg.lat_deg, cfg.lon_deg, cfg.alt_amsl_m)
            xs, ys = self.map_xy(lats, lons)
            with open(tmp, "w") as f:
                for k, (t, _lat, _lon, alt, _e, _n, mode, seq, armed) in enumerate(rows):
                    f.write(json.dumps({"t_s": t, "sysid": cfg.sysid, "lat_deg": float(lats[k]),
                                        "lon_deg": float(lons[k]), "alt_rel_m": round(alt, 4), "x_m": float(xs[k]),
                                        "y_m": float(ys[k]), "mode": mode, "mission_seq": seq,
                                        "armed": armed}) + "\n")
            tmp.replace(path)
            out.append(path)
        return out
