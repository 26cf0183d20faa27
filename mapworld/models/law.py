"""LAW: end-to-end driving with a latent world model, trained self-supervised on the next frame.

Li et al., "Enhancing End-to-End Autonomous Driving with Latent World Model" (ICLR 2025;
BraveGroup/LAW, ``projects/mmdet3d_plugin/LAW/``; ../shared/reference/planner-architectures.md,
section 3). The public code is for nuScenes only; this is its NAVSIM-style (BEV latent) form,
as the reference notes suggest and the paper's NAVSIM variant describes:

1. **perception without labels**: camera only by default (``lidar: true`` adds the LiDAR branch),
   the TransFuser backbone with NAVSIM's latent LiDAR input, scene latents = the BEV tokens of
   F_state (:class:`~mapworld.models.perception.StateTokens`); no agent or BEV-semantic heads,
   LAW learns from no perception annotation;
2. **plan first**: the trajectory query of the TransFuser query decoder -> trajectory head
   (8, 3); L1 to the expert (weight 1, LAW's waypoint loss). NAVSIM's ego token carries the
   driving command, which replaces LAW's one-mode-per-command head;
3. **latent world model** (``wm_prediction``): the flattened plan (24 values) is concatenated to
   every scene latent, ``action_aware_encoder`` = MLP(256 + 24 -> 256 -> 256 -> 256), then a
   2-layer ``nn.TransformerDecoder`` called as decoder(x, x) predicts the next frame's latents;
4. **self-supervision**: MSE(prediction, latents of the frame 0.5 s later computed by the same
   backbone from ``features.future_camera``, **detached**), weight 0.2 (``wm_loss_weight``).
   The world model runs in training only.

Recipe (LAW's is nuScenes': AdamW 5e-5, wd 0.01, backbone x 0.1, clip 35, cosine with 500
warm-up iterations, 12 epochs of batch 8): we keep AdamW with wd 0.01, the gradient clip of 35
(in the zoo YAML) and warm-up + cosine, and take the learning rate of the zoo's TransFuser
schedule on the same backbone (3e-4), since LAW's 5e-5 was set for a Swin-T image backbone at
batch 8 over 12 nuScenes epochs, not a ResNet fusion backbone trained from scratch.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .planner import PlannerOutput
from .recipes import Recipe
from .registry import register_model
from .transfuser import NUM_POSES, TransFuser


class LatentWorldModel(nn.Module):
    """(scene latents (B, n, d), plan (B, T, 3)) -> predicted next-frame latents (B, n, d)."""

    def __init__(self, d_model: int = 256, heads: int = 8, d_ffn: int = 1024, layers: int = 2,
                 num_poses: int = NUM_POSES, dropout: float = 0.1):
        super().__init__()
        self.action_aware_encoder = nn.Sequential(
            nn.Linear(d_model + 3 * num_poses, d_model), nn.ReLU(inplace=True),
            nn.Linear(d_model, d_model), nn.ReLU(inplace=True), nn.Linear(d_model, d_model))
        layer = nn.TransformerDecoderLayer(d_model, heads, d_ffn, dropout, batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)

    def forward(self, latents: torch.Tensor, plan: torch.Tensor) -> torch.Tensor:
        action = plan.flatten(1)[:, None].expand(-1, latents.shape[1], -1)
        x = self.action_aware_encoder(torch.cat([latents, action], dim=-1))
        return self.decoder(x, x)


@register_model("law")
class LAW(TransFuser):
    """LAW (module docstring)."""
    # LAW's NAVSIM recipe is not public: LAW's optimiser (AdamW, wd 0.01, cosine after warm-up;
    # projects/configs/law/default.py) at NAVSIM's length and batch, with TransFuser's lr for batch 64
    published_recipe = Recipe("LAW projects/configs/law/default.py optimiser; navsim default_training.yaml length "
                              "and batch (no public NAVSIM recipe)", lr=1e-4, weight_decay=0.01, lr_schedule="cosine",
                              epochs=100, batch_per_device=64, warmup_epochs=1)

    targets = ("targets.trajectory", "features.future_camera")

    def __init__(self, lidar: bool = False, world_model_layers: int = 2, trajectory_weight: float = 1.0,
                 world_model_weight: float = 0.2, lr: float = 3e-4, weight_decay: float = 0.01,
                 lr_schedule: str = "cosine", **kwargs):
        self.latent = not lidar  # camera only unless asked: NAVSIM's latent LiDAR input
        super().__init__(trajectory_weight=trajectory_weight, agent_class_weight=0.0, agent_box_weight=0.0,
                         bev_semantic_weight=0.0, lr=lr, weight_decay=weight_decay, lr_schedule=lr_schedule,
                         **kwargs)
        self.save_hyperparameters()
        self.hparams.profile = self.profile
        h = self.hparams
        del self.agent_head, self.bev_semantic_head  # LAW learns from no perception label
        self.world_model = LatentWorldModel(h.d_model, h.decoder_heads, h.d_ffn, world_model_layers)
        if not self.latent:
            self.targets = LAW.targets + ("features.future_lidar",)

    def setup(self, stage: str) -> None:
        source = getattr(self.trainer.datamodule, "source", None)
        if stage == "fit" and source is not None and not getattr(source, "future_sensors", False):
            raise ValueError("LAW learns from the frame 0.5 s later: the data has no future-frame sensors; set "
                             "data.init_args.source.init_args.future_sensors: true (a feature cache needs "
                             "`mapworld data cache --future-sensors`)")

    @property
    def needs_bev_map(self) -> bool:
        return False  # no BEV-semantic head: the top-down path is never needed

    def auxiliary(self, perception) -> PlannerOutput:
        return {}

    def scene_latents(self, camera: torch.Tensor, lidar: torch.Tensor | None) -> torch.Tensor:
        """The BEV tokens of F_state (B, n, d) the backbone computes from one frame's sensors."""
        _, fused = self.backbone(camera, lidar, top_down=False)
        return self.state_tokens.bev_tokens(fused)

    def plan(self, batch: dict) -> PlannerOutput:
        perception = self.perceive(batch)
        trajectory = self.trajectory_head(perception.ego_query)
        out = {"trajectory": trajectory}
        if self.training:
            out["predicted_latents"] = self.world_model(perception.keyval[:, :-1], trajectory)
        return out

    def next_frame_latents(self, batch: dict) -> torch.Tensor:
        """The self-supervised target: the next frame's scene latents, with no gradient."""
        f = batch["features"]
        with torch.no_grad():
            lidar = None if self.latent else f["future_lidar"].float()
            return self.scene_latents(f["future_camera"].float(), lidar).detach()

    def loss(self, output: PlannerOutput, batch: dict) -> dict[str, torch.Tensor]:
        h = self.hparams
        terms = {"trajectory": F.l1_loss(output["trajectory"], batch["targets"]["trajectory"].float()),
                 "world_model": F.mse_loss(output["predicted_latents"], self.next_frame_latents(batch))}
        total = h.trajectory_weight * terms["trajectory"] + h.world_model_weight * terms["world_model"]
        return {"loss": total, **{k: v.detach() for k, v in terms.items()}}
