"""Replanning in flight around a lost vehicle: the others fly on, from where they stand.

On one clock a lost vehicle (its link gone, out of GUIDED, stuck off its path) holds every other
vehicle for ever. Once the supervisor has held for a vehicle's trouble for ``[flight]
lost_after_s`` (``gcs.supervisor``, state VEHICLE_LOST), the flight lands the lost vehicle in
place if it still answers and plans the others anew with the fleet's own planner and judge:

- their starts are where telemetry has them now (the fleet is held: they are at rest);
- the lost vehicle is an obstacle: a disc round its last position, of radius d_min + the
  tracking margin + its uncertainty (last speed x the position's age + its braking distance)
  less the UAV radius, so that a survivor's centre keeps d_min from anywhere the lost one can
  be, with its own tracking error (the planner keeps the UAV radius and the obstacle margin
  from the disc). A choice: where a survivor stands closer than that, the disc is shrunk to
  leave it room to leave (said in the log); it never shrinks below the lost vehicle's radius;
- ``gcs.planning.plan_fleet`` plans, makes flyable, encodes and judges the new plan exactly as
  before take-off (plan, flyable trajectories, missions by ``planner.verify``); a plan that
  fails any of them is not flown, and the fleet lands in place instead;
- the survivors fly it on a new fleet clock from tau = 0 (their starts: where they stand).

Vehicles that end with ``rtl`` are replanned to ``land`` at their goals: their planned return
went home from the old start, and a new one from mid-flight is not planned here.
"""
from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from mission_io.fleet import Fleet
from planner.flyable import MotionLimits
from planner.maps.grid import OccupancyGrid

from .stop_safe import braking_distance_m

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class LostZone:
    """Where a lost vehicle may be: its last position and how far from it (metres, map frame)."""

    name: str
    xy: tuple[float, float]
    uncertainty_m: float


def lost_zone(name: str, xy, speed_m_s: float, age_s: float, limits: MotionLimits) -> LostZone:
    """A lost vehicle's zone: last position, grown by last speed x age + its braking distance."""
    reach = speed_m_s * max(age_s, 0.0) + float(braking_distance_m(speed_m_s, limits))
    return LostZone(name, (float(xy[0]), float(xy[1])), reach)


def zone_radius_m(zone: LostZone, d_min_m: float, margin_m: float, uav_radius_m: float,
                  obstacle_margin_m: float, survivors: dict[str, tuple[float, float]]) -> float:
    """The radius of the obstacle disc for ``zone`` (see the module docstring), shrunk where a
    survivor stands closer, never below the UAV radius."""
    wanted = d_min_m + margin_m + zone.uncertainty_m - uav_radius_m
    room = min((math.dist(zone.xy, xy) for xy in survivors.values()), default=math.inf)
    # a survivor's start must be free for a UAV of radius r + m_o, with a cell and a half to join the graph
    fits = room - (uav_radius_m + obstacle_margin_m) - 0.05
    radius = max(uav_radius_m, min(wanted, fits))
    if radius < wanted:
        log.warning("the zone round lost %s shrunk from %.2f to %.2f m: a vehicle stands %.2f m from it",
                    zone.name, wanted, radius, room)
    return radius


def grid_with_discs(grid: OccupancyGrid, discs: list[tuple[tuple[float, float], float]]) -> OccupancyGrid:
    """A copy of ``grid`` with every cell whose centre lies within a disc (centre, radius) occupied."""
    occ = grid.occupied.copy()
    rows, cols = np.indices(occ.shape)
    centres = grid.cell_to_xy(rows, cols)
    for (cx, cy), r in discs:
        occ |= np.hypot(centres[..., 0] - cx, centres[..., 1] - cy) <= r
    return OccupancyGrid(occ, grid.resolution_m, grid.origin_m, f"{grid.source} with lost vehicles")


def survivors_fleet(fleet: Fleet, survivors: dict[str, tuple[float, float]]) -> Fleet:
    """The fleet of the survivors only, each starting where it stands (``rtl`` ends in ``land``)."""
    vehicles = [dataclasses.replace(v, start=tuple(map(float, survivors[v.name])),
                                    end="land" if v.end == "rtl" else v.end)
                for v in fleet.vehicles if v.name in survivors]
    return dataclasses.replace(fleet, vehicles=vehicles)


#: room kept between the survivors' starts and the obstacle margin a replan keeps, for the planner to
#: give flyable trajectories that cut a corner more room (rounds of ``gcs.planning.plan_fleet``)
ROOM_TO_WIDEN_M = 0.04
#: a replan keeps at least this obstacle margin (metres beyond the UAV radius), or none is flown
MIN_OBSTACLE_MARGIN_M = 0.02


def replan(fleet: Fleet, grid: OccupancyGrid, survivors: dict[str, tuple[float, float]], zones: list[LostZone],
           margin_m: float, obstacle_margin_m: float, progress=None):
    """The verified plan (``gcs.planning.FleetPlan``) of the survivors from where they stand,
    round the lost vehicles' zones; raises ``GcsError`` if none is found or it does not verify.

    A choice: vehicles stopped mid-flight stand where their trajectories put them, often nearer a
    wall than any start of a plan made on the ground (their trajectories keep the obstacle margin
    less their tracking error), and the planner cannot give the new trajectories more room than
    their starts have. So the replan keeps the obstacle margin their starts leave room for (less
    ``ROOM_TO_WIDEN_M``), at most the fleet's, at least ``MIN_OBSTACLE_MARGIN_M``
    (``FleetPlan.obstacle_margin_m`` says which; the flight says so): the alternative is landing
    everyone where they are."""
    from mission_io.fleet import fleet_task

    from .errors import GcsError
    from .planning import endpoint_room, plan_fleet

    discs = [(z.xy, zone_radius_m(z, fleet.d_min_m, margin_m, fleet.uav_radius_m, obstacle_margin_m, survivors))
             for z in zones]
    # on cells half the size: the planner joins a start to its graph with 1.6 cells of clearance
    # to spare, which on the map's own cells is most of the room a vehicle stopped near a wall has
    marked = grid_with_discs(grid.upsampled(2), discs)
    fleet_s = survivors_fleet(fleet, survivors)
    fits = endpoint_room(marked, fleet_task(fleet_s)) - fleet.uav_radius_m - ROOM_TO_WIDEN_M
    m_o = min(obstacle_margin_m, fits)
    if m_o < MIN_OBSTACLE_MARGIN_M:
        raise GcsError(f"a vehicle stands too close to an obstacle to replan from ({fits + ROOM_TO_WIDEN_M:.3f} m "
                       f"of room beyond its radius)")
    tries = sorted({max(m, MIN_OBSTACLE_MARGIN_M) for m in (m_o, 0.6 * m_o, 0.35 * m_o)}, reverse=True)
    for k, m_try in enumerate(tries):
        if m_try < obstacle_margin_m:
            log.warning("replanning with an obstacle margin of %.3f m, not %.2f m: a vehicle stands near a wall",
                        m_try, obstacle_margin_m)
        planner = {**fleet.planner, "obstacle_margin_m": m_try}
        try:
            return plan_fleet(dataclasses.replace(fleet_s, planner=planner), grid=marked,
                              progress=progress)
        except GcsError as exc:
            # a smaller margin leaves more room to widen a cut corner (the starts bound the room)
            if "obstacle margin" not in str(exc) or k == len(tries) - 1:
                raise
            log.warning("replanning: %s", exc)
    raise AssertionError("unreachable")
