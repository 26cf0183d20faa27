"""Old import paths that keep working for one release, with a ``DeprecationWarning`` naming the new one."""

from __future__ import annotations

import importlib
import warnings


def moved_module(old: str, new: str):
    """A module ``__getattr__`` for ``old``, whose contents now live in module ``new``."""

    def __getattr__(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        value = getattr(importlib.import_module(new), name)
        warnings.warn(f"{old}.{name} moved to {new}.{name}; the old path goes in the next release",
                      DeprecationWarning, stacklevel=2)
        return value

    return __getattr__
