"""The ``platoon`` command: the top of the project. It sits above every package it runs —
:mod:`platoon_env` (``demo``, ``slam-log``), :mod:`baselines` and :mod:`training` (``train``,
``evaluate``) — and nothing imports it back. ``python -m platoon_cli ...`` runs it like ``platoon ...``."""

from platoon_cli.main import build_parser, main

__all__ = ["main", "build_parser"]
