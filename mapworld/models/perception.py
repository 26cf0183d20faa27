"""Shared perception: TransFuser's image + LiDAR backbone and the BEV/state tokens planners attend to.

Follows NAVSIM's TransFuser (``navsim/agents/transfuser/transfuser_backbone.py`` and
``transfuser_model.py``; Chitta et al., TransFuser, PAMI 2022): two timm encoders run stage
by stage, and after each of the four stages a GPT over pooled image and LiDAR tokens
exchanges information between the branches (residual, bilinearly upsampled); the last LiDAR
stage is the fused BEV feature, and a small top-down path lifts it to a finer BEV map for
the semantic and detection heads. MAP-World (paper eq. 2) builds F_state from the same
pieces: :class:`StateTokens` is concat(BEV tokens, Emb_ego) plus learned positions.

Module attribute names follow NAVSIM's where they exist, so state dicts line up with its
backbone. Token grids follow the input: ``input size // 32`` per axis (8 x 32 image and
8 x 8 LiDAR anchors at the ``paper`` profile, as NAVSIM).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

OUTPUT_STRIDES = (8, 16, 32)  # timm's dilated ResNet / RegNet feature extractors


def create_encoder(architecture: str, in_chans: int, weights: bool | str | None, field: str,
                   output_stride: int = 32) -> nn.Module:
    """A timm feature extractor (``features_only``) with weights from nowhere, a local file or timm.

    ``weights``: False / None: random init; a path: a state dict (``.pth``, ``.bin`` or
    ``.safetensors``) that timm loads as its pretrained file (adapting the first conv to
    ``in_chans``); True: timm's own pretrained source (the Hugging Face hub), which fails
    with a message naming ``field`` when it cannot be reached. ``output_stride`` 16 or 8 dilates
    the last stages instead of striding them (timm's ``output_stride``: the same weights, a finer
    last feature map); 32 is the architecture as published.
    """
    import timm

    if not timm.is_model(architecture):
        raise ValueError(f"{field}: {architecture!r} is not a timm model")
    options = {"in_chans": in_chans, "features_only": True}
    if output_stride != 32:
        options["output_stride"] = output_stride
    if weights is None or weights is False:
        return timm.create_model(architecture, pretrained=False, **options)
    if isinstance(weights, str | Path):
        path = Path(weights).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"{field}: weights file {str(path)!r} does not exist")
        try:
            return timm.create_model(architecture, pretrained=True, pretrained_cfg_overlay={"file": str(path)}, **options)
        except (RuntimeError, KeyError, ValueError) as err:
            raise ValueError(f"{field}: {str(path)!r} is not a {architecture} state dict ({err})") from None
    try:
        return timm.create_model(architecture, pretrained=True, **options)
    except Exception as err:  # the hub raises many types (offline, DNS, HTTP, missing cache)
        raise RuntimeError(
            f"{field}=true: the pretrained weights of timm model {architecture!r} could not be fetched "
            f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}). Download them where the "
            f"hub is reachable and pass the file instead, e.g. {field}: /path/to/{architecture}.safetensors") from None


def encoder_stages(encoder: nn.Module, field: str) -> tuple[list[str] | None, list[list[str]]]:
    """Split a timm ``FeatureListNet`` into (stem, four stages) of child module names.

    Like NAVSIM, a fifth, earliest feature level is treated as the stem and run before the
    first fusion.
    """
    return_layers = getattr(encoder, "return_layers", None)
    if return_layers is None:
        raise ValueError(f"{field}: {type(encoder).__name__} is not a sequential timm feature extractor; "
                         "TransFuser runs its encoders stage by stage (use a ResNet / RegNet style model)")
    groups, current = [], []
    for name, _ in encoder.named_children():
        current.append(name)
        if name in return_layers:
            groups.append(current)
            current = []
    if len(groups) not in (4, 5):
        raise ValueError(f"{field}: TransFuser fuses at 4 scales; this encoder has {len(groups)} feature levels")
    return (groups[0] if len(groups) == 5 else None), groups[-4:]


class SelfAttention(nn.Module):
    """Multi-head self-attention with separate key / query / value projections (GPT-style)."""

    def __init__(self, n_embd: int, n_head: int, attn_pdrop: float, resid_pdrop: float):
        super().__init__()
        if n_embd % n_head:
            raise ValueError(f"fusion_heads={n_head} does not divide the stage width {n_embd}")
        self.key, self.query, self.value = (nn.Linear(n_embd, n_embd) for _ in range(3))
        self.attn_drop = nn.Dropout(attn_pdrop)
        self.resid_drop = nn.Dropout(resid_pdrop)
        self.proj = nn.Linear(n_embd, n_embd)
        self.n_head = n_head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, c = x.shape

        def heads(layer: nn.Linear) -> torch.Tensor:
            return layer(x).view(b, t, self.n_head, c // self.n_head).transpose(1, 2)

        y = F.scaled_dot_product_attention(heads(self.query), heads(self.key), heads(self.value),
                                           dropout_p=self.attn_drop.p if self.training else 0.0)
        return self.resid_drop(self.proj(y.transpose(1, 2).reshape(b, t, c)))


class Block(nn.Module):
    """Pre-LayerNorm transformer block; the MLP uses ReLU, as TransFuser's GPT."""

    def __init__(self, n_embd: int, n_head: int, block_exp: int, attn_pdrop: float, resid_pdrop: float):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(n_embd), nn.LayerNorm(n_embd)
        self.attn = SelfAttention(n_embd, n_head, attn_pdrop, resid_pdrop)
        self.mlp = nn.Sequential(nn.Linear(n_embd, block_exp * n_embd), nn.ReLU(True),
                                 nn.Linear(block_exp * n_embd, n_embd), nn.Dropout(resid_pdrop))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


