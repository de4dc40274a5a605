"""``lwmnav calibrate arrival``: a run's arrival rule from the test split's pairs.

The signal (:mod:`lwmnav.arrival`) is read on (observation, goal) pairs of one
split's trajectories, ``gap_min``–``gap_max`` keyframes apart, and the threshold chosen against
their true distances (read by the calibration only, as ``eval wm`` reads the test poses).
The benchmark's episodes are never used. The rule goes to ``RUN/arrival.json``, which the
navigator of that run folder then reads (``planner:RUN``, ``bc:RUN``, ``nomad:RUN``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lwmnav.config import ConfigError, field
from lwmnav.data.dataset import NavDataset, goal_pose_in_robot_frame
from lwmnav.data.loader import context_of, load_observation
from lwmnav.arrival import STOP_RADIUS_M, TARGET_PRECISION, ArrivalError, calibrate, write_rule
from lwmnav.models.device import DEVICE_HELP, check_device_name, on_device
from lwmnav.models.registry import load_policy_model, load_scorer
from lwmnav.runs import RunDir, image_preparation
from lwmnav.progress import progress_bar
from lwmnav.pretrained import PretrainedError, is_shipped, resolve_run


@dataclass
class CalibrateArrivalConfig:
    run: str = field("", help="run folder: an LWM world model (train wm), BC (train bc) or NoMaD (train nomad)")
    dataset: str = field("", help="the dataset whose split's pairs calibrate (GNM layout with its split lists)")
    split: str = field("test", help="split whose trajectories give the pairs")
    gap_min: int = field(1, help="smallest gap (keyframes) between observation and goal")
    gap_max: int = field(20, help="largest gap (keyframes) between observation and goal")
    stride: int = field(2, help="keyframes between the observations taken from a trajectory")
    max_pairs: int = field(6000, help="pairs drawn (at random, seeded) when there are more")
    radius_m: float = field(STOP_RADIUS_M, help="a STOP counts as right within this distance (m) of the goal")
    target_precision: float = field(TARGET_PRECISION, help="least share of STOPs within radius_m on the pairs")
    consecutive: int = field(1, help="answers in a row the signal must be below the threshold before STOP")
    batch_size: int = field(64, help="pairs per forward pass")
    seed: int = field(0, help="seed of the pair draw")
    device: str = field("auto", help=DEVICE_HELP)

    def __post_init__(self) -> None:
        check_device_name(self.device)
        if not self.run:
            raise ConfigError("`run` must name a run folder (--run RUN_DIR)")
        if not self.dataset:
            raise ConfigError("`dataset` must name the dataset to calibrate on (--dataset DATA_DIR)")
        if not 1 <= self.gap_min <= self.gap_max:
            raise ConfigError(f"`gap_min` and `gap_max` must satisfy 1 ≤ gap_min ≤ gap_max. Got {self.gap_min}, {self.gap_max}")
        for name in ("stride", "max_pairs", "consecutive", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`{name}` must be ≥ 1. Got {getattr(self, name)}")
        if not 0 < self.target_precision < 1 or self.radius_m <= 0:
            raise ConfigError(f"need 0 < `target_precision` < 1 and `radius_m` > 0. Got {self.target_precision}, {self.radius_m}")


def _signal_model(run_dir: Path) -> tuple[Any, str]:
    """The run's model and the arrival signal its navigator reads."""
    run = RunDir(run_dir)
    if run.holds("world_model"):
        model, _ = load_scorer(run_dir)
        return model, "still_compatibility"
    if run.holds("baseline"):
        policy = load_policy_model(run_dir)
        if hasattr(policy, "predict_distance"):
            return policy, "distance_head"
    raise ArrivalError(f"{run_dir}: arrival rules are calibrated for LWM world models (standing still's compatibility) and "
                       "for BC and NoMaD (their distance head); this run folder holds neither")


