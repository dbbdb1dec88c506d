"""Reading and writing maps: ROS map_server YAML + PGM/PNG, and Moving AI ``.map`` files."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..errors import MapError
from ..files import MAP_IMAGE_CAP_BYTES, TEXT_CAP_BYTES, UnreadableFile, read_capped
from ..files import atomic_write_bytes  # noqa: F401 (its old home; imported from here by older code)
from .grid import OccupancyGrid

ROS_REQUIRED_KEYS = ("image", "resolution", "origin")
MOVINGAI_FREE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")
MAX_MAP_PIXELS = 50_000_000  # a map image or grid larger than this is refused before decoding


def load_map(path, resolution_m: float | None = None) -> OccupancyGrid:
    """Load a map by its file name: ``.yaml``/``.yml`` (ROS) or ``.map`` (Moving AI).

    Moving AI maps carry no scale: ``resolution_m`` says how many metres one cell is.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return load_ros_map(path)
    if suffix == ".map":
        if resolution_m is None:
            raise MapError(path, "a Moving AI map needs a resolution in metres per cell", "resolution")
        return load_movingai_map(path, resolution_m)
    raise MapError(path, "unknown map format: expected a ROS .yaml or a Moving AI .map file")


def load_ros_map(yaml_path) -> OccupancyGrid:
    """Load a ROS map_server map (YAML + PGM/PNG), trinary, scale or raw mode.

    Cells between the free and occupied thresholds (unknown) count as obstacles, as do fully
    transparent pixels of an image with an alpha channel.
    """
    yaml_path = Path(yaml_path)
    h = _ros_header(yaml_path)
    import cv2  # OpenCV only to decode the image (``check_map_file`` reads no image)

    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # a broken image is our one-line error
    try:
        data = read_capped(h.image_path, MAP_IMAGE_CAP_BYTES, "map image")
    except UnreadableFile as exc:
        raise MapError(yaml_path, f"cannot read {h.image_path} ({exc.why})", "image") from None
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        image = None
    finally:
        cv2.utils.logging.setLogLevel(level)
    if image is None or image.ndim not in (2, 3) or image.size == 0:
        raise MapError(yaml_path, f"{h.image_path} is not an image OpenCV can read", "image")
    occupied = _occupancy_from_image(image, h.mode, h.negate, h.occ_th, h.free_th)
    return OccupancyGrid(occupied, h.resolution, (h.origin[0], h.origin[1]), str(yaml_path))


