"""Reader of CARMEN laser logs (``ODOM`` and ``FLASER`` records) and of ``NAME.gt.tsv`` references.

Formats (metres, radians)::

    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp

In a raw log the FLASER poses are wheel odometry. The front laser covers 180°, beam 0 at -90°
(right of the heading) unless told otherwise (:meth:`CarmenLog.scan_geometry`).

**No-return code.** Each scanner reports "no return" as its own maximum code (50, about 51.1,
81.91, 32.767, ...). :func:`no_return_threshold` reads it off the log itself: the largest reading
``m`` of the whole log, and every reading at or above ``m - max(5 cm, 1 % of m)`` is a no-return
(the scanners' range resolution at their maximum; the code jitters by up to ~0.2 m on the
51.1 m scanners). A log without any no-return loses only the few returns that close to its
farthest one.

**Duration.** :func:`log_duration_s` estimates how long the robot took from the scans'
timestamps, robust to the ways they break: steps of zero (csail's stamps are truncated to two
values), a wrapped or reversed clock (infinite-corridor counts down from -0.4 s, then wraps to
4.3e9 s), single jumps (each step is capped at 10 x the median step). When fewer than half the
steps have a usable time, the duration is the odometry path length at ``CARMEN_NOMINAL_SPEED_MPS``
(1 m/s, more than the data sets' robots drive: a shorter duration, so a stricter speed test).
Lines starting with ``#`` and
other record types are skipped; a malformed ODOM or FLASER line raises ValueError naming the
file, the line number and the problem. Files ending in ``.gz`` are read through gzip; a truncated
or corrupt gzip file raises ValueError (one line, naming the file and the last line read).

**Implausible lines are skipped** (with one :class:`CarmenLogWarning` per file giving the count,
and listed in :attr:`CarmenLog.skipped_lines`): a FLASER line with a negative range reading, and
an ODOM or FLASER line whose odometry (or FLASER laser pose) is farther from the last accepted
line's than a robot can drive in the time between them::

    |Δxy| > (k + 1) · CARMEN_JUMP_FLOOR_M + CARMEN_MAX_SPEED_MPS · min(max(Δt, 0), (k + 1) · CARMEN_MAX_GAP_S)

with ``Δt`` the difference of the ipc timestamps and ``k`` the lines of that record type skipped
since the last accepted one (so one corrupt line does not make its good neighbours look far off).
5 m/s is several times what the robots of the public CARMEN data sets drive (at most ~1 m/s, 2.8 m/s
between two scans of edmonton with timestamp jitter); the 3 m floor covers logs whose timestamps are
all zero or repeated (freiburg-campus, csail: up to 1.66 m between scans with Δt = 0); ``Δt`` is
capped at 10 s so a corrupt or wrapped timestamp (infinite-corridor has a jump of 4.3e9 s) does not
lift the bound. On the nine logs of the shared data sets no line is skipped. A single corrupt value
(x = 1e4) is thus skipped instead of growing the SLAM map by kilometres; when more than
``CARMEN_MAX_CONSECUTIVE_SKIPS`` lines in a row are implausible (the odometry was reset, or the last
accepted line was the corrupt one) the log is rejected with ValueError.
"""

from __future__ import annotations

import gzip
import math
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon_env.slam.scan import ScanGeometry

__all__ = ["CarmenLog", "read_carmen_log", "carmen_scan_geometry", "read_reference_poses", "no_return_threshold",
           "log_duration_s", "CARMEN_NOMINAL_SPEED_MPS", "CARMEN_NO_RETURN_M", "CarmenLogWarning",
           "CARMEN_MAX_SPEED_MPS", "CARMEN_JUMP_FLOOR_M",
           "CARMEN_MAX_GAP_S", "CARMEN_MAX_CONSECUTIVE_SKIPS"]

CARMEN_NO_RETURN_M = 50.0  # [m] readings >= this are no-returns when nothing else is known
CARMEN_NOMINAL_SPEED_MPS = 1.0  # [m/s] speed a log without usable timestamps is timed at
CARMEN_MAX_SPEED_MPS = 5.0  # [m/s] fastest plausible robot between two records (see the module docstring)
CARMEN_JUMP_FLOOR_M = 3.0  # [m] jump always allowed between two records (logs with zero or repeated stamps)
CARMEN_MAX_GAP_S = 10.0  # [s] time between two records counted at most (corrupt or wrapped timestamps)
CARMEN_MAX_CONSECUTIVE_SKIPS = 10  # more implausible lines in a row: the log is rejected


