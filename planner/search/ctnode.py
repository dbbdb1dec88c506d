"""A node of the LRCG-HCBS constraint tree, its conflicts (eq. 34) and constraints (eq. 35), and the start slack of a UAV not planned yet: shared
by the search (``hcbs``) and its prioritised fallback (``prioritised``), in a module of their own
so that neither imports the other."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..graph.refine import GraphView
from ..solution import TimedPath
from .lowlevel import GraphPath

# a UAV not planned yet is taken to stand at its start this much longer than its current path
# does: it may well leave later once replanned, and one that cannot leave before an earlier UAV
# sweeps past its start would fail (measured on the bench scale family: fewer promotions). A
# shorter stand holds up less the UAVs planned earlier that pass its start (1 s: median
# cost/bound of 8 instances of 32 UAVs 1.383 against 1.437), but then 1 of 16 instances of 48
# UAVs found no plan in 20 s (2 s: 2.8 s): completeness first. (Measured before the free-space
# lattice; the prioritised fallback's first round now uses ``prioritised.FIRST_ROUND_SLACK_S``,
# and this slack from its second round on.)
START_SLACK_S = 2.0


@dataclass(frozen=True)
class Conflict:
    """Two UAVs closer than d_min over [t_from, t_to], and the base edges they were on (eq. 34)."""

    a: int
    b: int
    t_from: float
    t_to: float
    edges: tuple[int, ...]


@dataclass(frozen=True)
class Constraint:
    """UAV ``agent`` must keep d_min from this trajectory between t_from and t_to (eq. 35)."""

    agent: int
    t_s: np.ndarray
    xy_m: np.ndarray
    t_from: float
    t_to: float


@dataclass
class CTNode:
    view: GraphView
    constraints: tuple[Constraint, ...]
    paths: list[GraphPath]
    timed: list[TimedPath]
    conflicts: dict[tuple[int, int], Conflict]
    refined_at_expansion: bool = False

    @property
    def cost(self) -> float:
        return float(sum(p.arrival_s for p in self.timed))
