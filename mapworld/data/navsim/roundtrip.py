"""How closely a NAVSIM data root exported from the world reads back: per-sample agreement figures.

:func:`compare` puts a world sample next to the NAVSIM reader's sample of the same token.
Rasters are compared cell by cell, and ids up to renumbering (the reader numbers lanes and
lights per scene). Arrays that the reader interpolates from 2 Hz frames are compared as
maximum errors. ``mapworld bench navsim-roundtrip`` and tests/test_navsim.py aggregate these
figures over many samples.
"""

from __future__ import annotations

import numpy as np


def _partition_mismatch(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of cells whose id pair is not the one-to-one majority mapping between a and b's ids."""
    pairs, counts = np.unique(np.stack([a.ravel(), b.ravel()]), axis=1, return_counts=True)
    best: dict[int, tuple[int, int]] = {}
    for (x, y), c in zip(pairs.T, counts, strict=True):
        if x not in best or c > best[x][1]:
            best[int(x)] = (int(y), int(c))
    used = {}
    agree = 0
    for x, (y, c) in best.items():
        if used.get(y) is None:
            used[y] = x
            agree += c
    return 1.0 - agree / a.size


def _red_cells(scene: dict, steps) -> np.ndarray:
    """(len(steps), H, W) cells of a red on-route light."""
    ids = scene["light_id"].astype(np.int64)
    red = np.concatenate([np.zeros((1, scene["light_red"].shape[1]), bool), scene["light_red"]], 0)
    return np.stack([red[ids, t] for t in steps])


def compare(world: dict, navsim: dict) -> dict[str, float]:
    """Agreement of one sample pair (numpy samples); see the module docstring."""
    ws, ns = world["scene"], navsim["scene"]
    out: dict[str, float] = {}
    for key in ("drivable", "intersection"):
        out[f"scene.{key}"] = float(np.mean(ws[key] != ns[key]))
    out["scene.lane_id"] = _partition_mismatch(ws["lane_id"], ns["lane_id"])
    # the world's oncoming lanes lie off the route, so the reader's "outside the route lanes" holds them
    out["scene.oncoming_not_covered"] = float(np.mean(ws["oncoming"] & ~ns["oncoming"]))
    frames = range(0, ws["light_red"].shape[1], 5)
    out["scene.red_light_at_frames"] = float(np.mean(_red_cells(ws, frames) != _red_cells(ns, frames)))
    both = ws["route_valid"] & ns["route_valid"]
    out["scene.route_valid"] = float(np.mean(ws["route_valid"] != ns["route_valid"]))
    out["scene.route_m"] = float(np.abs(ws["route"][both, :2] - ns["route"][both, :2]).max()) if both.any() else 0.0
    out["scene.speed_limit"] = float(abs(ws["speed_limit"][0] - ns["speed_limit"][0]))
    # agents exist from one 2 Hz frame to another in the log: compare at the frames
    out["scene.agent_valid"] = float(np.mean(np.sort(ws["agent_valid"][::5].sum(0)) != np.sort(ns["agent_valid"][::5].sum(0))))
    for key in ("expert_future", "ego_past"):
        out[f"scene.{key}_m"] = float(np.abs(ws[key][..., :2] - ns[key][..., :2]).max())
    out["scene.ego_state"] = float(np.abs(ws["ego_state"][:7] - ns["ego_state"][:7]).max())
    # agents at the 2 Hz frames, matched by their t = 0 box (same nearest-first order unless tied)
    wv, nv = ws["agent_valid"][::5], ns["agent_valid"][::5]
    shared = wv & nv
    if shared.any():
        out["scene.agent_boxes_m"] = float(np.abs(ws["agent_boxes"][::5][shared][:, :2]
                                                  - ns["agent_boxes"][::5][shared][:, :2]).max())
    wt, nt = world["targets"], navsim["targets"]
    out["targets.trajectory"] = float(np.abs(wt["trajectory"] - nt["trajectory"]).max())
    diff = wt["agent_states"] - nt["agent_states"]
    diff[:, 2] = (diff[:, 2] + np.pi) % (2 * np.pi) - np.pi  # NAVSIM's box yaw is yaw - ego yaw, unwrapped
    out["targets.agent_states"] = float(np.abs(diff).max())
    out["targets.agent_labels"] = float(np.mean(wt["agent_labels"] != nt["agent_labels"]))
    out["targets.bev_semantic"] = float(np.mean(wt["bev_semantic"] != nt["bev_semantic"]))
    out["targets.future_bev_semantic"] = float(np.mean(wt["future_bev_semantic"] != nt["future_bev_semantic"]))
    wf, nf = world["features"], navsim["features"]
    for key in ("ego_status", "history"):
        out[f"features.{key}"] = float(np.abs(wf[key] - nf[key]).max())
    for key in ("camera", "lidar"):
        if key in wf and key in nf:
            out[f"features.{key}"] = float(np.abs(wf[key] - nf[key]).mean())
    return out
