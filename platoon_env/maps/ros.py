"""ROS ``map_server`` maps: a YAML file plus an image (PGM read natively, PNG & co. via Pillow).

Reading follows ``map_server`` (ROS 1 ``image_loader.cpp``, Nav2 ``map_io``) exactly:

* the image's grey level (colour images: the mean of the colour channels, alpha ignored) is
  normalised to ``[0, 1]`` by the image's maximum value (255 for 8-bit images, 65535 for 16-bit
  ones, the header ``maxval`` for PGM);
* ``p = (255 − pixel) / 255`` if ``negate == 0`` else ``pixel / 255`` (shown for 8-bit);
* ``trinary`` (default) and ``scale`` modes: occupied if ``p > occupied_thresh``, free if
  ``p < free_thresh``; in between is unknown (``trinary``) or a graded cost 1..99 (``scale``);
* ``raw`` mode: the pixel value *is* the ROS cell value (0..100, 255 = unknown, ``negate`` ignored).

The image's top row is the largest y; rows are flipped so that row 0 of the
:class:`~platoon_env.maps.grid.OccupancyMap` is the bottom. ``origin`` is the map-frame pose of the
lower-left pixel. Rotated maps (non-zero origin yaw) are not supported.

:class:`OccupancyMap` is binary (+ unknown), so :func:`load_ros_map` reports ROS value 100 as
occupied, 0 as free, -1 as unknown; ``scale``-mode costs 1..99 count as unknown (blocked, like
unknown) and ``raw`` values are classified with ``occupied_thresh`` / ``free_thresh`` on
``value / 100``. :func:`ros_occupancy_values` gives the exact ROS ``int8`` values instead.

Every malformed input raises :class:`MapFormatError` (a ``ValueError``) naming the file, the field
and the offending value.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from platoon_env.config._validate import ConfigError
from platoon_env.maps.grid import OccupancyMap

__all__ = [
    "MapFormatError",
    "RosMapMeta",
    "load_ros_map",
    "read_pgm",
    "read_ros_map_meta",
    "ros_occupancy_values",
    "save_probability_map",
    "save_ros_map",
    "write_pgm",
]

PathLike = str | os.PathLike

# map_saver's grey levels and thresholds (ROS 1 map_saver, Nav2 map_saver defaults).
PIXEL_OCCUPIED = 0
PIXEL_FREE = 254
PIXEL_UNKNOWN = 205
SAVE_OCCUPIED_THRESH = 0.65
SAVE_FREE_THRESH = 0.196
_YAW_TOL = 1e-9  # [rad] |yaw| below this counts as zero
_MODES = ("trinary", "scale", "raw")
_PGM_SUFFIXES = (".pgm", ".pnm")


class MapFormatError(ConfigError):
    """A map YAML or image is malformed. The message names the file, the field and the value."""


@dataclass(frozen=True)
class RosMapMeta:
    """The validated fields of a map_server YAML file."""

    yaml_path: Path
    image_path: Path
    resolution_m: float
    origin_xy_m: tuple[float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str


# ---------------------------------------------------------------------------------- YAML
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _field_number(path: Path, doc: dict, key: str) -> float:
    v = doc[key]
    if not _is_number(v) or not math.isfinite(v):
        raise MapFormatError(f"{path}: field {key!r} must be a finite number, got {v!r}")
    return float(v)


def read_ros_map_meta(yaml_path: PathLike) -> RosMapMeta:
    """Parse and validate a map_server YAML file (the image is not read)."""
    path = Path(yaml_path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(f"{path}: map YAML file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"{path}: cannot read map YAML file: {exc}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapFormatError(f"{path}: invalid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise MapFormatError(f"{path}: a map YAML must be a mapping of fields, got {type(doc).__name__} "
                             f"{doc!r:.80}")
    for key in ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"):
        if key not in doc:
            raise MapFormatError(f"{path}: missing required field {key!r}")

    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"{path}: field 'image' must be a non-empty file name, got {image!r}")
    image_path = Path(image) if os.path.isabs(image) else path.parent / image

    res = _field_number(path, doc, "resolution")
    if res <= 0:
        raise MapFormatError(f"{path}: field 'resolution' must be > 0 [m/cell], got {doc['resolution']!r}")

    origin = doc["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) != 3
            or not all(_is_number(v) and math.isfinite(v) for v in origin)):
        raise MapFormatError(f"{path}: field 'origin' must be a list of 3 finite numbers [x, y, yaw], "
                             f"got {origin!r}")
    if abs(origin[2]) > _YAW_TOL:
        raise MapFormatError(f"{path}: field 'origin' has yaw {origin[2]!r} [rad]: rotated maps are not "
                             f"supported (only yaw 0); rotate the image instead")

    negate = doc["negate"]
    if isinstance(negate, bool):
        negate = int(negate)
    if not isinstance(negate, int) or negate not in (0, 1):
        raise MapFormatError(f"{path}: field 'negate' must be 0 or 1, got {doc['negate']!r}")

    occ_th = _field_number(path, doc, "occupied_thresh")
    free_th = _field_number(path, doc, "free_thresh")
    for key, v in (("occupied_thresh", occ_th), ("free_thresh", free_th)):
        if not 0.0 <= v <= 1.0:
            raise MapFormatError(f"{path}: field {key!r} must be in [0, 1], got {doc[key]!r}")
    if free_th >= occ_th:
        raise MapFormatError(f"{path}: field 'free_thresh' ({doc['free_thresh']!r}) must be smaller than "
                             f"'occupied_thresh' ({doc['occupied_thresh']!r})")

    mode = doc.get("mode", "trinary")
    if mode not in _MODES:
        raise MapFormatError(f"{path}: field 'mode' must be one of {_MODES}, got {mode!r}")
    return RosMapMeta(path, image_path, res, (float(origin[0]), float(origin[1])), bool(negate),
                      occ_th, free_th, mode)


# ---------------------------------------------------------------------------------- PGM
_WS = b" \t\n\r\v\f"


def _pgm_header(path: Path, data: bytes) -> tuple[bytes, list[int], int]:
    """Magic, [width, height, maxval] and the offset of the raster (after one whitespace byte)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise MapFormatError(f"{path}: field 'magic' of a PGM image must be 'P5' (binary) or 'P2' (ASCII), "
                             f"got {magic!r}")
    pos, values = 2, []
    for name in ("width", "height", "maxval"):
        while True:  # skip whitespace and comments (header only: a few bytes)
            while pos < len(data) and data[pos] in _WS:
                pos += 1
            if pos < len(data) and data[pos:pos + 1] == b"#":
                nl = data.find(b"\n", pos)
                pos = len(data) if nl < 0 else nl + 1
                continue
            break
        start = pos
        while pos < len(data) and data[pos] not in _WS and data[pos:pos + 1] != b"#":
            pos += 1
        tok = data[start:pos]
        if not tok:
            raise MapFormatError(f"{path}: truncated PGM header: field {name!r} is missing")
        if not tok.isdigit():
            raise MapFormatError(f"{path}: PGM header field {name!r} must be a positive integer, got "
                                 f"{tok.decode('latin-1')!r}")
        v = int(tok)
        hi = 65535 if name == "maxval" else 1 << 24
        if not 1 <= v <= hi:
            raise MapFormatError(f"{path}: PGM header field {name!r} must be in [1, {hi}], got {v}")
        values.append(v)
    if pos >= len(data):
        raise MapFormatError(f"{path}: PGM pixel data truncated: the file ends after header field 'maxval' "
                             f"{values[2]}")
    if data[pos] not in _WS:
        raise MapFormatError(f"{path}: PGM header must end with one whitespace byte after field 'maxval', "
                             f"got {data[pos:pos + 1]!r}")
    return magic, values, pos + 1


