"""PDM-Closed, the planner NAVSIM's metric cache runs for the EP normaliser, batched over scenes.

Follows navsim's ``PDMClosedPlanner`` as ``metric_cache_processor.py`` builds it, from what is
observed at t = 0 only:

* **observation** (``observation/pdm_observation.py`` ``update``, ``pdm_object_manager.py``): the
  agents' boxes at t = 0; vehicles, pedestrians and bicycles (nuPlan's ``AGENT_TYPES``; the
  nearest 50 / 25 / 10 to the ego centre) move at their logged t = 0 speed (``scene.agent_velocity``)
  along their heading (turned by pi when the velocity points backwards), the other objects (the nearest 50) stay; the occupancy is sampled
  every 0.2 s (``observation_sample_res=2``); the on-route connectors red at t = 0 are obstacles;
* **proposals** (``proposal/pdm_generator.py``, ``proposal/batch_idm_policy.py``): the route
  centerline and its parallels 1 m to the right and left, each with five IDM policies (target
  speed {0.2, ..., 1.0} x the speed limit, minimum gap 1 m, headway 1.5 s, a_max 1.5 m/s^2,
  decel_max 3 m/s^2, acceleration exponent 10, the acceleration clipped to [-decel_max, a_max],
  explicit Euler at 0.1 s). The leading object is searched every second step (``leading_agent_
  update_rate=2``; at odd steps the previous row is kept, at step 1 the zero row the generator
  starts from) among the objects that meet the corridor ahead (the path's vertices over the fastest
  policy's 5 s, ``scene.route_vertex_s``, buffered by half the ego width with square caps) and whose
  centroid projects ahead of the ego; the nearest by footprint distance, its speed projected on the
  ego heading (0 for static objects and red lights). Poses lie on the path at the IDM progress (the t = 0 pose is the ego's projection);
* **selection** (``abstract_pdm_closed_planner.py``): the 15 proposals are simulated from the ego
  state and scored against that observation by the version's scorer without history (v1 PDMS;
  v2 EPDMS without EC, ``_aggregate_pdm_scores``); the first best is kept.

The kept proposal is then scored against the logged scene (``scene``), which is what the EP
normaliser compares with. Red connectors are read from the route points on ``scene.light_id``
cells (the scene carries no connector polygons): their footprint distance is the arclength from
the ego's front to the first such point.
"""

from __future__ import annotations

import math

import torch

from ..core.ego import EGO_CENTER_SHIFT, EGO_FRONT, EGO_LENGTH, EGO_REAR, EGO_WIDTH
from ..core.geometry import box_corners
from ..core.scene import NO_VERTEX
from .areas import ego_points, lookup
from .pdms import sub_scores, v1_aggregate, v1_multiplier, v2_aggregate, v2_multiplier
from .progress import project_signed
from .simulation import DT, NUM_STATES, simulate, wrap

SPEED_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
LATERAL_OFFSETS = (0.0, -1.0, 1.0)  # the centerline first, then navsim's lateral_offsets=[-1.0, 1.0]
IDM = {"min_gap": 1.0, "headway": 1.5, "a_max": 1.5, "decel_max": 3.0, "exponent": 10}
AGENT_CAPS = {1: 50, 2: 25, 3: 10}  # vehicle, pedestrian, bicycle: PDMObjectManager's MAX_DYNAMIC_OBJECTS
STATIC_CAP = 50
OBSERVATION_RESOLUTION = 2  # steps per occupancy map
LEAD_UPDATE = 2  # steps between leading-agent searches
HORIZON_S = 5.0  # the planner's trajectory sampling (4 s proposals + 1 s), which sizes the corridor
FAR = 1e6


def _nearest(mask: torch.Tensor, distance: torch.Tensor, cap: int) -> torch.Tensor:
    """``mask`` (B, A) kept only for its ``cap`` smallest ``distance`` entries per row."""
    d = torch.where(mask, distance, torch.full_like(distance, math.inf))
    rank = d.argsort(1).argsort(1)
    return mask & (rank < cap)