def check_map_file(path, resolution_m: float | None = None) -> None:
    """Raise the ``MapError`` that ``load_map`` would raise for a missing or malformed map file,
    as far as it can be told without decoding a ROS map's image (its YAML, and its image's
    header and size; a Moving AI map is read whole): a command checks its inputs with this at
    once, before it imports the planner."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        _ros_header(path)
    else:
        load_map(path, resolution_m)


@dataclass(frozen=True)
class _RosHeader:
    image_path: Path
    resolution: float
    origin: list
    mode: str
    negate: int
    occ_th: float
    free_th: float


def _ros_header(yaml_path: Path) -> _RosHeader:
    """A ROS map YAML read and checked, and its image's header (not its pixels)."""
    try:
        text = read_capped(yaml_path, TEXT_CAP_BYTES, "map file").decode("utf-8")
    except UnreadableFile as exc:
        raise MapError(yaml_path, f"cannot read the map file ({exc.why})") from None
    except UnicodeDecodeError:
        raise MapError(yaml_path, "not valid YAML: not UTF-8 text") from None
    try:
        meta = yaml.safe_load(text)
    except RecursionError:
        raise MapError(yaml_path, "not valid YAML: nested too deeply") from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f"line {line + 1}" if line is not None else None
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())  # one line
        raise MapError(yaml_path, f"not valid YAML: {problem}", where) from None
    if not isinstance(meta, dict):
        raise MapError(yaml_path, "a ROS map YAML must be a mapping of keys")
    for key in ROS_REQUIRED_KEYS:
        if key not in meta:
            raise MapError(yaml_path, "required key is missing", key)

    resolution = _number(meta, "resolution", yaml_path)
    if resolution <= 0:
        raise MapError(yaml_path, f"must be > 0, got {resolution}", "resolution")
    origin = meta["origin"]
    if not (isinstance(origin, (list, tuple)) and len(origin) in (2, 3)):
        raise MapError(yaml_path, f"must be [x, y, yaw], got {origin!r}", "origin")
    try:
        if any(isinstance(v, bool) for v in origin):
            raise TypeError
        origin = [float(v) for v in origin]
    except (TypeError, ValueError):
        raise MapError(yaml_path, f"must be numbers, got {origin!r}", "origin") from None
    if not all(math.isfinite(v) for v in origin):
        raise MapError(yaml_path, f"must be finite, got {origin!r}", "origin")
    if len(origin) == 3 and abs(origin[2]) > 1e-9:
        raise MapError(yaml_path, "a rotated map origin (yaw != 0) is not supported; put the rotation "
                       "in the fleet file's [geo] yaw_deg instead", "origin")
    negate = meta.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(yaml_path, f"must be 0 or 1, got {negate!r}", "negate")
    occ_th = _number(meta, "occupied_thresh", yaml_path, default=0.65)
    free_th = _number(meta, "free_thresh", yaml_path, default=0.196)
    if not (0.0 <= free_th < occ_th <= 1.0):
        raise MapError(yaml_path, f"need 0 <= free_thresh < occupied_thresh <= 1, got {free_th} and {occ_th}",
                       "occupied_thresh")
    mode = meta.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in ("trinary", "scale", "raw"):
        raise MapError(yaml_path, f"must be trinary, scale or raw, got {mode!r}", "mode")
    mode = mode.lower()
    if not isinstance(meta["image"], str) or not meta["image"].strip() or "\0" in meta["image"]:
        raise MapError(yaml_path, f"must be an image file name, got {meta['image']!r}", "image")
    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    try:
        head = read_capped(image_path, 4096, "map image", head_only=True)  # a FIFO or a device: one line
    except UnreadableFile as exc:
        what = "does not exist" if exc.why == "No such file or directory" else f"cannot be read ({exc.why})"
        raise MapError(yaml_path, f"image file {image_path} {what}", "image") from None
    width, height = _image_size(head, image_path, yaml_path)
    if width * height > MAX_MAP_PIXELS:
        raise MapError(yaml_path, f"{image_path} claims {width} x {height} pixels, more than the "
                                  f"{MAX_MAP_PIXELS} a map may have", "image")
    return _RosHeader(image_path, resolution, origin, mode, negate, occ_th, free_th)


def _image_size(head: bytes, image_path: Path, yaml_path: Path) -> tuple[int, int]:
    """Width and height from the image's first bytes, before decoding it (PNG, PNM, BMP)."""
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24 and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if head[:2] == b"BM" and len(head) >= 26:
        return abs(int.from_bytes(head[18:22], "little", signed=True)), \
            abs(int.from_bytes(head[22:26], "little", signed=True))
    if len(head) >= 2 and head[0:1] == b"P" and head[1:2] in b"123456":
        # magic, then width and height as decimal numbers between whitespace and # comments
        fields, k = [], 2
        while len(fields) < 2 and k < len(head):
            c = head[k:k + 1]
            if c == b"#":
                while k < len(head) and head[k:k + 1] not in b"\r\n":
                    k += 1
            elif c.isdigit():
                j = k
                while j < len(head) and head[j:j + 1].isdigit():
                    j += 1
                fields.append(int(head[k:j]))
                k = j
                continue
            elif not c.isspace():
                break
            k += 1
        if len(fields) == 2:
            return fields[0], fields[1]
    raise MapError(yaml_path, f"{image_path} is not an image: no PNG, PGM/PPM/PBM or BMP header", "image")


def _number(meta: dict, key: str, path: Path, default: float | None = None) -> float:
    value = meta.get(key, default)
    if isinstance(value, bool):
        raise MapError(path, f"must be a number, got {value!r}", key)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise MapError(path, f"must be a number, got {value!r}", key) from None
    if not math.isfinite(value):
        raise MapError(path, f"must be finite, got {value!r}", key)
    return value


