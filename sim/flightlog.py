"""Reading flight logs back: the separation that was flown, and when each vehicle arrived.

All vehicles of one simulation are sampled at the same simulated instants, so between two
samples every pair moves linearly relative to each other and the closest approach inside the
interval has a closed form; the minimum is exact for the sampled (piecewise-linear) flights.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class FlightLog:
    sysid: int
    t_s: np.ndarray
    xy_m: np.ndarray  # map frame
    alt_rel_m: np.ndarray
    armed: np.ndarray


def read_log(path) -> FlightLog:
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    if not rows:
        raise ValueError(f"{path}: empty flight log")
    return FlightLog(int(rows[0]["sysid"]), np.array([r["t_s"] for r in rows]),
                     np.array([[r["x_m"], r["y_m"]] for r in rows]), np.array([r["alt_rel_m"] for r in rows]),
                     np.array([r["armed"] for r in rows]))


def min_separation(logs: list[FlightLog], airborne_m: float = 0.3):
    """(distance, time, sysid a, sysid b, midpoint) of the closest horizontal approach of any two
    vehicles while both were airborne (above ``airborne_m``)."""
    t = logs[0].t_s
    n = min(len(lg.t_s) for lg in logs)
    best = (np.inf, None, None, None, None)
    for i in range(len(logs)):
        for j in range(i + 1, len(logs)):
            a, b = logs[i], logs[j]
            d = a.xy_m[:n] - b.xy_m[:n]
            up = (a.alt_rel_m[:n] > airborne_m) & (b.alt_rel_m[:n] > airborne_m)
            d0, w = d[:-1], d[1:] - d[:-1]
            ww = np.einsum("ij,ij->i", w, w)
            s = np.clip(np.divide(-np.einsum("ij,ij->i", d0, w), ww, out=np.zeros_like(ww), where=ww > 0), 0, 1)
            dist = np.hypot(*(d0 + s[:, None] * w).T)
            dist[~(up[:-1] & up[1:])] = np.inf
            k = int(np.argmin(dist))
            if dist[k] < best[0]:
                tk = float(t[k] + s[k] * (t[k + 1] - t[k]))
                mid = (a.xy_m[k] + b.xy_m[k]) / 2
                best = (float(dist[k]), tk, a.sysid, b.sysid, (float(mid[0]), float(mid[1])))
    return best


def arrival_time(log: FlightLog, goal_xy, tol_m: float = 0.3) -> float | None:
    """The first time after which the vehicle stays within ``tol_m`` of its goal."""
    d = np.hypot(*(log.xy_m - np.asarray(goal_xy)).T)
    outside = np.nonzero(d > tol_m)[0]
    if len(outside) == 0:
        return float(log.t_s[0])
    k = outside[-1] + 1
    return float(log.t_s[k]) if k < len(log.t_s) else None
