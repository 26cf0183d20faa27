"""NAVSIM TransFuser's features and targets computed from frame dicts, sensor files and the map.

Each function follows ``navsim/agents/transfuser/transfuser_features.py`` (navsim@0a380a9;
../shared/reference/navsim-data-and-metrics.md, section 2) at the size of a sensor profile;
at the ``paper`` profile they are NAVSIM's sizes. ``frames`` is one scene window and ``h``
the index of its current frame (``num_history_frames - 1``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import shapely

from ...core import raster, targets
from ...core.geometry import poses_to_local, to_local
from ...core.profiles import CROP_ROWS, CROP_SIDE_COLS, SensorProfile
from ...core.targets import lidar_histogram, nearest_vehicle_targets
from ...core.timegrid import NUM_TRAJECTORY  # TrajectorySampling(time_horizon=4, interval_length=0.5)
from . import maps
from .logs import NavsimDataError, global_pose
from .pcd import read_pcd

BEV_RADIUS = 32.0  # TransfuserConfig.bev_radius: get_proximal_map_objects square half-side


def read_image(path: Path, token: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB, as ``np.array(PIL.Image.open(path))``."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise NavsimDataError(f"{path}: camera image missing or unreadable (token {token})")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def stitch_cameras(l0: np.ndarray, f0: np.ndarray, r0: np.ndarray, profile: SensorProfile) -> np.ndarray:
    """``camera_feature`` (3, H, W) float32 in [0, 1]: crop ``[28:-28]`` rows of all three and
    ``[416:-416]`` columns of L0 and R0, stitch L0 | F0 | R0, ``cv2.resize`` to the profile, /255."""
    crops = [img[CROP_ROWS:-CROP_ROWS, cols] for img, cols in
             ((l0, slice(CROP_SIDE_COLS, -CROP_SIDE_COLS)), (f0, slice(None)), (r0, slice(CROP_SIDE_COLS, -CROP_SIDE_COLS)))]
    if any(c.size == 0 for c in crops) or len({c.shape[0] for c in crops}) != 1:
        raise NavsimDataError(f"camera images of shapes {[i.shape for i in (l0, f0, r0)]} leave no common crop; "
                              "NAVSIM's cameras are 1920 x 1080")
    stitched = cv2.resize(np.concatenate(crops, axis=1), (profile.camera_width, profile.camera_height))
    return np.ascontiguousarray(stitched.transpose(2, 0, 1)).astype(np.float32) / np.float32(255.0)


def camera_feature(frame: dict, sensor_root: Path, profile: SensorProfile) -> np.ndarray:
    cams = frame["cams"]
    images = [read_image(sensor_root / cams[name]["data_path"], frame["token"]) for name in ("CAM_L0", "CAM_F0", "CAM_R0")]
    return stitch_cameras(*images, profile)


def lidar_feature(frame: dict, sensor_root: Path, profile: SensorProfile) -> np.ndarray:
    """``lidar_feature`` (1, X, Y): the histogram of the merged cloud above 0.2 m (ego frame)."""
    path = sensor_root / frame["lidar_path"]
    if not path.is_file():
        raise NavsimDataError(f"{path}: point cloud missing (token {frame['token']})")
    return lidar_histogram(read_pcd(path), profile.lidar_pixels_per_meter)


def ego_status(frame: dict) -> np.ndarray:
    """``status_feature`` (8,) = driving command (4), velocity (2), acceleration (2) (``ego_dynamic_state``)."""
    dynamic = np.asarray(frame["ego_dynamic_state"], np.float32)
    return np.concatenate([np.asarray(frame["driving_command"], np.float32).reshape(4), dynamic[:2], dynamic[2:4]])


def relative_poses(frames: list[dict], indices, h: int) -> np.ndarray:
    """Global poses of ``frames[indices]`` in the frame of ``frames[h]`` (float32 (N, 3))."""
    origin = global_pose(frames[h])
    return poses_to_local(np.stack([global_pose(frames[i]) for i in indices]), origin).astype(np.float32)


def history(frames: list[dict], h: int, num_history: int = 4) -> np.ndarray:
    """Past poses (4, 3) of the history frames, the current one last at (0, 0, 0)."""
    return relative_poses(frames, range(h - num_history + 1, h + 1), h)


def trajectory(frames: list[dict], h: int) -> np.ndarray:
    """``trajectory`` (8, 3): frames h+1 ... h+8 relative to frame h (``Scene.get_future_trajectory``, no
    interpolation)."""
    return relative_poses(frames, range(h + 1, h + 1 + NUM_TRAJECTORY), h)


def annotation_boxes(frame: dict) -> tuple[np.ndarray, np.ndarray]:
    """(N, 5) boxes x, y, heading, length, width in the frame's ego frame and (N,) names."""
    anns = frame["anns"]
    boxes = np.asarray(anns["gt_boxes"], np.float64).reshape(-1, 7)
    names = np.asarray(anns["gt_names"]).astype(str).reshape(-1)
    if len(names) != len(boxes):
        raise NavsimDataError(f"frame {frame['token']}: anns has {len(boxes)} gt_boxes but {len(names)} gt_names")
    return boxes[:, [0, 1, 6, 3, 4]], names


