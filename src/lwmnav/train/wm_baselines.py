"""`lwmnav train dino-wm` and `lwmnav train nwm`: the baseline world models (design.md §4) on half A.

Both learn from ground-truth trajectories only (no counterfactual sequences) and train
through the shared loop (:func:`lwmnav.train.trainer.train`):

* DINO-WM (:class:`FrameWindows`): an observation, the next ``history`` keyframes and their
  waypoints; MSE of the predicted to the true next-frame features of the frozen encoder.
* NWM (:class:`FutureFrames`): an observation, one keyframe ``k`` ≤ H ahead (k uniform over
  the steps the trajectory has left) with its waypoint; DDPM noise MSE on that frame.

A run folder holds what an LWM run holds for ``lwmnav eval wm`` (``candidates.safetensors``,
the same 64 k-means candidates, and ``tokenizer.safetensors``), plus ``model.safetensors``,
``wm_baseline.yaml`` (which baseline and its model config: all :func:`load_wm_baseline`
needs), ``config.yaml`` (the whole run), a resumable ``checkpoint/`` and TensorBoard logs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from lwmnav.config import ConfigError, field, save_config, to_dict
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import ImageConfig
from lwmnav.data.samples import FrameWindows, FutureFrames
from lwmnav.models.baselines.dino_wm import DinoWM, DinoWMConfig
from lwmnav.models.baselines.nwm import NWM, NWMConfig
from lwmnav.runs import RunDir, image_preparation, training_dataset
from lwmnav.models.registry import load_model
from lwmnav.train.trainer import TrainConfig, check_run_dir, check_run_paths, train
from lwmnav.train.vocabulary import VocabularyConfig, ensure_vocabulary

KINDS: dict[str, tuple[type, type[nn.Module]]] = {"dino_wm": (DinoWMConfig, DinoWM), "nwm": (NWMConfig, NWM)}


@dataclass
class WMBaselineDataConfig:
    dataset: str = field("", help="dataset folder (half A's poses are used)")
    stride: int = field(1, help="use every `stride`-th keyframe as an observation")
    crop_aspect: float = field(0.0, help="centre-crop to this width/height before resizing (0: none; NoMaD uses 4/3)")

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ConfigError(f"`data.stride` must be ≥ 1. Got {self.stride}")
        if self.crop_aspect < 0:
            raise ConfigError(f"`data.crop_aspect` must be ≥ 0. Got {self.crop_aspect}")


@dataclass
class DinoWMTrainRun:
    """Everything `lwmnav train dino-wm` needs; saved as the run's config.yaml."""

    data: WMBaselineDataConfig = field(default_factory=WMBaselineDataConfig, help="data")
    model: DinoWMConfig = field(default_factory=DinoWMConfig, help="model")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        check_run_paths(self.data.dataset, self.train.out)
        if not self.model.encoder.weights:
            raise ConfigError(
                "`model.encoder.weights` must name the pretrained encoder's safetensors file "
                "(DINO-WM predicts the features of a frozen pretrained encoder; `lwmnav train encoder` makes one). Got ''"
            )


@dataclass
class NWMTrainRun:
    """Everything `lwmnav train nwm` needs; saved as the run's config.yaml."""

    data: WMBaselineDataConfig = field(default_factory=WMBaselineDataConfig, help="data")
    model: NWMConfig = field(default_factory=NWMConfig, help="model")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        check_run_paths(self.data.dataset, self.train.out)
        if self.model.distance == "encoder" and not self.model.distance_encoder.weights:
            raise ConfigError(
                "`model.distance_encoder.weights` must name the pretrained encoder's safetensors file "
                "when `model.distance` is 'encoder' (or set distance to pixel or auto). Got ''"
            )


# ---------------------------------------------------------------------------------------
# Samples


# ---------------------------------------------------------------------------------------
# Training


def _prepare(run: DinoWMTrainRun | NWMTrainRun, size: int) -> tuple[NavDataset, ImageConfig, Path]:
    """Dataset, image config and run folder; fits the shared candidate set into the run folder when missing."""
    out = Path(run.train.out)
    ds = training_dataset(run)
    check_run_dir(run.train, run)  # before the run folder gets the artefacts and the model config
    ensure_vocabulary(VocabularyConfig(dataset=run.data.dataset, out=str(out), horizon=run.model.horizon, seed=run.train.seed), run.train.resume)
    return ds, image_preparation(size, run.data.crop_aspect), out


def _check_weights_file(path: str, name: str) -> None:
    if not Path(path).is_file():
        raise ConfigError(f"`{name}` must name an existing safetensors file. Got {path!r} (not a file)")


def _fit(kind: str, run, model: nn.Module, samples: torch.utils.data.Dataset, out: Path) -> dict:
    save_model_config(kind, model, out)
    summary = train(run.train, model, samples, run_config=run, progress_desc=f"train {kind.replace('_', '-')}")
    summary["train_samples"] = len(samples)
    summary["parameters"] = sum(p.numel() for p in model.parameters())
    summary["trainable_parameters"] = sum(p.numel() for p in model.parameters() if p.requires_grad)
    return summary


def train_dino_wm(run: DinoWMTrainRun) -> dict:
    """Train DINO-WM's predictor on half A; returns the trainer's summary plus sample and parameter counts."""
    _check_weights_file(run.model.encoder.weights, "model.encoder.weights")
    ds, image, out = _prepare(run, run.model.encoder.image_size)
    samples = FrameWindows(ds.labeled("train_a"), image, run.model.history, stride=run.data.stride, seed=run.train.seed)
    torch.manual_seed(run.train.seed)
    model = DinoWM(run.model)
    return _fit("dino_wm", run, model, samples, out)


def train_nwm(run: NWMTrainRun) -> dict:
    """Train the scaled-down NWM on half A; returns the trainer's summary plus sample and parameter counts."""
    if run.model.distance_encoder.weights:
        _check_weights_file(run.model.distance_encoder.weights, "model.distance_encoder.weights")
    ds, image, out = _prepare(run, run.model.image_size)
    samples = FutureFrames(ds.labeled("train_a"), image, run.model.horizon, stride=run.data.stride, seed=run.train.seed)
    torch.manual_seed(run.train.seed)
    model = NWM(run.model)
    return _fit("nwm", run, model, samples, out)


def save_model_config(kind: str, model: nn.Module, out: Path) -> None:
    """``wm_baseline.yaml`` of a DINO-WM or NWM run folder: what :func:`load_wm_baseline` rebuilds the model from."""
    # The trained weights hold the frozen encoders too: loading the run needs no pretrained file.
    cfg = model.cfg
    if kind == "dino_wm":
        cfg = dataclasses.replace(cfg, encoder=cfg.encoder.without_weights())
    else:
        # The distance is resolved before the weights path is dropped, or "auto" would load as pixel.
        cfg = dataclasses.replace(
            cfg, distance=model.distance_kind, distance_encoder=cfg.distance_encoder.without_weights()
        )
    save_config({"kind": kind, "model": to_dict(cfg)}, RunDir(out).model_config_file("wm_baseline"))


def load_wm_baseline(run_dir: str | Path, device: str = "cpu") -> DinoWM | NWM:
    """A trained DINO-WM or NWM from its run folder (``wm_baseline.yaml`` + safetensors weights)."""
    return load_model(run_dir, "wm_baseline", device=device)
