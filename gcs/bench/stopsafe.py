"""``python -m gcs.bench stopsafe``: what stop-safe speeds cost (``gcs.stop_safe``).

Each fleet file is planned as ``gcs plan-and-upload`` plans it; for each GUID_TIMEOUT asked for
(0.5 s: the fleet file's default; 0.8 s: loopback, as the flight sets it; 1.4 s: 0.3 s of latency
each way) the rate cap is computed and reported: the CPU it took, how much of the plan it keeps
below full rate, the plan's length at the cap (without the clock's ramps) and its slowest rate.
"""
from __future__ import annotations

import time
from pathlib import Path

from mission_io.fleet import load_fleet
from planner.flyable import MotionLimits

from ..planning import plan_fleet
from ..stop_safe import stop_safe_rates
from .supervisor import FLEETS

GUID_TIMEOUTS_S = (0.5, 0.8, 1.4)


def run(fleets: list[Path], guid_timeouts_s=GUID_TIMEOUTS_S) -> list[dict]:
    rows = []
    print("| fleet | UAVs | GUID_TIMEOUT s | cap CPU s | plan s | below full rate s | at the cap s | slowest rate |")
    print("|---|---|---|---|---|---|---|---|")
    for path in fleets:
        fleet = load_fleet(path)
        fp = plan_fleet(fleet)
        limits = MotionLimits(fleet.flight.accel_m_s2, fleet.flight.jerk_m_s3)
        for t in guid_timeouts_s:
            cpu = time.process_time()
            rates = stop_safe_rates(fp.flyable, fp.grid, fp.task.uav_radius_m, fp.obstacle_margin_m, fp.task.d_min_m,
                                    fp.margin_m, t, limits)
            row = {"fleet": path.name, "uavs": len(fleet.vehicles), "guid_timeout_s": t,
                   "cpu_s": time.process_time() - cpu, "plan_s": fp.flyable.end_s, "capped_s": rates.capped_s,
                   "flown_s": rates.flown_s, "slowest": float(rates.cap.min())}
            rows.append(row)
            print(f"| {row['fleet']} | {row['uavs']} | {t:g} | {row['cpu_s']:.2f} | {row['plan_s']:.1f} | "
                  f"{row['capped_s']:.1f} | {row['flown_s']:.1f} | {row['slowest']:.2f} |", flush=True)
    return rows
