"""``python -m sim``: simulated ArduCopters on loopback UDP, from a fleet file or in a row.

    python -m sim --fleet FLEET.toml [--speedup K] [--readiness S] [--gps-noise M]
                  [--slow NAME=FACTOR ...] [--fail-takeoff NAME ...] [--loss P] [--log-dir DIR]
    python -m sim --vehicles N --base-port P --home LAT,LON,ALT [--spacing M] ...

Runs until Ctrl-C (or SIGTERM); then writes the flight logs if --log-dir was given.
"""
from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
from dataclasses import replace

import pymap3d

from .clock import SimClock
from .errors import SimError
from .fleetfile import configs_for_fleet
from .link import Faults
from .server import SimServer
from .vehicle import VehicleConfig

DEFAULT_HOME = "47.397742,8.545594,488.0"


def spawn_configs(n: int, base_port: int, home: tuple[float, float, float], spacing_m: float = 2.0,
                  **kw) -> list[VehicleConfig]:
    """n vehicles in a row east of home, spacing_m apart, system ids 1..n, ports base_port + i."""
    out = []
    for i in range(n):
        lat, lon, _ = pymap3d.enu2geodetic(i * spacing_m, 0.0, 0.0, *home)
        out.append(VehicleConfig(i + 1, base_port + i if base_port else 0, float(lat), float(lon), home[2], **kw))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim", description="simulated ArduCopters on loopback UDP "
                                "(connect with udpout:127.0.0.1:PORT)")
    src = p.add_argument_group("which vehicles")
    src.add_argument("--fleet", metavar="FLEET.toml", help="one vehicle per [[uav]] of this fleet file, at its "
                     "start, with its sysid, on the port of its url (default: a row of --vehicles)")
    src.add_argument("--vehicles", type=int, default=None, help="without --fleet: how many (default 1)")
    src.add_argument("--base-port", type=int, default=14560,
                     help="without --fleet: vehicle i listens on UDP base-port + i (default %(default)s)")
    src.add_argument("--home", default=None, help=f"without --fleet: LAT,LON,ALT (degrees, degrees, metres AMSL) "
                     f"of the first vehicle (default {DEFAULT_HOME})")
    src.add_argument("--spacing", type=float, default=2.0,
                     help="without --fleet: metres between vehicles, eastwards (default %(default)s)")
    how = p.add_argument_group("how they behave")
    how.add_argument("--speedup", type=float, default=1.0,
                     help="vehicle seconds per real second (default %(default)s)")
    how.add_argument("--readiness", type=float, default=40.0,
                     help="vehicle seconds from boot until GPS and EKF let a vehicle arm (default %(default)s)")
    how.add_argument("--request-int", action="store_true",
                     help="ask for mission items with MISSION_REQUEST_INT, as PX4 (default: MISSION_REQUEST, "
                          "as ArduCopter)")
    how.add_argument("--gps-noise", type=float, default=0.0, metavar="M",
                     help="standard deviation of the noise on the reported position, metres (default %(default)s)")
    how.add_argument("--slow", action="append", default=[], metavar="NAME=FACTOR",
                     help="fleet vehicle NAME flies at FACTOR (0-1) of the commanded speed; repeatable "
                          "(default: none)")
    how.add_argument("--fail-takeoff", action="append", default=[], metavar="NAME",
                     help="fleet vehicle NAME accepts a takeoff but never climbs above 0.3 m; repeatable "
                          "(default: none)")
    how.add_argument("--stream-unasked", action="store_true",
                     help="stream telemetry from boot (default: only what the GCS asks for, as ArduCopter)")
    how.add_argument("--loss", type=float, default=0.0, metavar="P",
                     help="probability that a packet is lost, each way, on every link (default %(default)s)")
    how.add_argument("--seed", type=int, default=0, help="seed of every random choice (default %(default)s)")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="write the flight logs (vehicle<sysid>.jsonl) here on exit (default: none)")
    return p


def _home(text: str) -> tuple[float, float, float]:
    try:
        home = tuple(float(v) for v in text.split(","))
    except ValueError:
        home = ()
    if len(home) != 3 or not all(math.isfinite(v) for v in home) or abs(home[0]) > 90 or abs(home[1]) > 180:
        raise SimError(f"--home must be LAT,LON,ALT, got {text!r}")
    return home


def _per_name(configs: list[VehicleConfig], slow: list[str], fail: list[str]) -> list[VehicleConfig]:
    names = {c.name for c in configs}
    factors = {}
    for item in slow:
        name, _, value = item.partition("=")
        try:
            factor = float(value)
        except ValueError:
            factor = math.nan
        if not 0.0 < factor <= 1.0:
            raise SimError(f"--slow {item!r}: FACTOR must be a number in (0, 1]")
        factors[name] = factor
    for name in [*factors, *fail]:
        if name not in names:
            raise SimError(f"no vehicle named {name!r} in the fleet (known: {', '.join(sorted(names))})")
    return [replace(c, speed_factor=factors.get(c.name, c.speed_factor), fail_takeoff=c.name in fail or c.fail_takeoff)
            for c in configs]


def build(args) -> tuple[list[VehicleConfig], tuple[float, float, float, float]]:
    """The vehicles and the log origin the options ask for (SimError if they are wrong)."""
    options = dict(readiness_s=args.readiness, request_int=args.request_int, gps_noise_m=args.gps_noise,
                   stream_unasked=args.stream_unasked)
    if args.speedup <= 0 or args.readiness < 0 or args.gps_noise < 0 or not 0 <= args.loss < 1:
        raise SimError("--speedup must be > 0, --readiness and --gps-noise >= 0, --loss in [0, 1)")
    if args.fleet:
        if args.vehicles is not None or args.home is not None:
            raise SimError("--vehicles and --home are for a row of vehicles; a fleet file says where they are")
        configs, origin = configs_for_fleet(args.fleet, **options)
        return _per_name(configs, args.slow, args.fail_takeoff), origin
    if args.slow or args.fail_takeoff:
        raise SimError("--slow and --fail-takeoff name vehicles of a fleet file (--fleet)")
    home = _home(args.home or DEFAULT_HOME)
    n = 1 if args.vehicles is None else args.vehicles
    if n < 1:
        raise SimError(f"--vehicles must be >= 1, got {n}")
    return spawn_configs(n, args.base_port, home, args.spacing, **options), (*home, 0.0)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        configs, origin = build(args)
        faults = {c.sysid: Faults(loss=args.loss) for c in configs} if args.loss else None
        server = SimServer(configs, SimClock(args.speedup), faults, seed=args.seed, log_origin=origin).start()
    except (SimError, OSError) as exc:
        print(f"python -m sim: {exc}", file=sys.stderr)
        return 2
    for v in server.vehicles:
        c = v.cfg
        print(f"vehicle {c.name or c.sysid} (sysid {c.sysid}) on udpout:127.0.0.1:{c.port} "
              f"at {c.lat_deg:.7f}, {c.lon_deg:.7f}", flush=True)
    print(f"speed-up {args.speedup}x; Ctrl-C stops", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *a: done.set())
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    done.wait()
    server.stop()
    if args.log_dir:
        for path in server.write_logs(args.log_dir):
            print(f"wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
