"""Figures of an episode (:mod:`.plots`: tracks, errors); needs the ``render`` extra (matplotlib)."""
