"""A built-in MAVLink vehicle simulator: multicopters that behave like ArduCopter over UDP."""
