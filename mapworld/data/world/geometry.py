"""Moved to :mod:`mapworld.core.geometry` (this path works for one more release, with a DeprecationWarning)."""

from mapworld.core.deprecation import moved_module

__getattr__ = moved_module("mapworld.data.world.geometry", "mapworld.core.geometry")
