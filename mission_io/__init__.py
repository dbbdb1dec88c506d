"""Timed paths to MAVLink missions in WGS84, and the files QGroundControl and MAVProxy read."""
from .errors import MissionFormatError
from .geo import GeoFrame
from .items import Mission, MissionItem

__all__ = ["GeoFrame", "Mission", "MissionItem", "MissionFormatError"]
