"""The paper's baselines (section 6): CBS, PBS and LNS on the occupancy grid, CBS-MP on PRMs.

Each ``plan_*(grid, task, config, deadline_s, field)`` returns a ``Solution`` judged by the same
``planner.verify`` as LRCG's. ``PLANNERS`` maps the report's names to them.
"""
from .cbs import plan_cbs
from .cbsmp import plan_cbs_mp
from .common import BaselineConfig
from .lns import plan_lns
from .pbs import plan_pbs

PLANNERS = {"pbs": plan_pbs, "lns": plan_lns, "cbs": plan_cbs, "cbs-mp": plan_cbs_mp}

__all__ = ["PLANNERS", "BaselineConfig", "plan_cbs", "plan_cbs_mp", "plan_lns", "plan_pbs"]
