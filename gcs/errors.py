"""The GCS's exceptions: each names the vehicle, its endpoint and what was waited for."""
from pymavlink.dialects.v20 import ardupilotmega as mav

MISSION_RESULTS = {v: k for k, v in vars(mav).items() if k.startswith("MAV_MISSION_") and isinstance(v, int)
                   and not k.startswith("MAV_MISSION_TYPE") and not k.endswith("ENUM_END")}
COMMAND_RESULTS = {v: k for k, v in vars(mav).items() if k.startswith("MAV_RESULT_") and isinstance(v, int)
                   and not k.endswith("ENUM_END")}


class GcsError(Exception):
    """Base of the GCS's errors. ``vehicles`` names the vehicles the error is about (the daemon
    reports them beside the message; nothing reads them back out of the text)."""

    def __init__(self, *args, vehicles=()):
        super().__init__(*args)
        self.vehicles = tuple(vehicles)


class LinkError(GcsError):
    """A vehicle did not answer (or the link could not be opened)."""

    def __init__(self, vehicle: str, url: str, what: str):
        self.vehicle, self.url = vehicle, url
        super().__init__(f"vehicle {vehicle!r} ({url}): {what}", vehicles=(vehicle,))


class MissionRejected(GcsError):
    """The vehicle refused the mission with a MAV_MISSION_RESULT."""

    def __init__(self, vehicle: str, url: str, result: int, operation: str, cause: str | None = None):
        self.vehicle, self.url, self.result, self.operation, self.cause = vehicle, url, result, operation, cause
        name = MISSION_RESULTS.get(result, f"result {result}")
        why = f" after it {cause}" if cause else ""
        super().__init__(f"vehicle {vehicle!r} ({url}): {operation} rejected{why}: {name}", vehicles=(vehicle,))


class CommandFailed(GcsError):
    def __init__(self, vehicle: str, url: str, command: str, result: int | None):
        name = "no answer" if result is None else COMMAND_RESULTS.get(result, f"result {result}")
        self.vehicle, self.url = vehicle, url
        super().__init__(f"vehicle {vehicle!r} ({url}): {command} failed: {name}", vehicles=(vehicle,))


class VerifyFailed(GcsError):
    def __init__(self, vehicle: str, url: str, detail: str):
        self.vehicle, self.url = vehicle, url
        super().__init__(f"vehicle {vehicle!r} ({url}): mission read back differs: {detail}", vehicles=(vehicle,))
