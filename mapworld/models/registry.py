"""A small model registry in the style of timm: ``@register_model``, ``list_models``, ``create_model``.

An entry is a class or function that builds a :class:`~mapworld.models.planner.PlannerModule`;
its registered name is the zoo name (the YAML in ``zoo/`` and the leaderboard row).
"""

from __future__ import annotations

import fnmatch
import importlib
from collections.abc import Callable

_ENTRYPOINTS: dict[str, Callable] = {}


def register_model(name: str) -> Callable:
    """Class or factory decorator: ``@register_model("transfuser")``."""

    def add(fn: Callable) -> Callable:
        if name in _ENTRYPOINTS and _ENTRYPOINTS[name] is not fn:
            raise ValueError(f"model {name!r} is registered twice ({_ENTRYPOINTS[name]} and {fn})")
        _ENTRYPOINTS[name] = fn
        return fn

    return add


def list_models(pattern: str = "*") -> list[str]:
    """Registered model names matching a shell-style ``pattern``, sorted."""
    return sorted(n for n in _ENTRYPOINTS if fnmatch.fnmatch(n, pattern))


def create_model(name: str, **overrides):
    """Build the registered model ``name`` with keyword overrides of its defaults."""
    if name not in _ENTRYPOINTS:
        raise ValueError(f"unknown model {name!r}; registered: {', '.join(list_models()) or 'none'}")
    return _ENTRYPOINTS[name](**overrides)


def registered_name(cls) -> str | None:
    """The zoo name a class is registered under, or None."""
    return next((name for name, fn in _ENTRYPOINTS.items() if fn is cls), None)


def class_at(class_path: str) -> type:
    """The class a config's ``class_path`` names (``package.module.Class``); ValueError naming it if none."""
    module, _, name = class_path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError):
        raise ValueError(f"class_path {class_path!r}: no such class") from None
