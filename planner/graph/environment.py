"""Everything the planner derives from one map and one UAV radius, with the time each stage took."""
from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import PreparationStopped
from ..maps.field import ClearanceField
from ..maps.grid import OccupancyGrid
from .gvd import GvdGraph, build_gvd
from .lrcg import LRCG

#: asked between (and inside) the preparation stages; True stops the build
ShouldStop = Callable[[], bool]


@dataclass
class Environment:
    """Map, distance field, GVD and the base LRCG, built once and shared by plans."""

    grid: OccupancyGrid
    field: ClearanceField
    gvd: GvdGraph
    lrcg: LRCG
    timings_s: dict[str, float] = field(default_factory=dict)

    @classmethod
    def build(cls, grid: OccupancyGrid, uav_radius_m: float, lam: float = 0.6,
              max_cell_m: float = 0.05, should_stop: ShouldStop | None = None) -> "Environment":
        """Inflate, compute r_M, the GVD and its graph, and the channels (paper section 4.1).

        ``should_stop()``, if given, is asked before each stage, every few dozen thinning
        sub-iterations and between LRCG channels (each wait is bounded by one compiled step:
        well under a second on a 2560 x 2560 fine grid); when it returns True the build raises
        ``PreparationStopped`` naming the stage. Without it, the build runs to the end.
        """
        def check(stage: str) -> None:
            if should_stop is not None and should_stop():
                raise PreparationStopped(stage)

        check("the distance field")
        t0 = time.perf_counter()
        f = ClearanceField(grid, uav_radius_m, max_cell_m)
        t1 = time.perf_counter()
        check("the GVD")
        gvd = build_gvd(f, should_stop=should_stop)
        t2 = time.perf_counter()
        check("the LRCG")
        lrcg = LRCG.from_gvd(gvd, f, lam, should_stop=should_stop)
        t3 = time.perf_counter()
        timings = {"distance_field_s": t1 - t0, "gvd_graph_s": t2 - t1, "gvd_thinning_s": gvd.thinning_s,
                   "lrcg_s": t3 - t2}
        return cls(grid, f, gvd, lrcg, timings)

    def sizes(self) -> dict[str, int]:
        return {
            "gvd_pixels": int(self.gvd.skeleton.sum()) if self.gvd.skeleton is not None else 0,
            "vertices": self.lrcg.n_vertices,
            "edges": len(self.lrcg.edges),
            "circles": self.lrcg.n_circles(),
        }


@functools.cache
def warm_up() -> float:
    """Load (or, in a fresh checkout, compile) the numba kernels of map preparation; returns
    the seconds it took. Call it before a deadline starts: the first build in a process
    otherwise pays for it (about 0.2 s from numba's cache, 10 s or more when nothing is
    cached yet). Later calls return at once.
    """
    t0 = time.perf_counter()
    occ = np.zeros((12, 12), dtype=bool)
    occ[4:8, 4:8] = True  # a block in a room: a loop around it, so every kernel runs
    Environment.build(OccupancyGrid(occ, 0.05), 0.0)
    return time.perf_counter() - t0
