"""``python -m sim``: simulated ArduCopters on loopback UDP, from a fleet file or in a row.

    python -m sim --fleet FLEET.toml [--speedup K] [--readiness S] [--gps-noise M]
                  [--slow NAME=FACTOR ...] [--fail-takeoff NAME ...] [--log-dir DIR]
                  [--loss P] [--duplicate P] [--reorder P] [--latency S]
                  [--outage [WHO=]START,DURATION ...] [--reboot [WHO=]T ...] [--signing-key FILE]
    python -m sim --vehicles N --base-port P --home LAT,LON,ALT [--spacing M] ...

Runs until Ctrl-C (or SIGTERM); then writes the flight logs if --log-dir was given. WHO is a
fleet vehicle's name or a system id (without it: every vehicle); times are vehicle seconds
since the simulator started, as --readiness.
"""
from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, replace

import pymap3d

from .clock import SimClock
from .errors import SimError
from .fleetfile import configs_for_fleet, read_signing_key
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
    bad = p.add_argument_group("link faults and reboots")
    bad.add_argument("--loss", type=float, default=0.0, metavar="P",
                     help="probability that a packet is lost, each way, on every link (default %(default)s)")
    bad.add_argument("--duplicate", type=float, default=0.0, metavar="P",
                     help="probability that a packet arrives twice, each way (default %(default)s)")
    bad.add_argument("--reorder", type=float, default=0.0, metavar="P",
                     help="probability that a packet is held back behind the next one, each way "
                          "(default %(default)s)")
    bad.add_argument("--latency", type=float, default=0.0, metavar="S",
                     help="real seconds every packet is delayed, each way (default %(default)s)")
    bad.add_argument("--outage", action="append", default=[], metavar="[WHO=]START,DURATION",
                     help="no packets either way from vehicle second START for DURATION vehicle seconds, for "
                          "vehicle WHO (a name or system id) or every vehicle; repeatable, one outage per vehicle "
                          "(default: none)")
    bad.add_argument("--reboot", action="append", default=[], metavar="[WHO=]T",
                     help="power-cycle vehicle WHO (or every vehicle) at vehicle second T: its mission and "
                          "state are lost; repeatable (default: none)")
    how.add_argument("--signing-key", default=None, metavar="FILE",
                     help="sign with this MAVLink 2 key (32 bytes or 64 hex digits) and refuse unsigned packets, "
                          "on every vehicle without a signing_key_file of its own (default: no signing)")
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


@dataclass(frozen=True)
class Events:
    """--outage and --reboot, by system id: (start, duration) and reboot times, vehicle seconds."""

    outages: dict[int, list[tuple[float, float]]]
    reboots: dict[int, list[float]]


def _who(item: str, option: str, configs: list[VehicleConfig]) -> tuple[list[int], str]:
    """The system ids an option's [WHO=] names (every vehicle without one), and the rest."""
    who, sep, rest = item.rpartition("=")
    if not sep:
        return [c.sysid for c in configs], item
    for c in configs:
        if who in (c.name, str(c.sysid)) and who:
            return [c.sysid], rest
    known = ", ".join(c.name or str(c.sysid) for c in configs)
    raise SimError(f"{option} {item!r}: no vehicle {who!r} (known: {known})")


def _seconds(text: str, option: str, item: str, positive: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise SimError(f"{option} {item!r}: {text!r} must be a number of seconds "
                       f"{'> 0' if positive else '>= 0'}")
    return value


def events(args, configs: list[VehicleConfig]) -> Events:
    """The outages and reboots the options ask for (SimError naming the option if wrong)."""
    outages: dict[int, list] = {}
    reboots: dict[int, list] = {}
    for item in args.outage:
        sysids, rest = _who(item, "--outage", configs)
        start, sep, duration = rest.partition(",")
        if not sep:
            raise SimError(f"--outage {item!r}: must be [WHO=]START,DURATION (vehicle seconds)")
        span = (_seconds(start, "--outage", item), _seconds(duration, "--outage", item, positive=True))
        for sysid in sysids:
            outages.setdefault(sysid, []).append(span)
    for item in args.reboot:
        sysids, rest = _who(item, "--reboot", configs)
        t = _seconds(rest, "--reboot", item)
        for sysid in sysids:
            reboots.setdefault(sysid, []).append(t)
    for sysid, spans in outages.items():
        if len(spans) > 1:
            raise SimError(f"--outage: one outage per vehicle (system {sysid} has {len(spans)})")
    return Events(outages, reboots)


def link_faults(args, configs: list[VehicleConfig], ev: Events, clock: SimClock) -> dict[int, Faults] | None:
    """Each vehicle's link faults; outages from vehicle seconds on ``clock`` to real (monotonic) times."""
    if not (args.loss or args.duplicate or args.reorder or args.latency or ev.outages):
        return None
    out = {}
    for c in configs:
        outage = None
        if c.sysid in ev.outages:
            (start, duration), = ev.outages[c.sysid]
            t0 = time.monotonic() - clock.real_seconds(clock.now())
            outage = (t0 + clock.real_seconds(start), t0 + clock.real_seconds(start + duration))
        out[c.sysid] = Faults(loss=args.loss, duplicate=args.duplicate, reorder=args.reorder,
                              latency_s=args.latency, outage=outage)
    return out


def build(args) -> tuple[list[VehicleConfig], tuple[float, float, float, float]]:
    """The vehicles and the log origin the options ask for (SimError if they are wrong)."""
    options = dict(readiness_s=args.readiness, request_int=args.request_int, gps_noise_m=args.gps_noise,
                   stream_unasked=args.stream_unasked)
    if args.speedup <= 0 or args.readiness < 0 or args.gps_noise < 0 or not 0 <= args.loss < 1:
        raise SimError("--speedup must be > 0, --readiness and --gps-noise >= 0, --loss in [0, 1)")
    if not (0 <= args.duplicate <= 1 and 0 <= args.reorder <= 1) or not 0 <= args.latency <= 60:
        raise SimError("--duplicate and --reorder must be in [0, 1], --latency in [0, 60] seconds")
    if args.signing_key is not None:
        try:
            options["signing_key"] = read_signing_key(args.signing_key)
        except SimError as exc:
            raise SimError(f"--signing-key: {exc}") from None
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
        ev = events(args, configs)
        clock = SimClock(args.speedup)
        server = SimServer(configs, clock, link_faults(args, configs, ev, clock), seed=args.seed, log_origin=origin)
        for sysid, times in ev.reboots.items():
            for t in times:
                server.reboot_at(sysid, t)
        server.start()
    except (SimError, OSError) as exc:
        print(f"python -m sim: {exc}", file=sys.stderr)
        return 2
    for v in server.vehicles:
        c = v.cfg
        print(f"vehicle {c.name or c.sysid} (sysid {c.sysid}) on udpout:127.0.0.1:{c.port} "
              f"at {c.lat_deg:.7f}, {c.lon_deg:.7f}{', signing' if c.signing_key else ''}", flush=True)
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
