"""Scripted policies that act on the env's observations only (no privileged state)."""

from baselines.paper_controller import PaperController
from baselines.pure_pursuit import PurePursuitController, PurePursuitGains
from baselines.simple import RandomPolicy, ZeroPolicy

__all__ = ["PaperController", "PurePursuitController", "PurePursuitGains", "RandomPolicy", "ZeroPolicy"]