def observed_agents(scene: dict, initial_state: torch.Tensor) -> dict[str, torch.Tensor]:
    """The t = 0 observation: boxes (B, A, 5), velocity (B, A, 2) along the track heading, ``dynamic``
    and ``kept`` masks (B, A), after PDMObjectManager's per-type caps."""
    valid = scene["agent_valid"]
    box0 = scene["agent_boxes"][:, 0].to(initial_state.dtype)
    logged = scene["agent_velocity"].to(initial_state.dtype) * valid[:, 0, :, None]
    speed = torch.linalg.vector_norm(logged, dim=-1)
    forward = wrap(box0[..., 2] - torch.atan2(logged[..., 1], logged[..., 0])).abs() < math.pi / 2
    track = torch.where(forward, box0[..., 2], box0[..., 2] + math.pi)
    velocity = speed[..., None] * torch.stack([torch.cos(track), torch.sin(track)], -1)
    cls = scene["agent_class"]
    present = valid[:, 0] & (cls > 0)
    centre = torch.stack([initial_state[:, 0] + EGO_CENTER_SHIFT * torch.cos(initial_state[:, 2]),
                          initial_state[:, 1] + EGO_CENTER_SHIFT * torch.sin(initial_state[:, 2])], -1)
    distance = torch.linalg.vector_norm(box0[..., :2] - centre[:, None], dim=-1)
    dynamic = torch.zeros_like(present)
    for c, cap in AGENT_CAPS.items():
        dynamic |= _nearest(present & (cls == c), distance, cap)
    static = _nearest(present & ~torch.isin(cls, torch.tensor(tuple(AGENT_CAPS))), distance, STATIC_CAP)
    return {"boxes": box0, "velocity": velocity, "dynamic": dynamic, "kept": dynamic | static}


def _compact(obs: dict) -> dict:
    """The observation with the kept agents first and the never-kept slots cut (the search's cost)."""
    order = torch.argsort((~obs["kept"]).to(torch.int8), dim=1, stable=True)
    n = max(int(obs["kept"].sum(1).max()), 1)
    idx = order[:, :n]

    def take(x):
        return torch.gather(x, 1, idx.reshape(*idx.shape, *[1] * (x.ndim - 2)).expand(-1, -1, *x.shape[2:]))

    return {k: take(v) for k, v in obs.items()}


def boxes_at(obs: dict, steps: torch.Tensor) -> torch.Tensor:
    """Observed boxes (B, len(steps), A, 5) at simulation steps ``steps`` (each on its 0.2 s map)."""
    t = (torch.div(steps, OBSERVATION_RESOLUTION, rounding_mode="floor") * OBSERVATION_RESOLUTION).to(
        obs["boxes"].dtype) * DT
    shift = obs["velocity"][:, None] * t[None, :, None, None] * obs["dynamic"][:, None, :, None]
    boxes = obs["boxes"][:, None].repeat(1, len(steps), 1, 1)
    boxes[..., :2] = boxes[..., :2] + shift
    return boxes


def forecast_scene(scene: dict, obs: dict) -> dict:
    """``scene`` as PDM-Closed's observation shows it: the t = 0 agents forecast at constant velocity,
    the lights frozen at their t = 0 state."""
    t = scene["agent_boxes"].shape[1]
    kept = obs["kept"][:, None].expand(-1, t, -1)
    lights = scene["light_red"]
    return {**scene, "agent_boxes": boxes_at(obs, torch.arange(t)).to(scene["agent_boxes"].dtype),
            "agent_valid": kept, "agent_moving": scene["agent_moving"][:, :1].expand(-1, t, -1) & kept,
            "light_red": lights[:, :, :1].expand_as(lights)}


