"""The leader's wireless broadcast channel: loss, bursts, outages, latency, relays."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import Flag, Integer, Real, Windows, spec_field

__all__ = ["CommsSpec", "MAX_LATENCY_SCANS", "MAX_OUTAGES"]

MAX_LATENCY_SCANS = 1000  # [scan periods] the channel keeps this many messages in flight at most
MAX_OUTAGES = 1000  # outage windows (every message sent is tested against each)
MAX_OUTAGE_TIME_S = 1.0e7  # [s] latest start and longest duration of an outage (115 days)


@dataclass(frozen=True)
class CommsSpec:
    """The leader's wireless broadcast channel (scan + odometry + velocity every scan period).

    Every follower has its own link to the leader. A message reaches a follower after
    ``latency_scans`` scan periods unless its copy is lost on that link:

    - **independent loss**: each copy with probability ``loss_probability`` (up to 1: nothing arrives);
    - **bursty loss** (``p_good_to_bad > 0``): a two-state Gilbert-Elliott chain per link, stepped
      once per scan period — good to bad with ``p_good_to_bad``, bad to good with ``p_bad_to_good``
      (a burst lasts ``1 / p_bad_to_good`` scans on average) — losing copies with
      ``loss_probability`` in the good state and ``burst_loss_probability`` in the bad one;
    - **outages**: ``(start_s, duration_s)`` windows in which every message sent is lost;
    - **relay** (a mesh): follower ``k`` forwards the leader message it received to follower
      ``k + 1`` over a link with the same loss model, so a copy lost on the direct link can still
      arrive through the platoon.

    With ``reliable_start`` the platoon forms before it sets off: the leader's first message
    (sent at the reset, from its known initial pose) reaches every follower whatever the loss
    model (acknowledged and sent again until it does; it still arrives after ``latency_scans``).
    Every follower's map then starts from a leader scan at a known pose; without it, a follower
    whose first messages are lost starts its map from a later scan placed by the leader's
    odometry, and the whole map is off by that odometry's error (with SLAM and 90 % loss, a
    rotation of a few degrees: own-pose errors of a metre across the paper's route).
    """

    # [-] each copy is dropped with this probability (good state)
    loss_probability: float = spec_field(0.0, Real(0.0, 1.0))
    latency_scans: int = spec_field(0, Integer(0, MAX_LATENCY_SCANS))  # [scan periods] delivery delay
    # [-] per scan period and link: a burst of losses starts (0: no bursts) / the burst ends
    p_good_to_bad: float = spec_field(0.0, Real(0.0, 1.0))
    p_bad_to_good: float = spec_field(0.25, Real(0.0, 1.0, lo_open=True))
    burst_loss_probability: float = spec_field(1.0, Real(0.0, 1.0))  # [-] loss probability of a copy during a burst
    # [s] (start, duration) windows with no delivery
    outages: tuple[tuple[float, float], ...] = spec_field(
        (), Windows(Real(0.0, MAX_OUTAGE_TIME_S), Real(0.0, MAX_OUTAGE_TIME_S), MAX_OUTAGES))
    relay: bool = spec_field(False, Flag())  # followers forward the leader's messages down the platoon
    reliable_start: bool = spec_field(True, Flag())  # the leader's first message reaches every follower

    def __post_init__(self) -> None:
        v.check_fields(self)

    @property
    def bursty(self) -> bool:
        return self.p_good_to_bad > 0.0

    def in_outage(self, t_s: float) -> bool:
        """Whether a message sent at ``t_s`` falls in an outage."""
        return any(start <= t_s < start + dur for start, dur in self.outages)