def read_pgm(path: PathLike) -> tuple[np.ndarray, int]:
    """Read a binary (P5, 8- or 16-bit big-endian) or ASCII (P2) PGM image.

    Returns ``(pixels, maxval)``: ``pixels`` is ``(H, W)`` uint16, **top row first** as stored.
    A P5 raster must have exactly ``W·H`` samples (trailing ASCII whitespace is tolerated).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MapFormatError(f"{path}: image file not found") from None
    except OSError as exc:
        raise MapFormatError(f"{path}: cannot read image file: {exc}") from None
    magic, (width, height, maxval), start = _pgm_header(path, data)
    n = width * height
    if magic == b"P5":
        bps = 1 if maxval < 256 else 2
        raster = data[start:]
        need = n * bps
        if len(raster) < need:
            raise MapFormatError(f"{path}: PGM pixel data truncated: header says width {width} × height "
                                 f"{height} × {bps} byte(s) = {need} bytes, file has {len(raster)}")
        if len(raster) > need and raster[need:].strip(_WS):
            raise MapFormatError(f"{path}: PGM size mismatch: header says width {width} × height {height} "
                                 f"({need} bytes) but {len(raster) - need} extra bytes follow")
        pix = np.frombuffer(raster, dtype=np.uint8 if bps == 1 else ">u2", count=n).astype(np.uint16)
    else:
        text = data[start:]
        if b"#" in text:  # tolerate comments in the raster of plain PGM
            text = b"\n".join(line.split(b"#", 1)[0] for line in text.split(b"\n"))
        tokens = np.array(text.split(), dtype=np.bytes_)
        if tokens.size != n:
            kind = "truncated" if tokens.size < n else "size mismatch"
            raise MapFormatError(f"{path}: PGM (P2) {kind}: header says width {width} × height {height} = "
                                 f"{n} samples, file has {tokens.size}")
        ok = np.char.isdigit(tokens)
        if not ok.all():
            bad = tokens[np.argmin(ok)].decode("latin-1")
            raise MapFormatError(f"{path}: PGM (P2) pixel value must be a non-negative integer, got {bad!r}")
        wide = tokens.astype(np.int64)
        if (wide > 65535).any():
            raise MapFormatError(f"{path}: PGM pixel value {int(wide.max())} exceeds maxval {maxval}")
        pix = wide.astype(np.uint16)
    if pix.size and int(pix.max()) > maxval:
        raise MapFormatError(f"{path}: PGM pixel value {int(pix.max())} exceeds header field 'maxval' "
                             f"{maxval}")
    return pix.reshape(height, width), maxval


def write_pgm(path: PathLike, pixels: np.ndarray, comment: str = "") -> None:
    """Write ``(H, W)`` uint8 ``pixels`` (top row first) as a binary P5 PGM with maxval 255."""
    pix = np.asarray(pixels)
    if pix.ndim != 2 or pix.dtype != np.uint8:
        raise MapFormatError(f"{path}: write_pgm needs a 2-D uint8 array, got {pix.dtype} shape {pix.shape}")
    h, w = pix.shape
    note = f"# {comment}\n".encode("ascii", "replace") if comment else b""
    head = b"P5\n" + note + f"{w} {h}\n255\n".encode()
    Path(path).write_bytes(head + np.ascontiguousarray(pix).tobytes())


def _read_pillow(yaml_path: Path, image_path: Path) -> tuple[np.ndarray, int, np.ndarray | None]:
    """Grey levels (H, W) float64 top row first, their maximum value and the fully transparent pixels
    (``None`` without alpha channel), via Pillow."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:
        raise MapFormatError(f"{yaml_path}: field 'image' is {image_path.name!r}: reading this image format "
                             f"needs Pillow (pip install pillow); PGM images are read without it") from None
    try:
        with Image.open(image_path) as img:
            img.load()
            mode = img.mode
            if mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
                mode = img.mode
            elif mode in ("1", "CMYK", "YCbCr", "LAB", "HSV"):
                img = img.convert("L")
                mode = "L"
            arr = np.asarray(img)
    except FileNotFoundError:
        raise MapFormatError(f"{yaml_path}: field 'image' file {str(image_path)!r} not found") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise MapFormatError(f"{yaml_path}: field 'image' file {str(image_path)!r} is not a readable image: "
                             f"{exc}") from None
    if mode.startswith("I;16") or mode == "I":
        maxval = 65535
    elif mode == "F":
        raise MapFormatError(f"{yaml_path}: field 'image' file {str(image_path)!r} has unsupported float "
                             f"pixels (mode 'F')")
    else:
        maxval = 255
    grey = arr.astype(np.float64)
    transparent = None
    if grey.ndim == 3:
        n_colour = {"LA": 1, "La": 1, "RGBA": 3, "RGBa": 3}.get(mode, grey.shape[2])
        if n_colour < grey.shape[2]:
            transparent = arr[:, :, -1] == 0
        grey = grey[:, :, :n_colour].mean(axis=2)
    return grey, maxval, transparent


