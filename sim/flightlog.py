"""Reading flight logs back (JSON Lines, one per vehicle, written by ``SimServer.write_logs``).

What was flown is judged by the one verifier, ``planner.verify`` (see ``gcs.demo.judge_flight``):
the simulator only records its vehicles' true positions, all at the same simulated instants.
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
