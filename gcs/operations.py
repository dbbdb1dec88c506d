"""Fleet operations: one link per vehicle, connect, upload and verify, the fleet's abort.

Flying a plan is ``gcs.flight`` (checks, arming, take-off, the supervisor on the fleet clock).
"""
from __future__ import annotations

import concurrent.futures as cf
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_io.fleet import Fleet, VehicleSpec
from mission_io.items import Mission

from . import protocol
from .errors import GcsError
from .link import COPTER_MODES, VehicleLink

log = logging.getLogger(__name__)
MODES = COPTER_MODES


@dataclass
class VehicleResult:
    name: str
    ok: bool
    error: str | None = None
    seconds: float = 0.0


def parallel(fn, names: list[str], max_workers: int = 32) -> dict[str, VehicleResult]:
    """Run fn(name) for every vehicle at once; errors are collected per vehicle, not raised."""
    out: dict[str, VehicleResult] = {}

    def run(name):
        t0 = time.monotonic()
        try:
            fn(name)
            return VehicleResult(name, True, None, time.monotonic() - t0)
        except GcsError as exc:
            return VehicleResult(name, False, str(exc), time.monotonic() - t0)

    with cf.ThreadPoolExecutor(max_workers=min(max_workers, max(1, len(names)))) as pool:
        for r in pool.map(run, names):
            out[r.name] = r
    return out


class FleetLinks:
    """One link per vehicle of a fleet (recording DIR/NAME.tlog of each when ``tlog_dir`` is given)."""

    def __init__(self, fleet: Fleet, tlog_dir=None):
        self.fleet = fleet
        self.tlog_dir = None if tlog_dir is None else Path(tlog_dir)
        self.links: dict[str, VehicleLink] = {}
        self.specs: dict[str, VehicleSpec] = {v.name: v for v in fleet.vehicles}

    def open(self, name: str) -> VehicleLink:
        """Open one vehicle's link (its tlog, its signing key) without waiting for it to speak;
        LinkError when the link cannot be opened."""
        spec = self.specs[name]
        tlog = None if self.tlog_dir is None else self.tlog_dir / f"{name}.tlog"
        link = VehicleLink(name, spec.url, spec.sysid, tlog_path=tlog, signing_key=spec.signing_key)
        self.links[name] = link
        return link

    def connect(self, heartbeat_timeout_s: float = 10.0) -> dict[str, VehicleResult]:
        def one(name):
            self.open(name).wait_heartbeat(heartbeat_timeout_s)
        return parallel(one, list(self.specs))

    def close(self) -> None:
        for link in self.links.values():
            link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- missions -----------------------------------------------------------------------
    def upload_and_verify(self, missions: dict[str, Mission], names=None, progress=None) -> dict[str, VehicleResult]:
        def one(name):
            link = self.links[name]
            items = missions[name].items
            protocol.upload(link, items, progress=(lambda k, n: progress(name, k, n)) if progress else None)
            protocol.verify(link, items)
        return parallel(one, names or list(missions))

    def upload_plan(self, plan, names=None, progress=None) -> dict[str, VehicleResult]:
        """Upload a fleet plan's missions, refused (GcsError) unless the verifier accepted them
        as encoded."""
        why = plan.missions_refusal()
        if why:
            raise GcsError(f"upload refused: {why}")
        return self.upload_and_verify(plan.missions, names, progress)

    def holds_mission(self, name: str, mission: Mission) -> str | None:
        """None if the vehicle holds the mission, else why not (e.g. after a reboot)."""
        try:
            return protocol.compare(mission.items, protocol.download(self.links[name]))
        except GcsError as exc:
            return str(exc)

    def abort(self) -> dict[str, VehicleResult]:
        """Without a flight in this process: every vehicle stops where it is (LOITER, which
        brakes within a metre) and lands in place; vehicles on the ground are disarmed."""
        def one(name):
            link = self.links[name]
            if not link.telemetry.armed:
                return
            if (link.telemetry.alt_rel_m or 0.0) <= 0.3:
                protocol.command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, name="disarm")
                return
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, MODES["LOITER"], name="set mode LOITER")
            deadline = time.monotonic() + 4.0
            while time.monotonic() < deadline:
                vn, ve = link.telemetry.vel_ne_m_s or (0.0, 0.0)
                if (vn * vn + ve * ve) ** 0.5 < 0.15:
                    break
                time.sleep(0.05)
            protocol.command(link, mav.MAV_CMD_DO_SET_MODE, 1, MODES["LAND"], name="set mode LAND")
        return parallel(one, list(self.links))
