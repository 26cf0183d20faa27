"""Old import paths that keep working for one release, with a ``DeprecationWarning`` naming the new one."""

from __future__ import annotations

import importlib
import warnings


def moved_module(old: str, new: str, elsewhere: dict[str, str] | None = None):
    """A module ``__getattr__`` for ``old``, whose contents now live in module ``new`` (the names in
    ``elsewhere`` in the module it maps them to). The warning points at the caller's line."""

    def __getattr__(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        target = (elsewhere or {}).get(name, new)
        value = getattr(importlib.import_module(target), name)
        warnings.warn(f"{old}.{name} moved to {target}.{name}; the old path goes in the next release",
                      DeprecationWarning, stacklevel=2)
        return value

    return __getattr__
