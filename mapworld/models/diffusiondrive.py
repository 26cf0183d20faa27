"""DiffusionDrive: truncated diffusion over trajectory anchors; and its anchor-free variant.

Liao et al., "DiffusionDrive: Truncated Diffusion Model for End-to-End Autonomous Driving"
(CVPR 2025), as its public NAVSIM code builds it (``navsim/agents/diffusiondrive/``;
../shared/reference/planner-architectures.md, section 2):

* perception is TransFuser's (:meth:`~mapworld.models.transfuser.TransFuser.perceive`, agent and
  BEV heads, their losses); the planning BEV is :class:`~mapworld.models.mode_decoder.PlanningBEV`;
* **truncated diffusion** (:class:`TruncatedDDIM`): DDIM, scaled-linear betas 1e-4 ... 0.02 over
  1000 steps, x0-prediction, clipped to [-1, 1]; trajectories in the normalised frame
  x' = 2 (x + 1.2) / 56.9 - 1, y' = 2 (y + 20) / 46 - 1 (heading is not diffused). Training noises
  the anchors at t ~ U{0 ... 49}; inference noises them at t = 8 and runs **two** denoising steps
  at the time steps (10, 0), each a DDIM step t -> t - 1 from the decoder's x0; the plan is the
  last step's last-layer regression at the most confident mode (not the DDIM sample);
* **queries**: the DAB-DETR sine embedding of the 8 noisy points (64 per point) -> Linear-ReLU-
  LN-Linear; the time step -> sinusoidal embedding -> Linear-Mish-Linear;
* **cascade decoder** (2 layers, :class:`DiffusionDecoderLayer`): grid-sampled BEV attention at
  the mode's points, agent and ego cross-attention, FFN without residual, FiLM by the time
  embedding, refinement (cls, reg) with reg xy added to the layer's input points. Every layer
  starts from the same query feature; layer l + 1 samples at layer l's points (detached);
* **loss**: per layer 10 focal(cls) + 8 L1(reg) with the positive mode the *anchor* nearest the
  expert, times 12, + 10 agent class + 1 agent box + 14 BEV CE; AdamW 6e-4, warm-up + cosine.

The inference noise is drawn from a generator seeded by ``inference_seed`` on every call, so a
score is reproducible (the public code draws from the global RNG).

**DiffusionDrive (Extra)** (:class:`DiffusionDriveExtra`, the paper's ``tab:mode``, "diffusion
without anchors, one mode"): the same model and losses with K = 1 and no anchor file; the
diffusion starts from the constant-velocity extrapolation of the current ego state along the
current heading (x = v t, y = 0, in the ego frame), which also stands in for the anchor wherever
the anchor-based model uses one (the noised start, the positive mode). This is our reading of the
paper's one-line description.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .anchors import AnchorSet
from .losses import closest_mode, multimodal_trajectory_loss
from .mode_decoder import BEV_RANGE, ModeDecoderLayer, ModeRefinement, PlanningBEV
from .planner import PlannerOutput
from .recipes import Recipe
from .registry import register_model
from .transfuser import NUM_POSES, TransFuser

FRAME_SECONDS = 0.5
# norm_odo of the public code: x in [-1.2, 55.7] m, y in [-20, 26] m -> [-1, 1]
X_OFFSET, X_SPAN, Y_OFFSET, Y_SPAN = 1.2, 56.9, 20.0, 46.0


def normalise_xy(xy: torch.Tensor) -> torch.Tensor:
    return torch.stack([2 * (xy[..., 0] + X_OFFSET) / X_SPAN - 1, 2 * (xy[..., 1] + Y_OFFSET) / Y_SPAN - 1], -1)


def denormalise_xy(z: torch.Tensor) -> torch.Tensor:
    return torch.stack([(z[..., 0] + 1) / 2 * X_SPAN - X_OFFSET, (z[..., 1] + 1) / 2 * Y_SPAN - Y_OFFSET], -1)


class TruncatedDDIM(nn.Module):
    """DDIM (eta 0, x0-prediction, x0 clipped to [-1, 1], alpha-bar 1 before step 0) on a scaled-linear
    schedule: beta_t = (sqrt(1e-4) + t (sqrt(0.02) - sqrt(1e-4)) / 999)^2, alpha-bar_t = prod (1 - beta)."""

    def __init__(self, train_steps: int = 1000, beta_start: float = 1e-4, beta_end: float = 0.02):
        super().__init__()
        betas = torch.linspace(beta_start ** 0.5, beta_end ** 0.5, train_steps, dtype=torch.float32) ** 2
        self.register_buffer("alpha_bar", torch.cumprod(1.0 - betas, dim=0), persistent=False)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """q(x_t | x0) = sqrt(a_t) x0 + sqrt(1 - a_t) noise, ``t`` (B,) per sample."""
        a = self.alpha_bar[t].view(-1, *([1] * (x0.dim() - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def step(self, x0: torch.Tensor, t: int, sample: torch.Tensor) -> torch.Tensor:
        """One DDIM step t -> t - 1 (``set_timesteps(1000)``): eps from the unclipped x0, then
        x_{t-1} = sqrt(a_{t-1}) clip(x0) + sqrt(1 - a_{t-1}) eps."""
        a = self.alpha_bar[t]
        a_prev = self.alpha_bar[t - 1] if t > 0 else torch.ones_like(a)
        eps = (sample - a.sqrt() * x0) / (1 - a).sqrt()
        return a_prev.sqrt() * x0.clamp(-1, 1) + (1 - a_prev).sqrt() * eps


def sine_embedding(points: torch.Tensor, dims: int = 64, temperature: float = 10000.0) -> torch.Tensor:
    """DAB-DETR's position embedding of (..., 2) points (x, y): per coordinate c, frequencies
    2 pi c / T^(2 floor(i / 2) / (dims / 2)), sin on even i and cos on odd i; [y part, x part]."""
    half = dims // 2
    i = torch.arange(half, dtype=torch.float32, device=points.device)
    freq = temperature ** (2 * torch.div(i, 2, rounding_mode="floor") / half)
    parts = []
    for c in (1, 0):
        phase = points[..., c, None] * (2 * math.pi) / freq
        parts.append(torch.where(i % 2 == 0, phase.sin(), phase.cos()))
    return torch.cat(parts, dim=-1)


def timestep_embedding(t: torch.Tensor, dims: int) -> torch.Tensor:
    """Sinusoidal embedding [sin(t w_j), cos(t w_j)], w_j = 10000^(-j / (dims / 2 - 1))."""
    half = dims // 2
    w = torch.exp(torch.arange(half, device=t.device, dtype=torch.float32) * -(math.log(10000.0) / (half - 1)))
    phase = t.float()[:, None] * w[None]
    return torch.cat([phase.sin(), phase.cos()], dim=-1)


class DiffusionDecoderLayer(nn.Module):
    """One cascade layer: :class:`ModeDecoderLayer` (BEV at the points, agents, ego query, FFN
    without residual), FiLM by the time embedding (x (1 + scale) + shift, from Mish -> Linear),
    :class:`ModeRefinement`; the regressed xy are offsets from the layer's input points."""

    def __init__(self, d_model: int, heads: int, d_ffn: int, num_poses: int, dropout: float = 0.1):
        super().__init__()
        self.decoder = ModeDecoderLayer(d_model, heads, d_ffn, num_poses, BEV_RANGE, dropout,
                                        context_attention=True, ffn_residual=False)
        self.modulation = nn.Sequential(nn.Mish(), nn.Linear(d_model, 2 * d_model))
        self.refinement = ModeRefinement(d_model, num_poses)

    def forward(self, features: torch.Tensor, points: torch.Tensor, bev: torch.Tensor, agents: torch.Tensor,
                ego: torch.Tensor, time: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.decoder(features, points, bev, agents, ego)
        scale, shift = self.modulation(time).chunk(2, dim=-1)
        logits, poses = self.refinement(x * (1 + scale) + shift)
        return logits, torch.cat([poses[..., :2] + points, poses[..., 2:]], dim=-1)


@register_model("diffusiondrive")
class DiffusionDrive(TransFuser):
    """DiffusionDrive (module docstring). ``anchors``: an anchor file; null takes the file
    ``mapworld anchors --k <num_modes> --dims xy`` wrote for the run's training split."""
    published_recipe = Recipe("hustvl/DiffusionDrive get_coslr_optimizers: AdamW 6e-4, wd 1e-4, WarmupCosLR 3 -> 100 "
                              "epochs; batch 64 per GPU (default_training.yaml)", lr=6e-4, weight_decay=1e-4,
                              lr_schedule="cosine", epochs=100, batch_per_device=64, warmup_epochs=3)

    uses_anchors = True

    def __init__(self, num_modes: int = 20, anchors: str | None = None, diffusion_layers: int = 2,
                 train_timesteps: int = 50, truncation_step: int = 8, denoising_steps: int = 2,
                 step_span: int = 20, inference_seed: int = 0, trajectory_weight: float = 12.0,
                 trajectory_cls_weight: float = 10.0, trajectory_reg_weight: float = 8.0,
                 agent_class_weight: float = 10.0, agent_box_weight: float = 1.0,
                 bev_semantic_weight: float = 14.0, lr: float = 6e-4, weight_decay: float = 1e-4,
                 lr_schedule: str = "cosine", **kwargs):
        if num_modes < 1:
            raise ValueError(f"num_modes={num_modes}: need at least 1 mode")
        if not 0 < train_timesteps <= 1000 or not 0 <= truncation_step < 1000:
            raise ValueError(f"train_timesteps={train_timesteps}, truncation_step={truncation_step}: "
                             "time steps lie in [0, 1000)")
        if denoising_steps < 1:
            raise ValueError(f"denoising_steps={denoising_steps}: need at least 1 step")
        super().__init__(trajectory_weight=trajectory_weight, agent_class_weight=agent_class_weight,
                         agent_box_weight=agent_box_weight, bev_semantic_weight=bev_semantic_weight, lr=lr,
                         weight_decay=weight_decay, lr_schedule=lr_schedule, **kwargs)
        self.save_hyperparameters()
        self.hparams.profile = self.profile
        h = self.hparams
        self.planning_bev = PlanningBEV(h.d_model, h.bev_channels, self.backbone.lidar_anchors)
        self.diffusion = TruncatedDDIM()
        self.anchor_encoder = nn.Sequential(nn.Linear(64 * NUM_POSES, h.d_model), nn.ReLU(inplace=True),
                                            nn.LayerNorm(h.d_model), nn.Linear(h.d_model, h.d_model))
        self.time_mlp = nn.Sequential(nn.Linear(h.d_model, 4 * h.d_model), nn.Mish(),
                                      nn.Linear(4 * h.d_model, h.d_model))
        self.layers = nn.ModuleList(DiffusionDecoderLayer(h.d_model, h.decoder_heads, h.d_ffn, NUM_POSES)
                                    for _ in range(diffusion_layers))
        if self.uses_anchors:
            self.anchor_set = AnchorSet(num_modes, "xy", NUM_POSES, anchors)

    # -- anchors -----------------------------------------------------------------------------------
    def setup(self, stage: str) -> None:
        if self.uses_anchors:
            self.anchor_set.resolve(self.trainer.datamodule, required=stage == "fit")

    def start_points(self, batch: dict) -> torch.Tensor:
        """Where the diffusion starts, (B, K, T, 2): the anchors (refused, naming the command, if none
        were loaded from a file or a checkpoint)."""
        anchors = self.anchor_set.require()
        return anchors[None].expand(len(batch["features"]["ego_status"]), -1, -1, -1)

    # -- model -------------------------------------------------------------------------------------
    def decode(self, noisy: torch.Tensor, t: torch.Tensor, bev: torch.Tensor, agents: torch.Tensor,
               ego: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The cascade on normalised noisy points (B, K, T, 2) at time steps ``t`` (B,)."""
        points = denormalise_xy(noisy.clamp(-1, 1))
        features = self.anchor_encoder(sine_embedding(points).flatten(-2))
        time = self.time_mlp(timestep_embedding(t, self.hparams.d_model))[:, None]
        outputs = []
        for layer in self.layers:
            logits, poses = layer(features, points, bev, agents, ego[:, None], time)
            outputs.append((logits, poses))
            points = poses[..., :2].detach()
        return outputs

    def plan(self, batch: dict) -> PlannerOutput:
        anchors = self.start_points(batch)
        perception = self.perceive(batch)
        bev = self.planning_bev(perception.keyval[:, :-1], perception.bev_map)
        start = normalise_xy(anchors.to(bev.dtype))
        b, device = len(start), start.device
        ego, agents = perception.ego_query, perception.agent_queries
        h = self.hparams
        if self.training:
            t = torch.randint(0, h.train_timesteps, (b,), device=device)
            noisy = self.diffusion.add_noise(start, torch.randn_like(start), t).clamp(-1, 1)
            layers = self.decode(noisy, t, bev, agents, ego)
        else:
            g = torch.Generator(device=device).manual_seed(h.inference_seed)
            noise = torch.randn(start.shape, generator=g, device=device, dtype=start.dtype)
            sample = self.diffusion.add_noise(start, noise, torch.full((b,), h.truncation_step, device=device))
            for step in self.inference_timesteps():
                layers = self.decode(sample, torch.full((b,), step, device=device), bev, agents, ego)
                sample = self.diffusion.step(normalise_xy(layers[-1][1][..., :2]), step, sample)
        logits, modes = layers[-1]
        best = logits.argmax(-1)
        out = {"trajectory": modes[torch.arange(b, device=device), best], "modes": modes,
               "mode_probs": logits.softmax(-1), **self.auxiliary(perception)}
        if self.training:
            out["layer_logits"] = torch.stack([lg for lg, _ in layers])
            out["layer_modes"] = torch.stack([md for _, md in layers])
            out["start_points"] = anchors
        return out

    def inference_timesteps(self) -> list[int]:
        """The public code's ``roll_timesteps``: round(arange(steps) * span / steps), descending
        ([10, 0] for 2 steps over 20)."""
        n = self.hparams.denoising_steps
        return [int(round(i * self.hparams.step_span / n)) for i in range(n)][::-1]

    def loss(self, output: PlannerOutput, batch: dict) -> dict[str, torch.Tensor]:
        h, expert = self.hparams, batch["targets"]["trajectory"].float()
        terms = self.perception_loss(output, batch)
        positive = closest_mode(output["start_points"], expert)  # nearest anchor, not nearest prediction
        cls_sum = reg_sum = 0.0
        for logits, modes in zip(output["layer_logits"], output["layer_modes"], strict=True):
            cls, reg = multimodal_trajectory_loss(logits, modes, expert, positive)
            cls_sum, reg_sum = cls_sum + cls, reg_sum + reg
        terms["trajectory_cls"], terms["trajectory_reg"] = cls_sum, reg_sum
        total = (h.trajectory_weight * (h.trajectory_cls_weight * cls_sum + h.trajectory_reg_weight * reg_sum)
                 + self.weighted_perception_loss(terms))
        return {"loss": total, **{k: v.detach() for k, v in terms.items()}}

    @property
    def needs_bev_map(self) -> bool:
        return True  # the planning BEV reads the top-down map at inference too


@register_model("diffusiondrive_extra")
class DiffusionDriveExtra(DiffusionDrive):
    """DiffusionDrive (Extra), ``tab:mode``: one mode, no anchors; the diffusion starts from the
    constant-velocity extrapolation of the ego state (module docstring)."""

    uses_anchors = False

    def __init__(self, num_modes: int = 1, anchors: str | None = None, **kwargs):
        if num_modes != 1:
            raise ValueError(f"num_modes={num_modes}: DiffusionDrive (Extra) has exactly one mode")
        if anchors is not None:
            raise ValueError(f"anchors={anchors!r}: DiffusionDrive (Extra) uses no anchor set")
        super().__init__(num_modes=1, anchors=None, **kwargs)

    def start_points(self, batch: dict) -> torch.Tensor:
        """(B, 1, T, 2): x = v t along the current heading (the ego frame's x axis), y = 0."""
        status = batch["features"]["ego_status"].float()
        speed = torch.linalg.vector_norm(status[:, 4:6], dim=-1)
        t = FRAME_SECONDS * torch.arange(1, NUM_POSES + 1, device=status.device, dtype=status.dtype)
        x = speed[:, None] * t[None]
        return torch.stack([x, torch.zeros_like(x)], dim=-1)[:, None]
