"""Policy metrics (design.md §5): PE/OE of a policy's final waypoint on the standard test samples.

Every policy answers ``predict(obs, goal)`` (:mod:`lwmnav.models.policy_api`). Two errors:

* **final** (``pe``/``oe``): the last waypoint the policy outputs against the goal pose. For
  the LWM token policy that is where it decided to stop ([END]); this is the paper's metric.
* **at the goal's step** (``pe_at_goal_step``): the waypoint at the true goal's step
  ``min(gap, K)``. BC and NoMaD always predict K = 8 waypoints and have no notion of where to
  stop, so their *final* waypoint is 8 steps ahead whatever the goal's distance; the
  at-step error gives them the true gap for free, which a deployed policy never has.

Label quality (``label_quality``) scores a labels file against the labelled split's true
poses: only evaluation code reads them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lwmnav.actions import wrap_angle
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.dataset import EvalSample, NavDataset, goal_pose_in_robot_frame
from lwmnav.data.loader import ImageConfig, context_of, load_observation
from lwmnav.eval.breakdowns import bearing_table, by_goal_bearing
from lwmnav.io import atomic_write_json, atomic_write_text
from lwmnav.models.policy_api import WaypointPolicy
from lwmnav.arrival import STOP_RADIUS_M
from lwmnav.data.labels import read_labels
from lwmnav.eval.wm_metrics import standard_samples
from lwmnav.label import label_video
from lwmnav.models.device import DEVICE_HELP, check_device_name, on_device
from lwmnav.models.registry import load_policy_model
from lwmnav.progress import progress_bar
from lwmnav.runs import RunDir


@dataclass
class EvalPolicyConfig:
    """`lwmnav eval policy`: PE/OE of a trained policy on the standard test samples."""

    checkpoint: str = field("", help="policy run folder (`lwmnav train policy`, `train bc`, `train nomad`)")
    dataset: str = field("", help="dataset folder (its test split is scored)")
    samples: str = field("", help="sample list JSON (default: DATASET/eval_samples_{split}_h{H}.json, shared with `eval wm`)")
    horizon: int = field(16, help="horizon of the default sample list (the world model's H)")
    split: str = field("test", help="split to score")
    gap_min: int = field(5, help="smallest goal gap, when the sample list is made here")
    gap_max: int = field(0, help="largest goal gap, when the sample list is made here (0: the horizon)")
    stride: int = field(5, help="observation stride, when the sample list is made here")
    batch_size: int = field(32, help="samples per forward pass")
    seed: int = field(0, help="seed of the sample list")
    device: str = field("auto", help=DEVICE_HELP)
    out: str = field("", help="output JSON (default: CHECKPOINT/eval_policy.json); a Markdown table is written beside it")

    def __post_init__(self) -> None:
        if not self.checkpoint or not self.dataset:
            raise ConfigError("`checkpoint` and `dataset` must both be given")
        check_device_name(self.device)


def _errors(pred: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(pred[:2] - goal[:2])), float(abs(wrap_angle(pred[2] - goal[2])))


def evaluate_policy(
    policy: WaypointPolicy,
    dataset: NavDataset,
    samples: list[EvalSample],
    split: str = "test",
    batch_size: int = 32,
    progress: bool = True,
    crop_aspect: float | None = None,
) -> dict:
    trajs = dataset.poses_for_evaluation(split)
    image = ImageConfig(size=(policy.image_size, policy.image_size), crop_aspect=crop_aspect)

    def images(refs, context=None):
        return torch.stack([load_observation(trajs.by_name(n), i, image, context) for n, i in refs])

    rows: dict[str, list[float]] = {k: [] for k in ("pe", "oe", "pe_at_goal_step", "oe_at_goal_step", "steps")}
    goals: list[np.ndarray] = []
    start = time.perf_counter()
    for lo in progress_bar(range(0, len(samples), batch_size), desc="eval policy", unit="batch", disable=not progress):
        batch = samples[lo : lo + batch_size]
        with torch.no_grad():
            # an LWM policy with past frames reads them with the observation
            out = policy.predict(images([(s.traj, s.t) for s in batch], context_of(policy)), images([(s.traj, s.goal) for s in batch]))
        final = out.final().float().numpy()
        at_step = out.at_step(torch.tensor([s.gap for s in batch])).float().numpy()
        for k, s in enumerate(batch):
            g = goal_pose_in_robot_frame(trajs.by_name(s.traj), s.t, s.goal)
            goals.append(g)
            pe, oe = _errors(final[k], g)
            rows["pe"].append(pe)
            rows["oe"].append(oe)
            pe, oe = _errors(at_step[k], g)
            rows["pe_at_goal_step"].append(pe)
            rows["oe_at_goal_step"].append(oe)
            rows["steps"].append(float(out.lengths[k]))
    metrics = {k: float(np.mean(v)) for k, v in rows.items()}
    metrics["pe_median"] = float(np.median(rows["pe"]))
    metrics["by_goal_bearing"] = by_goal_bearing(np.asarray(goals), {k: rows[k] for k in ("pe", "oe")})
    metrics["samples"] = len(samples)
    metrics["seconds"] = time.perf_counter() - start
    return metrics


def markdown_row(name: str, m: dict) -> str:
    deg = 180 / np.pi
    return (
        f"| {name} | {m['pe']:.3f} | {m['oe'] * deg:.1f} | {m['pe_at_goal_step']:.3f} | {m['oe_at_goal_step'] * deg:.1f} | "
        f"{m['steps']:.1f} | {m['samples']} |"
    )


def bearing_markdown(m: dict) -> str:
    """PE/OE of the final waypoint by the goal's bearing from the observation."""
    return "By the goal's bearing from the observation (a 90° camera sees up to 45°):\n\n" + bearing_table(
        m["by_goal_bearing"], {"pe": "PE (m)", "oe": "OE (°)"})


