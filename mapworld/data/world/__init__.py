"""The embedded driving world: procedural maps, traffic, expert ego and NAVSIM-shaped samples."""

from .config import OOD_STATS, SCENARIO_TYPES, SPLITS, WorldConfig, WorldStats, split_identity
from .generator import EmbeddedWorld

__all__ = ["EmbeddedWorld", "WorldConfig", "WorldStats", "OOD_STATS", "SCENARIO_TYPES", "SPLITS", "split_identity"]
