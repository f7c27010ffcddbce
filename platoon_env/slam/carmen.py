"""Reader of CARMEN laser logs (``ODOM`` and ``FLASER`` records) and of ``NAME.gt.tsv`` references.

Formats (metres, radians)::

    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp

In a raw log the FLASER poses are wheel odometry. The front laser covers 180°, beam 0 at -90°
(right of the heading) unless told otherwise (:meth:`CarmenLog.scan_geometry`).

**Every scan is kept**: scan ``k`` of :class:`CarmenLog` is the ``k``-th FLASER line of the file,
whatever it holds, so a trajectory and a reference align by index. What is wrong in a line is
repaired where it stands and counted (:meth:`CarmenLog.reader_counts`, one
:class:`CarmenLogWarning` per file, every case in :attr:`CarmenLog.notes`):

* a reading that is not finite or is negative is an invalid beam (stored as NaN, which the SLAM
  ignores); the rest of the scan is used;
* an **implausible odometry step** — the FLASER odometry moves farther from the previous scan's
  than a robot can drive in the time between them::

      |Δxy| > CARMEN_JUMP_FLOOR_M + CARMEN_MAX_SPEED_MPS · min(Δt, CARMEN_MAX_GAP_S)

  (a corrupt value, an odometry reset, a robot carried) — is flagged in
  :attr:`CarmenLog.odometry_unknown`: the step's odometry is unknown.
  :attr:`CarmenLog.dead_reckoning` replaces it by no motion (the steps after it keep their own
  increments), and :func:`~platoon_env.slam.logrun.run_log` tells the estimator so. A single
  corrupt value flags two steps (into and out of it). The same test on the FLASER laser pose and
  on the ODOM records (neither is used by the SLAM) only counts.

5 m/s is several times what the robots of the public CARMEN data sets drive (at most ~1 m/s,
2.8 m/s between two scans of edmonton with timestamp jitter); the 3 m floor covers timestamp
jitter; ``Δt`` is capped at 10 s so a wrapped clock does not lift the bound. On the nine logs of
the shared data sets nothing is flagged or cleaned.

**Clock** (:func:`scan_clock`). ``Δt`` and every time written out come from a clock in seconds
since the first scan, robust to the ways the timestamps break: steps of zero, a reversed or
wrapped clock (infinite-corridor counts down from -0.4 s, then wraps to 4.3e9 s), single jumps
(each step is capped at 10 x the median step, a zero step counts as the median). When fewer than
half the steps have a usable time (csail's stamps are truncated to two values, freiburg-campus's
are all 0), the log has no timestamps: scan ``k`` is at ``k x period_s`` (``CARMEN_NOMINAL_PERIOD_S``
by default). The log's duration (the real-time factor's reference) is the clock's last value.

**No-return code.** Each scanner reports "no return" as its own maximum code (50, about 51.1,
81.91, 32.767, ...). :func:`no_return_threshold` reads it off the log itself: the largest reading
``m`` of the whole log, and every reading at or above ``m - max(5 cm, 1 % of m)`` is a no-return
(the scanners' range resolution at their maximum; the code jitters by up to ~0.2 m on the
51.1 m scanners). A log without any no-return loses only the few returns that close to its
farthest one.

Lines starting with ``#`` and other record types are skipped. A line whose structure is broken (a
missing field, a non-numeric value, a non-finite pose, a changing beam count) raises ValueError
naming the file, the line number and the problem. Files ending in ``.gz`` are read through gzip; a
truncated or corrupt gzip file raises ValueError (one line, naming the file and the last line read).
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
from platoon_env.util.geometry import compose, relative

__all__ = ["CarmenLog", "read_carmen_log", "carmen_scan_geometry", "read_reference_poses", "no_return_threshold",
           "scan_clock", "implausible_steps", "CARMEN_NO_RETURN_M", "CarmenLogWarning", "CARMEN_MAX_SPEED_MPS",
           "CARMEN_JUMP_FLOOR_M", "CARMEN_MAX_GAP_S", "CARMEN_NOMINAL_PERIOD_S"]

CARMEN_NO_RETURN_M = 50.0  # [m] readings >= this are no-returns when nothing else is known
CARMEN_NOMINAL_PERIOD_S = 0.3  # [s] time between two scans of a log without usable timestamps
CARMEN_MAX_SPEED_MPS = 5.0  # [m/s] fastest plausible robot between two records (see the module docstring)
CARMEN_JUMP_FLOOR_M = 3.0  # [m] jump always allowed between two records (timestamp jitter)
CARMEN_MAX_GAP_S = 10.0  # [s] time between two records counted at most (corrupt or wrapped timestamps)


class CarmenLogWarning(UserWarning):
    """Values of a CARMEN log were implausible and were repaired (the message gives the counts)."""


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """The laser scans and odometry of a CARMEN log, one entry per FLASER line (module docstring).

    Attributes:
        path: the file read.
        ranges_m: ``(n_scans, n_beams)`` FLASER readings [m]; NaN where a reading was not finite or
            negative.
        laser_poses: ``(n_scans, 3)`` FLASER ``x y theta``.
        odom_poses: ``(n_scans, 3)`` FLASER ``odom_x odom_y odom_theta`` (dead reckoning at the scan, as
            logged).
        scan_times_s: ``(n_scans,)`` FLASER ipc timestamps [s], as logged.
        odom_records: ``(n_odom, 7)`` ODOM ``x y theta tv rv accel ipc_timestamp``.
        scan_clock_s: ``(n_scans,)`` seconds since the first scan (:func:`scan_clock`).
        clock_from: ``"timestamps"`` or ``"nominal period P s"``.
        odometry_unknown: ``(n_scans,)`` bool: the odometry step from scan ``k - 1`` to ``k`` is
            implausible (False for scan 0).
        laser_pose_jumps: ``(n_scans,)`` bool: the same for the FLASER laser pose.
        odom_record_jumps: ``(n_odom,)`` bool: the same for the ODOM records.
        cleaned_readings: ``(n_scans,)`` number of readings of each scan set to NaN.
        scan_lines: ``(n_scans,)`` line number of each FLASER record.
        notes: ``(line number, what)`` of every repaired value, in file order.
    """

    path: Path
    ranges_m: np.ndarray
    laser_poses: np.ndarray
    odom_poses: np.ndarray
    scan_times_s: np.ndarray
    odom_records: np.ndarray
    scan_clock_s: np.ndarray
    clock_from: str
    odometry_unknown: np.ndarray
    laser_pose_jumps: np.ndarray
    odom_record_jumps: np.ndarray
    cleaned_readings: np.ndarray
    scan_lines: np.ndarray
    notes: tuple[tuple[int, str], ...] = ()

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
        """How long the robot took [s]: the clock's last value (module docstring)."""
        return float(self.scan_clock_s[-1])

    @property
    def dead_reckoning(self) -> np.ndarray:
        """``(n_scans, 3)`` the odometry with every implausible step replaced by no motion: each run
        of scans after such a step keeps its own increments, continued from the scan before it
        (equal to ``odom_poses`` when no step is flagged)."""
        out = self.odom_poses.copy()
        for k in np.flatnonzero(self.odometry_unknown):
            # scans k.. : the increments from odom_poses[k] on, composed onto the pose of scan k - 1
            out[k:] = compose(out[k - 1], relative(self.odom_poses[k], self.odom_poses[k:]))
        return out

    def reader_counts(self) -> dict:
        """What the reader found and repaired, for a summary file (plain ints, lists and strings)."""
        n, m = self.n_scans, self.odom_records.shape[0]
        unknown = np.flatnonzero(self.odometry_unknown)
        return {
            "scans": n, "odom_records": m, "clock": self.clock_from,
            "implausible_odometry_steps": int(unknown.size),
            "scans_with_unknown_odometry": [int(k) for k in unknown],
            "implausible_laser_pose_steps": int(self.laser_pose_jumps.sum()),
            "implausible_odom_record_steps": int(self.odom_record_jumps.sum()),
            "cleaned_readings": int(self.cleaned_readings.sum()),
            "scans_with_cleaned_readings": int(np.count_nonzero(self.cleaned_readings)),
            "notes": [{"line": int(line), "what": what} for line, what in self.notes],
        }

    def warning_text(self) -> str | None:
        """One line giving the counts of :meth:`reader_counts` and the first note (None: nothing to
        say)."""
        if not self.notes:
            return None
        n_steps, n_rec = max(0, self.n_scans - 1), max(0, self.odom_records.shape[0] - 1)
        parts = []
        for count, total, what in (
                (int(self.odometry_unknown.sum()), n_steps, "odometry steps implausible (treated as unknown)"),
                (int(self.laser_pose_jumps.sum()), n_steps, "laser-pose steps implausible (unused)"),
                (int(self.odom_record_jumps.sum()), n_rec, "ODOM steps implausible (unused)")):
            if count:
                parts.append(f"{count} of {total} {what}")
        if self.cleaned_readings.any():
            parts.append(f"{int(self.cleaned_readings.sum())} readings of {np.count_nonzero(self.cleaned_readings)} "
                         f"scans not finite or negative (ignored)")
        line, what = self.notes[0]
        return f"{self.path}: every scan kept; {', '.join(parts)} (first: line {line}: {what})"


