"""Loss terms shared by the zoo's planners.

Agent detection follows DETR's set loss as NAVSIM's ``transfuser_loss.py`` computes it: per
sample, a Hungarian matching (``scipy.optimize.linear_sum_assignment``) of ground-truth slots
to predictions under cost = ``class_weight`` * BCE(logit, valid) + ``box_weight`` * L1 over xy
of valid slots; then BCE over all matched pairs (mean) and L1 over the 5 box values of valid
ground truth (summed, divided by the number of valid boxes, at least 1).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment


def _pairwise_bce(valid: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """BCE-with-logits of every (ground truth i, prediction j) pair: (B, N) x (B, M) -> (B, N, M)."""
    z, x = valid[:, :, None].float(), logits[:, None, :]
    return x.clamp(min=0) - x * z + torch.log1p(torch.exp(-x.abs()))


def hungarian_match(pred_states: torch.Tensor, pred_logits: torch.Tensor, gt_states: torch.Tensor,
                    gt_valid: torch.Tensor, class_weight: float = 10.0, box_weight: float = 1.0) -> torch.Tensor:
    """For each sample, the prediction index matched to each ground-truth slot: (B, N) long."""
    with torch.no_grad():
        l1 = (gt_states[:, :, None, :2] - pred_states[:, None, :, :2]).abs().sum(-1) * gt_valid[:, :, None]
        cost = (class_weight * _pairwise_bce(gt_valid, pred_logits) + box_weight * l1).float().cpu().numpy()
    matched = np.empty(cost.shape[:2], dtype=np.int64)
    for b, c in enumerate(cost):
        rows, cols = linear_sum_assignment(c)
        matched[b, rows] = cols
    return torch.from_numpy(matched).to(pred_states.device)


def agent_detection_loss(pred_states: torch.Tensor, pred_logits: torch.Tensor, gt_states: torch.Tensor,
                         gt_valid: torch.Tensor, class_weight: float = 10.0,
                         box_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(classification, box) losses after Hungarian matching; unweighted (the caller weights them)."""
    gt_valid = gt_valid.bool()
    order = hungarian_match(pred_states, pred_logits, gt_states, gt_valid, class_weight, box_weight)
    states = torch.gather(pred_states, 1, order[..., None].expand(-1, -1, pred_states.shape[-1]))
    logits = torch.gather(pred_logits, 1, order)
    box = (F.l1_loss(states, gt_states, reduction="none").sum(-1) * gt_valid).sum() / gt_valid.sum().clamp(min=1)
    cls = F.binary_cross_entropy_with_logits(logits, gt_valid.float())
    return cls, box


def in_camera_cone(gt_states: torch.Tensor, gt_valid: torch.Tensor, max_angle: float) -> torch.Tensor:
    """``gt_valid`` restricted to boxes whose bearing |atan2(y, x)| <= ``max_angle`` (latent TransFuser:
    without LiDAR only what the front cameras see is supervised)."""
    bearing = torch.atan2(gt_states[..., 1], gt_states[..., 0])
    return gt_valid.bool() & (bearing.abs() <= max_angle)


def closest_mode(modes: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Index of the mode (B, K, T, >=2) whose waypoints are nearest the target (B, T, >=2) by mean
    Euclidean distance over xy: the winner that takes the regression loss. (B,) long, no gradient."""
    with torch.no_grad():
        return (modes[..., :2] - target[:, None, :, :2]).norm(dim=-1).mean(-1).argmin(-1)


CONFIDENCE_LOSSES = ("focal", "softmax")


def multimodal_trajectory_loss(logits: torch.Tensor, modes: torch.Tensor, target: torch.Tensor,
                               positive: torch.Tensor, confidence: str = "focal") -> tuple[torch.Tensor, torch.Tensor]:
    """(classification, regression) for one decoder layer, DiffusionDrive's ``LossComputer``:
    sigmoid focal loss (gamma 2, alpha 0.25, mean over B x K) of the logits (B, K) against the
    one-hot positive mode, and L1 of the positive mode's poses (B, T, 3) to the target. Unweighted.
    ``confidence="softmax"`` replaces the focal term by the cross-entropy of softmax(logits)
    against the positive (the multiple-choice loss of MTR/MultiPath)."""
    from torchvision.ops import sigmoid_focal_loss

    if confidence == "softmax":
        cls = F.cross_entropy(logits, positive)
    else:
        one_hot = F.one_hot(positive, logits.shape[1]).to(logits.dtype)
        cls = sigmoid_focal_loss(logits, one_hot, alpha=0.25, gamma=2.0, reduction="mean")
    chosen = modes[torch.arange(len(modes), device=modes.device), positive]
    return cls, F.l1_loss(chosen, target)


def path_cross_entropy(future_logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CE_k of MAP-World eq. 12 per path (B, M): ``future_logits`` (B, M, NH, C, H, W) are the world
    model's future BEV semantics for M trajectories at NH horizons, ``target`` (B, NH, H, W) the true
    future maps; the mean over pixels and horizons of each path."""
    b, m, nh, c, h, w = future_logits.shape
    expanded = target[:, None].expand(b, m, nh, h, w).reshape(-1, h, w)
    ce = F.cross_entropy(future_logits.reshape(-1, c, h, w), expanded, reduction="none")
    return ce.reshape(b, m, -1).mean(-1)


def path_integral_loss(future_logits: torch.Tensor, path_weights: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """MAP-World eq. 12-13: sum_k p_k CE_k (:func:`path_cross_entropy`), averaged over the batch;
    ``path_weights`` (B, M) are the weights p_k."""
    per_path = path_cross_entropy(future_logits, target)
    return (path_weights.to(per_path.dtype) * per_path).sum(-1).mean()


def softmax_focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 0.5, gamma: float = 2.0) -> torch.Tensor:
    """The multi-class focal loss on cross-entropy (WoTE's BEV ``FocalLoss``): mean over pixels of
    alpha (1 - p_t)^gamma CE, p_t = exp(-CE) clamped to >= 1e-6; logits (B, C, H, W), target (B, H, W)."""
    ce = F.cross_entropy(logits, target, reduction="none")
    pt = torch.exp(-ce).clamp(min=1e-6)
    return (alpha * (1 - pt) ** gamma * ce).mean()


def soft_cross_entropy(probs: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """-sum_k target_k log p_k, summed over the K candidates and averaged over the batch, with p
    clamped to [1e-6, 1 - 1e-6] (WoTE's imitation-reward loss); probs, target (B, K)."""
    return -(target * probs.clamp(1e-6, 1 - 1e-6).log()).sum(-1).mean()
