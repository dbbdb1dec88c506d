"""The planner's one exception family: every error names the input that was wrong."""


class PlannerError(Exception):
    """Base of every error the planner raises for bad input or an impossible task."""


class MapError(PlannerError):
    """A map file or array that cannot be used: names the file and the key or line."""

    def __init__(self, source: str, what: str, key: str | None = None):
        self.source = str(source)
        self.key = key
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        super().__init__(where + what)


class TaskError(PlannerError):
    """A task that cannot be planned: names the UAV, the field and the coordinate; ``uavs`` says
    which UAVs it is about (for whoever reports them beside the message)."""

    def __init__(self, message: str, uavs=()):
        super().__init__(message)
        self.uavs = tuple(uavs)


class PreparationStopped(PlannerError):
    """Map preparation (distance field, GVD, LRCG) was stopped because its ``should_stop()``
    said so, e.g. at a deadline: not bad input; ``stage`` names where it stopped."""

    def __init__(self, stage: str):
        self.stage = stage
        super().__init__(f"map preparation stopped while building {stage}")
