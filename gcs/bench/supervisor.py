"""``python -m gcs.bench supervisor``: how long one step of the flight supervisor takes.

Each fleet file is planned as ``gcs plan-and-upload`` plans it (``planning.plan_fleet``: the
flyable trajectories judged against the margins), then flown to the end on a stepped clock by
fake links (``stepped``) that put every vehicle a few centimetres off its trajectory. A step
reads every position, chooses the clock's rate, predicts the next second for separation and
obstacles and sends every target. The GCS steps 10 times per vehicle second, so at a speed-up K
a step has 100 / K ms of real time, shared with the link threads of the same process.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mission_io.fleet import load_fleet

from ..demo import DEMO_FLEET
from ..planning import plan_fleet
from ..supervisor import Supervisor, SupervisorState
from .stepped import FakeLink, SteppedClock

FLEETS = [DEMO_FLEET.with_name("scenario1_4uav_fleet.toml"), DEMO_FLEET]  # the demo's two
OFF_M = 0.03  # how far each vehicle is put off its trajectory (seeded, every step)


def step_times_ms(fleet_path: Path, max_steps: int = 2000) -> dict:
    """Plan the fleet, fly it to the end on a stepped clock, time every supervisor step."""
    fleet = load_fleet(fleet_path)
    fp = plan_fleet(fleet)
    fly = fp.flyable
    clock = SteppedClock()
    links = {name: FakeLink(name, k + 1, clock, fleet.geo) for k, name in enumerate(fly.paths)}
    sup = Supervisor(links, fly, fleet.geo, {v.name: v.alt_rel_m for v in fleet.vehicles}, fp.grid,
                     fp.task.d_min_m, fp.task.uav_radius_m, fp.margin_m, fleet.flight.target_rate_hz, clock=clock,
                     accel_lead_s=fleet.flight.accel_lead_s)
    step_s = 1.0 / fleet.flight.target_rate_hz
    rng = np.random.default_rng(len(links))
    times = []
    for _ in range(max_steps):
        tau, rate = sup.fleet_clock.tau_s, sup.fleet_clock.rate
        for name, link in links.items():
            p, v, _ = fly.paths[name].state(tau)
            link.be_at(p[0] + rng.uniform(-OFF_M, OFF_M, 2) / np.sqrt(2), v[0] * rate)
        clock.t += step_s
        t0 = time.perf_counter()
        snap = sup.step()
        times.append((time.perf_counter() - t0) * 1e3)
        if snap.state is SupervisorState.DONE:
            break
    t = np.array(times)
    return {"fleet": fleet_path.name, "vehicles": len(links), "steps": len(t), "step_ms": step_s * 1e3,
            "median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "max_ms": float(t.max()),
            "holds": len(sup.report.holds), "done": snap.state is SupervisorState.DONE}


def run(fleets: list[Path]) -> list[dict]:
    rows = []
    print("one supervisor step, each fleet planned as plan-and-upload plans it and flown on a stepped clock\n")
    print("| fleet | vehicles | steps | median ms | p95 ms | max ms | p95 share of a step at 1x | "
          "fastest speed-up (p95) | flown to the end |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in fleets:
        r = step_times_ms(path)
        rows.append(r)
        flown = ("yes" if r["done"] else "no") + (f", {r['holds']} holds" if r["holds"] else "")
        print(f"| {r['fleet']} | {r['vehicles']} | {r['steps']} | {r['median_ms']:.2f} | {r['p95_ms']:.2f} | "
              f"{r['max_ms']:.1f} | {r['p95_ms'] / r['step_ms']:.0%} | {r['step_ms'] / r['p95_ms']:.0f}x | {flown} |",
              flush=True)
    return rows
