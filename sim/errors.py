"""The simulator's exception type."""
from __future__ import annotations


class SimError(Exception):
    """Bad input to the simulator (a fleet file, a command-line option), with what was wrong."""


class FleetFileError(SimError):
    """A fleet file the simulator cannot spawn vehicles from: names the file and the key."""

    def __init__(self, source: str, key: str | None, message: str):
        self.source, self.key = source, key
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")
