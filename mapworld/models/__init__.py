"""The zoo: one shared PlannerModule, a registry, one file per planner family."""

from . import diffusiondrive, ego_mlp, law, map_world, reference, transfuser, wote  # noqa: F401  (importing a model file registers it)
from .planner import PlannerModule, PlannerOutput
from .registry import create_model, list_models, register_model

__all__ = ["PlannerModule", "PlannerOutput", "create_model", "list_models", "register_model"]
