"""The Python side of one estimator's compiled update: its :class:`~.state.KernelState`, the calls.

:class:`FusedCore` makes and keeps the state's parts (so that they can be read and reset from
Python, and copied: ``copy.deepcopy`` and ``pickle`` make a new state), points it at the estimator's
:class:`~platoon_env.slam.envmap.EnvironmentalMap`, adopts the EM's arrays when an update grew
them, and holds the generator's lock during the update (estimators that share a generator are
serialised; each draws exactly what ``rng.random()`` would).
"""

from __future__ import annotations

import threading
from collections import namedtuple

import numpy as np

from platoon_env.slam.alignment import GridFrame
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.fused.exact import rng_addresses
from platoon_env.slam.fused.state import (
    COUNTERS,
    OUTPUT,
    RNG,
    TRACKER,
    EMArrays,
    Scanner,
    attach_em,
    em_arrays,
    frame_of,
    new_state,
    params_of,
    scratch_of,
    set_frame,
    set_params,
)
from platoon_env.slam.fused.update import slam_update

__all__ = ["FusedCore", "OutRow", "POSE", "PREDICTION", "TRACK"]

#: one record of :data:`~.state.OUTPUT` as Python floats, by name (the fields are all float64)
OutRow = namedtuple("OutRow", OUTPUT.names)
#: the columns of the output poses, each the first of three consecutive fields (x, y, θ)
POSE, PREDICTION, TRACK = (OUTPUT.names.index(name) for name in ("x", "pred_x", "track_x"))
_NO_ODOM = np.zeros(3)  # the odometry of a tracker that does not run


class FusedCore:
    """One estimator's compiled update (module docstring): ``leader`` and ``own`` are the two
    scanners (:func:`~.state.scanner_of`; the same for a single robot), ``rng`` the generator the
    candidates are drawn from."""

    def __init__(self, config: SlamConfig, leader: Scanner, own: Scanner, rng: np.random.Generator) -> None:
        self.params = params_of(config)
        self.leader, self.own = leader, own
        self.trackers = np.zeros(2, dtype=TRACKER)
        self.recent = np.zeros((2, config.recovery.history))
        self.out = np.zeros(2, dtype=OUTPUT)
        self._out_rows = self.out.view(np.float64).reshape(2, len(OUTPUT.names))  # the same memory, as floats
        self.work, self.scratch = scratch_of(config.window_cells)
        self.counters = np.zeros(1, dtype=COUNTERS)
        self.rng_addresses = np.zeros(1, dtype=RNG)
        self.no_sums = np.zeros((0, 0, 3))
        self.frame = frame_of(GridFrame(0.0, config.grid_offset_m))
        self.init = [False, False]  # trackers initialised (mirrors trackers["initialised"])
        self.set_rng(rng)
        self._make_state()

    def _make_state(self) -> None:
        empty = EMArrays(np.zeros((0, 0), dtype=np.float32), self.no_sums, np.zeros((0, 0), dtype=np.uint64),
                         np.zeros((0, 0, 2)), np.zeros(2, dtype=np.int64))
        self.state = new_state(self.params, self.frame, self.leader, self.own, empty, self.trackers, self.recent,
                               self.out, self.scratch, self.counters, self.rng_addresses)
        self.em = None  # the EnvironmentalMap the state points at
        self._em_version = -1  # its version then
        self.counters["em_version"] = -1

    def set_rng(self, rng: np.random.Generator) -> None:
        self.rng = rng  # keeps the bit generator (whose state the addresses point into) alive
        self.rng_addresses[0] = rng_addresses(rng)
        lock = getattr(rng.bit_generator, "lock", None)
        self.lock = lock if lock is not None else threading.Lock()

    def __getstate__(self) -> dict:
        # a copy (deepcopy, pickle) gets a state of its own, and draws from its own generator: the
        # C addresses are retaken from the copied generator, never copied
        state = self.__dict__.copy()
        for key in ("lock", "state", "em", "_out_rows"):
            del state[key]
        state["rng_addresses"] = np.zeros_like(self.rng_addresses)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._out_rows = self.out.view(np.float64).reshape(2, len(OUTPUT.names))
        self.set_rng(self.rng)
        self._make_state()

    def set_frame(self, frame) -> None:
        """The grid frame (:class:`~platoon_env.slam.alignment.GridFrame`) of the poses in and out."""
        self.frame = frame_of(frame)
        set_frame(self.state, self.frame)

    def pose(self, t: int) -> np.ndarray:
        """Tracker ``t``'s pose (grid frame), a view."""
        return self.trackers["pose"][t]

    def clear(self, frame) -> None:
        """Forget both trackers (the scratch tags and stamps keep counting up: never reused)."""
        self.trackers[...] = np.zeros(2, dtype=TRACKER)
        self.recent[...] = 0.0
        self.out[...] = np.zeros(2, dtype=OUTPUT)
        self.counters["em_version"] = -1  # a new EM: the bitmap is rebuilt
        self.init = [False, False]
        self.set_frame(frame)

    def run(self, em, leader: bool, leader_ranges, leader_odom, own: bool, own_ranges, own_odom) -> list:
        """One :func:`~.update.slam_update` (GIL released inside), adopting a grown EM; returns the
        two trackers' :class:`OutRow` (their poses: :meth:`pose_of`)."""
        if em is not self.em or em._version != self._em_version:  # a new map, or arrays changed from Python
            if em is not self.em:
                self.counters["em_version"] = -1
            attach_em(self.state, em._logodds, em._sums if em._sums is not None else self.no_sums, em._origin)
            self.em, self._em_version = em, em._version
        with self.lock:
            grew = slam_update(self.state, em._version, leader, leader_ranges, leader_odom, own, own_ranges,
                               own_odom)
        if grew:
            em._adopt(*em_arrays(self.state))
        if leader:
            self.init[0] = True
        if own:
            self.init[1] = True
        rows = self._out_rows.tolist()
        return OutRow._make(rows[0]), OutRow._make(rows[1])

    def run_without_odometry(self, em, ranges, odom) -> OutRow:
        """:meth:`run` of tracker 0 alone for a scan whose odometry step is unknown: a zero increment
        (its stored odometry set to ``odom``), searched with the recovery search's base spreads in
        place of the search's (which also grow the guard's variance); returns tracker 0's row."""
        self.trackers["odom"][0] = odom
        p = self.params
        set_params(self.state, p._replace(search=p.search._replace(xy_base=p.wide.xy_base, th_base=p.wide.th_base)))
        try:
            return self.run(em, True, ranges, odom, False, ranges, _NO_ODOM)[0]
        finally:
            set_params(self.state, p)

    def pose_of(self, t: int, column: int) -> np.ndarray:
        """A new ``(3,)`` array of the pose of tracker ``t``'s output at ``column`` (:data:`POSE`,
        :data:`PREDICTION` or :data:`TRACK`; world frame), as the last update left it."""
        return self._out_rows[t, column:column + 3].copy()