def _read_image(meta: RosMapMeta) -> tuple[np.ndarray, int, np.ndarray | None]:
    """The grey levels ``(H, W)`` float64 (top row first), the image's maximum value and the fully
    transparent pixels (``None`` if the image has no alpha channel)."""
    img = meta.image_path
    if not img.is_file():
        raise MapFormatError(f"{meta.yaml_path}: field 'image' file {str(img)!r} not found")
    with img.open("rb") as fh:
        head = fh.read(2)
    netpbm = len(head) == 2 and head[:1] == b"P" and head[1:].isdigit()
    if img.suffix.lower() in _PGM_SUFFIXES or netpbm:
        try:
            pix, maxval = read_pgm(img)
        except MapFormatError as exc:
            raise MapFormatError(f"{meta.yaml_path}: field 'image': {exc}") from None
        return pix.astype(np.float64), maxval, None
    return _read_pillow(meta.yaml_path, img)


# ---------------------------------------------------------------------------------- decoding
def _values(meta: RosMapMeta, grey: np.ndarray, maxval: int, transparent: np.ndarray | None) -> np.ndarray:
    """ROS OccupancyGrid values int8 (−1 unknown, 0..100), image row order."""
    if meta.mode == "raw":
        v = grey.round().astype(np.int64)
        bad = ~((v <= 100) | (v == 255))
        if bad.any():
            raise MapFormatError(f"{meta.image_path}: in 'raw' mode pixel values must be 0..100 or 255 "
                                 f"(unknown), got {int(v[bad][0])}")
        return np.where(v == 255, -1, v).astype(np.int8)
    p = grey / maxval if meta.negate else (maxval - grey) / maxval
    out = np.full(grey.shape, -1, dtype=np.int8)
    out[p > meta.occupied_thresh] = 100
    out[p < meta.free_thresh] = 0
    if meta.mode == "scale":
        mid = (p <= meta.occupied_thresh) & (p >= meta.free_thresh)
        if transparent is not None:  # map_server: transparent in-between pixels stay unknown
            mid &= ~transparent
        ratio = (p[mid] - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh)
        out[mid] = (1 + 98 * ratio).astype(np.int8)
    return out


