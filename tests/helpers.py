"""Independent checks computed from sample arrays alone (not from the world's internals), and the
`mapworld` command run in the test's own process."""

from __future__ import annotations

import subprocess

import numpy as np
import shapely
import torch

from mapworld.core.ego import EGO_CENTER_SHIFT, EGO_LENGTH, EGO_WIDTH
from mapworld.core.geometry import box_corners
from mapworld.core.scene import SCENE_GRID
from mapworld.metrics.comfort import poses_are_comfortable


def ego_boxes(poses: np.ndarray) -> np.ndarray:
    return box_corners(poses[:, 0], poses[:, 1], poses[:, 2], EGO_LENGTH, EGO_WIDTH, EGO_CENTER_SHIFT)


def overlaps_any_agent(poses: np.ndarray, scene: dict) -> bool:
    """Ego poses (51, 3) at 10 Hz over 0..5 s against the scene's agent boxes at the same steps.
    Boxes farther apart than the sum of their circumradii cannot touch; shapely decides the rest."""
    boxes, valid = scene["agent_boxes"][: len(poses)], scene["agent_valid"][: len(poses)]
    corners = ego_boxes(poses)
    centre = corners.mean(1)
    reach = 0.5 * np.hypot(EGO_LENGTH, EGO_WIDTH) + 0.5 * np.hypot(boxes[..., 3], boxes[..., 4])
    near = valid & (np.hypot(boxes[..., 0] - centre[:, None, 0], boxes[..., 1] - centre[:, None, 1]) < reach)
    t, a = np.nonzero(near)
    if t.size == 0:
        return False
    b = boxes[t, a]
    other = shapely.polygons(box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]))
    return bool(shapely.intersects(shapely.polygons(corners[t]), other).any())


def corners_drivable(poses: np.ndarray, scene: dict, tolerance_cells: int = 1) -> bool:
    """All ego corners on drivable raster cells (allowing ``tolerance_cells`` for the 0.25 m cells)."""
    g = SCENE_GRID
    c = ego_boxes(poses).reshape(-1, 2)
    row = np.floor((c[:, 0] - g.x0) / g.res).astype(int)
    col = np.floor((c[:, 1] - g.y0) / g.res).astype(int)
    if (row < 0).any() or (row >= g.height).any() or (col < 0).any() or (col >= g.width).any():
        return False
    d = scene["drivable"]
    k = tolerance_cells
    ok = np.zeros(len(c), bool)
    for dr in range(-k, k + 1):
        for dc in range(-k, k + 1):
            ok |= d[np.clip(row + dr, 0, g.height - 1), np.clip(col + dc, 0, g.width - 1)]
    return bool(ok.all())


def comfortable(past: np.ndarray, future: np.ndarray) -> bool:
    """NAVSIM comfort over the 10 Hz past (16 poses to t = 0) and the future up to 4 s."""
    return bool(poses_are_comfortable(np.concatenate([past, future[1:41]]), 0.1))


def digest(sample: dict) -> str:
    import hashlib

    h = hashlib.sha256()

    def walk(node, prefix=""):
        for k in sorted(node):
            v = node[k]
            if isinstance(v, dict):
                walk(v, prefix + k + ".")
            else:
                h.update((prefix + k).encode())
                arr = v.numpy() if hasattr(v, "numpy") else v
                h.update(np.ascontiguousarray(arr).tobytes() if isinstance(arr, np.ndarray) else str(arr).encode())

    walk(sample)
    return h.hexdigest()


# -- hand-built scoring scenes (empty drivable world, one lane id unless split) ----------------

