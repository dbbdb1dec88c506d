"""The ground station: links to vehicles, the mission protocol, starting a fleet together, CLI."""
