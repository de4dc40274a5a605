"""`lwmnav train wm`: counterfactual training of the latent world model (design.md §2)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from lwmnav.config import ConfigError, field
from lwmnav.data.loader import checked_mirror
from lwmnav.data.samples import WorldModelSamples
from lwmnav.models.world_model import WMLossConfig, WorldModel, WorldModelConfig
from lwmnav.runs import RunDir, image_preparation, training_dataset
from lwmnav.models.registry import load_model
from lwmnav.train.trainer import TrainConfig, check_run_dir, check_run_paths, train
from lwmnav.train.vocabulary import VocabularyConfig, ensure_vocabulary
from lwmnav.config import save_config


@dataclass
class WMDataConfig:
    dataset: str = field("", help="dataset folder (half A is used)")
    counterfactuals: int = field(15, help="sequences from other trajectories per sample: M - 1 (paper M = 16; 0 is the M = 1 ablation)")
    goals_per_obs: int = field(1, help="goals drawn per observation (one prediction pass without goal prompting)")
    stride: int = field(1, help="use every `stride`-th keyframe as an observation")
    crop_aspect: float = field(0.0, help="centre-crop to this width/height before resizing (0: none; NoMaD uses 4/3)")
    mirror: float = field(0.0, help="probability of mirroring a sample left-right (images flipped, y and yaw negated; labels unchanged)")

    def __post_init__(self) -> None:
        checked_mirror(self.mirror, "data.mirror")


@dataclass
class WMTrainRun:
    """Everything `lwmnav train wm` needs; saved as the run's config.yaml."""

    data: WMDataConfig = field(default_factory=WMDataConfig, help="data")
    model: WorldModelConfig = field(default_factory=WorldModelConfig, help="model")
    loss: WMLossConfig = field(default_factory=WMLossConfig, help="loss")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        check_run_paths(self.data.dataset, self.train.out)
        if self.loss.pose_weight < 0:
            raise ConfigError(f"`loss.pose_weight` must be ≥ 0. Got {self.loss.pose_weight}")
        if bool(self.loss.pose_weight) != self.model.pose_head:
            # A head without a loss would hold parameters that never get a gradient (DDP refuses them).
            raise ConfigError("`loss.pose_weight` > 0 and `model.pose_head: true` go together; "
                              f"got pose_weight {self.loss.pose_weight}, pose_head {self.model.pose_head}")
        if self.loss.event_weight < 0:
            raise ConfigError(f"`loss.event_weight` must be ≥ 0. Got {self.loss.event_weight}")
        if bool(self.loss.event_weight) != self.model.event_head:
            raise ConfigError("`loss.event_weight` > 0 and `model.event_head: true` go together; "
                              f"got event_weight {self.loss.event_weight}, event_head {self.model.event_head}")


def train_world_model(run: WMTrainRun) -> dict:
    out = Path(run.train.out)
    ds = training_dataset(run)
    check_run_dir(run.train, run)  # before the run folder gets the artefacts and the model config
    ensure_vocabulary(VocabularyConfig(dataset=run.data.dataset, out=str(out), horizon=run.model.horizon, seed=run.train.seed), run.train.resume)
    image = image_preparation(run.model.encoder.image_size, run.data.crop_aspect)
    samples = WorldModelSamples(
        ds.labeled("train_a"),
        image,
        horizon=run.model.horizon,
        counterfactuals=run.data.counterfactuals,
        goals_per_obs=run.data.goals_per_obs,
        stride=run.data.stride,
        seed=run.train.seed,
        mirror=run.data.mirror,
        events=run.model.event_head,
        event_sequence=run.loss.event_sequence,
        context=run.model.frame_context,
    )
    torch.manual_seed(run.train.seed)
    model = WorldModel(run.model, loss=run.loss)
    _save_model_config(run, out)
    summary = train(run.train, model, samples, run_config=run, progress_desc="train wm")
    summary["train_samples"] = len(samples)
    summary["parameters"] = sum(p.numel() for p in model.parameters())
    return summary


def _save_model_config(run: WMTrainRun, out: Path) -> None:
    import dataclasses


    # The trained weights hold the encoder too: loading the run needs no pretrained file.
    encoder = run.model.encoder.without_weights()
    save_config(dataclasses.replace(run.model, encoder=encoder, cross_view_weights=""), RunDir(out).model_config_file("world_model"))


def load_world_model(run_dir: str | Path, device: str = "cpu") -> WorldModel:
    """A trained world model from its run folder (config + safetensors weights)."""
    return load_model(run_dir, "world_model", device=device)
