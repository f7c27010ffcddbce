"""The leader's wireless broadcast channel: loss, bursts, outages, latency, relays."""

from __future__ import annotations

from dataclasses import dataclass

from platoon_env.config import _validate as v
from platoon_env.config._validate import ConfigError

__all__ = ["CommsSpec", "MAX_LATENCY_SCANS"]

MAX_LATENCY_SCANS = 1000  # [scan periods] the channel keeps this many messages in flight at most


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
    """

    loss_probability: float = 0.0  # [-] each copy is dropped with this probability (good state)
    latency_scans: int = 0  # [scan periods] delivery delay
    p_good_to_bad: float = 0.0  # [-] per scan period and link: a burst of losses starts (0: no bursts)
    p_bad_to_good: float = 0.25  # [-] per scan period and link: the burst ends
    burst_loss_probability: float = 1.0  # [-] loss probability of a copy during a burst
    outages: tuple[tuple[float, float], ...] = ()  # [s] (start, duration) windows with no delivery
    relay: bool = False  # followers forward the leader's messages down the platoon

    def __post_init__(self) -> None:
        o = "CommsSpec"
        v.in_range(o, "loss_probability", self.loss_probability, 0.0, 1.0)
        if isinstance(self.latency_scans, bool) or not isinstance(self.latency_scans, int) \
                or not 0 <= self.latency_scans <= MAX_LATENCY_SCANS:
            raise ConfigError(f"{o}.latency_scans must be an integer in [0, {MAX_LATENCY_SCANS}], got "
                              f"{self.latency_scans!r}")
        v.in_range(o, "p_good_to_bad", self.p_good_to_bad, 0.0, 1.0)
        v.in_range(o, "p_bad_to_good", self.p_bad_to_good, 0.0, 1.0, lo_open=True)
        v.in_range(o, "burst_loss_probability", self.burst_loss_probability, 0.0, 1.0)
        try:
            windows = tuple((float(a), float(b)) for a, b in self.outages)
        except (TypeError, ValueError):
            raise ConfigError(f"{o}.outages must be (start_s, duration_s) pairs, got {self.outages!r}") from None
        for k, (start, dur) in enumerate(windows):
            v.non_negative(o, f"outages[{k}].start_s", start)
            v.non_negative(o, f"outages[{k}].duration_s", dur)
        object.__setattr__(self, "outages", windows)
        v.boolean(o, "relay", self.relay)

    @property
    def bursty(self) -> bool:
        return self.p_good_to_bad > 0.0

    def in_outage(self, t_s: float) -> bool:
        """Whether a message sent at ``t_s`` falls in an outage."""
        return any(start <= t_s < start + dur for start, dur in self.outages)
