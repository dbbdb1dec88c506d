"""``python -m gcs.bench upload``: upload + verify a 100-item mission to 1, 8 and 32 simulated
vehicles at 0 % and 20 % packet loss, beside MAVSDK's ``MissionRaw.upload_mission`` on the same
simulator in the same run; ``--signed`` signs both ends (MAVLink 2 signing; MAVSDK then sits out:
it does not sign here). ``python -m gcs.bench supervisor``: the time of one step of the flight
supervisor on the demo's fleets (``supervisor``). ``python -m gcs.bench startup``: CPU and wall time
of process starts and whether numba compiled (``startup``). ``python -m gcs.bench stopsafe``: what
the stop-safe speeds cost (``stopsafe``)."""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import pymap3d

from mission_io.build import MissionOptions, build_mission
from mission_io.geo import GeoFrame
from planner.solution import TimedPath
from sim.clock import SimClock
from sim.link import Faults
from sim.server import SimServer
from sim.vehicle import VehicleConfig

from .. import protocol
from ..link import VehicleLink
from ..operations import parallel

HOME = (47.397742, 8.545594, 488.0)


def hundred_items() -> list:
    """A mission of exactly 100 items: home, takeoff, speed, 97 waypoints of a zig-zag."""
    pts = [[0.0, 0.0]] + [[(k % 2) * 3.0 + 0.01 * k, 1.0 * k] for k in range(1, 98)]
    t = [0.0]
    for a, b in zip(pts[:-1], pts[1:]):
        t.append(t[-1] + math.dist(a, b))
    m = build_mission(TimedPath("bench", np.array(t), np.array(pts)), GeoFrame(*HOME), MissionOptions())
    return m.items[:100]


#: the key of a --signed run (a benchmark's, not a secret)
BENCH_KEY = bytes(range(1, 33))


def start_sim(n: int, loss: float, seed: int, signing_key: bytes | None = None) -> SimServer:
    configs = []
    for i in range(n):
        lat, lon, _ = pymap3d.enu2geodetic(3.0 * i, 0.0, 0.0, *HOME)
        configs.append(VehicleConfig(i + 1, 0, float(lat), float(lon), HOME[2], readiness_s=0.5, upload_grace_s=0.2,
                                     signing_key=signing_key))
    faults = {c.sysid: Faults(loss=loss) for c in configs} if loss else None
    return SimServer(configs, SimClock(1.0), faults, seed=seed).start()


def ours(server: SimServer, items, signing_key: bytes | None = None) -> dict:
    links = {f"v{v.cfg.sysid}": VehicleLink(f"v{v.cfg.sysid}", f"udpout:127.0.0.1:{v.cfg.port}", v.cfg.sysid,
                                            signing_key=signing_key)
             for v in server.vehicles}
    try:
        parallel(lambda n: links[n].wait_heartbeat(20.0), list(links))
        time.sleep(0.6)  # past the vehicles' upload grace period
        t0 = time.monotonic()
        up = parallel(lambda n: protocol.upload(links[n], items), list(links))
        t_up = time.monotonic() - t0
        ver = parallel(lambda n: protocol.verify(links[n], items), list(links))
        t_all = time.monotonic() - t0
        ok = sum(up[n].ok and ver[n].ok for n in links)
        return {"upload_s": t_up, "upload_verify_s": t_all, "ok": ok}
    finally:
        for link in links.values():
            link.close()


