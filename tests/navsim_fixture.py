"""A tiny NAVSIM data root built in NAVSIM's exact layout and schema (no binaries committed).

``build(root)`` writes, under ``root``:

- ``maps/nuplan-maps-v1.0.json`` and ``maps/us-nv-las-vegas-strip/9.15.1915/map.gpkg``: one
  junction in the nuPlan GeoPackage schema (layer names and columns as nuplan-devkit reads
  them), stored in WGS84 with ``meta.projectedCoordSystem`` = EPSG:32611 (Las Vegas UTM);
- ``data/navsim_logs/mini/<log>.pkl``: two logs of 16 frames at 2 Hz with OpenScene frame dicts;
- ``data/sensor_blobs/mini/<log>/CAM_*/<token>.jpg`` (1920 x 1080) and ``MergedPointCloud/<token>.pcd``.

Map, in UTM metres relative to ``ORIGIN`` (x east, y north):
roadblock 10 (x 0 .. 60): lanes 100 (y -3.5 .. 0) and 101 (0 .. 3.5) heading +x;
roadblock 11 (x 0 .. 60): lane 102 (y 3.5 .. 7) heading -x (oncoming);
intersection 20 (x 60 .. 80); roadblock connector 30 with connectors 200 (100 -> 103) and
201 (101 -> 104); roadblock 12 (x 80 .. 200): lanes 103, 104; walkway 40 (y 7 .. 10);
car park 50 (x 0 .. 60, y -13 .. -3.5); stop polygon 70 before the junction.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import cv2
import numpy as np
import shapely

from mapworld.data.navsim import maps
from mapworld.data.navsim.export import LOCATION_CRS, MAP_VERSIONS
from mapworld.data.navsim.logs import write_log
from mapworld.data.navsim.pcd import write_pcd

ORIGIN = np.array([664000.0, 3999000.0])
LOCATION, VERSION, CRS = "us-nv-las-vegas-strip", "9.15.1915", "EPSG:32611"
LOGS = ("2021.05.12.22.00.38_veh-35_01008_01518", "2021.06.07.18.53.26_veh-26_00005_00427")
N_FRAMES = 16
CAMS = ("CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0")
ROUTE = ["10", "30", "12"]


def _box(x0, y0, x1, y1):
    return shapely.box(ORIGIN[0] + x0, ORIGIN[1] + y0, ORIGIN[0] + x1, ORIGIN[1] + y1)


def _line(*points):
    return shapely.LineString([(ORIGIN[0] + x, ORIGIN[1] + y) for x, y in points])


def map_layers() -> dict[str, dict]:
    lanes = {100: (0, -3.5, 60, 0, 10, 0), 101: (0, 0, 60, 3.5, 10, 1), 102: (0, 3.5, 60, 7, 11, 0),
             103: (80, -3.5, 200, 0, 12, 0), 104: (80, 0, 200, 3.5, 12, 1)}
    baselines = {100: ((0, -1.75), (60, -1.75)), 101: ((0, 1.75), (60, 1.75)), 102: ((60, 5.25), (0, 5.25)),
                 103: ((80, -1.75), (200, -1.75)), 104: ((80, 1.75), (200, 1.75))}
    connectors = {200: (100, 103, ((60, -1.75), (80, -1.75))), 201: (101, 104, ((60, 1.75), (80, 1.75)))}
    boundary_lines = [((0, y), (60, y)) for y in (-3.5, 0, 3.5, 7)] + [((80, y), (200, y)) for y in (-3.5, 0, 3.5)]
    return {
        "lanes_polygons": {
            "fid": list(lanes), "geometry": [_box(*v[:4]) for v in lanes.values()],
            "lane_fid": list(lanes), "lane_group_fid": [v[4] for v in lanes.values()],
            "lane_index": [v[5] for v in lanes.values()], "speed_limit_mps": [13.4] * len(lanes),
            "left_boundary_fid": [1, 2, 3, 6, 7], "right_boundary_fid": [2, 3, 4, 7, 8]},
        "baseline_paths": {
            "fid": list(range(300, 300 + len(baselines) + len(connectors))),
            "geometry": [_line(*p) for p in baselines.values()] + [_line(*c[2]) for c in connectors.values()],
            "lane_fid": list(baselines) + [None] * len(connectors),
            "lane_connector_fid": [None] * len(baselines) + list(connectors)},
        "lane_connectors": {
            "fid": list(connectors), "geometry": [_line(*c[2]) for c in connectors.values()],
            "exit_lane_fid": [c[0] for c in connectors.values()], "entry_lane_fid": [c[1] for c in connectors.values()],
            "lane_group_connector_fid": [30, 30], "speed_limit_mps": [13.4, 13.4],
            "traffic_light_stop_line_fids": ["70", "70"]},
        "gen_lane_connectors_scaled_width_polygons": {
            "fid": [400, 401], "geometry": [_box(60, -3.5, 80, 0), _box(60, 0, 80, 3.5)],
            "lane_connector_fid": [200, 201], "left_boundary_fid": [2, 3], "right_boundary_fid": [1, 2]},
        "lane_groups_polygons": {"fid": [10, 11, 12], "geometry": [_box(0, -3.5, 60, 3.5), _box(0, 3.5, 60, 7),
                                                                    _box(80, -3.5, 200, 3.5)]},
        "lane_group_connectors": {"fid": [30], "geometry": [_box(60, -3.5, 80, 3.5)], "from_lane_group_fid": [10],
                                  "to_lane_group_fid": [12], "intersection_fid": [20]},
        "road_segments": {"fid": [90, 91], "geometry": [_box(0, -3.5, 60, 7), _box(80, -3.5, 200, 3.5)]},
        "intersections": {"fid": [20], "geometry": [_box(60, -3.5, 80, 7)]},
        "walkways": {"fid": [40], "geometry": [_box(0, 7, 200, 10)]},
        "crosswalks": {"fid": [45], "geometry": [_box(82, -3.5, 85, 3.5)]},
        "carpark_areas": {"fid": [50], "geometry": [_box(0, -13, 60, -3.5)]},
        "generic_drivable_areas": {"fid": [60], "geometry": [_box(200, -3.5, 210, 3.5)]},
        "stop_polygons": {"fid": [70], "geometry": [_box(58, -3.5, 60, 3.5)], "stop_polygon_type_fid": [2]},
        "boundaries": {"fid": list(range(1, 1 + len(boundary_lines))),
                       "geometry": [_line(*b) for b in boundary_lines]},
    }


def _token(*parts) -> str:
    return hashlib.sha256("/".join(map(str, parts)).encode()).hexdigest()[:16]


def _quaternion(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _agents(log: int, k: int, ego: np.ndarray) -> list[tuple]:
    """(name, track, global x, y, yaw, l, w, h, vx, vy) at frame k."""
    t = 0.5 * k
    out = [("vehicle", "lead", 25.0 + 8.0 * t, -1.75, 0.0, 4.5, 1.9, 1.6, 8.0, 0.0),
           ("vehicle", "oncoming", 55.0 - 10.0 * t, 5.25, math.pi, 4.8, 2.0, 1.7, -10.0, 0.0),
           ("pedestrian", "walker", 30.0, 8.5, 0.0, 0.6, 0.6, 1.8, 0.0, 0.0),
           ("traffic_cone", "cone", 20.0, -8.0, 0.0, 0.4, 0.4, 0.8, 0.0, 0.0)]
    if k >= 6:  # a car that appears mid-log, parked in the car park
        out.append(("vehicle", "late", 15.0, -10.0, 0.5 * math.pi, 4.4, 1.8, 1.5, 0.0, 0.0))
    return out


def _image(camera: int, k: int) -> np.ndarray:
    image = np.zeros((1080, 1920, 3), np.uint8)
    image[:540] = (200, 160 + 10 * camera, 120)
    image[540:] = (60, 60, 60 + 5 * k)
    cv2.line(image, (0, 800), (1919, 700 + 10 * camera), (255, 255, 255), 8)
    return image


def _points(ego: np.ndarray, agents: list[tuple]) -> np.ndarray:
    """Ground ring (z 0) plus 60 points on each agent's box at 0.5 .. 1.5 m, in the ego frame."""
    rng = np.random.default_rng(int(ego[0] * 10) % 1000)
    angle = rng.uniform(-math.pi, math.pi, 400)
    ground = np.stack([8 * np.cos(angle), 8 * np.sin(angle), np.zeros(400)])
    parts = [ground]
    c, s = math.cos(ego[2]), math.sin(ego[2])
    for _, _, x, y, _, length, width, height, _, _ in agents:
        dx, dy = x + ORIGIN[0] - ego[0], y + ORIGIN[1] - ego[1]
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        u = rng.uniform(-0.5, 0.5, (2, 60))
        parts.append(np.stack([lx + u[0] * length, ly + u[1] * width, rng.uniform(0.5, min(1.5, height), 60)]))
    xyz = np.concatenate(parts, axis=1)
    n = xyz.shape[1]
    return np.concatenate([xyz, np.full((1, n), 0.3), np.arange(n)[None] % 32, np.zeros((1, n))]).astype(np.float32)