def _occupancy_from_image(image: np.ndarray, mode: str, negate: int, occ_th: float, free_th: float) -> np.ndarray:
    alpha = None
    if image.ndim == 3:
        if image.shape[2] == 4:
            alpha = image[:, :, 3]
            image = image[:, :, :3]
        gray = image.astype(float).mean(axis=2)  # map_server averages the colour channels
    else:
        gray = image.astype(float)
    max_value = 65535.0 if image.dtype == np.uint16 else 255.0
    if mode == "raw":
        # the pixel value is the occupancy in percent; anything else (e.g. 255) is unknown
        occupied = ~(gray <= free_th * 100.0)
    else:
        p = gray / max_value if negate else (max_value - gray) / max_value
        occupied = ~(p < free_th)  # occupied, and unknown between the thresholds
    if alpha is not None:
        occupied |= alpha == 0
    return occupied


def load_movingai_map(path, resolution_m: float) -> OccupancyGrid:
    """Load a Moving AI benchmark ``.map`` (``type``, ``height``, ``width``, ``map`` header)."""
    path = Path(path)
    try:
        lines = read_capped(path, TEXT_CAP_BYTES, "map file").decode("utf-8").splitlines()
    except UnreadableFile as exc:
        raise MapError(path, f"cannot read the map file ({exc.why})") from None
    except UnicodeDecodeError:
        raise MapError(path, "not a Moving AI map: not text") from None
    header: dict[str, str] = {}
    n = 0
    while n < len(lines) and lines[n].strip().lower() != "map":
        parts = lines[n].split()
        if len(parts) != 2:
            raise MapError(path, f"expected 'key value' in the header, got {lines[n]!r}", f"line {n + 1}")
        header[parts[0].lower()] = parts[1]
        n += 1
    if n == len(lines):
        raise MapError(path, "no 'map' line ends the header", f"line {n}")
    for key in ("height", "width"):
        if key not in header or not header[key].isdigit() or int(header[key]) < 2:
            raise MapError(path, f"header needs a whole number >= 2, got {header.get(key)!r}", key)
    height, width = int(header["height"]), int(header["width"])
    if height * width > MAX_MAP_PIXELS:
        raise MapError(path, f"claims {width} x {height} cells, more than the {MAX_MAP_PIXELS} a map may have",
                       "height")
    rows = lines[n + 1:n + 1 + height]
    if len(rows) != height:
        raise MapError(path, f"expected {height} rows, found {len(rows)}", "height")
    rows = [row.rstrip("\r\n") for row in rows]
    text = "".join(rows)
    if len(text) == height * width and set(text) <= MOVINGAI_FREE | MOVINGAI_BLOCKED:
        # the usual case, in one pass (a Python loop per cell took a second on 2000 x 2000 maps)
        cells = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
        blocked = np.zeros(256, dtype=bool)
        blocked[[ord(ch) for ch in MOVINGAI_BLOCKED]] = True
        occupied = blocked[cells].reshape(height, width)
        return OccupancyGrid(occupied, float(resolution_m), (0.0, 0.0), str(path))
    for r, row in enumerate(rows):  # something is wrong: find the first bad row or cell
        if len(row) != width:
            raise MapError(path, f"expected {width} cells, found {len(row)}", f"line {n + 2 + r}")
        for c, ch in enumerate(row):
            if ch not in MOVINGAI_BLOCKED and ch not in MOVINGAI_FREE:
                raise MapError(path, f"unknown cell {ch!r} at column {c + 1}", f"line {n + 2 + r}")
    raise AssertionError("unreachable: every row has the width and known cells")


def save_ros_map(grid: OccupancyGrid, yaml_path, image_format: str = ".png") -> None:
    """Write a grid as a ROS map_server trinary map: ``NAME.yaml`` beside ``NAME.png`` (or .pgm)."""
    yaml_path = Path(yaml_path)
    pgm_path = yaml_path.with_suffix(image_format)
    import cv2

    image = np.where(grid.occupied, 0, 254).astype(np.uint8)
    ok, encoded = cv2.imencode(image_format, image)
    if not ok:
        raise MapError(pgm_path, "OpenCV could not encode the image")
    meta = {
        "image": pgm_path.name,
        "mode": "trinary",
        "resolution": grid.resolution_m,
        "origin": [grid.origin_m[0], grid.origin_m[1], 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    atomic_write_bytes(pgm_path, encoded.tobytes())
    atomic_write_bytes(yaml_path, yaml.safe_dump(meta, sort_keys=False).encode())
