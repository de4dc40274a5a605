"""`lwmnav train encoder`: pretraining of the from-scratch encoders, mostly self-supervised.

On real data the project's encoders start from DINOv2 or CroCo; on the simulator nothing of
the kind exists, so this pretrains the CPU encoders on the dataset's frames, without poses
(both training halves are read as unlabeled video):

* ``masked_image`` (3-channel encoders: the DINO-WM baseline's frozen encoder, ``tiny``):
  masked image modelling — random patches of a frame are blanked at the input (SimMIM-style,
  so the convolutional stem and the ViT are pretrained the same way) and a light decoder
  reconstructs their pixels from the encoder's tokens.
* ``cross_view`` (6-channel early-fusion encoders: ``tiny-p``): cross-view completion, as
  CroCo pretrains LWM-B-P's encoder — the first frame is masked, a second frame of the same
  trajectory 1–``gap_max`` keyframes away is shown whole, and the masked patches of the first
  are reconstructed. Filling them in needs the correspondence between the two views, which
  is what a world model comparing an observation with a goal has to see.
* ``relative_pose`` (6-channel early-fusion encoders; supervised, so it reads half A's poses
  only): the pair's relative pose (x, y, θ of the second frame in the first's robot frame)
  is regressed from the mean-pooled tokens. With ``pretrain.cross_view_layers`` the encoder
  is a 3-channel one reading each image apart and the pose is regressed from the
  observation's tokens after cross-view blocks (the world model's ``cross_view`` prompting,
  later fusion); those blocks are saved as ``cross_view.safetensors``. Much cheaper per pair than a world-model step
  (no M×H candidate tokens), so the encoder sees ~8× more pairs in the same time.

Loss: MSE on the masked patches' pixels, each patch normalised by its own mean and variance
(MAE's ``norm_pix_loss``); for ``relative_pose``, smooth-L1 on (x, y) in metres plus MSE on
(cos θ, sin θ). The run folder holds ``encoder.safetensors`` (the encoder's state
dict, what ``EncoderConfig.weights`` loads) and ``encoder.yaml`` next to the trainer's files.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
from torch import nn

from lwmnav.config import ConfigError, field, save_config
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import checked_mirror
from lwmnav.data.closed_loop import ClosedLoopPairs
from lwmnav.data.samples import PosePairs, SeededDataset, VideoFrames
from lwmnav.io import atomic_path
from lwmnav.models.encoders import SCRATCH_KINDS, EncoderConfig, build_encoder
from lwmnav.models.pose import PosePretrainer
from lwmnav.runs import RunDir, image_preparation
from lwmnav.train.trainer import TrainConfig, check_run_paths, train


#: the cross-view blocks of a relative_pose run with pretrain.cross_view_layers (model.cross_view_weights of a world model)
CROSS_VIEW_FILE = "cross_view.safetensors"


@dataclass
class EncoderDataConfig:
    dataset: str = field("", help="dataset folder (frames of both training halves; no poses are read)")
    splits: tuple[str, ...] = field(("train_a", "train_b"), help="splits whose frames are read")
    gap_min: int = field(1, help="cross_view: smallest keyframe gap to the second view")
    gap_max: int = field(16, help="cross_view: largest keyframe gap to the second view (the world model's horizon)")
    stride: int = field(1, help="use every `stride`-th frame")
    crop_aspect: float = field(0.0, help="centre-crop to this width/height before resizing (0: none)")
    mirror: float = field(0.0, help="relative_pose: probability of mirroring a pair left-right (both images flipped, y and θ negated)")
    cross_trajectory: float = field(0.0, help="relative_pose: share of pairs whose second frame is another trajectory's keyframe within cross_radius_m in the same frame (simulator datasets: the same world)")
    cross_radius_m: float = field(3.0, help="relative_pose: how far (m) a cross-trajectory pair's second frame may be from the first")
    reverse: float = field(0.0, help="relative_pose: share of pairs read backwards (the later frame observes, the earlier one is the goal, behind it)")
    closed_loop: str = field("", help="relative_pose: a closed-loop pairs folder (lwmnav data closed-loop): states a navigator visited in training worlds with their goal images")
    closed_loop_share: float = field(0.0, help="relative_pose: share of the pairs drawn from `closed_loop` instead of the dataset")

    def __post_init__(self) -> None:
        checked_mirror(self.mirror, "data.mirror")
        if not 1 <= self.gap_min <= self.gap_max:
            raise ConfigError(f"`data.gap_min`/`data.gap_max` must satisfy 1 ≤ gap_min ≤ gap_max. Got {self.gap_min}, {self.gap_max}")
        if "test" in self.splits:
            raise ConfigError("`data.splits` must not include 'test': pretraining on test frames leaks them into every model")
        if not 0.0 <= self.cross_trajectory <= 1.0:
            raise ConfigError(f"`data.cross_trajectory` must be in [0, 1] (a share of the pairs). Got {self.cross_trajectory}")
        if self.cross_radius_m <= 0:
            raise ConfigError(f"`data.cross_radius_m` must be > 0. Got {self.cross_radius_m}")
        if not 0.0 <= self.reverse <= 1.0:
            raise ConfigError(f"`data.reverse` must be in [0, 1] (a share of the pairs). Got {self.reverse}")
        if not 0.0 <= self.closed_loop_share <= 1.0:
            raise ConfigError(f"`data.closed_loop_share` must be in [0, 1] (a share of the pairs). Got {self.closed_loop_share}")
        if bool(self.closed_loop) != bool(self.closed_loop_share):
            raise ConfigError("`data.closed_loop` (a closed-loop pairs folder) and `data.closed_loop_share` (> 0) go together. "
                              f"Got {self.closed_loop!r} and {self.closed_loop_share}")


@dataclass
class MaskedPretrainConfig:
    objective: Literal["masked_image", "cross_view", "relative_pose"] = field(
        "masked_image",
        help="masked_image: one frame (3-channel encoder); cross_view: a masked frame and a whole second view (6-channel); "
        "relative_pose: regress the pair's relative pose (6-channel, half A's poses)",
    )
    mask_ratio: float = field(0.75, help="fraction of the (first) frame's patches that are blanked")
    decoder_width: int = field(128, help="width of the reconstruction decoder")
    decoder_depth: int = field(1, help="Transformer layers of the reconstruction decoder")
    cross_view_layers: int = field(0, help="relative_pose: later fusion instead of early: a 3-channel encoder reads each image, the observation's "
                                   "tokens attend to the goal's through this many cross-view blocks (a cross_view world model starts from them: "
                                   "model.cross_view_weights); 0: the 6-channel early fusion")
    cross_view_width: int = field(128, help="relative_pose with cross_view_layers: the blocks' width (the world model's `width`)")
    cross_view_heads: int = field(4, help="relative_pose with cross_view_layers: attention heads (the world model's `heads`)")
    cross_view_ffn: int = field(512, help="relative_pose with cross_view_layers: feed-forward width (the world model's `ffn`)")

    def __post_init__(self) -> None:
        if not 0 < self.mask_ratio < 1:
            raise ConfigError(f"`pretrain.mask_ratio` must be in (0, 1). Got {self.mask_ratio}")
        if self.cross_view_layers < 0 or (self.cross_view_layers and self.objective != "relative_pose"):
            raise ConfigError(f"`pretrain.cross_view_layers` must be ≥ 0, and > 0 only with the relative_pose objective. Got "
                              f"{self.cross_view_layers} with {self.objective}")
        if self.cross_view_width % self.cross_view_heads:
            raise ConfigError(f"`pretrain.cross_view_width` must be divisible by `pretrain.cross_view_heads`. Got "
                              f"{self.cross_view_width}, {self.cross_view_heads}")


@dataclass
class EncoderPretrainRun:
    data: EncoderDataConfig = field(default_factory=EncoderDataConfig, help="data")
    encoder: EncoderConfig = field(default_factory=EncoderConfig, help="the encoder to pretrain")
    pretrain: MaskedPretrainConfig = field(default_factory=MaskedPretrainConfig, help="pretext task")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        check_run_paths(self.data.dataset, self.train.out)
        cross_view = self.pretrain.cross_view_layers > 0
        want = 3 if self.pretrain.objective == "masked_image" or cross_view else 6
        if self.encoder.in_chans != want:
            what = "relative_pose objective with cross-view blocks (each image apart)" if cross_view else f"{self.pretrain.objective} objective"
            raise ConfigError(f"`encoder.in_chans` must be {want} for the {what}. Got {self.encoder.in_chans}")
        if cross_view and self.encoder.kind == "correlation":
            raise ConfigError("`encoder.kind` correlation compares both images in one encoder: it cannot read them apart for "
                              "`pretrain.cross_view_layers`")
        for name in ("mirror", "cross_trajectory", "reverse", "closed_loop_share"):
            if getattr(self.data, name) and self.pretrain.objective != "relative_pose":
                raise ConfigError(f"`data.{name}` applies to the relative_pose objective only. Got {self.pretrain.objective} with "
                                  f"{name} {getattr(self.data, name)}")
        if self.pretrain.objective == "relative_pose" and set(self.data.splits) != {"train_a"}:
            raise ConfigError(f"`data.splits` must be [train_a] for relative_pose: only half A's poses may be read. Got {list(self.data.splits)}")
        if self.encoder.kind not in SCRATCH_KINDS:
            raise ConfigError(f"`encoder.kind` {self.encoder.kind} is pretrained already: load its weights with `encoder.weights`")


def patchify(images: torch.Tensor, patch: int) -> torch.Tensor:
    """[B, C, h, w] → [B, (h/p)·(w/p), p·p·C], row-major over the patch grid."""
    b, c, h, w = images.shape
    x = images.reshape(b, c, h // patch, patch, w // patch, patch)
    return x.permute(0, 2, 4, 3, 5, 1).reshape(b, (h // patch) * (w // patch), patch * patch * c)


def random_patch_masks(seeds: torch.Tensor, patches: int, ratio: float) -> torch.Tensor:
    """One mask per sample from its own seed (the same sample is masked the same way with any batch): bool [B, N]."""
    count = max(1, int(round(ratio * patches)))
    masks = torch.zeros(len(seeds), patches, dtype=torch.bool)
    for k, s in enumerate(seeds.tolist()):
        g = torch.Generator().manual_seed(int(s))
        masks[k, torch.randperm(patches, generator=g)[:count]] = True
    return masks


class MaskedPretrainer(nn.Module):
    """Encoder + light decoder that reconstructs the blanked patches of the first frame."""

    def __init__(self, encoder: EncoderConfig, pretrain: MaskedPretrainConfig):
        super().__init__()
        self.cfg, self.pretrain_cfg = encoder, pretrain
        self.encoder = build_encoder(encoder)
        self.patch = encoder.patch_size
        grid = encoder.image_size // encoder.patch_size
        self.decoder_in = nn.Linear(encoder.width, pretrain.decoder_width)
        self.decoder_pos = nn.Parameter(torch.zeros(1, grid * grid, pretrain.decoder_width))
        nn.init.trunc_normal_(self.decoder_pos, std=0.02)
        layer = nn.TransformerEncoderLayer(
            pretrain.decoder_width, max(1, pretrain.decoder_width // 32), 4 * pretrain.decoder_width, dropout=0.0, batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerEncoder(layer, pretrain.decoder_depth, enable_nested_tensor=False) if pretrain.decoder_depth else nn.Identity()
        self.to_pixels = nn.Sequential(nn.LayerNorm(pretrain.decoder_width), nn.Linear(pretrain.decoder_width, self.patch * self.patch * 3))

    def masked_input(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Blank (zero = the dataset mean after normalisation) the masked patches of ``image``."""
        b, _, h, w = image.shape
        grid = mask.reshape(b, 1, h // self.patch, w // self.patch).float()
        keep = 1.0 - nn.functional.interpolate(grid, scale_factor=self.patch, mode="nearest")
        return image * keep

    def forward(self, image: torch.Tensor, mask: torch.Tensor, view: torch.Tensor | None = None) -> torch.Tensor:
        """Loss on the masked patches. image [B, 3, h, w], mask bool [B, N], view [B, 3, h, w] or None."""
        x = self.masked_input(image, mask)
        if view is not None:
            x = torch.cat([x, view], dim=1)
        tokens = self.encoder(x)
        pred = self.to_pixels(self.decoder(self.decoder_in(tokens) + self.decoder_pos))
        target = patchify(image, self.patch)
        target = (target - target.mean(-1, keepdim=True)) / (target.var(-1, keepdim=True) + 1e-6).sqrt()
        err = ((pred - target) ** 2).mean(-1)
        return (err * mask).sum() / mask.sum().clamp_min(1)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """The reconstruction loss with each frame's seeded patch mask (``mask_ratio``)."""
        grid = (self.cfg.image_size // self.patch) ** 2
        mask = random_patch_masks(batch["mask_seed"], grid, self.pretrain_cfg.mask_ratio).to(batch["image"].device)
        return self(batch["image"], mask, batch.get("view")), {}


def pretrain_encoder(run: EncoderPretrainRun) -> dict:
    out = Path(run.train.out)
    ds = NavDataset(run.data.dataset)
    if run.encoder.image_size % run.encoder.patch_size:
        raise ConfigError(f"`encoder.image_size` must be a multiple of `encoder.patch_size`. Got {run.encoder.image_size}, {run.encoder.patch_size}")
    image = image_preparation(run.encoder.image_size, run.data.crop_aspect)
    torch.manual_seed(run.train.seed)
    if run.pretrain.objective == "relative_pose":
        half_a = ds.labeled("train_a")
        groups = ds.shared_frame_groups() if run.data.cross_trajectory else None
        frames: SeededDataset = PosePairs(
            half_a, image, run.data.gap_min, run.data.gap_max, run.data.stride, run.train.seed, mirror=run.data.mirror,
            cross=run.data.cross_trajectory, groups=None if groups is None else [groups[tr.name] for tr in half_a.trajectories],
            cross_radius_m=run.data.cross_radius_m, reverse=run.data.reverse,
            closed_loop=ClosedLoopPairs(run.data.closed_loop) if run.data.closed_loop else None, closed_loop_share=run.data.closed_loop_share,
        )
        p = run.pretrain
        model: nn.Module = PosePretrainer(run.encoder, p.cross_view_layers, p.cross_view_width, p.cross_view_heads, p.cross_view_ffn)
    else:
        frames = VideoFrames(
            [ds.unlabeled(s) for s in run.data.splits],
            image,
            pairs=run.pretrain.objective == "cross_view",
            gap_min=run.data.gap_min,
            gap_max=run.data.gap_max,
            stride=run.data.stride,
            seed=run.train.seed,
        )
        model = MaskedPretrainer(run.encoder, run.pretrain)
    summary = train(run.train, model, frames, run_config=run, progress_desc=f"pretrain {run.pretrain.objective}")
    save_pretrained_encoder(model.encoder, dataclasses.replace(run.encoder.without_weights(), frozen=False), out)
    summary["train_samples"] = len(frames)
    summary["encoder_file"] = str(RunDir(out).encoder_file)
    if getattr(model, "cross_view_layers", 0):
        from safetensors.torch import save_file

        with atomic_path(out / CROSS_VIEW_FILE) as tmp:
            save_file(model.cross_view_state(), str(tmp))
        summary["cross_view_file"] = str(out / CROSS_VIEW_FILE)
    return summary


def save_pretrained_encoder(encoder: nn.Module, cfg: EncoderConfig, out: Path) -> None:
    from safetensors.torch import save_file

    state = {k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()}
    with atomic_path(RunDir(out).encoder_file) as tmp:
        save_file(state, str(tmp))
    save_config(cfg, RunDir(out).model_config_file("encoder"))