def agent_targets(frame: dict) -> dict[str, np.ndarray]:
    """``agent_states`` (30, 5) / ``agent_labels`` (30,): vehicles within +-32 m, nearest first."""
    boxes, names = annotation_boxes(frame)
    return nearest_vehicle_targets(boxes[names == "vehicle"])


def boxes_to_global(boxes: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Boxes (N, 5) in the ego frame of global ``pose`` -> the map frame (heading added, not wrapped)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    out = boxes.copy()
    out[:, 0] = pose[0] + c * boxes[:, 0] - s * boxes[:, 1]
    out[:, 1] = pose[1] + s * boxes[:, 0] + c * boxes[:, 1]
    out[:, 2] = boxes[:, 2] + pose[2]
    return out


def _local_rings(geometries, origin: np.ndarray, grid: raster.Grid) -> list[np.ndarray]:
    return [grid.pixels(to_local(r, origin)) for r in raster.polygon_rings(geometries)]


def bev_map_layers(nuplan_map: maps.NuPlanMap, pose: np.ndarray, profile: SensorProfile) -> np.ndarray:
    """BEV classes 1-3 (H, W) uint8 around the global rear-axle ``pose``: road = LANE and INTERSECTION
    polygons, walkways, centerline = the baseline paths of the LANEs and LANE_CONNECTORs found
    (2 px at 0.25 m). Objects are those of the +-32 m axis-aligned square (``get_proximal_map_objects``)."""
    grid = raster.bev_grid(profile)
    x, y = float(pose[0]), float(pose[1])
    lanes, inter, walk = (nuplan_map.layer(n) for n in (maps.LANE, maps.INTERSECTION, maps.WALKWAYS))
    road = list(lanes.geometry[lanes.proximal(x, y, BEV_RADIUS)]) + list(inter.geometry[inter.proximal(x, y, BEV_RADIUS)])
    lines = [shapely.get_coordinates(g) for g in baseline_paths_near(nuplan_map, x, y, BEV_RADIUS)]
    return targets.bev_map_layers(grid, _local_rings(road, pose, grid),
                                  _local_rings(walk.geometry[walk.proximal(x, y, BEV_RADIUS)], pose, grid),
                                  [grid.pixels(to_local(line, pose)) for line in lines], profile.bev_resolution)


def baseline_paths_near(nuplan_map: maps.NuPlanMap, x: float, y: float, radius: float) -> list:
    """Baseline paths of the LANEs and LANE_CONNECTORs of the square (lanes by polygon, connectors by line)."""
    paths = nuplan_map.layer(maps.BASELINE_PATHS)
    lanes, connectors = nuplan_map.layer(maps.LANE), nuplan_map.layer(maps.LANE_CONNECTOR)
    wanted = {("lane_fid", fid) for fid in lanes.ids[lanes.proximal(x, y, radius)]}
    wanted |= {("lane_connector_fid", fid) for fid in connectors.ids[connectors.proximal(x, y, radius)]}
    out = []
    for col in ("lane_fid", "lane_connector_fid"):
        refs = paths.column(col, str(nuplan_map.path))
        out += [g for g, ref in zip(paths.geometry, refs, strict=True) if (col, ref) in wanted]
    return out


def bev_semantic(map_layers: np.ndarray, frame: dict, profile: SensorProfile, origin_frame: dict | None = None
                 ) -> np.ndarray:
    """The 7-class BEV map (H, W) int64: ``map_layers`` plus the boxes of ``frame`` painted in class order.

    Boxes are in ``frame``'s ego frame; with ``origin_frame`` they are moved into that frame's
    (the future BEV targets keep the current frame)."""
    boxes, names = annotation_boxes(frame)
    if origin_frame is not None and len(boxes):
        world = boxes_to_global(boxes, global_pose(frame))
        boxes = np.concatenate([poses_to_local(world[:, :3], global_pose(origin_frame)), boxes[:, 3:]], 1)
    return targets.bev_semantic(map_layers, raster.bev_grid(profile), boxes, names)
