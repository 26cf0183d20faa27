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
    x_ids, y_ids = a.ravel().astype(np.int64), b.ravel().astype(np.int64)
    low, span = int(y_ids.min()), int(y_ids.max() - y_ids.min()) + 1
    # one int64 key per cell, ordered as the (x, y) pairs: np.unique over it is a 1-D sort
    keys, counts = np.unique(x_ids * span + (y_ids - low), return_counts=True)
    xs, ys = np.divmod(keys, span)
    best: dict[int, tuple[int, int]] = {}
    for x, y, c in zip(xs.tolist(), (ys + low).tolist(), counts.tolist(), strict=True):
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
    out["scene.oncoming"] = float(np.mean(ws["oncoming"] != ns["oncoming"]))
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
    out["scene.ego_state"] = float(np.abs(ws["ego_state"] - ns["ego_state"]).max())
    out["scene.prev_scored"] = float((ws["prev_scored"] != ns["prev_scored"]).any())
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
    for key in ("future_bev_semantic", "future_frame_bev_semantic"):
        out[f"targets.{key}"] = float(np.mean(wt[key] != nt[key]))
    wf, nf = world["features"], navsim["features"]
    for key in ("ego_status", "history"):
        out[f"features.{key}"] = float(np.abs(wf[key] - nf[key]).max())
    for key in ("camera", "lidar"):
        if key in wf and key in nf:
            out[f"features.{key}"] = float(np.abs(wf[key] - nf[key]).mean())
    return out


_JOB: dict = {}


def scores_of(sample: dict) -> dict[str, float]:
    """PDMS and EPDMS of the logged expert and of constant velocity on one sample (the metric suite)."""
    import torch

    from ...metrics.reference import reference_plan
    from ...metrics.scorer import score_plans
    from ..contract import collate, to_torch

    batch = collate([to_torch(sample)])
    out = {}
    with torch.no_grad():
        for name in ("human", "constant_velocity"):
            plan = reference_plan(name, batch)[0].float()  # as the zoo's reference planners plan
            s = score_plans(plan, batch["scene"])
            out[f"{name}.pdms"], out[f"{name}.epdms"] = float(s["pdms"][0]), float(s["epdms"][0])
    return out


def _compare_one(i: int) -> dict[str, float]:
    world, dataset, split = _JOB["world"], _JOB["dataset"], _JOB["split"]
    navsim, original = dataset.sample(i), world.sample(split, i)
    if navsim["meta"]["token"] != original["meta"]["token"]:
        raise AssertionError(f"round trip: sample {i} reads back as token {navsim['meta']['token']}")
    out = compare(original, navsim)
    if _JOB["scores"]:
        a, b = scores_of(original), scores_of(navsim)
        out.update({f"score.{k}_abs_diff": abs(a[k] - b[k]) for k in a})
        out.update({f"score.{k}_world": a[k] for k in a}, **{f"score.{k}_navsim": b[k] for k in b})
    return out


def round_trip(n: int, split: str = "val", profile: str = "tiny", sensors: bool = False, root=None,
               seed: int = 0, workers: int = 2, scores: bool = False) -> dict:
    """Export the first ``n`` samples of ``split`` and read them back: per key the mean, 99th percentile and
    maximum of :func:`compare` over the samples, with the export and read times (``workers`` processes
    read and compare); ``scores`` adds the PDMS / EPDMS of two reference plans scored on both sides."""
    import multiprocessing as mp
    import shutil
    import tempfile
    import time
    from pathlib import Path

    from ..world import EmbeddedWorld, WorldConfig
    from .export import export_world
    from .source import NavsimSource

    world = EmbeddedWorld(WorldConfig(seed=seed), profile, sensors=sensors)
    target = Path(root) if root else Path(tempfile.mkdtemp(prefix="navsim-roundtrip-"))
    try:
        t0 = time.perf_counter()
        export_world(world, split, range(n), target, sensors=sensors)
        t1 = time.perf_counter()
        source = NavsimSource({split: {"logs": split, "tokens": str(target / "tokens.yaml")}}, profile=profile,
                              sensors=sensors, data_root=str(target), maps_root=str(target / "maps"))
        _JOB.update(world=world, dataset=source.dataset(split), split=split, scores=scores)
        if workers > 1:
            with mp.get_context("fork").Pool(workers) as pool:
                rows = pool.map(_compare_one, range(n), chunksize=max(1, n // (4 * workers)))
        else:
            rows = [_compare_one(i) for i in range(n)]
        t2 = time.perf_counter()
    finally:
        if root is None:
            shutil.rmtree(target, ignore_errors=True)
    keys = sorted({k for r in rows for k in r})
    stats = {}
    for key in keys:
        v = np.array([r[key] for r in rows if key in r])
        stats[key] = {"mean": float(v.mean()), "p99": float(np.percentile(v, 99)), "max": float(v.max())}
    return {"samples": n, "split": split, "profile": profile, "sensors": sensors, "export_s": round(t1 - t0, 1),
            "read_and_compare_s": round(t2 - t1, 1), "agreement": stats}