def no_return_threshold(ranges_m) -> float:
    """The no-return threshold of a log's readings [m]: its largest reading ``m`` less
    ``max(0.05, 0.01 m)`` (module docstring)."""
    r = np.asarray(ranges_m, dtype=np.float64)
    r = r[np.isfinite(r)]
    if r.size == 0 or r.max() <= 0.0:
        return CARMEN_NO_RETURN_M
    m = float(r.max())
    return m - max(0.05, 0.01 * m)


def check_period(period_s) -> float:
    """``period_s`` as a float if it is a number of seconds in (0, 3600], else ValueError naming it."""
    if isinstance(period_s, bool) or not isinstance(period_s, (int, float)) or not math.isfinite(period_s) \
            or not 0.0 < period_s <= 3600.0:
        raise ValueError(f"period_s must be a number of seconds in (0, 3600], got {period_s!r}")
    return float(period_s)


def scan_clock(times_s, period_s: float = CARMEN_NOMINAL_PERIOD_S) -> tuple[np.ndarray, str]:
    """``(seconds since the first record, how)`` of records stamped ``times_s`` (module docstring);
    ``how`` is ``"timestamps"`` or ``"nominal period P s"``. The clock always increases."""
    period_s = check_period(period_s)
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    if t.size >= 2:
        dt = np.abs(np.diff(t))
        good = np.isfinite(dt) & (dt > 0.0)
        if good.mean() >= 0.5:
            med = float(np.median(dt[good]))
            steps = np.where(good, np.minimum(dt, 10.0 * med), med)
            return np.concatenate([[0.0], np.cumsum(steps)]), "timestamps"
    return period_s * np.arange(t.size, dtype=np.float64), f"nominal period {period_s:g} s"


