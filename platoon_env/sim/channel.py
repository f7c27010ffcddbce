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

__all__ = ["LeaderBroadcast", "BroadcastChannel", "ChannelBatch", "PeerChannel"]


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


def link_losses(spec: CommsSpec, bad: np.ndarray, rng: np.random.Generator,
                burst_rng: np.random.Generator) -> np.ndarray:
    """Which copies of one message are lost on links in Gilbert-Elliott states ``bad (n,)``
    (updated in place) when ``spec`` is bursty (from ``burst_rng``), else independently
    (:func:`draw_losses`, from ``rng``)."""
    n = bad.shape[0]
    if not spec.bursty:
        return draw_losses(spec, n, rng)
    u = burst_rng.random((2, n))
    np.copyto(bad, np.where(bad, u[0] >= spec.p_bad_to_good, u[0] < spec.p_good_to_bad))
    return u[1] < np.where(bad, spec.burst_loss_probability, spec.loss_probability)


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
        if msg.seq == 0 and self.spec.reliable_start:
            lost[:] = False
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
    ``stamp`` ``(E, S)``, ``seq`` ``(E, S)``, ``lost`` ``(E, S, F)`` (the copy on each follower's link)
    and ``relay_lost`` ``(E, S, F)`` (the copy follower ``f - 1`` forwards to ``f``). At scan ``j``
    follower ``f`` receives message ``j - latency_scans`` unless its copy is lost and, with relays,
    no copy reached it through the followers ahead: with independent loss only, exactly what
    :class:`BroadcastChannel` does with one queue per follower. ``bad`` ``(E, F)`` is each link's
    Gilbert-Elliott state.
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
        self.relay_lost = np.ones((n_worlds, s, n_followers), dtype=bool)
        self.bad = np.zeros((n_worlds, n_followers), dtype=bool)
        self.delivered = np.zeros((n_worlds, n_followers), dtype=bool)
        self.slot = np.zeros((n_worlds, n_followers), dtype=np.int64)

    def reset_world(self, e: int) -> None:
        """A new episode: every link starts in the good state."""
        self.bad[e] = False

    def send(self, e: int, seq: int, ranges_m: np.ndarray, odom_pose: np.ndarray, speed_mps: float, stamp_s: float,
             rng: np.random.Generator, rng_faults: np.random.Generator | None = None) -> None:
        """World ``e``'s leader broadcasts message ``seq``: independent losses from ``rng`` (as the
        one-world channel draws them), bursts and relays from ``rng_faults``."""
        spec = self.spec
        k = seq % self.n_slots
        self.ranges[e, k] = ranges_m
        self.odom[e, k] = odom_pose
        self.speed[e, k] = speed_mps
        self.stamp[e, k] = stamp_s
        self.seq[e, k] = seq
        self.lost[e, k] = link_losses(spec, self.bad[e], rng, rng_faults)
        if spec.relay:
            self.relay_lost[e, k] = rng_faults.random(self.lost.shape[2]) < spec.loss_probability
        if spec.outages and spec.in_outage(stamp_s):
            self.lost[e, k] = True
            self.relay_lost[e, k] = True
        if seq == 0 and spec.reliable_start:  # the platoon's start: the first message is acknowledged
            self.lost[e, k] = False

    def receive(self, e: int, seq: int) -> None:
        """Fill ``delivered[e]`` and ``slot[e]`` for world ``e``'s scan ``seq``."""
        due = seq - self.spec.latency_scans
        if due < 0:
            self.delivered[e] = False
            return
        k = due % self.n_slots
        self.slot[e] = k
        got = self.delivered[e]
        np.logical_not(self.lost[e, k], out=got)
        if self.spec.relay:  # down the platoon: follower f gets it from f - 1 if that copy survives
            for f in range(1, got.shape[0]):
                if not got[f] and got[f - 1] and not self.relay_lost[e, k, f]:
                    got[f] = True


class PeerChannel:
    """The followers' own broadcasts down the platoon, over the same kind of radio as the leader's.

    Every scan period each follower sends its own position estimate and its 1-sigma uncertainty;
    follower ``f >= 1`` receives its predecessor ``f - 1``'s over a link with the leader channel's
    loss model (independent loss, Gilbert-Elliott bursts, outages; :class:`CommsSpec`) and latency.
    ``pred (E, F, 3)`` holds, per follower, the latest ``(x, y, sigma)`` of its predecessor it
    received and ``pred_stamp (E, F)`` when that was sent (-inf: nothing yet; follower 0's
    predecessor is the leader, whose poses it estimates itself). Random draws come from the
    generator given to :meth:`send` and only when messages can be lost."""

    def __init__(self, spec: CommsSpec, n_worlds: int, n_followers: int) -> None:
        self.spec = spec
        self.n_slots = s = spec.latency_scans + 1
        self.msg = np.zeros((n_worlds, s, n_followers, 3))
        self.stamp = np.zeros((n_worlds, s))
        self.lost = np.zeros((n_worlds, s, n_followers), dtype=bool)  # column f: the copy on link f - 1 -> f
        self.bad = np.zeros((n_worlds, n_followers), dtype=bool)
        self.pred = np.zeros((n_worlds, n_followers, 3))
        self.pred_stamp = np.full((n_worlds, n_followers), -np.inf)

    def reset_world(self, e: int) -> None:
        """A new episode: nothing received yet, every link in the good state."""
        self.bad[e] = False
        self.pred_stamp[e] = -np.inf

    def send(self, e: int, seq: int, estimates: np.ndarray, stamp_s: float, rng: np.random.Generator) -> None:
        """World ``e``'s followers broadcast message ``seq``: ``estimates (F, 3)`` = (x, y, sigma)."""
        spec = self.spec
        k = seq % self.n_slots
        self.msg[e, k] = estimates
        self.stamp[e, k] = stamp_s
        self.lost[e, k] = link_losses(spec, self.bad[e], rng, rng)
        if spec.outages and spec.in_outage(stamp_s):
            self.lost[e, k] = True

    def receive(self, e: int, seq: int) -> None:
        """Every follower ``f >= 1`` of world ``e`` takes its predecessor's message due at scan ``seq``
        unless its copy is lost."""
        due = seq - self.spec.latency_scans
        if due < 0:
            return
        k = due % self.n_slots
        got = ~self.lost[e, k, 1:]
        self.pred[e, 1:][got] = self.msg[e, k, :-1][got]
        self.pred_stamp[e, 1:][got] = self.stamp[e, k]
