"""`lwmnav train bc` and `lwmnav train nomad`: the baseline policies on half A's true actions (design.md §5).

Both read (observation, goal, next-H waypoints, gap) samples from half A
(:class:`lwmnav.data.loader.ActionSamples`) and train through the shared loop
(:func:`lwmnav.train.trainer.train`). A run folder holds ``model.safetensors``,
``baseline.yaml`` (which baseline, and its model config: all :func:`load_baseline` needs),
``config.yaml`` (the whole run), a resumable ``checkpoint/`` and TensorBoard logs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch

from lwmnav.config import ConfigError, field, save_config, to_dict
from lwmnav.data.loader import checked_mirror
from lwmnav.data.samples import ActionSamples
from lwmnav.models.baselines.bc import BCConfig, BCLossConfig, BCPolicy
from lwmnav.models.baselines.nomad import NoMaDConfig, NoMaDLossConfig, NoMaDPolicy
from lwmnav.runs import RunDir, image_preparation, training_dataset
from lwmnav.models.registry import load_model
from lwmnav.train.trainer import TrainConfig, check_run_dir, check_run_paths, train

KINDS = {"bc": (BCConfig, BCPolicy), "nomad": (NoMaDConfig, NoMaDPolicy)}


@dataclass
class ActionDataConfig:
    dataset: str = field("", help="dataset folder (half A's poses are used)")
    gap_min: int = field(1, help="smallest goal gap in keyframes (the temporal-distance label)")
    gap_max: int = field(20, help="largest goal gap in keyframes (GNM/NoMaD: 20)")
    stride: int = field(1, help="use every `stride`-th keyframe as an observation")
    crop_aspect: float = field(0.0, help="centre-crop to this width/height before resizing (0: none; NoMaD uses 4/3)")
    mirror: float = field(0.0, help="probability of mirroring a sample left-right (images flipped, y and yaw negated)")

    def __post_init__(self) -> None:
        checked_mirror(self.mirror, "data.mirror")
        if not 1 <= self.gap_min <= self.gap_max:
            raise ConfigError(
                f"`data.gap_min`/`data.gap_max` must satisfy 1 ≤ gap_min ≤ gap_max. Got {self.gap_min}, {self.gap_max}"
            )
        if self.stride < 1:
            raise ConfigError(f"`data.stride` must be ≥ 1. Got {self.stride}")
        if self.crop_aspect < 0:
            raise ConfigError(f"`data.crop_aspect` must be ≥ 0. Got {self.crop_aspect}")


@dataclass
class BCTrainRun:
    """Everything `lwmnav train bc` needs; saved as the run's config.yaml."""

    data: ActionDataConfig = field(default_factory=ActionDataConfig, help="data")
    model: BCConfig = field(default_factory=BCConfig, help="model")
    loss: BCLossConfig = field(default_factory=BCLossConfig, help="loss")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        check_run_paths(self.data.dataset, self.train.out)


@dataclass
class NoMaDTrainRun:
    """Everything `lwmnav train nomad` needs; saved as the run's config.yaml."""

    data: ActionDataConfig = field(default_factory=ActionDataConfig, help="data")
    model: NoMaDConfig = field(default_factory=NoMaDConfig, help="model")
    loss: NoMaDLossConfig = field(default_factory=NoMaDLossConfig, help="loss")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        check_run_paths(self.data.dataset, self.train.out)


def action_samples(run: BCTrainRun | NoMaDTrainRun) -> ActionSamples:
    """Half A's samples for a run; sets ``run.model.action_scale`` to the dataset's waypoint spacing."""
    ds = training_dataset(run)
    image = image_preparation(run.model.context.encoder.image_size, run.data.crop_aspect)
    return ActionSamples(
        ds.labeled("train_a"),
        image,
        gap_min=run.data.gap_min,
        gap_max=run.data.gap_max,
        horizon=run.model.horizon,
        stride=run.data.stride,
        seed=run.train.seed,
        mirror=run.data.mirror,
    )


def _train(run, kind: str) -> dict:
    out = Path(run.train.out)
    samples = action_samples(run)
    check_run_dir(run.train, run)  # before the run folder gets the model config
    torch.manual_seed(run.train.seed)
    model = KINDS[kind][1](run.model, loss=run.loss)
    out.mkdir(parents=True, exist_ok=True)
    _save_model_config(kind, run.model, out)
    summary = train(run.train, model, samples, run_config=run, progress_desc=f"train {kind}")
    summary["train_samples"] = len(samples)
    summary["parameters"] = sum(p.numel() for p in model.parameters())
    return summary


def train_bc(run: BCTrainRun) -> dict:
    """Train the BC baseline; returns the trainer's summary plus ``train_samples`` and ``parameters``."""
    return _train(run, "bc")


def train_nomad(run: NoMaDTrainRun) -> dict:
    """Train the NoMaD baseline; returns the trainer's summary plus ``train_samples`` and ``parameters``."""
    return _train(run, "nomad")


def _save_model_config(kind: str, cfg: BCConfig | NoMaDConfig, out: Path) -> None:
    # The trained weights hold the encoders too: loading the run needs no pretrained file.
    encoder = cfg.context.encoder.without_weights()
    cfg = dataclasses.replace(cfg, context=dataclasses.replace(cfg.context, encoder=encoder, goal_weights=""))
    save_config({"kind": kind, "model": to_dict(cfg)}, RunDir(out).model_config_file("baseline"))


def load_baseline(run_dir: str | Path, device: str = "cpu") -> BCPolicy | NoMaDPolicy:
    """A trained BC or NoMaD policy from its run folder (``baseline.yaml`` + safetensors weights)."""
    return load_model(run_dir, "baseline", device=device)
