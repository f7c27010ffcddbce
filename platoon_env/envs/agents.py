"""The agents' names: follower ``k`` (1-based, ``k = 1 .. n_followers``) is ``"follower_k"``."""

from __future__ import annotations

__all__ = ["agent_name", "agent_names", "follower_index"]


def agent_name(index: int) -> str:
    """The name of the follower with 0-based ``index``."""
    return f"follower_{index + 1}"


def agent_names(n_followers: int) -> list[str]:
    return [agent_name(k) for k in range(n_followers)]


def follower_index(agent: object) -> int | None:
    """The 0-based index of ``"follower_k"`` (``k - 1``), None for any other name."""
    if isinstance(agent, str) and agent.startswith("follower_") and agent[9:].isdigit() and int(agent[9:]) >= 1:
        return int(agent[9:]) - 1
    return None
