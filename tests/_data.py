"""Where the tests find the shared data sets (the real CARMEN logs and their references):
``$PLATOON_SHARED_DATA`` if set, else ``shared/data`` beside the repository (``../shared/data``
from its root). Tests that need the data skip when the folder is missing."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SHARED_DATA", "shared_data"]


def shared_data() -> Path:
    """The shared data folder (it may not exist)."""
    env = os.environ.get("PLATOON_SHARED_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data"


SHARED_DATA = shared_data()