def build(root: Path, split: str = "mini", annotated: bool = True) -> dict[str, Path]:
    """Write the data root; returns {"data": ..., "maps": ...}."""
    root = Path(root)
    maps_root, data_root = root / "maps", root / "data"
    maps.write_map(maps_root, LOCATION, VERSION, map_layers(), CRS)
    for other, (crs, _, _) in LOCATION_CRS.items():  # nuPlan's maps DB opens all four locations
        if other != LOCATION:
            maps.write_map(maps_root, other, MAP_VERSIONS[other], {}, crs)
    (data_root / "navsim_logs" / split).mkdir(parents=True, exist_ok=True)
    for log_index, log_name in enumerate(LOGS):
        frames = []
        y_lane, speed = (-1.75, 6.0) if log_index == 0 else (1.75, 4.0)
        for k in range(N_FRAMES):
            t = 0.5 * k
            x = 2.0 + speed * t
            yaw = 0.02 * math.sin(0.3 * t)
            ego = np.array([ORIGIN[0] + x, ORIGIN[1] + y_lane, yaw])
            token = _token(log_name, k)
            agents = _agents(log_index, k, ego)
            cams = {}
            for ci, cam in enumerate(CAMS):
                rel = f"{log_name}/{cam}/{token}.jpg"
                if cam in ("CAM_F0", "CAM_L0", "CAM_R0"):
                    path = data_root / "sensor_blobs" / split / rel
                    path.parent.mkdir(parents=True, exist_ok=True)
                    cv2.imwrite(str(path), cv2.cvtColor(_image(ci, k), cv2.COLOR_RGB2BGR))
                cams[cam] = {"data_path": rel, "sensor2lidar_rotation": np.eye(3),
                             "sensor2lidar_translation": np.array([1.5, 0.0, 1.6]),
                             "cam_intrinsic": np.array([[1545.0, 0, 960], [0, 1545.0, 560], [0, 0, 1]]),
                             "distortion": np.zeros(5)}
            lidar_rel = f"{log_name}/MergedPointCloud/{token}.pcd"
            write_pcd(data_root / "sensor_blobs" / split / lidar_rel, _points(ego, agents))
            c, s = math.cos(yaw), math.sin(yaw)
            boxes, names, velocities, tracks = [], [], [], []
            for name, track, ax, ay, ayaw, length, width, height, vx, vy in agents:
                dx, dy = ax + ORIGIN[0] - ego[0], ay + ORIGIN[1] - ego[1]
                boxes.append([c * dx + s * dy, -s * dx + c * dy, 0.8, length, width, height, ayaw - yaw])
                names.append(name)
                velocities.append([c * vx + s * vy, -s * vx + c * vy, 0.0])
                tracks.append(_token(log_name, track))
            red = k < 9
            frames.append({
                "token": token, "frame_idx": k, "timestamp": 1_620_857_000_000_000 + k * 500_000,
                "log_name": log_name, "log_token": _token(log_name), "scene_name": f"scene-{log_index:04d}",
                "scene_token": _token(log_name, "scene"), "map_location": LOCATION,
                "roadblock_ids": list(ROUTE), "vehicle_name": "veh-35",
                "can_bus": np.array([ego[0], ego[1], 0.0, *_quaternion(yaw), 0, 0, 9.81, speed, 0, 0, 0, 0, 0, 0, 0]),
                "lidar_path": lidar_rel, "lidar2ego_translation": np.array([0.0, 0.0, 1.9]),
                "lidar2ego_rotation": [1.0, 0.0, 0.0, 0.0],
                "ego2global_translation": np.array([ego[0], ego[1], 0.0]), "ego2global_rotation": _quaternion(yaw),
                "ego2global": np.eye(4), "lidar2ego": np.eye(4), "lidar2global": np.eye(4),
                "ego_dynamic_state": [speed, 0.0, 0.0, 0.0],
                "traffic_lights": [(200, red), (201, False)],
                "driving_command": np.array([0, 1, 0, 0]),
                "cams": cams,
                "sample_prev": frames[-1]["token"] if frames else None, "sample_next": None,
                "anns": {"gt_boxes": np.array(boxes), "gt_names": np.array(names),
                         "gt_velocity_3d": np.array(velocities), "instance_tokens": np.array(tracks),
                         "track_tokens": np.array(tracks)},
            })
            if not annotated:
                del frames[-1]["anns"]
        for a, b in zip(frames[:-1], frames[1:], strict=True):
            a["sample_next"] = b["token"]
        write_log(data_root / "navsim_logs" / split / f"{log_name}.pkl", frames)  # loadable by numpy 1 (navsim)
    return {"data": data_root, "maps": maps_root}