def implausible_steps(xy, clock_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(flag, moved [m], allowed [m])`` per record of positions ``xy`` ``(n, 2)`` at times
    ``clock_s``: ``flag[k]`` when the step from record ``k - 1`` to ``k`` is farther than a robot can
    drive (module docstring); entry 0 is never flagged."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    moved = np.zeros(p.shape[0])
    allowed = np.full(p.shape[0], CARMEN_JUMP_FLOOR_M)
    if p.shape[0] >= 2:
        moved[1:] = np.hypot(*np.diff(p, axis=0).T)
        dt = np.clip(np.diff(np.asarray(clock_s, dtype=np.float64)), 0.0, CARMEN_MAX_GAP_S)
        allowed[1:] += CARMEN_MAX_SPEED_MPS * dt
    return ~(moved <= allowed), moved, allowed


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


def _floats(tokens: list[str], path: Path, lineno: int, record: str, what: str, finite: bool = True) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError as exc:
        raise ValueError(f"{path}:{lineno}: {record} has a non-numeric {what}: {exc}") from None
    if finite and not all(math.isfinite(x) for x in values):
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
    ranges = _floats(tok[2:2 + n], path, lineno, "FLASER", "range reading", finite=False)
    poses = _floats(tok[2 + n:2 + n + 6], path, lineno, "FLASER", "pose value")
    stamp = _floats(tok[2 + n + 6:2 + n + 7], path, lineno, "FLASER", "ipc timestamp", finite=False)
    return ranges, poses, stamp[0]


def _parse_odom(tok: list[str], path: Path, lineno: int):
    if len(tok) < 8:
        raise ValueError(f"{path}:{lineno}: ODOM needs x y theta tv rv accel ipc_timestamp "
                         f"(at least 8 fields), got {len(tok)}")
    rec = _floats(tok[1:7], path, lineno, "ODOM", "field")
    return rec + _floats(tok[7:8], path, lineno, "ODOM", "ipc timestamp", finite=False)


def _read_records(path: Path):
    """The FLASER and ODOM records of the file as lists, with their line numbers."""
    flaser: list[tuple[list[float], list[float], float, int]] = []
    odom: list[tuple[list[float], int]] = []
    n_beams = None
    lineno = 0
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
                    flaser.append((r, p, t, lineno))
                elif tok[0] == "ODOM":
                    odom.append((_parse_odom(tok, path, lineno), lineno))
    except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
        raise ValueError(f"{path}: truncated or corrupt gzip file ({exc}; {lineno} lines read)") from None
    if not flaser:
        raise ValueError(f"{path}: no FLASER records")
    return flaser, odom


def _jump_notes(flags, moved, allowed, clock, lines, what: str, consequence: str) -> list[tuple[int, str]]:
    return [(int(lines[k]), f"{what} moves {moved[k]:.4g} m in {clock[k] - clock[k - 1]:.4g} s from line "
             f"{int(lines[k - 1])}, more than the {allowed[k]:.4g} m a robot can drive ({CARMEN_MAX_SPEED_MPS:g} "
             f"m/s x time + {CARMEN_JUMP_FLOOR_M:g} m): {consequence}") for k in np.flatnonzero(flags)]


def read_carmen_log(path, period_s: float = CARMEN_NOMINAL_PERIOD_S) -> CarmenLog:
    """Read every ODOM and FLASER record of a CARMEN log (plain or ``.gz``), repairing implausible
    values with one :class:`CarmenLogWarning` (module docstring). ``period_s``: the time between two
    scans of a log without usable timestamps [s]."""
    path = Path(path)
    period_s = check_period(period_s)
    flaser, odom = _read_records(path)
    ranges = np.array([f[0] for f in flaser], dtype=np.float64)
    poses = np.array([f[1] for f in flaser], dtype=np.float64).reshape(-1, 6)
    stamps = np.array([f[2] for f in flaser], dtype=np.float64)
    lines = np.array([f[3] for f in flaser], dtype=np.int64)
    records = np.array([o[0] for o in odom], dtype=np.float64).reshape(-1, 7)
    odom_lines = np.array([o[1] for o in odom], dtype=np.int64)

    bad = ~(ranges >= 0.0)  # NaN, -inf and negative readings
    bad |= np.isinf(ranges)
    ranges[bad] = np.nan
    cleaned = bad.sum(axis=1)
    notes = [(int(lines[k]), f"FLASER has {int(cleaned[k])} readings that are not finite or negative (ignored)")
             for k in np.flatnonzero(cleaned)]

    clock, how = scan_clock(stamps, period_s)
    unknown, moved, allowed = implausible_steps(poses[:, 3:5], clock)
    notes += _jump_notes(unknown, moved, allowed, clock, lines, "FLASER odometry", "its odometry step is unknown")
    laser_jumps, moved, allowed = implausible_steps(poses[:, 0:2], clock)
    notes += _jump_notes(laser_jumps, moved, allowed, clock, lines, "FLASER laser pose", "unused")
    odom_clock, _ = scan_clock(records[:, 6], period_s)
    odom_jumps, moved, allowed = implausible_steps(records[:, 0:2], odom_clock)
    notes += _jump_notes(odom_jumps, moved, allowed, odom_clock, odom_lines, "ODOM odometry", "unused")
    notes.sort(key=lambda note: note[0])

    log = CarmenLog(path, ranges, poses[:, :3].copy(), poses[:, 3:].copy(), stamps, records, clock, how, unknown,
                    laser_jumps, odom_jumps, cleaned, lines, tuple(notes))
    text = log.warning_text()
    if text is not None:
        warnings.warn(text, CarmenLogWarning, stacklevel=2)
    return log


def read_reference_poses(path) -> np.ndarray:
    """``(n, 3)`` reference poses ``x y theta`` of a ``NAME.gt.tsv`` file (rows ``index x y theta``,
    ``#`` comments; row ``k`` has index ``k``: the pose of scan ``k`` of the log). Raises ValueError
    naming the file and line for a malformed or out-of-order row."""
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
