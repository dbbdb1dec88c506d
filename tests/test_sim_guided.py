"""GUIDED tracking of a streamed timed path, against what ArduCopter did (shared/ARDUCOPTER.md).

The path of the measurement: 6 m north at 1 m/s, 2 s wait, 5 m east at 1 m/s, 4 m south-east at
0.5 m/s. Four vehicles fly it at once at 5x, targets streamed at 10 Hz of vehicle time over
loopback: (1) instant velocity steps as position + velocity targets (GLOBAL_INT), (2) the same
path with 1 m/s^2 velocity ramps as position + velocity + acceleration targets (LOCAL_NED),
(3) position-only targets, (4) a stream that stops after 2 s. Errors come from the flight logs
(the true positions), against the path at the vehicle time of each log row.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pymap3d
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from .simtools import client, guided_takeoff, read_log_rows, request_streams, start_sim

pytestmark = [pytest.mark.slow, pytest.mark.flight]  # GUIDED tracking measured in real time

N, E = 1j, 1 + 0j
SE = (1 - 1j) / abs(1 - 1j)
LEGS = [(0.0, 6.0, N * 1.0), (6.0, 8.0, 0j), (8.0, 13.0, E * 1.0), (13.0, 21.0, SE * 0.5)]  # (t0, t1, velocity)
CORNER = 6j + 5  # the 45 deg turn, flown without stopping
END = CORNER + 4 * SE
POS_VEL, POS_VEL_ACC, POS_ONLY = 0x9C0, 0x800, 0x9F8  # the type masks of the measurement
SPEEDUP, RATE_HZ, ALT_M = 5.0, 10.0, 3.0
LOSS_AT_S = 2.0


class TimedPath:
    """Position, velocity, acceleration (east + 1j north) of pieces of constant acceleration."""

    def __init__(self, pieces):  # [(t0, accel)], starting at rest at 0
        self.t0 = [t for t, _ in pieces]
        self.acc = [a for _, a in pieces]
        self.p0, self.v0 = [0j], [0j]
        for k in range(1, len(pieces)):
            dt = self.t0[k] - self.t0[k - 1]
            self.p0.append(self.p0[-1] + self.v0[-1] * dt + self.acc[k - 1] * dt * dt / 2)
            self.v0.append(self.v0[-1] + self.acc[k - 1] * dt)

    def __call__(self, t):
        if t < self.t0[0]:
            return 0j, 0j, 0j
        k = int(np.searchsorted(self.t0, t, side="right")) - 1
        dt = t - self.t0[k]
        return self.p0[k] + self.v0[k] * dt + self.acc[k] * dt * dt / 2, self.v0[k] + self.acc[k] * dt, self.acc[k]


def step_path(t):
    """The planner's path: velocity steps at the leg ends."""
    p = 0j
    for t0, t1, v in LEGS:
        if t <= t0:
            break
        p += v * (min(t, t1) - t0)
    return p, next((v for t0, t1, v in LEGS if t0 <= t < t1), 0j), 0j


def ramped_path(ramp_m_s2=1.0):
    """The same legs with each velocity change spread over |dv| / ramp, centred on its time,
    all shifted 0.5 s later so that the path starts from rest at 0."""
    changes, prev = [], 0j
    for t0, _, v in LEGS:
        changes.append((t0, v - prev))
        prev = v
    changes.append((LEGS[-1][1], -prev))
    pieces = []
    for tc, dv in changes:
        if abs(dv) > 0:
            half = abs(dv) / ramp_m_s2 / 2
            pieces += [(tc - half + 0.5, dv / (2 * half)), (tc + half + 0.5, 0j)]
    return TimedPath(pieces)


RAMPED = ramped_path()


def along(p, origin, direction):
    return ((p - origin) * np.conj(direction)).real


def dist_to_polyline(q, poly):
    a, b = poly[:-1], poly[1:]
    ab = b - a
    s = np.clip(((q[:, None] - a[None]) * np.conj(ab)[None]).real / np.maximum(abs(ab) ** 2, 1e-12)[None], 0, 1)
    return abs(q[:, None] - (a[None] + s * ab[None])).min(axis=1)


def send_target(c, sysid, home, kind, mask, p, v, a):
    """One target: GLOBAL_INT (relative altitude) or LOCAL_NED (from the EKF origin, its home)."""
    if kind == "local":
        c.mav.set_position_target_local_ned_send(0, sysid, 1, mav.MAV_FRAME_LOCAL_NED, mask, p.imag, p.real, -ALT_M,
                                                 v.imag, v.real, 0, a.imag, a.real, 0, 0, 0)
    else:
        lat, lon, _ = pymap3d.enu2geodetic(p.real, p.imag, 0.0, *home)
        c.mav.set_position_target_global_int_send(0, sysid, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                                                  int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), ALT_M,
                                                  v.imag, v.real, 0, a.imag, a.real, 0, 0, 0)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """Fly the four variants at once; (t_s since the start of the path, positions) per variant."""
    variants = {"steps": (step_path, POS_VEL, "global", None), "ramped": (RAMPED, POS_VEL_ACC, "local", None),
                "position": (step_path, POS_ONLY, "global", None), "loss": (step_path, POS_VEL, "global", LOSS_AT_S)}
    sim = start_sim(len(variants), speedup=SPEEDUP, readiness_s=0.5, spacing_m=30.0)
    try:
        clients = [client(port, streams_hz=None) for port in sim.ports]
        for c in clients:
            request_streams(c, 5.0, mav.MAV_DATA_STREAM_POSITION)
        for k, c in enumerate(clients):
            guided_takeoff(c, ALT_M, sysid=k + 1)
        homes = [(v.cfg.lat_deg, v.cfg.lon_deg, v.cfg.alt_amsl_m) for v in sim.vehicles]
        t0 = sim.clock.now()
        tick, sender_late_s = 0, 0.0
        while True:
            tau = tick / RATE_HZ
            if tau > 26.0:
                break
            while sim.clock.now() - t0 < tau:  # targets on the GCS's clock (here: the vehicles' own)
                time.sleep(0.001)
            sender_late_s = max(sender_late_s, sim.clock.now() - t0 - tau)  # this process held up
            for k, (path, mask, kind, stop_at) in enumerate(variants.values()):
                if stop_at is None or tau < stop_at:
                    send_target(clients[k], k + 1, homes[k], kind, mask, *path(tau))
            tick += 1
        out = {"sender_late_s": sender_late_s}
        logs = sim.write_logs(tmp_path_factory.mktemp("guided"))
        for k, (name, path) in enumerate(zip(variants, logs)):
            rows = [r for r in read_log_rows(path) if r["t_s"] >= t0]
            ts = np.array([r["t_s"] - t0 for r in rows])
            ps = np.array([complex(r["x_m"], r["y_m"]) for r in rows]) - k * 30.0  # from its own home
            out[name] = (ts, ps)
        return out
    finally:
        sim.stop()