class GPT(nn.Module):
    """Self-attention over image and LiDAR tokens of one stage, with learned positions."""

    def __init__(self, n_embd: int, image_anchors: tuple[int, int], lidar_anchors: tuple[int, int],
                 n_layer: int = 2, n_head: int = 4, block_exp: int = 4, pdrop: float = 0.1):
        super().__init__()
        self.image_tokens = image_anchors[0] * image_anchors[1]
        n_tokens = self.image_tokens + lidar_anchors[0] * lidar_anchors[1]
        self.pos_emb = nn.Parameter(torch.zeros(1, n_tokens, n_embd))
        self.drop = nn.Dropout(pdrop)
        self.blocks = nn.Sequential(*(Block(n_embd, n_head, block_exp, pdrop, pdrop) for _ in range(n_layer)))
        self.ln_f = nn.LayerNorm(n_embd)
        self.apply(self._init_weights)

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, 0.0, 0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)

    def forward(self, image: torch.Tensor, lidar: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        (b, c, hi, wi), (hl, wl) = image.shape, lidar.shape[2:]
        tokens = torch.cat([image.flatten(2), lidar.flatten(2)], dim=2).transpose(1, 2)  # (B, N, C), row-major
        x = self.ln_f(self.blocks(self.drop(self.pos_emb + tokens)))
        image_out, lidar_out = x[:, : self.image_tokens], x[:, self.image_tokens:]
        return (image_out.transpose(1, 2).reshape(b, c, hi, wi), lidar_out.transpose(1, 2).reshape(b, c, hl, wl))


class TransfuserBackbone(nn.Module):
    """Image + LiDAR encoders fused by a GPT after each of four stages (NAVSIM's ``TransfuserBackbone``).

    ``forward(image, lidar)`` returns ``(bev_feature_upscale, fused)``: the top-down BEV map
    (B, ``bev_channels``, LH / 4, LW / 4), or None with ``top_down=False``, and the last LiDAR
    stage (B, C, LH / s, LW / s) for the LiDAR encoder's output stride s (``lidar_output_stride``:
    NAVSIM's 32, or 16 / 8 for more BEV tokens from a smaller grid).
    With ``latent`` (NAVSIM's latent TransFuser) the LiDAR input is a learned tensor and the
    ``lidar`` argument is ignored.
    """

    def __init__(self, image_size: tuple[int, int], lidar_size: tuple[int, int],
                 image_architecture: str = "resnet34", lidar_architecture: str = "resnet34",
                 image_weights: bool | str | None = False, latent: bool = False, lidar_channels: int = 1,
                 bev_channels: int = 64, fusion_layers: int = 2, fusion_heads: int = 4, fusion_dropout: float = 0.1,
                 lidar_output_stride: int = 32):
        super().__init__()
        if lidar_output_stride not in OUTPUT_STRIDES:
            raise ValueError(f"lidar_output_stride: {lidar_output_stride} is not one of "
                             f"{', '.join(map(str, OUTPUT_STRIDES))}")
        self.image_encoder = create_encoder(image_architecture, 3, image_weights, "image_weights")
        self.lidar_encoder = create_encoder(lidar_architecture, lidar_channels, False, "lidar_backbone",
                                            lidar_output_stride)
        self._image_stem, self._image_stages = encoder_stages(self.image_encoder, "image_backbone")
        self._lidar_stem, self._lidar_stages = encoder_stages(self.lidar_encoder, "lidar_backbone")
        if latent:
            self.lidar_latent = nn.Parameter(torch.randn(1, lidar_channels, *lidar_size))
        self.latent = latent

        image_channels = self.image_encoder.feature_info.channels()[-4:]
        lidar_channels_out = self.lidar_encoder.feature_info.channels()[-4:]
        stride = self.image_encoder.feature_info.reduction()[-1]
        lidar_stride = self.lidar_encoder.feature_info.reduction()[-1]
        self.image_anchors = (max(1, image_size[0] // stride), max(1, image_size[1] // stride))
        self.lidar_anchors = (max(1, lidar_size[0] // lidar_stride), max(1, lidar_size[1] // lidar_stride))
        self.avgpool_img = nn.AdaptiveAvgPool2d(self.image_anchors)
        self.avgpool_lidar = nn.AdaptiveAvgPool2d(self.lidar_anchors)
        self.transformers = nn.ModuleList(
            GPT(c, self.image_anchors, self.lidar_anchors, fusion_layers, fusion_heads, 4, fusion_dropout)
            for c in image_channels)
        self.lidar_channel_to_img = nn.ModuleList(nn.Conv2d(cl, ci, 1) for cl, ci in zip(lidar_channels_out, image_channels, strict=True))
        self.img_channel_to_lidar = nn.ModuleList(nn.Conv2d(ci, cl, 1) for cl, ci in zip(lidar_channels_out, image_channels, strict=True))
        self.num_features = lidar_channels_out[-1]

        # top-down path of the last LiDAR stage: 1/32 -> 1/16 -> 1/4 of the LiDAR grid
        self.c5_conv = nn.Conv2d(lidar_channels_out[-1], bev_channels, 1)
        self.up_conv5 = nn.Conv2d(bev_channels, bev_channels, 3, padding=1)
        self.up_conv4 = nn.Conv2d(bev_channels, bev_channels, 3, padding=1)
        self.upsample = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)
        self.upsample2 = nn.Upsample(size=(lidar_size[0] // 4, lidar_size[1] // 4), mode="bilinear", align_corners=False)

    @staticmethod
    def _run(encoder: nn.Module, names: list[str] | None, x: torch.Tensor) -> torch.Tensor:
        for name in names or ():
            x = encoder[name](x)
        return x

    def _fuse(self, image: torch.Tensor, lidar: torch.Tensor, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        image_tokens = self.avgpool_img(image)
        lidar_tokens = self.lidar_channel_to_img[i](self.avgpool_lidar(lidar))
        image_out, lidar_out = self.transformers[i](image_tokens, lidar_tokens)
        lidar_out = self.img_channel_to_lidar[i](lidar_out)
        image = image + F.interpolate(image_out, size=image.shape[2:], mode="bilinear", align_corners=False)
        lidar = lidar + F.interpolate(lidar_out, size=lidar.shape[2:], mode="bilinear", align_corners=False)
        return image, lidar

    def forward(self, image: torch.Tensor, lidar: torch.Tensor | None = None,
                top_down: bool = True) -> tuple[torch.Tensor | None, torch.Tensor]:
        if self.latent:
            lidar = self.lidar_latent.expand(image.shape[0], -1, -1, -1)
        elif lidar is None:
            raise ValueError("features.lidar: missing (only the latent TransFuser runs without LiDAR)")
        image = self._run(self.image_encoder, self._image_stem, image)
        lidar = self._run(self.lidar_encoder, self._lidar_stem, lidar)
        for i, (image_stage, lidar_stage) in enumerate(zip(self._image_stages, self._lidar_stages, strict=True)):
            image = self._run(self.image_encoder, image_stage, image)
            lidar = self._run(self.lidar_encoder, lidar_stage, lidar)
            image, lidar = self._fuse(image, lidar, i)
        return (self.top_down(lidar) if top_down else None), lidar

    def top_down(self, grid: torch.Tensor) -> torch.Tensor:
        """The top-down path: a (B, ``num_features``, LH / s, LW / s) grid -> (B, ``bev_channels``,
        LH / 4, LW / 4) map (1x1 conv, x2 upsample + 3x3 conv, upsample to 1/4 + 3x3 conv, ReLUs)."""
        p5 = F.relu(self.c5_conv(grid))
        p4 = F.relu(self.up_conv5(self.upsample(p5)))
        return F.relu(self.up_conv4(self.upsample2(p4)))


class StateTokens(nn.Module):
    """F_state = concat(BEV tokens, Emb_ego) + learned positions (MAP-World eq. 2; NAVSIM's keyval).

    The fused BEV feature (B, C, h, w) is projected to ``d_model`` by a 1x1 conv and
    flattened row-major to h*w tokens; the 8-d ego status (command, velocity, acceleration)
    becomes one more token; a learned embedding of the h*w + 1 positions is added.
    """

    def __init__(self, in_channels: int, grid: tuple[int, int], d_model: int = 256, status_dim: int = 8):
        super().__init__()
        self.bev_downscale = nn.Conv2d(in_channels, d_model, 1)
        self.status_encoding = nn.Linear(status_dim, d_model)
        self.keyval_embedding = nn.Embedding(grid[0] * grid[1] + 1, d_model)

    def bev_tokens(self, fused: torch.Tensor) -> torch.Tensor:
        """The h*w BEV tokens with their positions (F_state without the ego token)."""
        bev = self.bev_downscale(fused).flatten(2).transpose(1, 2)
        return bev + self.keyval_embedding.weight[None, :-1]

    def forward(self, fused: torch.Tensor, status: torch.Tensor) -> torch.Tensor:
        ego = self.status_encoding(status)[:, None] + self.keyval_embedding.weight[None, -1:]
        return torch.cat([self.bev_tokens(fused), ego], dim=1)
