"""The MAVLink 2 signing key file's format: 32 raw bytes, or 64 hexadecimal digits with white
space around them; a key of all zeros is MAVLink's "no signing" and refused. The one decoder of
it, for the ground station (``mission_io.fleet``) and the simulated vehicle (``sim.fleetfile``,
which may import this module: it needs no planner). Each reads the file its own way, under a cap."""
from __future__ import annotations

SIGNING_KEY_BYTES = 32


def decode_signing_key(data: bytes, path) -> bytes:
    """The key in a signing key file's bytes; ValueError naming the file says what is wrong."""
    key = data
    if len(data) != SIGNING_KEY_BYTES:
        text = data.strip()
        try:
            key = bytes.fromhex(text.decode("ascii")) if len(text) == 2 * SIGNING_KEY_BYTES else b""
        except (UnicodeDecodeError, ValueError):
            key = b""
    if len(key) != SIGNING_KEY_BYTES:
        raise ValueError(f"the signing key file {str(path)!r} must hold {SIGNING_KEY_BYTES} bytes or "
                         f"{2 * SIGNING_KEY_BYTES} hexadecimal digits, it holds {len(data)} bytes")
    if not any(key):
        raise ValueError(f"the signing key in {str(path)!r} is all zeros (MAVLink's way of saying: no signing)")
    return key