def ros_occupancy_values(yaml_path: PathLike) -> np.ndarray:
    """The exact ``nav_msgs/OccupancyGrid`` values map_server would publish: ``(H, W)`` int8,
    −1 unknown, 0 free … 100 occupied, **row 0 = bottom** (already flipped)."""
    meta = read_ros_map_meta(yaml_path)
    return np.flipud(_values(meta, *_read_image(meta)))


def load_ros_map(yaml_path: PathLike, name: str | None = None) -> OccupancyMap:
    """Load a map_server YAML (+ image) as an :class:`OccupancyMap` named ``name`` (default: the YAML
    file stem). ``unknown`` is ``None`` when the map has no unknown cells."""
    meta = read_ros_map_meta(yaml_path)
    values = np.flipud(_values(meta, *_read_image(meta)))
    if meta.mode == "raw":
        p = values.astype(np.float64) / 100.0
        occupied = (values >= 0) & (p > meta.occupied_thresh)
        free = (values >= 0) & (p < meta.free_thresh)
    else:
        occupied, free = values == 100, values == 0
    unknown = ~(occupied | free)
    return OccupancyMap(occupied, meta.resolution_m, meta.origin_xy_m, unknown if unknown.any() else None,
                        meta.yaml_path.stem if name is None else name)


# ---------------------------------------------------------------------------------- saving
def _image_target(yaml_path: PathLike, image_name: str | None) -> tuple[Path, Path, str]:
    ypath = Path(yaml_path)
    name = f"{ypath.stem}.pgm" if image_name is None else str(image_name)
    if not name or os.path.isabs(name):
        raise MapFormatError(f"{ypath}: image_name must be a relative file name, got {image_name!r}")
    img = ypath.parent / name
    img.parent.mkdir(parents=True, exist_ok=True)
    return ypath, img, Path(name).as_posix()


def _write_yaml(ypath: Path, image_rel: str, resolution_m: float, origin_xy_m: tuple[float, float],
                occupied_thresh: float, free_thresh: float) -> None:
    doc = {
        "image": image_rel,
        "mode": "trinary",
        "resolution": float(resolution_m),
        "origin": [float(origin_xy_m[0]), float(origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": occupied_thresh,
        "free_thresh": free_thresh,
    }
    ypath.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None), encoding="utf-8")


