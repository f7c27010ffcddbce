"""The leader's broadcast channel (wireless LAN in the paper).

Each scan period the leader broadcasts its scan, its odometry pose and its current speed
(§3.1 step 1, eq. (9)'s ``v_t``). The channel delivers each message to each follower after
``latency_scans`` scan periods, or drops it with probability ``loss_probability`` (independently
per follower). Followers then have to do without that scan; the next message carries cumulative
odometry, so nothing else is lost.

:class:`ChannelBatch` is the channel of every world of a batch: a ring buffer of the last
``latency_scans + 1`` messages per world and, per message and follower, whether that copy is lost.
:class:`BroadcastChannel` is the same channel for one world, message by message.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from platoon_env.config import CommsSpec

__all__ = ["LeaderBroadcast", "BroadcastChannel", "ChannelBatch"]


@dataclass(frozen=True)
class LeaderBroadcast:
    """One message from the leader."""

    seq: int  # message number, from 0
    stamp_s: float  # [s] time the scan was taken
    ranges_m: np.ndarray  # (n_beams,) the leader's scan
    odom_pose: np.ndarray  # (3,) the leader's odometry pose (x, y, theta) at the scan
    speed_mps: float  # [m/s] the leader's current speed (from its wheel encoders)


def draw_losses(spec: CommsSpec, n_receivers: int, rng: np.random.Generator) -> np.ndarray:
    """Which of the ``n_receivers`` copies of one message are lost (one uniform per copy, drawn
    only when the loss probability is positive)."""
    p = spec.loss_probability
    return rng.random(n_receivers) < p if p > 0 else np.zeros(n_receivers, dtype=bool)


class BroadcastChannel:
    """Lossy, delayed one-to-many channel from the leader to ``n_receivers`` followers."""

    def __init__(self, spec: CommsSpec, n_receivers: int) -> None:
        self.spec = spec
        self.n_receivers = n_receivers
        self._queues: list[deque] = [deque() for _ in range(n_receivers)]

    def reset(self) -> None:
        for q in self._queues:
            q.clear()

    def send(self, msg: LeaderBroadcast, rng: np.random.Generator) -> None:
        """Queue ``msg`` for every receiver (each copy may be lost)."""
        lost = draw_losses(self.spec, self.n_receivers, rng)
        for k, q in enumerate(self._queues):
            q.append(None if lost[k] else msg)

    def receive(self, receiver: int) -> LeaderBroadcast | None:
        """The message due for ``receiver`` at this scan period (``None`` if lost or not yet due)."""
        q = self._queues[receiver]
        if len(q) <= self.spec.latency_scans:
            return None
        return q.popleft()


class ChannelBatch:
    """The broadcast channels of ``n_worlds`` worlds, ``n_followers`` receivers each.

    Message ``j`` of world ``e`` (sent at its ``j``-th scan) sits in slot ``j % S`` of the ring
    buffers (``S = latency_scans + 1``): ``ranges`` ``(E, S, B)``, ``odom`` ``(E, S, 3)``, ``speed``,
    ``stamp`` ``(E, S)``, ``seq`` ``(E, S)`` and ``lost`` ``(E, S, F)``. At scan ``j`` follower ``f``
    receives message ``j - latency_scans`` unless its copy is lost: exactly what
    :class:`BroadcastChannel` does with one queue per follower.
    """

    def __init__(self, spec: CommsSpec, n_worlds: int, n_followers: int, n_beams: int) -> None:
        self.spec = spec
        s = spec.latency_scans + 1
        self.n_slots = s
        self.ranges = np.zeros((n_worlds, s, n_beams))
        self.odom = np.zeros((n_worlds, s, 3))
        self.speed = np.zeros((n_worlds, s))
        self.stamp = np.zeros((n_worlds, s))
        self.seq = np.zeros((n_worlds, s), dtype=np.int64)
        self.lost = np.zeros((n_worlds, s, n_followers), dtype=bool)
        self.delivered = np.zeros((n_worlds, n_followers), dtype=bool)
        self.slot = np.zeros((n_worlds, n_followers), dtype=np.int64)

    def send(self, e: int, seq: int, ranges_m: np.ndarray, odom_pose: np.ndarray, speed_mps: float, stamp_s: float,
             rng: np.random.Generator) -> None:
        """World ``e``'s leader broadcasts message ``seq``."""
        k = seq % self.n_slots
        self.ranges[e, k] = ranges_m
        self.odom[e, k] = odom_pose
        self.speed[e, k] = speed_mps
        self.stamp[e, k] = stamp_s
        self.seq[e, k] = seq
        self.lost[e, k] = draw_losses(self.spec, self.lost.shape[2], rng)

    def receive(self, e: int, seq: int) -> None:
        """Fill ``delivered[e]`` and ``slot[e]`` for world ``e``'s scan ``seq``."""
        due = seq - self.spec.latency_scans
        if due < 0:
            self.delivered[e] = False
            return
        k = due % self.n_slots
        self.slot[e] = k
        np.logical_not(self.lost[e, k], out=self.delivered[e])
