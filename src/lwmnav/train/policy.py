"""`lwmnav train policy`: the LWM token policy by cross-entropy on a labels file (design.md §5).

The labels come from `lwmnav label` (a world model's pseudo-labels of half B, or the
true-pose upper bound). The token vocabulary travels with the labels file, so the policy's
decoded waypoints are in the same units as its labels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch

from lwmnav.config import ConfigError, field, save_config
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import ImageConfig, checked_mirror
from lwmnav.data.samples import LabelSamples
from lwmnav.data.labels import read_labels
from lwmnav.models.policy import LWMPolicy, PolicyConfig
from lwmnav.models.policy_api import WaypointPolicy
from lwmnav.runs import RunDir
from lwmnav.models.registry import load_model, load_policy_model
from lwmnav.train.trainer import TrainConfig, check_run_dir, train


@dataclass
class LabelDataConfig:
    labels: str = field("", help="labels file from `lwmnav label`")
    dataset: str = field("", help="dataset folder holding the labelled video")
    mirror: float = field(0.0, help="probability of mirroring a pair left-right (images flipped, label path's y negated and tokenised again)")

    def __post_init__(self) -> None:
        checked_mirror(self.mirror, "data.mirror")


@dataclass
class PolicyTrainRun:
    """Everything `lwmnav train policy` needs; saved as the run's config.yaml."""

    data: LabelDataConfig = field(default_factory=LabelDataConfig, help="data")
    model: PolicyConfig = field(default_factory=PolicyConfig, help="model")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")

    def __post_init__(self) -> None:
        if not self.data.labels or not self.data.dataset:
            raise ConfigError("`data.labels` and `data.dataset` must both be given")
        if not self.train.out:
            raise ConfigError("`train.out` must name a run folder. Got ''")


def train_policy(run: PolicyTrainRun) -> dict:
    labels = read_labels(run.data.labels)
    horizon = labels.tokens.shape[1] - 2
    if run.model.horizon != horizon:
        print(f"policy horizon set to the labels' horizon {horizon} (config said {run.model.horizon})")
        run.model.horizon = horizon
    if run.model.num_actions != len(labels.centres):
        raise ConfigError(f"`model.num_actions` ({run.model.num_actions}) ≠ the labels' vocabulary ({len(labels.centres)} tokens)")
    stops = int((labels.tokens[:, 1] == run.model.num_actions + 1).sum())
    if stops and not run.model.stop_token:
        raise ConfigError(f"{run.data.labels}: {stops} STOP labels (made with `label --stop true`), but `model.stop_token` is false: "
                          "the policy could never answer STOP. Set --model.stop-token true or label without --stop")
    size = run.model.encoder.image_size
    samples = LabelSamples(
        labels, NavDataset(run.data.dataset), ImageConfig(size=(size, size)), mirror=run.data.mirror, seed=run.train.seed,
        context=run.model.frame_context,
    )
    torch.manual_seed(run.train.seed)
    model = LWMPolicy(run.model, torch.from_numpy(labels.centres).float())
    out = Path(run.train.out)
    check_run_dir(run.train, run)  # before the run folder gets the model config
    out.mkdir(parents=True, exist_ok=True)
    save_config(dataclasses.replace(run.model, encoder=run.model.encoder.without_weights()), RunDir(out).model_config_file("policy"))
    summary = train(run.train, model, samples, run_config=run, progress_desc="train policy")
    summary["train_samples"] = len(samples)
    summary["labels"] = str(run.data.labels)
    summary["label_source"] = labels.meta.get("source")
    return summary


def load_policy(run_dir: str | Path, device: str = "cpu") -> LWMPolicy:
    """A trained LWM token policy from its run folder (policy.yaml + safetensors weights)."""
    return load_model(run_dir, "policy", device=device)


def load_policy_run(run_dir: str | Path, device: str = "cpu") -> WaypointPolicy:
    """Any trained policy (:func:`lwmnav.models.registry.load_policy_model`)."""
    return load_policy_model(run_dir, device)

