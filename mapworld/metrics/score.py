"""Moved: the reference plans to :mod:`mapworld.metrics.reference`, ``score_planner`` to
:mod:`mapworld.scoring` (this path works for one more release, with a DeprecationWarning)."""

from mapworld.core.deprecation import moved_module

__getattr__ = moved_module("mapworld.metrics.score", "mapworld.metrics.reference", {"score_planner": "mapworld.scoring"})