TABLE_HEADER = (
    "| policy | PE (m) | OE (°) | PE at goal step (m) | OE at goal step (°) | mean steps | samples |\n"
    "|---|---|---|---|---|---|---|"
)


def run_eval_policy(cfg: EvalPolicyConfig) -> dict:
    run = RunDir(cfg.checkpoint)
    policy = on_device(load_policy_model(run.path), cfg.device)
    ds = NavDataset(cfg.dataset)
    samples, samples_path = standard_samples(cfg, ds, cfg.horizon)
    torch.manual_seed(cfg.seed)  # sampling policies (NoMaD) draw from the global generator
    metrics = evaluate_policy(policy, ds, samples, cfg.split, cfg.batch_size, crop_aspect=run.crop_aspect)
    result = {"checkpoint": str(run.path), "dataset": str(cfg.dataset), "samples_file": str(samples_path), "config": to_dict(cfg), "metrics": metrics}
    out = Path(cfg.out) if cfg.out else run.eval_file("policy")
    atomic_write_json(out, result)
    atomic_write_text(out.with_suffix(".md"), TABLE_HEADER + "\n" + markdown_row(run.path.name, metrics) + "\n\n" + bearing_markdown(metrics) + "\n")
    return result


def label_quality(labels, dataset: NavDataset) -> dict:
    """PE/OE of each label's final waypoint against the true goal pose (evaluation only); a
    STOP label's final waypoint is where the robot stands. With STOP labels, also their
    precision: the share whose true goal is within 1 m (the benchmark's STOP radius)."""
    trajs = dataset.poses_for_evaluation(labels.meta.get("split", "train_b"))
    pe, oe, stop_right = [], [], []
    for n in range(len(labels)):
        ti, t, g = (int(v) for v in labels.pairs[n])
        goal = goal_pose_in_robot_frame(trajs.by_name(labels.names[ti]), t, g)
        path = labels.decoded(n)
        if not len(path):  # STOP
            stop_right.append(float(np.hypot(goal[0], goal[1])) <= STOP_RADIUS_M)
        e = _errors(path[-1] if len(path) else np.zeros(3), goal)
        pe.append(e[0])
        oe.append(e[1])
    quality = {"pe": float(np.mean(pe)), "pe_median": float(np.median(pe)), "oe": float(np.mean(oe)), "pairs": len(labels)}
    if stop_right:
        quality.update(stop_labels=len(stop_right), stop_precision=float(np.mean(stop_right)))
    return quality


def true_pe_tracker(dataset_dir: str, horizon: int, count: int, split: str = "test"):
    """``evaluate(policy) → {true_pe, true_oe}`` on ``count`` standard test samples, for training curves."""
    ds = NavDataset(dataset_dir)
    samples, _ = standard_samples(EvalPolicyConfig(checkpoint="(training)", dataset=dataset_dir, horizon=horizon, split=split), ds, horizon)
    subset = [samples[i] for i in np.unique(np.linspace(0, len(samples) - 1, min(count, len(samples))).round().astype(int))]

    def evaluate(policy: WaypointPolicy) -> dict[str, float]:
        m = evaluate_policy(policy, ds, subset, split, progress=False)
        return {"true_pe": m["pe"], "true_oe": m["oe"]}

    return evaluate


def label_with_quality(cfg, progress: bool = True) -> dict:
    """``label_video(cfg)``, then the labels' PE/OE against the split's true poses in its summary.

    The quality reads poses, so it is evaluation and stays out of the labelling code; the
    summary JSON beside the labels file gets a ``quality`` entry.
    """
    summary = label_video(cfg, progress)
    summary["quality"] = label_quality(read_labels(summary["labels"]), NavDataset(cfg.dataset))
    atomic_write_json(cfg.out_path().with_suffix(".json"), summary)
    return summary
