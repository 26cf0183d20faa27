"""The ``scene`` scoring context (docs/contract.md) of a NAVSIM scene, from its frames and the nuPlan map.

What NAVSIM's metric cache computes (navsim@0a380a9 ``metric_caching/metric_cache_processor.py``,
``pdm_planner/observation/pdm_occupancy_map.py`` / ``pdm_observation.py``) is rasterised
into the same fixed grid as the embedded world (0.25 m, x in [-24, 104), y in [-56, 56)):

- ``drivable``: polygons of :data:`maps.DRIVABLE_LAYERS` around the ego (``PDMDrivableMap``);
- ``lane_id``: the lane polygons of that area, numbered per scene (connectors not painted, as
  in the world); ``intersection``: intersections;
- ``oncoming``: everywhere outside the route's lanes and lane connectors, i.e. NAVSIM's
  "centre not in an on-route lane" (``pdm_scorer._calculate_ego_area``);
- ``light_id`` / ``light_red``: on-route lane connectors named in the frames' ``traffic_lights``,
  red at 10 Hz holding each 2 Hz frame's state for 0.5 s (v2 ``_interpolate_traffic_light_status``);
- ``route``: baseline paths followed from the ego's lane through the route's roadblocks (the
  centerline of PDM-Closed; see :func:`route_centerline`);
- agents: the annotated boxes of frames h ... h+10 tracked by ``track_token``, moved to the
  current frame and interpolated linearly to 10 Hz (``_interpolate_gt_observation``); a track
  is valid between its first and last sighting;
- ego: states of the logged poses interpolated to 10 Hz (``expert_future``, ``ego_past``).
"""

from __future__ import annotations

import numpy as np
import shapely

from ...core import raster
from ...core.ego import ego_states
from ...core.geometry import poses_to_local, to_local, wrap_angle
from ...core.scene import AGENT_CLASSES, MAX_LIGHTS, NO_VERTEX, ROUTE_VERTICES, SCENE_GRID, route_points
from ...core.timegrid import DT, FRAME_INTERVAL_S, FRAME_STEPS, HORIZON_STEPS, PAST_STEPS
from . import maps
from .features import annotation_boxes, boxes_to_global
from .logs import global_pose

# map objects within this square half-side: the whole scene raster (its far corners are 118 m away).
# NAVSIM's metric cache uses 100 m; what lies between is beyond the reach of a 4 s plan.
MAP_RADIUS = 120.0
ROUTE_LENGTH = 250.0  # m of centerline followed ahead of the ego's lane ...
ROUTE_BEHIND = 25.0  # ... and behind it
FALLBACK_SPEED_LIMIT = 15.0  # m/s, PDM-Closed IDM fallback speed
MOVING_SPEED = 0.05  # m/s


