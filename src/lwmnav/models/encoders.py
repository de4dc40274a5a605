"""Observation encoders: image(s) → tokens [B, N, D].

* ``vit``: a small ViT trained from scratch (timm's VisionTransformer).
* ``conv``: a convolutional stem (stride-2 3×3 convs, GroupNorm, ReLU) then Transformer
  layers; learns faster than a pure ViT at CPU sizes.
* ``correlation``: early fusion through a correlation volume (FlowNetC, RAFT): one conv stem
  encodes the observation and the goal apart, every observation patch is compared with every
  goal patch (at the stem's scale and at half of it, for goals nearer or farther than the
  view's content), and each token carries its two patches and their rows of comparisons into
  the Transformer layers. Takes the stacked 6-channel input of early fusion.
* ``dinov2_small``: timm's ``vit_small_patch14_dinov2`` with weights from a local file in
  Meta's (or timm's) format; nothing is downloaded.
* ``croco_v2_base``: a CroCo-v2-compatible ViT-B/16 with 2D RoPE (:mod:`lwmnav.models.croco`),
  weights from an official ``CroCo_V2_ViTBase_*Decoder.pth``.

``in_chans = 6`` is early-fusion goal prompting: observation and goal stacked channel-wise
into one encoder, as GNM/NoMaD's goal encoder does.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.data.loader import FrameContext
from lwmnav.errors import EncoderWeightsError
from lwmnav.models.croco import build_croco


#: the families this package builds and trains from scratch, whose weights files are its own
#: state dicts (the others load published checkpoints: DINOv2, CroCo v2)
SCRATCH_KINDS = ("conv", "correlation", "vit")


@dataclass
class EncoderConfig:
    kind: Literal["vit", "conv", "correlation", "dinov2_small", "croco_v2_base"] = field("conv", help="encoder family")
    image_size: int = field(64, help="square input size in pixels")
    patch_size: int = field(8, help="ViT patch size (vit); the conv stem downsamples to image_size/patch_size")
    width: int = field(128, help="token width of the encoder")
    depth: int = field(2, help="Transformer layers of the encoder")
    stem_blocks: int = field(0, help="conv: residual 3×3 conv blocks after each stride-2 conv of the stem (0: one conv per stage)")
    soft_matches: bool = field(False, help="correlation: add each patch's soft-argmax match in the other image (its displacement, in grid units) and the match's weight to its token")
    heads: int = field(4, help="attention heads of the encoder")
    in_chans: int = field(3, help="input channels (6 = observation and goal stacked: early fusion)")
    weights: str = field(
        "", help="local weights file (dinov2_small: Meta's dinov2_vits14_pretrain.pth or a timm state dict; croco_v2_base: CroCo_V2_ViTBase_*Decoder.pth)"
    )
    frozen: bool = field(False, help="keep the encoder's weights fixed")

    def __post_init__(self) -> None:
        if self.kind == "dinov2_small":
            if self.image_size % 14:
                raise ConfigError(f"`encoder.image_size` must be a multiple of 14 for dinov2_small. Got {self.image_size}")
        elif self.kind == "croco_v2_base" and self.patch_size != 16:
            raise ConfigError(f"`encoder.patch_size` must be 16 for croco_v2_base (the ViT-B/16 checkpoints). Got {self.patch_size}")
        elif self.image_size % self.patch_size:
            raise ConfigError(
                f"`encoder.image_size` must be a multiple of `encoder.patch_size` ({self.patch_size}). Got {self.image_size}"
            )
        if self.kind == "correlation" and (self.image_size // self.patch_size) % 2:
            raise ConfigError(f"the correlation encoder pools its {self.image_size // self.patch_size}-patch grid by 2: "
                              "`encoder.image_size / encoder.patch_size` must be even")
        if self.soft_matches and self.kind != "correlation":
            raise ConfigError(f"`encoder.soft_matches` needs `encoder.kind` correlation (it reads the correlation volume). Got {self.kind}")
        if self.kind in ("conv", "correlation") and self.patch_size & (self.patch_size - 1):
            raise ConfigError(f"`encoder.patch_size` must be a power of two for the conv stem. Got {self.patch_size}")
        if self.width % self.heads:
            raise ConfigError(f"`encoder.width` must be divisible by `encoder.heads`. Got {self.width}, {self.heads}")
        if self.stem_blocks < 0:
            raise ConfigError(f"`encoder.stem_blocks` must be ≥ 0. Got {self.stem_blocks}")
        if self.in_chans not in (3, 6):
            raise ConfigError(f"`encoder.in_chans` must be 3 or 6. Got {self.in_chans}")


    def without_weights(self) -> "EncoderConfig":
        """This config as a trained run saves it: the run's own weights file holds the encoder,
        so loading the run needs no pretrained file (and a moved one breaks nothing)."""
        return dataclasses.replace(self, weights="")


def _group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(8 if channels % 8 == 0 else 1, channels)


class ResidualConvBlock(nn.Module):
    """ResNet's basic block (two 3×3 convs) with GroupNorm: depth for the stem's receptive field."""

    def __init__(self, channels: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1), _group_norm(channels), nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1), _group_norm(channels),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x + self.body(x))


def _conv_stem(cfg: EncoderConfig, in_chans: int) -> nn.Sequential:
    """Stride-2 3×3 convs from ``in_chans`` to ``cfg.width`` channels at 1/``patch_size`` scale."""
    stages = int(math.log2(cfg.patch_size))
    layers: list[nn.Module] = []
    ch = in_chans
    for k in range(stages):
        out = cfg.width if k == stages - 1 else max(32, cfg.width // 2 ** (stages - 1 - k))
        layers += [nn.Conv2d(ch, out, 3, stride=2, padding=1), _group_norm(out), nn.ReLU(inplace=True)]
        layers += [ResidualConvBlock(out) for _ in range(cfg.stem_blocks)]
        ch = out
    return nn.Sequential(*layers)


class _StemAndLayers(nn.Module):
    """A stem, then learnt positions, ``cfg.depth`` pre-norm Transformer layers and a final
    LayerNorm over the grid's tokens. The names and the order of initialisation are the conv
    encoder's, which saved checkpoints and seeded runs rely on."""

    def __init__(self, cfg: EncoderConfig, stem: nn.Module):
        super().__init__()
        self.stem = stem
        grid = cfg.image_size // cfg.patch_size
        self.pos = nn.Parameter(torch.zeros(1, grid * grid, cfg.width))
        nn.init.trunc_normal_(self.pos, std=0.02)
        layer = nn.TransformerEncoderLayer(cfg.width, cfg.heads, 4 * cfg.width, dropout=0.0, batch_first=True, norm_first=True)
        self.blocks = nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False) if cfg.depth else nn.Identity()
        self.norm = nn.LayerNorm(cfg.width)

    def transform(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.norm(self.blocks(tokens + self.pos))


class ConvTransformerEncoder(_StemAndLayers):
    def __init__(self, cfg: EncoderConfig):
        super().__init__(cfg, _conv_stem(cfg, cfg.in_chans))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.transform(self.stem(x).flatten(2).transpose(1, 2))


class CorrelationEncoder(_StemAndLayers):
    """Early fusion through a correlation volume (``kind: correlation``).

    The stacked input [B, 6, h, w] is split into observation and goal, which one stem encodes
    apart into grids of N patches. The volume holds every observation patch's scaled dot
    product with every goal patch, at the grid's scale and against the other image pooled
    2×2: a goal ahead of the robot shows the observation's centre magnified, a goal behind it
    shows the observation's content from farther away. Token i joins observation patch i,
    goal patch i, the observation patch's rows of the volume and the goal patch's columns, so
    the tokens are as many as the conv encoder's and the layers above cost the same.

    With ``soft_matches`` each token also gets, per direction and scale, where its patch's
    match lies in the other image (the soft-argmax of its row, as a displacement in patches)
    and the match's weight: the geometry a pose estimate needs (a goal ahead spreads the
    observation's central matches outwards), which a linear layer on the rows cannot compute.
    """

    def __init__(self, cfg: EncoderConfig):
        super().__init__(cfg, _conv_stem(cfg, 3))
        grid = cfg.image_size // cfg.patch_size
        patches, pooled = grid * grid, (grid // 2) ** 2
        self.feature_norm = nn.LayerNorm(cfg.width)
        self.soft_matches = cfg.soft_matches
        matches = 2 * 2 * 3 if cfg.soft_matches else 0  # two directions × two scales × (dx, dy, weight)
        self.fuse = nn.Linear(2 * cfg.width + 2 * (patches + pooled) + matches, cfg.width)
        if cfg.soft_matches:
            # sharpness of the soft-argmax, learnt: at 1 its softmax is attention's over the scaled products
            self.match_log_temperature = nn.Parameter(torch.zeros(()))
            self.register_buffer("grid_xy", _grid_coordinates(grid), persistent=False)
            self.register_buffer("pooled_xy", _grid_coordinates(grid // 2, 2), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        features = self.stem(torch.cat([x[:, :3], x[:, 3:6]], dim=0))
        pooled = nn.functional.avg_pool2d(features, 2)
        features = self.feature_norm(features.flatten(2).transpose(1, 2))
        pooled = self.feature_norm(pooled.flatten(2).transpose(1, 2))
        obs, goal = features[:b], features[b:]
        scale = obs.shape[-1] ** -0.5
        direct = obs @ goal.transpose(1, 2) * scale  # [B, N(obs), N(goal)]; its transpose is the goal's side
        volume = torch.cat([direct, obs @ pooled[b:].transpose(1, 2) * scale], dim=2)  # + obs patches against the goal pooled
        reverse = torch.cat([direct.transpose(1, 2), goal @ pooled[:b].transpose(1, 2) * scale], dim=2)
        parts = [obs, goal, volume, reverse]
        if self.soft_matches:
            n = obs.shape[1]
            for rows in (volume, reverse):
                for scores, where in ((rows[..., :n], self.grid_xy), (rows[..., n:], self.pooled_xy)):
                    weights = (scores * self.match_log_temperature.exp()).softmax(dim=-1)
                    parts += [weights @ where - self.grid_xy, weights.amax(dim=-1, keepdim=True)]
        return self.transform(self.fuse(torch.cat(parts, dim=2)))


def _grid_coordinates(grid: int, cell: int = 1) -> torch.Tensor:
    """[grid², 2]: (x, y) of each patch's centre, row-major as the tokens, in units of the full
    grid's patches (a grid pooled 2×2 has ``cell`` 2: its centres lie between full-grid patches)."""
    ys, xs = torch.meshgrid(torch.arange(grid, dtype=torch.float32), torch.arange(grid, dtype=torch.float32), indexing="ij")
    return torch.stack([xs.flatten(), ys.flatten()], dim=1) * cell + (cell - 1) / 2


class TimmViTEncoder(nn.Module):
    """timm ViT without class-token output: returns the patch tokens."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.num_prefix = getattr(model, "num_prefix_tokens", 0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.forward_features(x)[:, self.num_prefix :]


def _vit(cfg: EncoderConfig) -> nn.Module:
    from timm.models.vision_transformer import VisionTransformer

    return VisionTransformer(
        img_size=cfg.image_size,
        patch_size=cfg.patch_size,
        in_chans=cfg.in_chans,
        embed_dim=cfg.width,
        depth=cfg.depth,
        num_heads=cfg.heads,
        num_classes=0,
        global_pool="",
        class_token=False,
    )


def dinov2_small(image_size: int = 224) -> nn.Module:
    import timm

    return timm.create_model("vit_small_patch14_dinov2", pretrained=False, img_size=image_size, num_classes=0)


def load_dinov2_weights(model: nn.Module, path: str | Path) -> None:
    """Load a DINOv2 checkpoint from a local file into timm's ``vit_small_patch14_dinov2``.

    Accepts Meta's release format (``dinov2_vits14_pretrain.pth``: ``pos_embed`` for 518 px,
    ``mask_token``, ``ls1.gamma``) and timm state dicts; position embeddings are resampled to
    the model's image size by timm's own filter. Strict: every model key must be filled.
    """
    from timm.models.vision_transformer import checkpoint_filter_fn

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: encoder weights file not found (weights are never downloaded)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
    for key in ("model", "state_dict", "teacher"):
        if isinstance(state, dict) and key in state and isinstance(state[key], dict):
            state = state[key]
    # CroCo files have a `patch_embed.proj.weight` too: tell them apart by their blocks' names first.
    if isinstance(state, dict) and any(k.startswith("enc_blocks.") for k in state):
        raise EncoderWeightsError(
            f"{path}: a CroCo checkpoint (keys enc_blocks.*), not DINOv2: use a CroCo preset (configs/wm/lwm-b.yaml, lwm-b-p.yaml)"
        )
    if not isinstance(state, dict) or "patch_embed.proj.weight" not in state:
        keys = list(state)[:5] if isinstance(state, dict) else type(state).__name__
        raise EncoderWeightsError(f"{path}: not a DINOv2 ViT checkpoint: no 'patch_embed.proj.weight' (first keys: {keys})")
    state = checkpoint_filter_fn(state, model)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise EncoderWeightsError(f"{path}: does not match vit_small_patch14_dinov2: missing {missing[:8]}, unexpected {unexpected[:8]}")


def build_encoder(cfg: EncoderConfig) -> nn.Module:
    if cfg.kind == "conv":
        enc: nn.Module = ConvTransformerEncoder(cfg)
    elif cfg.kind == "correlation":
        if cfg.in_chans != 6:
            raise ConfigError("the correlation encoder compares an observation with its goal: it takes both stacked "
                              f"(in_chans 6, early fusion), not {cfg.in_chans} channels")
        enc = CorrelationEncoder(cfg)
    elif cfg.kind == "vit":
        enc = TimmViTEncoder(_vit(cfg))
    elif cfg.kind == "dinov2_small":
        if cfg.in_chans != 3:
            raise ConfigError("`encoder.in_chans` must be 3 for dinov2_small (use cross_view goal prompting)")
        model = dinov2_small(cfg.image_size)
        if cfg.weights:
            load_dinov2_weights(model, cfg.weights)
        enc = TimmViTEncoder(model)
    elif cfg.kind == "croco_v2_base":
        enc, _ = build_croco(cfg.weights, cfg.in_chans, cfg.frozen, decoder=False)
    else:
        raise ConfigError(f"`encoder.kind` must be vit, conv, correlation, dinov2_small or croco_v2_base. Got {cfg.kind!r}")
    if cfg.weights and cfg.kind in SCRATCH_KINDS:
        from safetensors.torch import load_file

        try:
            missing, unexpected = enc.load_state_dict(load_file(cfg.weights), strict=False)
        except RuntimeError as exc:  # shape mismatches, e.g. a 6-channel file for a 3-channel encoder
            first = str(exc).strip().splitlines()[1:2] or [str(exc)]
            raise EncoderWeightsError(f"{cfg.weights}: does not fit the {cfg.kind} encoder (in_chans {cfg.in_chans}): {first[0].strip()}") from None
        if missing or unexpected:
            raise EncoderWeightsError(f"{cfg.weights}: does not match the {cfg.kind} encoder: missing {missing[:8]}, unexpected {unexpected[:8]}")
    if cfg.frozen:
        for p in enc.parameters():
            p.requires_grad_(False)
    return enc


def check_frame_context(frames: int, stride: int, init: str, fusion_field: str, fusion: str, frozen: bool) -> None:
    """The past-frame fields of a model config (``context_frames``, ``context_stride``,
    ``context_init``): in range, and only where :func:`widen_input` can serve them, an
    early-fusion encoder (``fusion_field`` is the config's field naming its fusion) that trains."""
    FrameContext(frames, stride)
    if init not in ("zero", "mean"):
        raise ConfigError(f"`context_init` must be zero or mean. Got {init!r}")
    if frames and fusion != "early_fusion":
        raise ConfigError(f"`context_frames` needs {fusion_field} early_fusion (the frames are stacked into its encoder). Got {fusion!r}")
    if frames and frozen:
        raise ConfigError("`context_frames` needs a trainable encoder: its weights for the past frames must learn")


def widen_input(encoder: nn.Module, frames: int, mean: bool = False) -> None:
    """Give a conv or ViT encoder 3·``frames`` more input channels after its own (past frames
    of the observation, whose own weights are the first 3 channels), in place.

    By default their weights start at zero, so the widened encoder computes what it did
    before (a pretrained encoder keeps its function) until training finds a use for them.
    With ``mean`` the observation's weights are shared out over it and the past frames (each
    gets 1/(1 + frames) of them, as timm and I3D inflate a pretrained input layer), so the
    encoder starts out seeing the frames' mean (``context_init: mean``). Widening draws no
    random numbers either way: the rest of a model seeded alike is initialised alike.
    """
    stem = encoder.stem[0] if isinstance(encoder, ConvTransformerEncoder) else getattr(
        getattr(getattr(encoder, "model", None), "patch_embed", None), "proj", None)
    if not isinstance(stem, nn.Conv2d):
        raise ConfigError(f"only conv and vit encoders take extra input channels; got {type(encoder).__name__}")
    with torch.random.fork_rng(devices=[]):  # its throwaway init draws nothing from the caller's seed
        wide = nn.Conv2d(stem.in_channels + 3 * frames, stem.out_channels, stem.kernel_size, stem.stride, stem.padding,
                         bias=stem.bias is not None)
    with torch.no_grad():
        wide.weight.zero_()
        wide.weight[:, : stem.in_channels] = stem.weight
        if mean:
            share = stem.weight[:, :3] / (1 + frames)
            wide.weight[:, :3] = share
            for k in range(frames):
                wide.weight[:, stem.in_channels + 3 * k : stem.in_channels + 3 * k + 3] = share
        if stem.bias is not None:
            wide.bias.copy_(stem.bias)
    wide.weight.requires_grad_(stem.weight.requires_grad)
    if isinstance(encoder, ConvTransformerEncoder):
        encoder.stem[0] = wide
    else:
        encoder.model.patch_embed.proj = wide


def check_observation(obs: torch.Tensor, context: FrameContext, owner: str) -> None:
    """That ``obs`` [B, C, h, w] holds the frames a model with ``context`` reads (C = 3·(1 + K))."""
    if obs.shape[1] != context.channels:
        raise ValueError(f"this {owner} takes observations of {context.channels} channels (context_frames {context.frames}: "
                         f"the current frame and {context.frames} past ones); got {obs.shape[1]}")


def early_fusion_input(obs: torch.Tensor, goal: torch.Tensor, context: FrameContext) -> torch.Tensor:
    """One early-fusion encoder input: the current frame, the goal, then the past frames (after
    both, so a 6-channel encoder widened by :func:`widen_input` reads the first two as before)."""
    return torch.cat([obs, goal] if not context.frames else [obs[:, :3], goal, obs[:, 3:]], dim=1)


def encoder_width(cfg: EncoderConfig) -> int:
    return {"dinov2_small": 384, "croco_v2_base": 768}.get(cfg.kind, cfg.width)