def calibration_pairs(trajs, cfg: CalibrateArrivalConfig) -> list[tuple[str, int, int, float]]:
    """(trajectory, t, goal, true distance m) of the split's pairs, at most ``max_pairs`` (seeded draw)."""
    pairs = []
    for traj in trajs.trajectories:
        for t in range(0, len(traj), cfg.stride):
            for goal in range(t + cfg.gap_min, min(t + cfg.gap_max, len(traj) - 1) + 1):
                pose = goal_pose_in_robot_frame(traj, t, goal)
                pairs.append((traj.name, t, goal, float(np.hypot(pose[0], pose[1]))))
    if len(pairs) > cfg.max_pairs:
        keep = np.random.default_rng(cfg.seed).choice(len(pairs), cfg.max_pairs, replace=False)
        pairs = [pairs[k] for k in sorted(keep)]
    return pairs


@torch.no_grad()
def calibrate_arrival(cfg: CalibrateArrivalConfig) -> dict[str, Any]:
    """Read the run's signal on the split's pairs, choose the threshold, write ``arrival.json``."""
    started = time.perf_counter()
    run_dir = Path(cfg.run)
    if is_shipped(run_dir):
        # A shipped model carries the arrival rule its metrics were measured with, and its
        # files are checked against its manifest (lwmnav.pretrained): a copy is recalibrated.
        raise PretrainedError(f"{cfg.run}: a shipped model, read-only, with its arrival rule (arrival.json); to recalibrate, "
                              f"copy its folder (cp -r {resolve_run(run_dir)} runs/my-copy) and calibrate the copy")
    model, signal_name = _signal_model(run_dir)
    model = on_device(model.eval(), cfg.device)
    ds = NavDataset(cfg.dataset)
    trajs = ds.poses_for_evaluation(cfg.split)
    pairs = calibration_pairs(trajs, cfg)
    if not pairs:
        raise ArrivalError(f"{cfg.dataset}: split {cfg.split!r} has no pairs {cfg.gap_min}–{cfg.gap_max} keyframes apart")
    image = image_preparation(int(model.image_size), RunDir(run_dir).crop_aspect)
    context = context_of(model)
    read = model.still_distance if signal_name == "still_compatibility" else model.predict_distance
    signal = []
    for k in progress_bar(range(0, len(pairs), cfg.batch_size), desc="calibrate arrival", unit="batch"):
        batch = pairs[k : k + cfg.batch_size]
        obs = torch.stack([load_observation(trajs.by_name(n), t, image, context) for n, t, _, _ in batch])
        goal = torch.stack([load_observation(trajs.by_name(n), g, image) for n, _, g, _ in batch])
        signal.append(read(obs, goal).float().cpu().numpy())
    values = np.concatenate(signal)
    distance = np.array([d for *_, d in pairs])
    rule = calibrate(values, distance, signal_name, cfg.radius_m, cfg.target_precision, cfg.consecutive,
                     dataset=str(cfg.dataset), split=cfg.split, gaps=[cfg.gap_min, cfg.gap_max], stride=cfg.stride, seed=cfg.seed,
                     signal_by_distance=_by_distance(values, distance))
    path = write_rule(run_dir, rule)
    c = rule.calibration
    print(f"{path}: STOP when {signal_name} ≤ {rule.threshold:.4g} ({rule.consecutive} answer(s) in a row): on {c['pairs']} "
          f"{cfg.split} pairs ({c['near_pairs']} within {cfg.radius_m:g} m) precision {c['precision']:.1%}, recall "
          f"{c['recall']:.1%}, AUROC {c['auroc']:.3f}" + ("" if c["reached"] else f" (the target {cfg.target_precision:.0%} was not reached)"))
    return {"rule": rule, "path": str(path), "seconds": time.perf_counter() - started}


def _by_distance(values: np.ndarray, distance: np.ndarray) -> list[dict[str, float]]:
    """The signal's median per true-distance bin: what it reads as the goal comes nearer."""
    rows = []
    for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0)):
        inside = (distance >= lo) & (distance < hi)
        if inside.any():
            rows.append({"min_m": lo, "max_m": hi, "pairs": int(inside.sum()), "median": float(np.median(values[inside]))})
    return rows


__all__ = ["CalibrateArrivalConfig", "calibrate_arrival", "calibration_pairs"]
