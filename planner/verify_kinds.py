"""The kinds of violation the judge (``planner.verify``) reports, in a module that imports
nothing, so that the ground station's verdict code can name them without loading the judge."""
from __future__ import annotations

import enum


class ViolationKind(enum.StrEnum):
    """What a violation is about (a StrEnum: it prints, compares and serialises as its word)."""

    START = "start"
    GOAL = "goal"
    TIME = "time"
    SPEED = "speed"
    OBSTACLE = "obstacle"
    SEPARATION = "separation"
    PATHS = "paths"
    STATUS = "status"