def test_instant_steps_lag_at_starts_overshoot_stops_and_cut_the_corner_without_drift(flights):
    ts, ps = flights["steps"]
    planned = np.array([step_path(t)[0] for t in ts])
    north, east = (ts > 0) & (ts < 6), (ts > 8) & (ts < 13)
    lag_m = (along(planned, 0, N) - along(ps, 0, N))[north].max()  # at 1 m/s: metres = seconds
    overshoot_m = along(ps, 6j, N)[ts < 9].max()
    corner_m = dist_to_polyline(ps[(ts > 12) & (ts < 16)], np.array([0j, 6j, CORNER, END])).max()
    print(f"steps: lag {lag_m:.2f} s, overshoot {overshoot_m:.2f} m, corner {corner_m:.2f} m, "
          f"max error {abs(ps - planned).max():.2f} m")
    assert 0.35 <= lag_m <= 0.65  # ArduCopter: 0.5 s at each start from rest
    assert 0.45 <= overshoot_m <= 0.68  # ArduCopter: 0.53-0.56 m
    assert 0.25 <= corner_m <= 0.48  # ArduCopter: 0.36 m at the 45 deg corner
    assert abs(ps - planned).max() <= 0.7  # ArduCopter: 0.56 m
    # no timing drift: each leg's end is passed within 0.15 s of the plan
    for point, direction, t_plan in ((6j, N, 6.0), (CORNER, E, 13.0)):
        s = along(ps, point, direction)
        t_pass = ts[np.nonzero((s >= 0) & (ts > t_plan - 3))[0][0]]
        assert abs(t_pass - t_plan) <= 0.15, (point, t_pass)
    assert abs(along(planned[east], 6j, E) - along(ps[east], 6j, E))[-5:].max() < 0.1


def test_ramped_targets_with_acceleration_feed_forward_are_tracked_within_a_decimetre_or_so(flights):
    ts, ps = flights["ramped"]
    planned = np.array([RAMPED(t)[0] for t in ts])
    err = abs(ps - planned)
    cross = dist_to_polyline(ps, np.array([RAMPED(t)[0] for t in np.arange(0, 23, 0.01)]))
    print(f"ramped: max error {err.max():.3f} m, cross-track {cross.max():.3f} m "
          f"(targets sent up to {flights['sender_late_s']:.2f} s late)")
    assert err.max() <= 0.18, f"sent up to {flights['sender_late_s']:.2f} s late"  # ArduCopter: 0.14 m
    assert cross.max() <= 0.15  # ArduCopter: <= 0.10 m


def test_position_only_targets_are_followed_about_a_second_late(flights):
    ts, ps = flights["position"]
    plan_t = np.arange(0, 21, 0.01)
    plan_p = np.array([step_path(t)[0] for t in plan_t])
    moving = ((ts > 1.5) & (ts < 6)) | ((ts > 9.5) & (ts < 21))
    late = [t - plan_t[np.argmin(abs(plan_p - p))] for t, p in zip(ts[moving], ps[moving])]
    cross = dist_to_polyline(ps, np.array([0j, 6j, CORNER, END]))
    print(f"position only: {np.percentile(late, 5):.2f}-{np.percentile(late, 95):.2f} s late, "
          f"cross-track {cross.max():.2f} m")
    assert 0.9 <= np.median(late) <= 1.6  # ArduCopter: 1.1-1.5 s
    assert cross.max() <= 0.2  # ArduCopter: 0.14 m


def test_a_lost_stream_flies_on_for_guid_timeout_then_stops_with_an_overshoot(flights):
    ts, ps = flights["loss"]
    last_target_m = (math.ceil(LOSS_AT_S * RATE_HZ) - 1) / RATE_HZ  # north, 1 m/s
    flown_on_m = ps.imag[-1] - last_target_m
    overshoot_m = ps.imag.max() - ps.imag[-1]
    print(f"loss: flew on {flown_on_m:.2f} m, overshoot {overshoot_m:.2f} m")
    assert 2.9 <= flown_on_m <= 3.3  # ArduCopter: 3.1 m at 1 m/s (GUID_TIMEOUT 3 s)
    assert 0.35 <= overshoot_m <= 0.65  # ArduCopter: 0.5 m
    assert abs(ps.imag[-20:] - ps.imag[-1]).max() < 0.02  # and it stays stopped