class CarmenLogWarning(UserWarning):
    """Lines of a CARMEN log were skipped as implausible (the message gives the count)."""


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
        skipped_lines: ``(line number, reason)`` of the implausible lines left out (module docstring).
    """

    path: Path
    ranges_m: np.ndarray
    laser_poses: np.ndarray
    odom_poses: np.ndarray
    scan_times_s: np.ndarray
    odom_records: np.ndarray
    skipped_lines: tuple[tuple[int, str], ...] = ()  # (line number, why) of every skipped line

    @property
    def n_scans(self) -> int:
        return int(self.ranges_m.shape[0])

    @property
    def n_beams(self) -> int:
        return int(self.ranges_m.shape[1])

    def scan_geometry(self, max_range_m: float | None = None, fov_rad: float = math.pi) -> ScanGeometry:
        """The scanner: ``fov_rad`` wide, centred ahead; readings at or above ``max_range_m`` are
        no-returns (None: :func:`no_return_threshold` of this log)."""
        if max_range_m is None:
            max_range_m = no_return_threshold(self.ranges_m)
        return carmen_scan_geometry(self.n_beams, max_range_m, fov_rad)

    @property
    def duration_s(self) -> float:
        """:func:`log_duration_s` of this log [s]."""
        return log_duration_s(self.scan_times_s, self.odom_poses)[0]


def no_return_threshold(ranges_m) -> float:
    """The no-return threshold of a log's readings [m]: its largest reading ``m`` less
    ``max(0.05, 0.01 m)`` (module docstring)."""
    r = np.asarray(ranges_m, dtype=np.float64)
    r = r[np.isfinite(r)]
    if r.size == 0 or r.max() <= 0.0:
        return CARMEN_NO_RETURN_M
    m = float(r.max())
    return m - max(0.05, 0.01 * m)


def log_duration_s(times_s, odom_poses=None) -> tuple[float, str]:
    """``(duration [s], how)`` of a log from its scan timestamps (module docstring); ``how`` is
    ``"timestamps"`` or ``"odometry path at 1 m/s"``."""
    t = np.asarray(times_s, dtype=np.float64)
    if t.size >= 2:
        dt = np.abs(np.diff(t))
        good = np.isfinite(dt) & (dt > 0.0)
        if good.mean() >= 0.5:
            med = float(np.median(dt[good]))
            use = np.where(good, np.minimum(dt, 10.0 * med), med)
            return float(use.sum()), "timestamps"
    if odom_poses is None:
        return math.nan, "unknown"
    p = np.asarray(odom_poses, dtype=np.float64)
    path = float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum()) if p.shape[0] > 1 else 0.0
    return path / CARMEN_NOMINAL_SPEED_MPS, f"odometry path at {CARMEN_NOMINAL_SPEED_MPS:g} m/s"


def carmen_scan_geometry(n_beams: int, max_range_m: float = CARMEN_NO_RETURN_M,
                         fov_rad: float = math.pi) -> ScanGeometry:
    """Front laser of a CARMEN log: ``fov_rad`` (default 180°) field of view centred ahead, beam 0
    at ``-fov/2``.

    An odd count spans ``-fov/2 .. +fov/2`` inclusive (361 beams on 180°: 0.5° apart); an even count
    is ``fov/n`` apart from ``-fov/2`` (180 beams: 1° apart, last at +89°), as in the data sets'
    description.
    """
    if n_beams < 2:
        raise ValueError(f"a CARMEN scan needs at least 2 beams, got {n_beams}")
    if not (math.isfinite(fov_rad) and 0.0 < fov_rad <= 2.0 * math.pi):
        raise ValueError(f"the field of view must be in (0, 360] degrees, got {math.degrees(fov_rad)!r}")
    step = fov_rad / (n_beams - 1) if n_beams % 2 == 1 else fov_rad / n_beams
    angles = -fov_rad / 2.0 + step * np.arange(n_beams)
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


class _JumpCheck:
    """Odometry of one record stream against its last accepted record (module docstring)."""

    def __init__(self, path: Path, what: str) -> None:
        self.path = path
        self.what = what
        self.last_xy: list[tuple[float, float]] = []  # positions of the last accepted record
        self.last_stamp = 0.0
        self.last_line = 0
        self.skipped_since = 0  # records skipped since then

    def implausible(self, xy: list[tuple[str, float, float]], stamp: float) -> str | None:
        """Why the record is implausible (None: plausible). ``xy``: (name, x, y) of each position checked."""
        if not self.last_xy:
            return None
        k = self.skipped_since
        elapsed = stamp - self.last_stamp
        counted = min(max(elapsed, 0.0), (k + 1) * CARMEN_MAX_GAP_S)
        allowed = (k + 1) * CARMEN_JUMP_FLOOR_M + CARMEN_MAX_SPEED_MPS * counted
        for (name, x, y), (lx, ly) in zip(xy, self.last_xy):
            d = math.hypot(x - lx, y - ly)
            if not d <= allowed:
                return (f"{self.what} {name} moves {d:.4g} m in {elapsed:.4g} s from line {self.last_line}, more than "
                        f"the {allowed:.4g} m a robot can drive ({CARMEN_MAX_SPEED_MPS:g} m/s x time + "
                        f"{CARMEN_JUMP_FLOOR_M:g} m)")
        return None

    def accept(self, xy: list[tuple[str, float, float]], stamp: float, lineno: int) -> None:
        self.last_xy = [(x, y) for _, x, y in xy]
        self.last_stamp = stamp
        self.last_line = lineno
        self.skipped_since = 0

    def skip(self, lineno: int, why: str) -> None:
        self.skipped_since += 1
        if self.skipped_since > CARMEN_MAX_CONSECUTIVE_SKIPS:
            raise ValueError(f"{self.path}:{lineno}: {self.skipped_since} {self.what} lines in a row are implausible "
                             f"({why}): the odometry was reset or line {self.last_line} is corrupt; the log cannot "
                             f"be used")


def read_carmen_log(path) -> CarmenLog:
    """Read the ODOM and FLASER records of a CARMEN log (plain or ``.gz``); implausible lines are
    skipped with a :class:`CarmenLogWarning` (see the module docstring)."""
    path = Path(path)
    ranges: list[list[float]] = []
    laser: list[list[float]] = []
    odom_p: list[list[float]] = []
    stamps: list[float] = []
    odom: list[list[float]] = []
    skipped: list[tuple[int, str]] = []
    n_beams = None
    lineno = 0
    flaser_check, odom_check = _JumpCheck(path, "FLASER"), _JumpCheck(path, "ODOM")
    try:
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
                    xy = [("odometry", p[3], p[4]), ("laser pose", p[0], p[1])]
                    why = next((f"FLASER has a negative range reading {x!r}" for x in r if x < 0.0), None)
                    why = why or flaser_check.implausible(xy, t)
                    if why is not None:
                        skipped.append((lineno, why))
                        flaser_check.skip(lineno, why)
                        continue
                    flaser_check.accept(xy, t, lineno)
                    ranges.append(r)
                    laser.append(p[:3])
                    odom_p.append(p[3:])
                    stamps.append(t)
                elif tok[0] == "ODOM":
                    rec = _parse_odom(tok, path, lineno)
                    xy = [("odometry", rec[0], rec[1])]
                    why = odom_check.implausible(xy, rec[6])
                    if why is not None:
                        skipped.append((lineno, why))
                        odom_check.skip(lineno, why)
                        continue
                    odom_check.accept(xy, rec[6], lineno)
                    odom.append(rec)
    except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
        raise ValueError(f"{path}: truncated or corrupt gzip file ({exc}; {lineno} lines read)") from None
    if not ranges:
        raise ValueError(f"{path}: no FLASER records")
    if skipped:
        n_fl = sum(why.startswith("FLASER") for _, why in skipped)
        first = skipped[0]
        warnings.warn(f"{path}: skipped {n_fl} of {n_fl + len(ranges)} FLASER and {len(skipped) - n_fl} of "
                      f"{len(skipped) - n_fl + len(odom)} ODOM lines with implausible values (first: line "
                      f"{first[0]}: {first[1]})", CarmenLogWarning, stacklevel=2)
    return CarmenLog(path, np.array(ranges, dtype=np.float64), np.array(laser, dtype=np.float64),
                     np.array(odom_p, dtype=np.float64), np.array(stamps, dtype=np.float64),
                     np.array(odom, dtype=np.float64).reshape(-1, 7), tuple(skipped))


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
