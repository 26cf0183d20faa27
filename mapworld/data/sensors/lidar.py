"""A spinning LiDAR ray cast against vertical prisms and the ground (its feature: :func:`mapworld.core.targets.lidar_histogram`).

Every azimuth column of a spinning LiDAR shares one horizontal direction, so a ray meets
a vertical prism where its horizontal line enters the prism's footprint (Cyrus-Beck
clipping against the footprint's edges) and the beam's height there lies between the
prism's bottom and top, or later through its top (descending beams) or bottom (rising
beams). Only the azimuths a prism subtends are tested. The ground is the plane z = 0.
"""

from __future__ import annotations

import numpy as np

from ...core.profiles import LidarConfig
from .scene3d import INTENSITY, Prisms

GROUND_INTENSITY = 0.1


def _candidate_pairs(prisms: Prisms, origin: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(ray index, prism index) pairs for the azimuths each prism's footprint subtends."""
    d = prisms.corners - origin
    ang = np.arctan2(d[..., 1], d[..., 0])  # (M, 4)
    centre = np.arctan2(d[..., 1].mean(1), d[..., 0].mean(1))
    rel = (ang - centre[:, None] + np.pi) % (2 * np.pi) - np.pi
    da = 2 * np.pi / steps
    lo = np.ceil((centre + rel.min(1) + np.pi) / da).astype(np.int64)
    hi = np.floor((centre + rel.max(1) + np.pi) / da).astype(np.int64)
    count = np.maximum(hi - lo + 1, 0)
    count[np.abs(rel).max(1) > np.pi / 2] = 0  # the origin is inside a footprint: ignore it
    m = np.repeat(np.arange(len(count)), count)
    start = np.repeat(np.cumsum(count) - count, count)
    a = (np.repeat(lo, count) + np.arange(count.sum()) - start) % steps
    return a, m


def cast(prisms: Prisms, rig: LidarConfig, rng: np.random.Generator) -> np.ndarray:
    """Point cloud (6, N) float32 in the ego frame: x, y, z, intensity, ring, lidar_id (NAVSIM's layout)."""
    A, B = rig.azimuth_steps, rig.beams
    o = np.array([rig.x, rig.y])
    az = -np.pi + np.arange(A) * (2 * np.pi / A)
    direction = np.stack([np.cos(az), np.sin(az)], 1)
    elev = np.radians(np.linspace(rig.fov_down, rig.fov_up, B))
    tan_e = np.tan(elev)
    best = np.full(A * B, np.inf)
    hit_kind = np.full(A * B, -1, np.int64)
    if len(prisms):
        a, m = _candidate_pairs(prisms, o, A)
        if a.size:
            c = prisms.corners[m]  # (P, 4, 2), counter-clockwise
            edge = np.roll(c, -1, axis=1) - c
            normal = np.stack([edge[..., 1], -edge[..., 0]], -1)  # outward for counter-clockwise corners
            dvec = direction[a][:, None, :]
            den = (normal * dvec).sum(-1)
            num = (normal * (c - o)).sum(-1)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / den
            t_in = np.where(den < 0, t, -np.inf).max(1)
            t_out = np.where(den > 0, t, np.inf).min(1)
            parallel_out = ((den == 0) & (num < 0)).any(1)
            ok = (t_out >= t_in) & (t_out > 0) & ~parallel_out & (t_in > 0)
            a, m, t_in, t_out = a[ok], m[ok], t_in[ok], t_out[ok]
            z0, z1 = prisms.z0[m][:, None], prisms.z1[m][:, None]
            z_in = rig.z + t_in[:, None] * tan_e[None, :]
            z_out = rig.z + t_out[:, None] * tan_e[None, :]
            with np.errstate(divide="ignore", invalid="ignore"):
                d_top = (z1 - rig.z) / tan_e[None, :]
                d_bottom = (z0 - rig.z) / tan_e[None, :]
            side = (z_in >= z0) & (z_in <= z1)
            top = (z_in > z1) & (z_out <= z1) & (tan_e < 0)[None, :]
            bottom = (z_in < z0) & (z_out >= z0) & (tan_e > 0)[None, :]
            dist = np.where(side, t_in[:, None], np.where(top, d_top, np.where(bottom, d_bottom, np.inf)))
            ray = (a[:, None] * B + np.arange(B)[None, :]).ravel()
            dist = dist.ravel()
            hit = np.isfinite(dist)
            ray, dist, kinds = ray[hit], dist[hit], np.repeat(prisms.kind[m], B)[hit]
            order = np.lexsort((dist, ray))
            first = np.ones(order.size, bool)
            first[1:] = ray[order][1:] != ray[order][:-1]
            sel = order[first]
            best[ray[sel]] = dist[sel]
            hit_kind[ray[sel]] = kinds[sel]
    ground = np.where(tan_e < 0, rig.z / np.maximum(-tan_e, 1e-9), np.inf)
    ground = np.broadcast_to(ground[None, :], (A, B)).ravel()
    use_ground = ground < best
    best = np.where(use_ground, ground, best)
    hit_kind = np.where(use_ground, -1, hit_kind)
    cos_e = np.broadcast_to(np.cos(elev)[None, :], (A, B)).ravel()
    rng_3d = best / cos_e
    keep = np.isfinite(rng_3d) & (rng_3d <= rig.max_range) & (rng.random(A * B) >= rig.dropout)
    r3 = rng_3d[keep] + rng.normal(0.0, rig.range_noise, int(keep.sum())) if rig.range_noise else rng_3d[keep]
    ray = np.flatnonzero(keep)
    ai, bi = ray // B, ray % B
    horizontal = r3 * np.cos(elev[bi])
    kind = hit_kind[keep]
    intensity = np.where(kind < 0, GROUND_INTENSITY, INTENSITY[np.maximum(kind, 0)])
    intensity = np.clip(intensity + rng.normal(0.0, 0.03, kind.size), 0.0, 1.0)
    pts = np.stack([o[0] + horizontal * direction[ai, 0], o[1] + horizontal * direction[ai, 1],
                    rig.z + r3 * np.sin(elev[bi]), intensity, bi.astype(float), np.zeros(kind.size)])
    return pts.astype(np.float32)
