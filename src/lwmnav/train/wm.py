"""`lwmnav train wm`: counterfactual training of the latent world model (design.md §2)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

from lwmnav.config import ConfigError, field
from lwmnav.data.loader import checked_mirror
from lwmnav.data.samples import WorldModelSamples
from lwmnav.models.world_model import WorldModel, WorldModelConfig, compatibility_loss, event_loss, goal_distances
from lwmnav.runs import RunDir, image_preparation, training_dataset
from lwmnav.models.registry import load_model
from lwmnav.train.trainer import TrainConfig, check_run_dir, check_run_paths, train
from lwmnav.train.vocabulary import VocabularyConfig, ensure_vocabulary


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
class WMLossConfig:
    kind: Literal["mse_log", "mse", "infonce", "contrastive_ranking"] = field("mse_log", help="loss variant (design.md §2)")
    yaw_weight: float = field(0.0, help="λ: add λ·|Δθ| to the label distance")
    pose_weight: float = field(0.0, help="weight of the auxiliary goal-pose loss (needs model.pose_head; 0: none)")
    event_weight: float = field(0.0, help="weight of the contact event loss, BCE on the observation's own future only (needs model.event_head and a dataset with collision flags; 0: none)")
    event_sequence: Literal["realised", "intended"] = field("realised", help="the own future the event head learns from: realised (odometry) or intended (the motion before a contact carried on through it, lwmnav.data.loader.intended_waypoints)")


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


def world_model_loss(kind: str, yaw_weight: float, pose_weight: float = 0.0, event_weight: float = 0.0):
    def loss_fn(model: torch.nn.Module, batch: dict[str, torch.Tensor]):
        wp, mask, steps = batch["waypoints"], batch["mask"], batch["goal_step"]  # [B,M,H,3] [B,M,H] [B,G]
        b, g = steps.shape
        intended = batch.get("event_waypoints")  # [B, H, 3]: the own future as meant, for the event head only
        with_intended = wp if intended is None else torch.cat([wp, intended[:, None]], dim=1)
        out = model(batch["obs"], batch["goal"], with_intended, with_pose=bool(pose_weight), with_events=bool(event_weight))
        scores, pred_pose, hazards = out.scores, out.pose, out.events  # [B, G, M(+1), H], [B, G, 4], [B, G, M(+1), H]
        if intended is not None:
            scores = scores[:, :, : wp.shape[1]]
        gt = wp[:, 0]  # ground truth is candidate 0
        goal_pose = gt.gather(1, (steps - 1)[..., None].expand(b, g, 3))  # [B, G, 3]
        wp_g = wp[:, None].expand(b, g, *wp.shape[1:])
        d = goal_distances(wp_g, goal_pose[..., :2], yaw_weight, goal_pose[..., 2])
        loss = compatibility_loss(
            scores.flatten(0, 1), d.flatten(0, 1), mask[:, None].expand(b, g, *mask.shape[1:]).flatten(0, 1), steps.flatten(), kind
        )
        logged = {}
        if pose_weight:
            pose = goal_pose.flatten(0, 1)
            target = torch.cat([pose[:, :2] / model.cfg.action_scale, torch.cos(pose[:, 2:]), torch.sin(pose[:, 2:])], dim=1)
            pose_loss = torch.nn.functional.smooth_l1_loss(pred_pose.flatten(0, 1), target)
            loss = loss + pose_weight * pose_loss
            logged["pose_loss"] = float(pose_loss.detach())
        if event_weight:
            # Only candidate 0, the observation's own future, has a known outcome (design.md §9).
            contact, known = batch["contact"], batch["contact_mask"]  # [B, H]
            own = hazards[:, :, 0 if intended is None else -1]  # [B, G, H]
            events = event_loss(own, contact[:, None].expand_as(own), known[:, None].expand_as(own))
            loss = loss + event_weight * events
            logged["event_loss"] = float(events.detach())
        return loss, logged

    return loss_fn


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
    model = WorldModel(run.model)
    _save_model_config(run, out)
    summary = train(run.train, model, samples, world_model_loss(run.loss.kind, run.loss.yaw_weight, run.loss.pose_weight, run.loss.event_weight), run_config=run, progress_desc="train wm")
    summary["train_samples"] = len(samples)
    summary["parameters"] = sum(p.numel() for p in model.parameters())
    return summary


def _save_model_config(run: WMTrainRun, out: Path) -> None:
    import dataclasses

    from lwmnav.config import save_config

    # The trained weights hold the encoder too: loading the run needs no pretrained file.
    encoder = run.model.encoder.without_weights()
    save_config(dataclasses.replace(run.model, encoder=encoder), RunDir(out).model_config_file("world_model"))


def load_world_model(run_dir: str | Path, device: str = "cpu") -> WorldModel:
    """A trained world model from its run folder (config + safetensors weights)."""
    return load_model(run_dir, "world_model", device=device)