def frame_boxes_global(frame: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(N, 5) global boxes, names, track tokens and (N, 2) global velocities (m/s) of one annotated frame
    (``gt_velocity_3d`` is in the frame's ego frame: navsim's ``annotations_to_detection_tracks`` rotates it
    by the ego heading)."""
    boxes, names = annotation_boxes(frame)
    pose = global_pose(frame)
    world = boxes_to_global(boxes, pose)
    v = np.asarray(frame["anns"]["gt_velocity_3d"], np.float64).reshape(-1, 3)[:, :2]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    tracks = np.asarray(frame["anns"]["track_tokens"]).astype(str).reshape(-1)
    return world, names, tracks, np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], -1)


def interpolate_poses(poses: np.ndarray, times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Poses (N, 3) at ``times`` linearly interpolated at ``at`` (heading unwrapped, then wrapped)."""
    heading = np.unwrap(poses[:, 2])
    return np.stack([np.interp(at, times, poses[:, 0]), np.interp(at, times, poses[:, 1]),
                     wrap_angle(np.interp(at, times, heading))], 1)


def agent_tracks(frames: list[dict], h: int, origin: np.ndarray, max_agents: int) -> dict[str, np.ndarray]:
    """``agent_boxes`` (T, A, 5), ``agent_class``, ``agent_valid``, ``agent_moving`` over 0 ... 5 s at 10 Hz and
    ``agent_velocity`` (A, 2), the logged velocity at t = 0 in the frame of ``origin``."""
    seen: dict[str, list] = {}
    c, s = np.cos(origin[2]), np.sin(origin[2])
    for k in range(h, min(h + HORIZON_STEPS // FRAME_STEPS + 1, len(frames))):
        world, names, tracks, velocities = frame_boxes_global(frames[k])
        for box, name, track, v in zip(world, names, tracks, velocities, strict=True):
            local_v = (c * v[0] + s * v[1], -s * v[0] + c * v[1])
            seen.setdefault(track, []).append(((k - h) * FRAME_INTERVAL_S, box, name, local_v))
    t = np.arange(HORIZON_STEPS) * DT
    boxes = np.zeros((HORIZON_STEPS, max_agents, 5), np.float32)
    valid = np.zeros((HORIZON_STEPS, max_agents), bool)
    moving = np.zeros((HORIZON_STEPS, max_agents), bool)
    cls = np.zeros(max_agents, np.int64)
    rows = []
    for track in sorted(seen):
        obs = seen[track]
        times = np.array([o[0] for o in obs])
        poses = interpolate_poses(np.stack([o[1][:3] for o in obs]), times, t)
        live = (t >= times[0] - 1e-9) & (t <= times[-1] + 1e-9)
        speed = np.interp(t, times, [np.hypot(*o[3]) for o in obs])
        local = poses_to_local(poses, origin)
        name = obs[0][2]
        label = AGENT_CLASSES.index(name) if name in AGENT_CLASSES else AGENT_CLASSES.index("generic_object")
        # dimensions from the first sighting (StateInterpolator keeps the first box's size)
        velocity0 = obs[0][3] if live[0] else (0.0, 0.0)
        rows.append((np.hypot(*local[0, :2]) if live[0] else 1e3 + np.hypot(*local[0, :2]), local, obs[0][1][3:5],
                     live, speed, label, velocity0))
    rows.sort(key=lambda r: r[0])
    velocity = np.zeros((max_agents, 2), np.float32)
    for j, (_, local, size, live, speed, label, velocity0) in enumerate(rows[:max_agents]):
        boxes[:, j, :3], boxes[:, j, 3:] = local, size
        valid[:, j], moving[:, j], cls[j], velocity[j] = live, live & (speed > MOVING_SPEED), label, velocity0
    boxes[~valid] = 0
    return {"agent_boxes": boxes, "agent_class": cls, "agent_valid": valid, "agent_moving": moving,
            "agent_velocity": velocity}


def route_lanes(nuplan_map: maps.NuPlanMap, roadblock_ids: list[str]) -> tuple[list[str], list[str]]:
    """(lane ids, lane connector ids) inside the route's roadblocks / roadblock connectors (``interior_edges``)."""
    blocks = set(map(str, roadblock_ids))
    lanes = nuplan_map.layer(maps.LANE)
    connectors = nuplan_map.layer(maps.LANE_CONNECTOR)
    where = str(nuplan_map.path)
    lane_ids = [fid for fid, g in zip(lanes.ids, lanes.column("lane_group_fid", where), strict=True) if g in blocks]
    conn_ids = [fid for fid, g in zip(connectors.ids, connectors.column("lane_group_connector_fid", where),
                                      strict=True) if g in blocks]
    return lane_ids, conn_ids


def _baseline(nuplan_map: maps.NuPlanMap, column: str, fid: str) -> np.ndarray | None:
    paths = nuplan_map.layer(maps.BASELINE_PATHS)
    hits = np.flatnonzero(paths.column(column, str(nuplan_map.path)) == fid)
    return shapely.get_coordinates(paths.geometry[hits[0]]) if len(hits) else None


def route_centerline(nuplan_map: maps.NuPlanMap, roadblock_ids: list[str], pose: np.ndarray,
                     route: tuple[list[str], list[str]] | None = None) -> np.ndarray | None:
    """Global centerline (N, 2) of the route from the ego's lane, or None without a route lane.

    PDM-Closed's ``_get_starting_lane`` picks the on-route lane (or connector) under the ego
    with the smallest heading error, and a Dijkstra over route lanes joins baseline paths. In
    a route every lane leads to one successor in the route, so the search reduces to
    following, from the starting lane, the successor inside the route (lane -> connector with
    ``exit_lane_fid`` = lane -> its ``entry_lane_fid``) until :data:`ROUTE_LENGTH` m or the route ends,
    and likewise backwards for :data:`ROUTE_BEHIND` m (``scene.route`` starts 20 m behind the ego).
    """
    lane_ids, conn_ids = route or route_lanes(nuplan_map, roadblock_ids)
    where = str(nuplan_map.path)
    lanes, connectors = nuplan_map.layer(maps.LANE), nuplan_map.layer(maps.LANE_CONNECTOR)
    conn_polys = nuplan_map.layer(maps.LANE_CONNECTOR_POLYGON)
    candidates = []  # (heading error, distance, kind, fid, line)
    ego = shapely.Point(float(pose[0]), float(pose[1]))
    for kind, ids in (("lane_fid", lane_ids), ("lane_connector_fid", conn_ids)):
        for fid in ids:
            line = _baseline(nuplan_map, kind, fid)
            if line is None or len(line) < 2:
                continue
            if kind == "lane_fid":
                polygon = lanes.geometry[lanes.index[fid]]
            else:
                hits = np.flatnonzero(conn_polys.column("lane_connector_fid", where) == fid)
                polygon = conn_polys.geometry[hits[0]] if len(hits) else shapely.buffer(shapely.LineString(line), 1.5)
            seg = int(np.argmin(np.hypot(*(line - pose[:2]).T)))
            a, b = line[max(seg - 1, 0)], line[min(seg + 1, len(line) - 1)]
            err = abs(float(wrap_angle(np.arctan2(b[1] - a[1], b[0] - a[0]) - pose[2])))
            candidates.append((0 if polygon.contains(ego) else 1, err, polygon.distance(ego), kind, fid, line))
    if not candidates:
        return None
    _, _, _, kind, fid, line = min(candidates, key=lambda c: c[:3])
    route_lane_set, route_conn_set = set(lane_ids), set(conn_ids)
    exits = connectors.column("exit_lane_fid", where)
    entries = connectors.column("entry_lane_fid", where)

    def follow(kind: str, fid: str, forward: bool, limit: float) -> list[np.ndarray]:
        """Baselines from ``fid``'s neighbour on, inside the route, until ``limit`` metres."""
        pieces, length, visited = [], 0.0, {fid}
        while length < limit:
            if kind == "lane_fid":  # a lane's successors / predecessors are connectors
                ends = exits if forward else entries
                nxt = [c for c, e in zip(connectors.ids, ends, strict=True) if e == fid and c in route_conn_set]
                kind = "lane_connector_fid"
            else:
                end = (entries if forward else exits)[connectors.index[fid]]
                nxt = [end] if end in route_lane_set else []
                kind = "lane_fid"
            nxt = [n for n in nxt if n not in visited]
            line = _baseline(nuplan_map, kind, nxt[0]) if nxt else None
            if line is None:
                break
            fid = nxt[0]
            visited.add(fid)
            pieces.append(line)
            length += float(np.hypot(*np.diff(line, axis=0).T).sum())
        return pieces

    # behind the ego too: scene.route starts 20 m back
    behind = follow(kind, fid, forward=False, limit=ROUTE_BEHIND)[::-1]
    return np.concatenate([*behind, line, *follow(kind, fid, forward=True, limit=ROUTE_LENGTH)])


def _proximal(nuplan_map: maps.NuPlanMap, name: str, pose: np.ndarray) -> tuple[np.ndarray, list]:
    layer = nuplan_map.layer(name)
    rows = layer.proximal(float(pose[0]), float(pose[1]), MAP_RADIUS)
    return layer.ids[rows], list(layer.geometry[rows])


def _fill(shape, dtype, polys, origin, value=1) -> np.ndarray:
    canvas = np.zeros(shape, dtype)
    rings = [SCENE_GRID.pixels(to_local(r, origin)) for r in raster.polygon_rings(polys)]
    raster.fill_each(canvas, rings, value)
    return canvas


def map_context(nuplan_map: maps.NuPlanMap, frames: list[dict], h: int,
                drivable_layers: tuple[str, ...] = maps.DRIVABLE_LAYERS) -> dict[str, np.ndarray]:
    """The map rasters, lights, route and speed limit of ``scene`` around frame ``h``."""
    origin = global_pose(frames[h])
    g = SCENE_GRID
    shape = (g.height, g.width)
    drivable_polys = [p for name in drivable_layers for p in _proximal(nuplan_map, name, origin)[1]]
    drivable = _fill(shape, np.uint8, drivable_polys, origin)
    intersection = _fill(shape, np.uint8, _proximal(nuplan_map, maps.INTERSECTION, origin)[1], origin)
    lane_id = np.zeros(shape, np.int16)
    lane_ids, lane_polys = _proximal(nuplan_map, maps.LANE, origin)
    for i, poly in enumerate(lane_polys):
        raster.fill_each(lane_id, [g.pixels(to_local(r, origin)) for r in raster.polygon_rings([poly])], i + 1)
    # every lane connector near the ego, one bit each: NAVSIM's multiple-lanes test counts them beside the lanes
    _, connectors = _proximal(nuplan_map, maps.LANE_CONNECTOR_POLYGON, origin)
    connector_bits = raster.bit_planes(shape, [g.pixels(to_local(raster.polygon_rings([connectors[j]])[0], origin))
                                               for j in raster.nearest_first(connectors, origin)])
    roadblocks = [str(r) for r in frames[h]["roadblock_ids"]]
    route_lane_ids, route_conn_ids = route_lanes(nuplan_map, roadblocks)
    lanes = nuplan_map.layer(maps.LANE)
    conn_polys = nuplan_map.layer(maps.LANE_CONNECTOR_POLYGON)
    conn_ref = conn_polys.column("lane_connector_fid", str(nuplan_map.path))
    conn_polygon = {ref: conn_polys.geometry[i] for i, ref in enumerate(conn_ref)}
    on_route = [lanes.geometry[lanes.index[f]] for f in route_lane_ids] + [conn_polygon[f] for f in route_conn_ids
                                                                           if f in conn_polygon]
    route_area = _fill(shape, np.uint8, on_route, origin)
    oncoming = 1 - route_area
    # the exact edges of the two areas NAVSIM tests per point (DAC corners, DDC centre)
    drivable_sd = raster.signed_distance(drivable, g, origin, raster.boundary_index(shapely.union_all(drivable_polys)))
    route_sd = raster.signed_distance(route_area, g, origin, raster.boundary_index(shapely.union_all(on_route)))
    # lights: on-route connectors named in any frame's traffic_lights, numbered in order of appearance
    frame_steps = range(h, min(h + HORIZON_STEPS // FRAME_STEPS + 1, len(frames)))
    lit: list[str] = []
    route_conn_set = set(route_conn_ids)
    for k in frame_steps:
        for conn, _ in frames[k]["traffic_lights"]:
            conn = str(int(conn)) if not isinstance(conn, str) else conn
            if conn in route_conn_set and conn not in lit and conn in conn_polygon and len(lit) < MAX_LIGHTS:
                lit.append(conn)
    light_id = np.zeros(shape, np.uint8)
    for i, conn in enumerate(lit):
        raster.fill_each(light_id, [g.pixels(to_local(r, origin)) for r in raster.polygon_rings([conn_polygon[conn]])], i + 1)
    light_red = np.zeros((MAX_LIGHTS, HORIZON_STEPS), bool)
    for t in range(HORIZON_STEPS):
        k = min(h + t // FRAME_STEPS, len(frames) - 1)
        red = {str(int(c)) if not isinstance(c, str) else c for c, is_red in frames[k]["traffic_lights"] if is_red}
        for i, conn in enumerate(lit):
            light_red[i, t] = conn in red
    line = route_centerline(nuplan_map, roadblocks, origin, (route_lane_ids, route_conn_ids))
    if line is None:
        route, route_valid = np.zeros((200, 3), np.float32), np.zeros(200, bool)
        route_vertex_s = np.full(ROUTE_VERTICES, NO_VERTEX, np.float32)
    else:
        route, route_valid, route_vertex_s = route_points(line, origin)
    limits = lanes.columns.get("speed_limit_mps")
    speed = FALLBACK_SPEED_LIMIT
    if limits is not None and route_lane_ids:
        values = [float(limits[lanes.index[f]]) for f in route_lane_ids
                  if limits[lanes.index[f]] is not None and np.isfinite(float(limits[lanes.index[f]]))]
        speed = float(np.median(values)) if values else FALLBACK_SPEED_LIMIT
    return {"drivable": drivable.view(bool), "drivable_sd": drivable_sd, "lane_id": lane_id,
            "connector_bits": connector_bits,
            "intersection": intersection.view(bool), "oncoming": oncoming.view(bool), "route_area_sd": route_sd, "light_id": light_id, "light_red": light_red, "route": route,
            "route_valid": route_valid, "route_vertex_s": route_vertex_s, "speed_limit": np.array([speed], np.float32)}


def ego_context(frames: list[dict], h: int, first: int) -> dict[str, np.ndarray]:
    """``ego_state``, ``ego_past``, ``ego_past_states`` and ``expert_future`` from the logged poses at 10 Hz.

    ``first`` is the earliest log frame used (history); velocities and accelerations are the frames'
    ``ego_dynamic_state`` (interpolated between frames), steering and yaw rates derived from the poses.
    """
    idx = range(first, min(h + HORIZON_STEPS // FRAME_STEPS + 1, len(frames)))
    times = np.array([(k - h) * FRAME_INTERVAL_S for k in idx])
    poses = np.stack([global_pose(frames[k]) for k in idx])
    dynamic = np.stack([np.asarray(frames[k]["ego_dynamic_state"], np.float64)[:4] for k in idx])
    t = np.round(np.arange(-(PAST_STEPS - 1), HORIZON_STEPS) * DT, 6)  # -1.5 ... 5.0 s
    p10 = interpolate_poses(poses, times, t)
    speed = np.interp(t, times, np.hypot(dynamic[:, 0], dynamic[:, 1]))
    accel = np.interp(t, times, dynamic[:, 2])
    origin = global_pose(frames[h])
    now = PAST_STEPS - 1
    states = ego_states(p10, speed, accel, range(0, now + 1), origin)
    # body-frame velocity and acceleration as logged (NAVSIM's EgoState.build_from_rear_axle takes them)
    states[:, 3:7] = np.stack([np.interp(t[:now + 1], times, dynamic[:, c]) for c in range(4)], 1)
    return {
        "ego_state": states[now],
        "ego_past": poses_to_local(p10[:PAST_STEPS], origin).astype(np.float32),
        "ego_past_states": states[:now],
        "expert_future": poses_to_local(p10[now:], origin).astype(np.float32),
    }
