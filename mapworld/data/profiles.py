"""Moved to :mod:`mapworld.core.profiles` (this path works for one more release, with a DeprecationWarning)."""

from mapworld.core.deprecation import moved_module

__getattr__ = moved_module("mapworld.data.profiles", "mapworld.core.profiles")
