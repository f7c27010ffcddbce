"""Reader of CARMEN laser logs (``ODOM`` and ``FLASER`` records) and of ``NAME.gt.tsv`` references.

Formats (metres, radians)::

    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp

In a raw log the FLASER poses are wheel odometry. The front laser covers 180°, beam 0 at -90°
(right of the heading); readings of 50 m or more are no-returns. Lines starting with ``#`` and
other record types are skipped; a malformed ODOM or FLASER line raises ValueError naming the
file, the line number and the problem. Files ending in ``.gz`` are read through gzip.
"""

from __future__ import annotations

import gzip
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon_env.slam.scan import ScanGeometry

__all__ = ["CarmenLog", "read_carmen_log", "carmen_scan_geometry", "read_reference_poses",
           "CARMEN_NO_RETURN_M"]

CARMEN_NO_RETURN_M = 50.0  # [m] readings >= this are no-returns


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """The laser scans and odometry of a CARMEN log.

    Attributes:
        path: the file read.
        ranges_m: ``(n_scans, n_beams)`` FLASER readings [m].
        laser_poses: ``(n_scans, 3)`` FLASER ``x y theta``.
        odom_poses: ``(n_scans, 3)`` FLASER ``odom_x odom_y odom_theta`` (dead reckoning at the scan).
        scan_times_s: ``(n_scans,)`` FLASER ipc timestamps [s].
        odom_records: ``(n_odom, 7)`` ODOM ``x y theta tv rv accel ipc_timestamp``.
    """

    path: Path
    ranges_m: np.ndarray
    laser_poses: np.ndarray
    odom_poses: np.ndarray
    scan_times_s: np.ndarray
    odom_records: np.ndarray

    @property
    def n_scans(self) -> int:
        return int(self.ranges_m.shape[0])

    @property
    def n_beams(self) -> int:
        return int(self.ranges_m.shape[1])

    def scan_geometry(self, max_range_m: float = CARMEN_NO_RETURN_M) -> ScanGeometry:
        return carmen_scan_geometry(self.n_beams, max_range_m)


def carmen_scan_geometry(n_beams: int, max_range_m: float = CARMEN_NO_RETURN_M) -> ScanGeometry:
    """Front laser of a CARMEN log: 180° field of view, beam 0 at -90°.

    An odd count spans -90°..+90° inclusive (361 beams: 0.5° apart); an even count is 180°/n apart
    from -90° (180 beams: 1° apart, last at +89°), as in the data sets' description.
    """
    if n_beams < 2:
        raise ValueError(f"a CARMEN scan needs at least 2 beams, got {n_beams}")
    step = math.pi / (n_beams - 1) if n_beams % 2 == 1 else math.pi / n_beams
    angles = -math.pi / 2.0 + step * np.arange(n_beams)
    return ScanGeometry(angles, max_range_m, 0.0)


def _open_text(path: Path):
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="ascii", errors="replace")
    return open(path, encoding="ascii", errors="replace")


def _floats(tokens: list[str], path: Path, lineno: int, record: str, what: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError as exc:
        raise ValueError(f"{path}:{lineno}: {record} has a non-numeric {what}: {exc}") from None
    if not all(math.isfinite(x) for x in values) and what != "range reading":
        raise ValueError(f"{path}:{lineno}: {record} has a non-finite {what}: {tokens}")
    return values


def _parse_flaser(tok: list[str], path: Path, lineno: int):
    if len(tok) < 2:
        raise ValueError(f"{path}:{lineno}: FLASER line has no reading count")
    try:
        n = int(tok[1])
    except ValueError:
        raise ValueError(f"{path}:{lineno}: FLASER reading count {tok[1]!r} is not an integer") from None
    if n < 1:
        raise ValueError(f"{path}:{lineno}: FLASER reading count must be >= 1, got {n}")
    need = 2 + n + 7  # readings, 6 pose values, ipc timestamp
    if len(tok) < need:
        raise ValueError(f"{path}:{lineno}: FLASER with {n} readings needs at least {need} fields "
                         f"(readings, x y theta odom_x odom_y odom_theta, timestamps), got {len(tok)}")
    ranges = _floats(tok[2:2 + n], path, lineno, "FLASER", "range reading")
    if any(math.isnan(r) for r in ranges):
        raise ValueError(f"{path}:{lineno}: FLASER has a NaN range reading")
    poses = _floats(tok[2 + n:2 + n + 6], path, lineno, "FLASER", "pose value")
    stamp = _floats(tok[2 + n + 6:2 + n + 7], path, lineno, "FLASER", "ipc timestamp")
    return ranges, poses, stamp[0]


def _parse_odom(tok: list[str], path: Path, lineno: int):
    if len(tok) < 8:
        raise ValueError(f"{path}:{lineno}: ODOM needs x y theta tv rv accel ipc_timestamp "
                         f"(at least 8 fields), got {len(tok)}")
    return _floats(tok[1:8], path, lineno, "ODOM", "field")


def read_carmen_log(path) -> CarmenLog:
    """Read the ODOM and FLASER records of a CARMEN log (plain or ``.gz``)."""
    path = Path(path)
    ranges: list[list[float]] = []
    laser: list[list[float]] = []
    odom_p: list[list[float]] = []
    stamps: list[float] = []
    odom: list[list[float]] = []
    n_beams = None
    with _open_text(path) as fh:
        for lineno, line in enumerate(fh, start=1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            if tok[0] == "FLASER":
                r, p, t = _parse_flaser(tok, path, lineno)
                if n_beams is None:
                    n_beams = len(r)
                elif len(r) != n_beams:
                    raise ValueError(f"{path}:{lineno}: FLASER has {len(r)} readings, earlier scans "
                                     f"have {n_beams}")
                ranges.append(r)
                laser.append(p[:3])
                odom_p.append(p[3:])
                stamps.append(t)
            elif tok[0] == "ODOM":
                odom.append(_parse_odom(tok, path, lineno))
    if not ranges:
        raise ValueError(f"{path}: no FLASER records")
    return CarmenLog(path, np.array(ranges, dtype=np.float64), np.array(laser, dtype=np.float64),
                     np.array(odom_p, dtype=np.float64), np.array(stamps, dtype=np.float64),
                     np.array(odom, dtype=np.float64).reshape(-1, 7))


def read_reference_poses(path) -> np.ndarray:
    """``(n, 3)`` reference poses ``x y theta`` of a ``NAME.gt.tsv`` file (rows ``index x y theta``,
    ``#`` comments). Raises ValueError naming the file and line for a malformed or out-of-order row."""
    path = Path(path)
    rows: list[list[float]] = []
    with open(path, encoding="ascii", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            if len(tok) < 4:
                raise ValueError(f"{path}:{lineno}: expected 'index x y theta', got {len(tok)} fields")
            vals = _floats(tok[:4], path, lineno, "reference row", "value")
            if int(vals[0]) != len(rows) or vals[0] != int(vals[0]):
                raise ValueError(f"{path}:{lineno}: expected index {len(rows)}, got {tok[0]!r}")
            rows.append(vals[1:4])
    if not rows:
        raise ValueError(f"{path}: no reference poses")
    return np.array(rows, dtype=np.float64)