def save_ros_map(occ_map: OccupancyMap, yaml_path: PathLike, image_name: str | None = None) -> Path:
    """Write ``occ_map`` as map_saver does: a P5 PGM (0 occupied, 254 free, 205 unknown; occupied wins
    over unknown) next to ``yaml_path`` (default name ``<yaml stem>.pgm``) and the YAML (negate 0,
    occupied_thresh 0.65, free_thresh 0.196). :func:`load_ros_map` reads it back exactly.
    Returns the YAML path."""
    ypath, img, rel = _image_target(yaml_path, image_name)
    pix = np.full(occ_map.shape, PIXEL_FREE, dtype=np.uint8)
    if occ_map.unknown is not None:
        pix[occ_map.unknown] = PIXEL_UNKNOWN
    pix[occ_map.occupied] = PIXEL_OCCUPIED
    write_pgm(img, np.flipud(pix), f"platoon_env save_ros_map {occ_map.name}".strip())
    _write_yaml(ypath, rel, occ_map.resolution_m, occ_map.origin_xy_m, SAVE_OCCUPIED_THRESH, SAVE_FREE_THRESH)
    return ypath


def save_probability_map(prob: np.ndarray, resolution_m: float, origin_xy_m: tuple[float, float],
                         yaml_path: PathLike, image_name: str | None = None) -> Path:
    """Write an occupancy-probability grid as a map_server map.

    Args:
        prob: ``(H, W)`` float occupancy probabilities in ``[0, 1]``, row 0 = bottom (min y); 0.5 and
            NaN mean unknown.
        resolution_m: cell edge [m].
        origin_xy_m: map-frame position [m] of the lower-left corner of cell ``(0, 0)``.
        yaml_path: the YAML to write; the image goes next to it (default ``<yaml stem>.pgm``).

    Pixel = ``round((1 − p) · 255)``, nudged by one grey level where 8-bit rounding would move a
    probability across a threshold, so that map_server's trinary reading (negate 0,
    occupied_thresh 0.65, free_thresh 0.196) gives *exactly* occupied for ``p > 0.65``, free for
    ``p < 0.196`` and unknown otherwise. Returns the YAML path.
    """
    p = np.array(prob, dtype=np.float64)
    if p.ndim != 2 or p.size == 0:
        raise MapFormatError(f"{yaml_path}: save_probability_map prob must be a non-empty 2-D array, got "
                             f"shape {p.shape}")
    bad = ~np.isnan(p) & ~((p >= 0.0) & (p <= 1.0))
    if bad.any():
        raise MapFormatError(f"{yaml_path}: save_probability_map prob must be in [0, 1] or NaN, got "
                             f"{p[bad].flat[0]!r}")
    if not (_is_number(resolution_m) and math.isfinite(resolution_m) and resolution_m > 0):
        raise MapFormatError(f"{yaml_path}: save_probability_map resolution_m must be > 0, got "
                             f"{resolution_m!r}")
    ox, oy = (float(v) for v in origin_xy_m)
    if not (math.isfinite(ox) and math.isfinite(oy)):
        raise MapFormatError(f"{yaml_path}: save_probability_map origin_xy_m must be finite, got "
                             f"{origin_xy_m!r}")
    p = np.where(np.isnan(p), 0.5, p)
    pix = np.rint((1.0 - p) * 255.0).astype(np.int64)
    occ_th, free_th = SAVE_OCCUPIED_THRESH, SAVE_FREE_THRESH

    def read(px: np.ndarray) -> np.ndarray:  # exactly what load_ros_map computes
        return (255.0 - px) / 255.0

    pix = np.where((p > occ_th) & ~(read(pix) > occ_th), pix - 1, pix)
    pix = np.where((p <= occ_th) & (read(pix) > occ_th), pix + 1, pix)
    pix = np.where((p < free_th) & ~(read(pix) < free_th), pix + 1, pix)
    pix = np.where((p >= free_th) & (read(pix) < free_th), pix - 1, pix)
    pix = np.clip(pix, 0, 255).astype(np.uint8)
    ypath, img, rel = _image_target(yaml_path, image_name)
    write_pgm(img, np.flipud(pix), "platoon_env save_probability_map")
    _write_yaml(ypath, rel, float(resolution_m), (ox, oy), occ_th, free_th)
    return ypath
