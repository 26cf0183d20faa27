"""WoTE: end-to-end driving with trajectory evaluation by a BEV world model.

Li et al., "End-to-End Driving with Online Trajectory Evaluation via BEV World Model" (ICCV 2025),
as its public NAVSIM code builds it (``navsim/agents/WoTE/``; ../shared/reference/
planner-architectures.md, section 4):

* **perception**: the TransFuser backbone; scene = the BEV tokens of F_state (no ego-status
  token); the ego status is encoded by F_state's status encoder;
* **trajectory encoding**: k-means anchors (K, 8, 3) flattened -> Linear(24, 128)-ReLU-Linear(128, d)
  (``mlp_planning_vb``) -> a 2-layer Transformer encoder across the K anchors (ffn 512) ->
  ``encode_ego_feat_mlp``(cat(ego status, anchor)) = the per-anchor ego feature;
* **offset refinement**: a 3-layer Transformer decoder (ffn 1024, no dropout) of the K ego
  features over the BEV tokens -> offsets (MLP d -> 1024 -> 24, heading tanh pi) and an offset
  imitation score (MLP d -> 128 -> 1, softmax over K);
* **BEV world model** (:class:`BEVWorldModel`): per anchor the BEV tokens with the ego feature
  splatted bilinearly at (0, 0); [ego, BEV] + positions -> a 2-layer Transformer encoder (ffn 512)
  -> the future ego token and BEV tokens, the future ego splatted again at the anchor's 4 s pose;
  reward feature = ``reward_cat_head``(cat(ego_0, ego_1, ``RewardConvNet``(cat(BEV_0, BEV_1))));
* **rewards**: imitation (MLP, softmax over K) and the simulation sub-scores NC, DAC, EP, TTC,
  comfort (5 MLPs, sigmoid), supervised by this project's scorer run on every anchor of every
  training sample, precomputed (``mapworld anchor-scores``; :mod:`~mapworld.models.anchors`);
* **selection** (eq. of the paper's section 3.4, ``reward_weights``): score = 0.1 log im + 0.5 log NC
  + 0.5 log DAC + 1.0 log(5 TTC + 2 C + 5 EP); the plan is anchor + offset at the best score. At
  inference the ego features are re-encoded from anchor + offset before the world model;
* **BEV semantics**: 8 classes, the 7 of TransFuser + the ego box (4.0 x 2.0 m) at (0, 0); the
  future map (training only) decodes the world model's BEV tokens of one anchor drawn per sample,
  target = the 4 s map (agents at 4 s) with the ego box at that anchor's 4 s pose. Decoder: a 1x1
  conv d -> backbone channels, the backbone's top-down path, an 8-class head;
* **loss**: 1.0 offset L1 (winner = anchor nearest the expert by L2 over the 24 values) + 0.1 soft
  CE of the offset score + 1.0 soft CE of the imitation reward (targets softmax(-L2(anchor,
  expert))) + 1.0 x 5 BCE of the simulation rewards + 10 focal(current map) + 0.1 focal(future
  map) (CE focal, alpha 0.5, gamma 2). Agent boxes: the public code builds an agent head whose
  loss weights default to 0, so it is not built here;
* **recipe**: AdamW 1e-4, wd 1e-4, warm-up + cosine (the public cosine runs over 100 epochs and
  training stops at 30).

Choices where the code and the geometry differ (documented in docs/models.md):

1. *Splat geometry.* WoTE's ``inject_ego_feat_to_bev_map`` maps x to rows by x * H / 32 from the
   grid's first row, which on NAVSIM's LiDAR grid (x over +-32 m) puts the current ego on the
   rearmost row and drops 4 s poses beyond 32 m. Here the ego is splatted where it is on the token
   grid (rows along x, columns along y, over +-32 m; bilinear over cell centres).
2. *The future map's anchor* is drawn in the training step from the run's seeded generator (WoTE
   draws it in its target builder with a fixed NumPy seed).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..core.profiles import get_profile
from ..core.timegrid import FUTURE_BEV_HORIZONS
from ..data.contract import Dims
from .anchors import AnchorSet, SimRewardTable
from .heads import BEVSemanticHead, bound_heading
from .losses import soft_cross_entropy, softmax_focal_loss
from .planner import PlannerOutput
from .recipes import Recipe
from .registry import register_model
from .transfuser import BEV_CLASSES, NUM_POSES, TransFuser

EGO_CLASS = BEV_CLASSES  # class 7, after TransFuser's 0 ... 6
EGO_LENGTH, EGO_WIDTH = 4.0, 2.0  # WoTE's ego box, metres, centred on the pose
GRID_EXTENT = 32.0  # the LiDAR grid (and its tokens) cover +-32 m in x and y
FUTURE_POSE = 7  # the 4 s pose: where the future ego is injected and the future map's ego box sits
SIM_REWARDS = ("nc", "dac", "ep", "ttc", "comfort")


def _mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, d_out))


def _encoder(d_model: int, heads: int, d_ffn: int, layers: int, dropout: float = 0.1) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(d_model, heads, d_ffn, dropout, batch_first=True)
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


def splat(tokens: torch.Tensor, features: torch.Tensor, xy: torch.Tensor, grid: tuple[int, int],
          extent: float = GRID_EXTENT) -> torch.Tensor:
    """Add ``features`` (N, d) to BEV tokens (N, h * w, d) bilinearly at ego-frame points ``xy``
    (N, 2) m: the tent weight max(0, 1 - |u - u_c|) max(0, 1 - |v - v_c|) of each cell centre c,
    u = (x + extent) / cell - 0.5 along rows, v likewise along columns; points off the grid add
    nothing (WoTE's ``inject_ego_feat_to_bev_map``, choice 1 of the module docstring)."""
    h, w = grid
    u = (xy[:, 0] + extent) * h / (2 * extent) - 0.5
    v = (xy[:, 1] + extent) * w / (2 * extent) - 0.5
    rows = torch.arange(h, device=xy.device, dtype=xy.dtype)
    cols = torch.arange(w, device=xy.device, dtype=xy.dtype)
    wr = (1 - (u[:, None] - rows).abs()).clamp(min=0)
    wc = (1 - (v[:, None] - cols).abs()).clamp(min=0)
    weights = (wr[:, :, None] * wc[:, None, :]).flatten(1)  # (N, h * w), row-major as the tokens
    return tokens + weights[..., None].to(tokens.dtype) * features[:, None]


def paint_box(bev: torch.Tensor, poses: torch.Tensor, resolution: float, value: int,
              length: float = EGO_LENGTH, width: float = EGO_WIDTH) -> torch.Tensor:
    """BEV class maps (B, H, W) with the cells whose centres lie in the box (length x width, centred
    on ``poses`` (B, 3)) set to ``value``; the maps' layout is the contract's (row = x / res from
    0 forward, column = y / res + W / 2)."""
    b, h, w = bev.shape
    x = (torch.arange(h, device=bev.device, dtype=poses.dtype) + 0.5) * resolution
    y = (torch.arange(w, device=bev.device, dtype=poses.dtype) + 0.5 - w / 2) * resolution
    dx = x[None, :, None] - poses[:, 0, None, None]
    dy = y[None, None, :] - poses[:, 1, None, None]
    cos, sin = poses[:, 2].cos()[:, None, None], poses[:, 2].sin()[:, None, None]
    along, across = cos * dx + sin * dy, -sin * dx + cos * dy
    inside = (along.abs() <= length / 2) & (across.abs() <= width / 2)
    return torch.where(inside, torch.full_like(bev, value), bev)


class RewardConvNet(nn.Module):
    """Two 3x3 conv-BN-ReLU and a global average pool: (N, C_in, h, w) -> (N, d)."""

    def __init__(self, in_channels: int, d_model: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(in_channels, d_model, 3, padding=1), nn.BatchNorm2d(d_model), nn.ReLU(inplace=True),
            nn.Conv2d(d_model, d_model, 3, padding=1), nn.BatchNorm2d(d_model), nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).flatten(1)


class BEVWorldModel(nn.Module):
    """One world-model step per candidate (``extract_reward_feature``): (BEV tokens (B, n, d) on
    ``grid``, ego features (B, K, d), anchors (K, T, >=2)) -> reward features (B, K, d) and the
    future BEV tokens (B, K, n, d)."""

    def __init__(self, grid: tuple[int, int], d_model: int = 256, heads: int = 8, d_ffn: int = 512,
                 layers: int = 2, dropout: float = 0.1):
        super().__init__()
        self.grid = grid
        n = grid[0] * grid[1]
        self.scene_position_embedding = nn.Embedding(n + 1, d_model)
        self.latent_world_model = _encoder(d_model, heads, d_ffn, layers, dropout)
        self.reward_conv_net = RewardConvNet(2 * d_model, d_model)
        self.reward_cat_head = _mlp(3 * d_model, d_model, d_model)

    def forward(self, tokens: torch.Tensor, ego: torch.Tensor,
                anchors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        (b, n, d), k = tokens.shape, ego.shape[1]
        ego = ego.reshape(b * k, d)
        now = splat(tokens.repeat_interleave(k, 0), ego, torch.zeros(b * k, 2, device=ego.device, dtype=ego.dtype),
                    self.grid)
        scene = torch.cat([ego[:, None], now], dim=1) + self.scene_position_embedding.weight[None]
        future = self.latent_world_model(scene)
        future_ego = future[:, 0]
        endpoint = anchors[:, FUTURE_POSE, :2].to(ego.dtype).repeat(b, 1)  # the raw anchors, also at inference
        future_bev = splat(future[:, 1:], future_ego, endpoint, self.grid)

        def as_grid(t: torch.Tensor) -> torch.Tensor:
            return t.transpose(1, 2).reshape(b * k, d, *self.grid)

        pooled = self.reward_conv_net(torch.cat([as_grid(now), as_grid(future_bev)], dim=1))
        reward = self.reward_cat_head(torch.cat([ego, future_ego, pooled], dim=-1))
        return reward.reshape(b, k, d), future_bev.reshape(b, k, n, d)


@register_model("wote")
class WoTE(TransFuser):
    """WoTE (module docstring). ``anchors``: an anchor file (null: the one ``mapworld anchors --k
    <num_anchors> --dims xyh`` wrote for the training split); ``sim_rewards``: the file of the
    anchors' simulation sub-scores (null: the one ``mapworld anchor-scores`` wrote for them)."""
    published_recipe = Recipe("liyingyanUCAS/WoTE configs/default.py (AdamW 1e-4, wd 1e-4, WarmupCosLR 3 -> 100 "
                              "epochs) and run_wote.sh (batch 16 per GPU, 30 epochs)", lr=1e-4, weight_decay=1e-4,
                              lr_schedule="cosine", epochs=30, batch_per_device=16, warmup_epochs=3,
                              schedule_epochs=100)

    targets = ("targets.trajectory", "targets.bev_semantic", "targets.future_bev_semantic")

    def __init__(self, num_anchors: int = 256, anchors: str | None = None, sim_rewards: str | None = None,
                 cluster_layers: int = 2, offset_layers: int = 3, world_model_layers: int = 2,
                 world_model_ffn: int = 512, future_horizon: float = 4.0,
                 future_bev_horizons: tuple[float, ...] | None = None,
                 reward_weights: tuple[float, float, float, float] = (0.1, 0.5, 0.5, 1.0),
                 offset_weight: float = 1.0, offset_imitation_weight: float = 0.1, imitation_weight: float = 1.0,
                 sim_reward_weight: float = 1.0, bev_semantic_weight: float = 10.0,
                 future_bev_semantic_weight: float = 0.1, focal_alpha: float = 0.5, focal_gamma: float = 2.0,
                 lr: float = 1e-4, weight_decay: float = 1e-4, lr_schedule: str = "cosine", **kwargs):
        if num_anchors < 1:
            raise ValueError(f"num_anchors={num_anchors}: need at least 1 anchor")
        if len(reward_weights) != 4:
            raise ValueError(f"reward_weights={list(reward_weights)}: give 4 weights (imitation, NC, DAC, the "
                             "weighted sum of TTC, comfort and EP)")
        horizons = tuple(float(h) for h in (future_bev_horizons or FUTURE_BEV_HORIZONS))
        if float(future_horizon) not in horizons:
            raise ValueError(f"future_horizon={future_horizon}: not among the data's future_bev_horizons "
                             f"{list(horizons)} (targets.future_bev_semantic)")
        super().__init__(agent_class_weight=0.0, agent_box_weight=0.0, bev_semantic_weight=bev_semantic_weight,
                         lr=lr, weight_decay=weight_decay, lr_schedule=lr_schedule, **kwargs)
        self.save_hyperparameters()
        self.hparams.profile = self.profile
        self.hparams.future_bev_horizons = horizons
        h = self.hparams
        p = get_profile(self.profile)
        self._dims = Dims.of(p, horizons=len(horizons))
        self.future_index = horizons.index(float(future_horizon))
        self.bev_resolution = p.bev_resolution
        del self.query_embedding, self.decoder, self.trajectory_head, self.agent_head  # WoTE has no query decoder
        self.grid = self.backbone.lidar_anchors
        self.anchor_set = AnchorSet(num_anchors, "xyh", NUM_POSES, anchors)
        self.sim_rewards = SimRewardTable(sim_rewards)
        d = h.d_model
        self.mlp_planning_vb = _mlp(3 * NUM_POSES, 128, d)
        self.cluster_encoder = _encoder(d, h.decoder_heads, world_model_ffn, cluster_layers)
        self.encode_ego_feat_mlp = _mlp(2 * d, d, d)
        layer = nn.TransformerDecoderLayer(d, h.decoder_heads, h.d_ffn, dropout=0.0, batch_first=True)
        self.offset_tf_decoder = nn.TransformerDecoder(layer, offset_layers)
        self.offset_head = _mlp(d, h.d_ffn, 3 * NUM_POSES)
        self.offset_score_head = _mlp(d, 128, 1)
        self.world_model = BEVWorldModel(self.grid, d, h.decoder_heads, world_model_ffn, world_model_layers)
        self.reward_head = _mlp(d, 128, 1)
        self.sim_reward_heads = nn.ModuleList(_mlp(d, 128, 1) for _ in SIM_REWARDS)
        self.new_scene_bev_feature_pos_embed = nn.Embedding(self.grid[0] * self.grid[1], d)
        self.bev_upscale = nn.Conv2d(d, self.backbone.num_features, 1)
        self.bev_semantic_head = BEVSemanticHead(h.bev_channels, BEV_CLASSES + 1, (p.bev_height, p.bev_width))

    def setup(self, stage: str) -> None:
        self.anchor_set.resolve(self.trainer.datamodule, required=stage == "fit")
        if stage == "fit":
            self.sim_rewards.resolve(self.trainer.datamodule, self.anchor_set.anchors)

    @property
    def needs_bev_map(self) -> bool:
        return False  # the BEV map is decoded from the tokens, not the backbone's top-down map

    # -- model -------------------------------------------------------------------------------------
    def ego_features(self, status: torch.Tensor, trajectories: torch.Tensor) -> torch.Tensor:
        """Per-candidate ego features (B, K, d) of trajectories (B, K, T, 3)."""
        b, k = trajectories.shape[:2]
        encoded = self.cluster_encoder(self.mlp_planning_vb(trajectories.reshape(b, k, -1)))
        return self.encode_ego_feat_mlp(torch.cat([status[:, None].expand(-1, k, -1), encoded], dim=-1))

    def bev_semantics(self, tokens: torch.Tensor) -> torch.Tensor:
        """BEV tokens (N, n, d) -> 8-class logits (N, 8, H, W)."""
        grid = tokens.transpose(1, 2).reshape(len(tokens), -1, *self.grid)
        return self.bev_semantic_head(self.backbone.top_down(self.bev_upscale(grid)))

    def plan(self, batch: dict) -> PlannerOutput:
        anchors = self.anchor_set.require().to(batch["features"]["ego_status"].device)
        _, fused = self.backbone(*self.sensor_inputs(batch), top_down=False)
        tokens = self.state_tokens.bev_tokens(fused)
        status = self.state_tokens.status_encoding(batch["features"]["ego_status"].float())
        b, k = len(tokens), len(anchors)
        fixed = anchors[None].expand(b, -1, -1, -1).to(tokens.dtype)
        ego = self.ego_features(status, fixed)
        refined = self.offset_tf_decoder(ego, tokens)
        offsets = bound_heading(self.offset_head(refined).reshape(b, k, NUM_POSES, 3))
        offset_probs = self.offset_score_head(refined).squeeze(-1).softmax(-1)
        candidates = fixed + offsets
        if not self.training:  # the reward network sees the refined candidates at inference
            ego = self.ego_features(status, candidates)
        reward, future_tokens = self.world_model(tokens, ego, anchors)
        imitation = self.reward_head(reward).squeeze(-1).softmax(-1)
        sim = torch.cat([head(reward) for head in self.sim_reward_heads], dim=-1).sigmoid()  # (B, K, 5)
        score = self.selection_score(imitation, sim)
        best = score.argmax(-1)
        out = {"trajectory": candidates[torch.arange(b, device=best.device), best], "modes": candidates,
               "mode_probs": score.softmax(-1)}
        if self.training:
            drawn = torch.randint(0, k, (b,), device=tokens.device)
            picked = future_tokens[torch.arange(b, device=drawn.device), drawn]
            out.update(offsets=offsets, offset_probs=offset_probs, imitation=imitation, sim_rewards=sim,
                       future_anchor=drawn, bev_semantic=self.bev_semantics(tokens),
                       future_bev_semantic=self.bev_semantics(picked + self.new_scene_bev_feature_pos_embed.weight))
        return out

    def selection_score(self, imitation: torch.Tensor, sim: torch.Tensor) -> torch.Tensor:
        """w0 log im + w1 log NC + w2 log DAC + w3 log(5 TTC + 2 C + 5 EP) (WoTE's
        ``weighted_reward_calculation``), (B, K)."""
        w = self.hparams.reward_weights
        nc, dac, ep, ttc, comfort = sim.clamp(min=1e-12).unbind(-1)  # an underflowed sigmoid must not give -inf
        return (w[0] * imitation.clamp(min=1e-12).log() + w[1] * nc.log() + w[2] * dac.log()
                + w[3] * torch.log(5 * ttc + 2 * comfort + 5 * ep))

    # -- loss --------------------------------------------------------------------------------------
    def loss(self, output: PlannerOutput, batch: dict) -> dict[str, torch.Tensor]:
        h, t = self.hparams, batch["targets"]
        anchors = self.anchor_set.anchors.to(output["offsets"].dtype)
        expert = t["trajectory"].float()
        b, k = output["offsets"].shape[:2]
        distance = torch.cdist(expert.reshape(b, 1, -1), anchors.reshape(1, k, -1).expand(b, -1, -1)).squeeze(1)
        winner = distance.argmin(-1)
        rows = torch.arange(b, device=winner.device)
        imitation_target = (-distance).softmax(-1)
        target_sim = self.sim_rewards.lookup(batch["meta"]["token"]).to(output["sim_rewards"])
        current = paint_box(t["bev_semantic"], torch.zeros(b, 3, device=expert.device), self.bev_resolution, EGO_CLASS)
        future = paint_box(t["future_bev_semantic"][:, self.future_index], anchors[output["future_anchor"], FUTURE_POSE],
                           self.bev_resolution, EGO_CLASS)
        terms = {
            "offset": F.l1_loss(output["offsets"][rows, winner], expert - anchors[winner]),
            "offset_imitation": soft_cross_entropy(output["offset_probs"], imitation_target),
            "imitation": soft_cross_entropy(output["imitation"], imitation_target),
            "sim_reward": 5 * F.binary_cross_entropy(output["sim_rewards"].clamp(1e-6, 1 - 1e-6), target_sim),
            "bev_semantic": softmax_focal_loss(output["bev_semantic"], current, h.focal_alpha, h.focal_gamma),
            "future_bev_semantic": softmax_focal_loss(output["future_bev_semantic"], future, h.focal_alpha,
                                                      h.focal_gamma),
        }
        total = (h.offset_weight * terms["offset"] + h.offset_imitation_weight * terms["offset_imitation"]
                 + h.imitation_weight * terms["imitation"] + h.sim_reward_weight * terms["sim_reward"]
                 + h.bev_semantic_weight * terms["bev_semantic"]
                 + h.future_bev_semantic_weight * terms["future_bev_semantic"])
        return {"loss": total, **{k: v.detach() for k, v in terms.items()}}