def box_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance between convex quadrilaterals a, b (..., 4, 2) (corners in order); 0 where they overlap."""
    def edges(c):
        return c, torch.roll(c, -1, dims=-2) - c

    def point_segment(p, start, d):  # p (..., 4, 2) to each segment (..., 4, 2): (..., 4, 4)
        rel = p[..., :, None, :] - start[..., None, :, :]
        u = ((rel * d[..., None, :, :]).sum(-1) / (d * d).sum(-1)[..., None, :].clamp(min=1e-12)).clamp(0, 1)
        return torch.linalg.vector_norm(rel - u[..., None] * d[..., None, :, :], dim=-1)

    (sa, da), (sb, db) = edges(a), edges(b)
    apart = torch.zeros(torch.broadcast_shapes(a.shape[:-2], b.shape[:-2]), dtype=torch.bool, device=a.device)
    for d in (da, db):  # separating axis test on every edge normal
        normal = torch.stack([-d[..., 1], d[..., 0]], -1)  # (..., 4, 2)
        pa = torch.einsum("...ij,...kj->...ki", a, normal)  # (..., 4 axes, 4 corners)
        pb = torch.einsum("...ij,...kj->...ki", b, normal)
        apart |= ((pa.max(-1).values < pb.min(-1).values) | (pb.max(-1).values < pa.min(-1).values)).any(-1)
    gap = torch.minimum(point_segment(a, sb, db).flatten(-2).min(-1).values,
                        point_segment(b, sa, da).flatten(-2).min(-1).values)
    return torch.where(apart, gap, torch.zeros_like(gap))


def _path(route: torch.Tensor, valid: torch.Tensor, offset: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The route's parallel at ``offset`` m (left positive): (B, P, 3) poses and their arclength (B, P)."""
    head = route[..., 2]
    line = route[..., :2] + offset * torch.stack([-torch.sin(head), torch.cos(head)], -1)
    step = torch.linalg.vector_norm(torch.diff(line, dim=1), dim=-1) * (valid[:, 1:] & valid[:, :-1])
    cum = torch.cat([torch.zeros_like(step[:, :1]), torch.cumsum(step, 1)], 1)
    return torch.cat([line, head[..., None]], -1), cum


def _remap(s: torch.Tensor, cum_from: torch.Tensor, cum_to: torch.Tensor) -> torch.Tensor:
    """Arclengths (B, N) along one path as arclengths along its parallel (vertex i to vertex i, linear between)."""
    idx = torch.searchsorted(cum_from.contiguous(), s.contiguous()).clamp(1, cum_from.shape[1] - 1)
    f0, f1 = torch.gather(cum_from, 1, idx - 1), torch.gather(cum_from, 1, idx)
    t0, t1 = torch.gather(cum_to, 1, idx - 1), torch.gather(cum_to, 1, idx)
    w = ((s - f0) / (f1 - f0).clamp(min=1e-9)).clamp(0, 1)
    return t0 + w * (t1 - t0)


