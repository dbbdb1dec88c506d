"""``python -m sim --vehicles N --base-port P --home LAT,LON,ALT --speedup K``."""
from __future__ import annotations

import argparse
import logging
import math
import signal
import threading

import pymap3d

from .clock import SimClock
from .link import Faults
from .server import SimServer
from .vehicle import VehicleConfig


def spawn_configs(n: int, base_port: int, home: tuple[float, float, float], spacing_m: float = 2.0,
                  **kw) -> list[VehicleConfig]:
    """n vehicles in a row east of home, spacing_m apart, system ids 1..n, ports base_port + i."""
    out = []
    for i in range(n):
        lat, lon, _ = pymap3d.enu2geodetic(i * spacing_m, 0.0, 0.0, *home)
        out.append(VehicleConfig(i + 1, base_port + i if base_port else 0, float(lat), float(lon), home[2], **kw))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim", description="simulated ArduCopters on loopback UDP")
    p.add_argument("--vehicles", type=int, default=1)
    p.add_argument("--base-port", type=int, default=14560, help="vehicle i listens on base-port + i")
    p.add_argument("--home", default="47.397742,8.545594,488.0", help="LAT,LON,ALT of the first vehicle")
    p.add_argument("--spacing", type=float, default=2.0, help="metres between vehicles (eastwards)")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--readiness", type=float, default=40.0, help="vehicle seconds before a vehicle can arm")
    p.add_argument("--request-int", action="store_true", help="ask for items with MISSION_REQUEST_INT (PX4)")
    p.add_argument("--loss", type=float, default=0.0, help="packet loss probability on every link")
    p.add_argument("--log-dir", default=None, help="write flight logs here on exit")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        home = tuple(float(v) for v in args.home.split(","))
        if len(home) != 3 or not all(math.isfinite(v) for v in home) or abs(home[0]) > 90:
            raise ValueError
    except ValueError:
        p.error(f"--home must be LAT,LON,ALT, got {args.home!r}")
    configs = spawn_configs(args.vehicles, args.base_port, home, args.spacing, readiness_s=args.readiness,
                            request_int=args.request_int)
    faults = {c.sysid: Faults(loss=args.loss) for c in configs} if args.loss else None
    server = SimServer(configs, SimClock(args.speedup), faults, log_origin=(*home, 0.0)).start()
    print(f"{args.vehicles} vehicle(s) on 127.0.0.1 ports {server.ports[0]}-{server.ports[-1]} "
          f"(connect with udpout:127.0.0.1:PORT), speed-up {args.speedup}x; Ctrl-C stops")
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *a: done.set())
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    done.wait()
    server.stop()
    if args.log_dir:
        for path in server.write_logs(args.log_dir):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
