"""Printing benchmark tables and writing their JSON."""
from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np

from ..mapio import atomic_write_bytes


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