def hand_scene(agents, lanes_split=False):
    """agents: list of (class, moving (a bool, or a callable of t), per-step boxes (51, 5) callable of t);
    ``agent_velocity`` is the boxes' rate at t = 0 (the logged velocity of an agent moving as drawn)."""
    g = SCENE_GRID
    a = max(len(agents), 1)
    boxes = torch.zeros(1, 51, a, 5)
    valid = torch.zeros(1, 51, a, dtype=torch.bool)
    moving = torch.zeros(1, 51, a, dtype=torch.bool)
    cls = torch.zeros(1, a, dtype=torch.int64)
    velocity = torch.zeros(1, a, 2)
    for i, (c, mv, box_at) in enumerate(agents):
        cls[0, i] = c
        velocity[0, i] = (torch.tensor(box_at(1e-3), dtype=torch.float64)[:2] -
                          torch.tensor(box_at(0.0), dtype=torch.float64)[:2]).float() / 1e-3
        for k in range(51):
            boxes[0, k, i] = torch.tensor(box_at(k * 0.1), dtype=torch.float32)
            valid[0, k, i] = True
            moving[0, k, i] = mv(k * 0.1) if callable(mv) else mv
    lane = torch.ones(1, g.height, g.width, dtype=torch.int16)
    if lanes_split:  # lane boundary along y = 0: the ego straddles two lanes
        lane[0, :, int((0.0 - g.y0) / g.res):] = 2
    return {"agent_boxes": boxes, "agent_valid": valid, "agent_moving": moving, "agent_class": cls,
            "agent_velocity": velocity,
            "drivable": torch.ones(1, g.height, g.width, dtype=torch.bool), "lane_id": lane,
            "drivable_sd": torch.ones(1, g.height, g.width, dtype=torch.float16),
            "connector_bits": torch.zeros(1, g.height, g.width, dtype=torch.int64),
            "route_area_sd": torch.ones(1, g.height, g.width, dtype=torch.float16),
            "intersection": torch.zeros(1, g.height, g.width, dtype=torch.bool),
            "oncoming": torch.zeros(1, g.height, g.width, dtype=torch.bool),
            "light_id": torch.zeros(1, g.height, g.width, dtype=torch.uint8),
            "light_red": torch.zeros(1, 8, 51, dtype=torch.bool)}


def edges_from_masks(scene: dict) -> dict:
    """``scene`` with ``drivable_sd`` / ``route_area_sd`` derived from its ``drivable`` / ``oncoming`` masks, for
    hand-built scenes whose edges run along cell boundaries: a cell centre's distance to the nearest cell of
    the other value, less half a cell (exact there)."""
    import cv2

    def sd(mask):
        out = []
        for m in mask.numpy().astype(np.uint8):
            inside = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            out.append(np.clip(np.where(m > 0, inside - 0.5, 0.5 - outside) * SCENE_GRID.res, -1, 1))
        return torch.as_tensor(np.stack(out), dtype=torch.float16)

    return {**scene, "drivable_sd": sd(scene["drivable"]), "route_area_sd": sd(~scene["oncoming"])}


def drive(speed, y=-1.75):
    t = torch.arange(41, dtype=torch.float64) * 0.1
    s = torch.zeros(1, 41, 11, dtype=torch.float64)
    s[0, :, 0], s[0, :, 1], s[0, :, 3] = speed * t, y, speed
    return s


def overfit(model: torch.nn.Module, batch: dict, steps: int, lr: float = 3e-4) -> tuple[dict, dict]:
    """Adam on one batch for ``steps`` steps: the loss terms (floats) at the first step and after the last."""
    opt = torch.optim.Adam(model.parameters(), lr=lr, fused=True)  # as PlannerModule.configure_optimizers on the CPU
    first = None
    for _ in range(steps):
        terms = model.loss(model.plan(batch), batch)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        first = first or {k: float(v.detach()) for k, v in terms.items()}
    with torch.no_grad():
        last = {k: float(v) for k, v in model.loss(model.plan(batch), batch).items()}
    return first, last


def run_cli(capsys, *args: str) -> subprocess.CompletedProcess:
    """``mapworld ARGS`` run by :func:`mapworld.cli.main` in this process, as ``python -m mapworld`` runs it: the
    exit code and what it printed (stdout and stderr captured apart, neither a terminal). In process, the
    test pays no interpreter start (about 10 s of imports on 2 cores); tests/test_cli_errors.py runs the
    command as a process. A command that sets torch's thread count gets the test's back afterwards."""
    from mapworld.cli import main

    threads = torch.get_num_threads()
    capsys.readouterr()
    code = 0
    try:
        main(list(args))
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else int(stop.code is not None)
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr()
    return subprocess.CompletedProcess(["mapworld", *args], code, out.out, out.err)
