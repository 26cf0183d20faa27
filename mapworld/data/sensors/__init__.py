"""Sensors of the embedded world: LiDAR ray casting, three front cameras, TransFuser's features."""

from ...core.targets import lidar_feature_from_counts, lidar_histogram
from .camera import camera_feature, render_cameras, views
from .lidar import cast
from .scene3d import Prisms, Structures, roadside_structures, scene_prisms

__all__ = ["Prisms", "Structures", "camera_feature", "cast", "lidar_feature_from_counts", "lidar_histogram",
           "render_cameras", "roadside_structures", "scene_prisms", "views"]