def mavsdk_upload(server: SimServer, items) -> dict:
    try:
        from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe
        from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    except ImportError:
        return {"upload_s": None, "ok": 0}
    log_subscribe(lambda level, message, file, line: True)  # keep MAVSDK's debug log off the table
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        for v in server.vehicles:
            sdk.add_any_connection(f"udpout://127.0.0.1:{v.cfg.port}")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and sum(s.is_connected() for s in sdk.get_systems()) < len(server.vehicles):
            time.sleep(0.05)
        systems = [s for s in sdk.get_systems() if s.is_connected()]
        raw = [MissionItem(it.seq, it.frame, it.command, 1 if it.seq == 0 else 0, it.autocontinue, it.param1,
                           it.param2, it.param3, it.param4, it.x, it.y, it.z, 0) for it in items]
        import concurrent.futures as cf

        def one(system):
            try:
                MissionRaw(system).upload_mission(raw)
                return True
            except Exception:  # MAVSDK raises its own error types; count it as failed
                return False

        t0 = time.monotonic()
        with cf.ThreadPoolExecutor(max_workers=len(systems) or 1) as pool:
            ok = sum(pool.map(one, systems))
        return {"upload_s": time.monotonic() - t0, "ok": ok}
    finally:
        sdk.destroy()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m gcs.bench", description=__doc__)
    sub = p.add_subparsers(dest="which", required=True)
    u = sub.add_parser("upload", help="upload + verify a 100-item mission, ours beside MAVSDK",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    u.add_argument("--vehicles", default="1,8,32", help="fleet sizes to run, comma-separated")
    u.add_argument("--loss", default="0,0.2", help="packet loss probabilities (each way), comma-separated")
    u.add_argument("--signed", action="store_true", help="MAVLink 2 signing on both ends (no MAVSDK column)")
    u.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    sv = sub.add_parser("supervisor", help="the time of one flight-supervisor step on the demo's fleets")
    sv.add_argument("--fleet", type=Path, action="append", default=None,
                    help="a fleet.toml to plan and fly (repeatable; default: the demo's 4- and 8-UAV fleets)")
    sv.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    ss = sub.add_parser("stopsafe", help="what the stop-safe speeds cost on the demo's fleets")
    ss.add_argument("--fleet", type=Path, action="append", default=None,
                    help="a fleet.toml to plan (repeatable; default: the demo's 4- and 8-UAV fleets)")
    ss.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    st = sub.add_parser("startup", help="CPU and wall time of a process start, and whether numba compiled")
    st.add_argument("--repeats", type=int, default=3, help="fresh processes per command")
    st.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    args = p.parse_args(argv)
    if args.which == "startup":
        from .startup import main as startup

        return startup(args)
    if args.which == "stopsafe":
        from .stopsafe import run as stopsafe
        from .supervisor import FLEETS

        rows = stopsafe(args.fleet or FLEETS)
        if args.json:
            args.json.write_text(json.dumps({"benchmark": "stopsafe", "rows": rows}, indent=1))
        return 0
    if args.which == "supervisor":
        from .supervisor import FLEETS, run

        rows = run(args.fleet or FLEETS)
        if args.json:
            args.json.write_text(json.dumps({"benchmark": "supervisor", "rows": rows}, indent=1))
        return 0
    items = hundred_items()
    key = BENCH_KEY if args.signed else None
    rows = []
    print(f"upload of a {len(items)}-item mission (vehicle side: the built-in simulator, ArduCopter-like"
          f"{'; signed' if key else ''})\n")
    print("| vehicles | loss | ours: upload s | ours: upload + verify s | ok | MAVSDK upload s | MAVSDK ok | ours / MAVSDK (upload) |")
    print("|---|---|---|---|---|---|---|---|")
    for n in [int(x) for x in args.vehicles.split(",")]:
        for loss in [float(x) for x in args.loss.split(",")]:
            server = start_sim(n, loss, seed=n, signing_key=key)
            try:
                a = ours(server, items, key)
            finally:
                server.stop()
            b = {"upload_s": None, "ok": 0}
            if key is None:
                server = start_sim(n, loss, seed=n + 100)
                try:
                    b = mavsdk_upload(server, items)
                finally:
                    server.stop()
            ratio = a["upload_s"] / b["upload_s"] if b["upload_s"] else math.nan
            row = {"vehicles": n, "loss": loss, **{f"ours_{k}": v for k, v in a.items()},
                   **{f"mavsdk_{k}": v for k, v in b.items()}, "ratio": ratio}
            rows.append(row)
            mv = f"{b['upload_s']:.2f}" if b["upload_s"] is not None else "-"
            print(f"| {n} | {loss:.0%} | {a['upload_s']:.2f} | {a['upload_verify_s']:.2f} | {a['ok']}/{n} | {mv} | "
                  f"{b['ok']}/{n} | {ratio:.2f} |", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"benchmark": "upload", "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
