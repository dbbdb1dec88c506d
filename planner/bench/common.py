"""Printing benchmark tables and writing their JSON."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np

from ..files import atomic_write_bytes

#: the public maps (Moving AI MAPF benchmark, ROS map_server) that tests and benchmarks read and
#: the project does not ship: ``$LRCG_MAPS_DIR``, else ``../shared/maps`` beside the repository
MAPS_DIR_ENV = "LRCG_MAPS_DIR"
SHARED = Path(os.environ.get(MAPS_DIR_ENV) or Path(__file__).resolve().parents[2].parent / "shared" / "maps")


def machine() -> dict:
    import os

    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "numpy": np.__version__}


def print_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> None:
    """Print rows as a Markdown table: columns are (key, header, format)."""
    headers = [h for _, h, _ in columns]
    cells = [[("" if r.get(k) is None else format(r[k], f)) for k, _, f in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(headers)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for c in cells:
        print("| " + " | ".join(v.rjust(w) for v, w in zip(c, widths)) + " |")


def write_json(path: Path | None, name: str, rows: list[dict]) -> None:
    if path is None:
        return
    data = {"benchmark": name, "machine": machine(), "rows": rows}
    atomic_write_bytes(path, json.dumps(data, indent=1, default=float).encode())


def movingai_pairs(path: Path, grid, n: int, d_min: float) -> list[tuple]:
    """The first n start/goal pairs of a Moving AI map's ``-random-1.scen`` file, in metres,
    skipping pairs closer than 2 d_min to a pair already taken."""
    scen = path.with_name(path.stem + "-random-1.scen")
    pairs = []
    for line in scen.read_text().splitlines()[1:]:
        f = line.split("\t")
        s = ((int(f[4]) + 0.5) * grid.resolution_m, (grid.height - int(f[5]) - 0.5) * grid.resolution_m)
        g = ((int(f[6]) + 0.5) * grid.resolution_m, (grid.height - int(f[7]) - 0.5) * grid.resolution_m)
        used = [p for pair in pairs for p in pair]
        if all(np.hypot(s[0] - p[0], s[1] - p[1]) >= 2 * d_min and np.hypot(g[0] - p[0], g[1] - p[1]) >= 2 * d_min
               for p in used):
            pairs.append((s, g))
        if len(pairs) == n:
            break
    return pairs
