"""Moved: the reference plans to :mod:`mapworld.metrics.reference`, ``score_planner`` to
:mod:`mapworld.scoring` (this path works for one more release, with a DeprecationWarning)."""

from mapworld.core.deprecation import moved_module

_reference = moved_module("mapworld.metrics.score", "mapworld.metrics.reference")
_scoring = moved_module("mapworld.metrics.score", "mapworld.scoring")


def __getattr__(name: str):
    return (_scoring if name == "score_planner" else _reference)(name)