def _on_path(path: torch.Tensor, cum: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Poses (B, N, 3) at arclengths ``s`` (B, N) along a path, clamped to its ends."""
    s = torch.minimum(s.clamp(min=0.0), cum[:, -1:])
    idx = torch.searchsorted(cum.contiguous(), s.contiguous()).clamp(1, cum.shape[1] - 1)
    c0, c1 = torch.gather(cum, 1, idx - 1), torch.gather(cum, 1, idx)
    w = ((s - c0) / (c1 - c0).clamp(min=1e-9)).clamp(0, 1)[..., None]
    p0 = torch.gather(path, 1, (idx - 1)[..., None].expand(-1, -1, 3))
    p1 = torch.gather(path, 1, idx[..., None].expand(-1, -1, 3))
    heading = p0[..., 2] + w[..., 0] * wrap(p1[..., 2] - p0[..., 2])
    return torch.cat([p0[..., :2] + w * (p1[..., :2] - p0[..., :2]), wrap(heading)[..., None]], -1)


def _red_connectors(scene: dict, path: torch.Tensor, cum: torch.Tensor, valid: torch.Tensor):
    """Start, end and centre arclength (B, L) of each route connector red at t = 0 on this path (inf: none)."""
    light = lookup(scene["light_id"], path[..., :2], outside=0).long()  # (B, P)
    red0 = scene["light_red"][:, :, 0]  # (B, L)
    ids = torch.arange(1, red0.shape[1] + 1, device=light.device)
    on = (light[:, None, :] == ids[None, :, None]) & red0[..., None] & valid[:, None, :]  # (B, L, P)
    s = cum[:, None, :].expand_as(on)
    start = torch.where(on, s, torch.full_like(s, math.inf)).min(-1).values
    end = torch.where(on, s, torch.full_like(s, -math.inf)).max(-1).values
    return start, end, (start + end) / 2


def idm_references(scene: dict, initial_state: torch.Tensor, obs: dict | None = None) -> torch.Tensor:
    """The 15 proposals' reference poses (B, 15, 41, 3) at 0.1 s from t = 0, centerline first; ``obs`` the
    :func:`observed_agents` of the scene when already computed."""
    route, valid = scene["route"].to(initial_state.dtype), scene["route_valid"]
    b = route.shape[0]
    n_long = len(SPEED_FRACTIONS)
    obs = _compact(observed_agents(scene, initial_state) if obs is None else obs)
    limit = scene["speed_limit"].to(route.dtype).reshape(b, 1)
    target = limit * torch.tensor(SPEED_FRACTIONS, dtype=route.dtype)[None]  # (B, 5)
    sqrt_ab = 2 * math.sqrt(IDM["a_max"] * IDM["decel_max"])
    steps = torch.arange(0, NUM_STATES, LEAD_UPDATE)  # the leading agent is searched at these steps only
    boxes_t = boxes_at(obs, steps)  # (B, S, A, 5)
    corners_t = box_corners(*(boxes_t[..., i] for i in range(5)))  # (B, S, A, 4, 2)
    ego_box0 = ego_points(initial_state[:, None, :3])[0][:, 0]  # (B, 4, 2)
    collided = (box_distance(ego_box0[:, None], corners_t[:, 0]) <= 0) & obs["kept"]  # ignored from then on
    speed0 = torch.linalg.vector_norm(obs["velocity"], dim=-1)
    out = []
    # the objects' centres projected once on the centerline, their boxes' extents along and across the
    # path from their heading relative to it; on a parallel the lateral offset shifts by the offset and the
    # arclength maps vertex to vertex (exact on straight paths)
    a = boxes_t.shape[2]
    along_c, lateral_c = project_signed(boxes_t[..., :2].reshape(b, -1, 2), route, valid)
    centre_cum = _path(route, valid, 0.0)[1]
    relative = boxes_t[..., 2].reshape(b, -1) - _on_path(route, centre_cum, along_c)[..., 2]
    half_l, half_w = boxes_t[..., 3].reshape(b, -1) / 2, boxes_t[..., 4].reshape(b, -1) / 2
    extent_lat = (half_l * torch.sin(relative)).abs() + (half_w * torch.cos(relative)).abs()
    extent_lon = ((half_l * torch.cos(relative)).abs() + (half_w * torch.sin(relative)).abs()).reshape(b, len(steps), a)
    extent_lat = extent_lat.reshape(b, len(steps), a)
    for offset in LATERAL_OFFSETS:
        path, cum = _path(route, valid, offset)
        ego_s = project_signed(initial_state[:, None, :2], path, valid)[0][:, 0]  # (B,)
        reach = ego_s + target[:, -1] * HORIZON_S
        # PDMPath.substring(ego, reach) keeps the path's own vertices in that range (exact ends only with
        # fewer than two), then the square-capped buffer adds half the ego width at both ends
        vertex = _remap(scene["route_vertex_s"].to(route.dtype).clamp(max=cum.shape[1]), centre_cum, cum)
        between = (scene["route_vertex_s"] < NO_VERTEX / 2) & (vertex >= ego_s[:, None]) & (vertex <= reach[:, None])
        two = between.sum(1) >= 2
        start = torch.where(two, torch.where(between, vertex, torch.full_like(vertex, math.inf)).min(1).values, ego_s)
        end = torch.where(two, torch.where(between, vertex, torch.full_like(vertex, -math.inf)).max(1).values, reach)
        # the corridor test: corners and centre within half the ego width of the path ahead
        centroid_s = _remap(along_c, centre_cum, cum).reshape(b, len(steps), a)  # (B, S, A)
        lateral = (lateral_c - offset).reshape(b, len(steps), a)
        half = EGO_WIDTH / 2
        within = (centroid_s + extent_lon >= start[:, None, None] - half) & (
            centroid_s - extent_lon <= end[:, None, None] + half)
        in_corridor = (lateral.abs() - extent_lat <= half) & within & obs["kept"][:, None] & ~collided[:, None]
        red_start, red_end, red_centre = _red_connectors(scene, path, cum, valid)
        red_in = (red_start < end[:, None] + half) & (red_end > start[:, None] - half)
        red_in &= ~((ego_s[:, None] - EGO_REAR >= red_start) & (ego_s[:, None] + EGO_FRONT <= red_end))  # ego inside
        x = ego_s[:, None].repeat(1, n_long)  # (B, 5) progress
        v = initial_state[:, 3:4].repeat(1, n_long)
        lead = torch.zeros(b, n_long, 3, dtype=route.dtype)  # progress, velocity, rear length
        poses = [_on_path(path, cum, x)]
        for k in range(1, NUM_STATES):
            if k % LEAD_UPDATE == 0:
                j = k // LEAD_UPDATE
                pose = poses[-1]  # the previous state, already on the path
                ego_box, ego_h = ego_points(pose)[0], pose[..., 2]  # (B, 5, 4, 2), (B, 5)
                ahead = in_corridor[:, j, None, :] & (centroid_s[:, j, None, :] > x[..., None])  # (B, 5, A)
                gap = torch.full(ahead.shape, math.inf, dtype=route.dtype)  # (B, 5, A): distances of those ahead
                bi, pi, ai = ahead.nonzero(as_tuple=True)
                gap[bi, pi, ai] = box_distance(ego_box[bi, pi], corners_t[bi, j, ai])
                red_gap = (red_start[:, None] - (x[..., None] + EGO_FRONT)).clamp(min=0.0)  # (B, 5, L)
                red_ok = red_in[:, None] & (red_centre[:, None] > x[..., None])
                red_gap = torch.where(red_ok, red_gap, torch.full_like(red_gap, math.inf))
                obj_gap, obj = gap.min(-1)
                light_gap = red_gap.min(-1).values
                use_light = light_gap < obj_gap
                nearest = torch.minimum(obj_gap, light_gap)
                heading = torch.gather(boxes_t[:, j, :, 2], 1, obj)
                speed = torch.gather(speed0, 1, obj) * torch.gather(obs["dynamic"], 1, obj)
                projected = speed * torch.cos(wrap(heading - ego_h))
                found = torch.isfinite(nearest)
                lead = torch.stack([
                    torch.where(found, x + torch.where(found, nearest, torch.zeros_like(nearest)), cum[:, -1:].expand_as(x)),
                    torch.where(found & ~use_light, projected, torch.zeros_like(projected)),
                    torch.where(found, torch.zeros_like(x), torch.full_like(x, EGO_LENGTH / 2))], -1)
            s_star = IDM["min_gap"] + v * IDM["headway"] + v * (v - lead[..., 1]) / sqrt_ab
            s_alpha = torch.clamp(lead[..., 0] - x - lead[..., 2], min=IDM["min_gap"])
            accel = IDM["a_max"] * (1 - (v / target) ** IDM["exponent"] - (s_star / s_alpha) ** 2)
            accel = accel.clamp(-IDM["decel_max"], IDM["a_max"])
            x, v = x + DT * v, v + DT * accel
            poses.append(_on_path(path, cum, x))
        out.append(torch.stack(poses, 2))  # (B, 5, 41, 3)
    return torch.cat(out, 1)


def pdm_closed(scene: dict, initial_state: torch.Tensor) -> dict[str, dict]:
    """PDM-Closed per version: ``{"v1": {"plan", "states", <sub-scores>}, "v2": {...}}``; ``plan`` (B, 8, 3)
    at 2 Hz, ``states`` (B, 41, 11) simulated, and against the logged ``scene`` what the EP normaliser
    needs: nc, dac, ddc, tlc, progress."""
    b = initial_state.shape[0]
    obs = observed_agents(scene, initial_state)
    refs = idm_references(scene, initial_state, obs)  # (B, 15, 41, 3)
    n = refs.shape[1]
    flat = refs.reshape(b * n, NUM_STATES, 3)
    states = simulate(flat[:, 1:], initial_state.repeat_interleave(n, 0), interval=DT, start_pose=flat[:, 0])
    s = sub_scores(states, forecast_scene(scene, obs))  # navsim scores the proposals without history
    rows = torch.arange(b)
    picks = {}
    for version, aggregate, multiplier, key in (("v1", v1_aggregate, v1_multiplier, "pdms"),
                                                 ("v2", v2_aggregate, v2_multiplier, "epdms")):
        best = (s["progress"] * multiplier(s)).reshape(b, n).max(1).values.repeat_interleave(n)
        picks[version] = aggregate(s, best)[key].reshape(b, n).argmax(1)  # the first best, as np.argmax
    kept = torch.stack([states.reshape(b, n, *states.shape[1:])[rows, picks[v]] for v in ("v1", "v2")], 1)
    gt = sub_scores(kept.flatten(0, 1), scene, multiplicative_only=True)  # two rows per scene (repeat_interleave)
    out = {}
    for j, version in enumerate(("v1", "v2")):
        chosen = {k: v.reshape(b, 2, *v.shape[1:])[:, j] for k, v in gt.items()}
        chosen["states"] = kept[:, j]
        chosen["plan"] = refs[rows, picks[version]][:, 5::5]  # t = 0.5 ... 4.0 s
        out[version] = chosen
    return out
