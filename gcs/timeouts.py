"""Waits that more than one face of the ground station offers as a default (the CLI's options,
the daemon, the fleet's links), in a module that imports nothing, so that ``gcs --help`` stays
light."""

#: seconds a command waits for a vehicle's first HEARTBEAT before it names it unreachable
HEARTBEAT_TIMEOUT_S = 10.0
