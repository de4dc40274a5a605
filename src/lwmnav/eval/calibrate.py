"""``lwmnav calibrate arrival``: a run's arrival rule, from pairs or from closed-loop rollouts.

``--on pairs`` (default): the signal (:mod:`lwmnav.arrival`) is read on (observation, goal)
pairs of one split's trajectories, ``gap_min``–``gap_max`` keyframes apart, and the threshold
is the one of most recall at ``target_precision`` against their true distances (read by the
calibration only, as ``eval wm`` reads the test poses).

``--on episodes``: the run's navigator (by default the benchmark's row, ``reflex:KIND:RUN``)
drives closed-loop episodes in training worlds with its arrival signal watched and never
obeyed (``arrival=watch``), so every answer's reading and the robot's true distance to the
goal there are recorded. Its motion does not depend on the decision, so each rollout replays
exactly under every rule (:func:`lwmnav.arrival.choose_rule`): the threshold and the answers
in a row of most successes are taken. These are the states the navigator itself visits,
where the pairs are the states a dataset's driver visited.

The benchmark's episodes (held-out worlds) are never used. The rule goes to
``RUN/arrival.json``, which the navigator of that run folder then reads (``planner:RUN``,
``bc:RUN``, ``nomad:RUN``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.dataset import NavDataset, goal_pose_in_robot_frame
from lwmnav.data.loader import context_of, load_observation
from lwmnav.arrival import (STOP_RADIUS_M, TARGET_PRECISION, ArrivalError, calibrate, choose_rule, read_rule, replay_rule,
                            scoring_of, write_rule)
from lwmnav.eval.benchmark import EvalNavConfig, NavConfig, eval_nav, read_nav_json
from lwmnav.sim.episodes import EpisodeConfig
from lwmnav.models.device import DEVICE_HELP, check_device_name, on_device
from lwmnav.models.registry import load_policy_model, load_scorer
from lwmnav.runs import RunDir, image_preparation
from lwmnav.progress import progress_bar
from lwmnav.pretrained import PretrainedError, is_shipped, resolve_run


ON = ("pairs", "episodes")
ROLLOUTS_DIR = "arrival-rollouts"


def training_rollouts() -> NavConfig:
    """The rollouts' benchmark: its rules, in 10 training worlds, 200 episodes of another episode seed."""
    return NavConfig(held_out=False, worlds=10, episodes=EpisodeConfig(count=200, seed=1), maps=0, workers=2, out="")


@dataclass
class CalibrateArrivalConfig:
    run: str = field("", help="run folder: an LWM world model (train wm), BC (train bc) or NoMaD (train nomad)")
    on: str = field("pairs", help="pairs: the split's (observation, goal) pairs, at target_precision; episodes: watched closed-loop rollouts of the run's navigator in training worlds, the rule of most successes")
    dataset: str = field("", help="pairs: the dataset whose split's pairs calibrate (GNM layout with its split lists)")
    split: str = field("test", help="split whose trajectories give the pairs")
    gap_min: int = field(1, help="smallest gap (keyframes) between observation and goal")
    gap_max: int = field(20, help="largest gap (keyframes) between observation and goal")
    stride: int = field(2, help="keyframes between the observations taken from a trajectory")
    max_pairs: int = field(6000, help="pairs drawn (at random, seeded) when there are more")
    radius_m: float = field(0.0, help=f"a STOP counts as right within this distance (m) of the goal; 0: pairs {STOP_RADIUS_M:g} m, episodes the rollouts' rollouts.success.stop_radius_m (the only radius there)")
    target_precision: float = field(TARGET_PRECISION, help="least share of STOPs within radius_m on the pairs")
    consecutive: int = field(1, help="answers in a row the signal must be below the threshold before STOP")
    batch_size: int = field(64, help="pairs per forward pass")
    seed: int = field(0, help="seed of the pair draw")
    device: str = field("auto", help=DEVICE_HELP)
    navigator: str = field("", help="episodes: the navigator spec rolled out, its arrival watched (default reflex:planner:RUN, reflex:bc:RUN or reflex:nomad:RUN:seed=0, the benchmark's rows)")
    max_consecutive: int = field(3, help="episodes: the rules searched stop after 1 to this many answers in a row below the threshold")
    rollouts: NavConfig = field(default_factory=training_rollouts, help="episodes: the rollouts (the benchmark's rules; training worlds; out: RUN/arrival-rollouts)")

    def __post_init__(self) -> None:
        check_device_name(self.device)
        if not self.run:
            raise ConfigError("`run` must name a run folder (--run RUN_DIR)")
        if self.on not in ON:
            raise ConfigError(f"`on` must be one of {list(ON)}. Got {self.on!r}")
        if self.on == "pairs" and not self.dataset:
            raise ConfigError("`dataset` must name the dataset to calibrate on (--dataset DATA_DIR)")
        if self.on == "episodes":
            if self.rollouts.held_out:
                raise ConfigError("`rollouts.held_out` must be false: the benchmark's held-out worlds are never used to calibrate")
            if self.rollouts.success.rule != "stop":
                raise ConfigError(f"`rollouts.success.rule` must be stop (a rule is chosen by its STOPs). Got {self.rollouts.success.rule!r}")
            # one radius: the rollouts' success rule decides which STOPs succeed, so the rule is chosen by the same one
            if self.radius_m == 0:
                self.radius_m = self.rollouts.success.stop_radius_m
            elif self.radius_m != self.rollouts.success.stop_radius_m:
                raise ConfigError(f"`radius_m` ({self.radius_m:g} m) must equal `rollouts.success.stop_radius_m` "
                                  f"({self.rollouts.success.stop_radius_m:g} m) with on=episodes: a rule is chosen by the "
                                  "rollouts' own successes (set --rollouts.success.stop-radius-m alone)")
            if self.max_consecutive < 1:
                raise ConfigError(f"`max_consecutive` must be ≥ 1. Got {self.max_consecutive}")
        elif self.radius_m == 0:
            self.radius_m = STOP_RADIUS_M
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
    if cfg.on == "episodes":
        return _calibrate_on_episodes(cfg, run_dir, model, signal_name, started)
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
                     signal_by_distance=_by_distance(values, distance), **scoring_of(model))
    path = write_rule(run_dir, rule)
    c = rule.calibration
    print(f"{path}: STOP when {signal_name} ≤ {rule.threshold:.4g} ({rule.consecutive} answer(s) in a row): on {c['pairs']} "
          f"{cfg.split} pairs ({c['near_pairs']} within {cfg.radius_m:g} m) precision {c['precision']:.1%}, recall "
          f"{c['recall']:.1%}, AUROC {c['auroc']:.3f}" + ("" if c["reached"] else f" (the target {cfg.target_precision:.0%} was not reached)"))
    return {"rule": rule, "path": str(path), "seconds": time.perf_counter() - started}


def default_navigator(run_dir: Path, model: Any, signal_name: str) -> str:
    """The benchmark's row for the run folder's model (:func:`_signal_model`'s): its planner, BC
    or NoMaD with the bumper reflex."""
    if signal_name == "still_compatibility":
        return f"reflex:planner:{run_dir}"
    if hasattr(model, "noise_shape"):  # NoMaD's reverse process: the benchmark's noise seed
        return f"reflex:nomad:{run_dir}:seed=0"
    return f"reflex:bc:{run_dir}"


def watched_traces(records: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(signals, distances) [N, T] of watched rollouts' records (``eval nav`` records): the
    arrival reading of each answer and the robot's distance to the goal where it read it
    (answer k reads the view at ``path[k]``); NaN past a rollout's end."""
    steps = max(len(r["goal_distances"]) for r in records)
    signals = np.full((len(records), steps), np.nan)
    distances = np.full((len(records), steps), np.nan)
    for n, r in enumerate(records):
        read = [np.nan if v is None else v for v in r["goal_distances"]]
        signals[n, : len(read)] = read
        path = np.asarray(r["path"], dtype=np.float64)[: len(read), :2]
        distances[n, : len(path)] = np.hypot(*(path - np.asarray(r["goal"][:2], dtype=np.float64)).T)
    return signals, distances


def _calibrate_on_episodes(cfg: CalibrateArrivalConfig, run_dir: Path, model: Any, signal_name: str, started: float) -> dict[str, Any]:
    """Roll the navigator out with its arrival watched (or reuse the rollouts of the same
    config), then choose the rule of most successes on them."""
    navigator = cfg.navigator or default_navigator(run_dir, model, signal_name)
    out = Path(cfg.rollouts.out or run_dir / ROLLOUTS_DIR)
    nav_cfg = EvalNavConfig(**{**{f: getattr(cfg.rollouts, f) for f in NavConfig.__dataclass_fields__}, "out": str(out),
                               "navigators": [f"watched={navigator}:arrival=watch"], "device": cfg.device})
    saved = out / "nav.json"
    result = None
    if saved.is_file():
        result = read_nav_json(saved)
        if result.get("config") != to_dict(nav_cfg):
            result = None  # another config's rollouts: roll out again
    if result is None:
        result = eval_nav(nav_cfg)
    records = [r for r in result["records"] if r["navigator"] == "watched"]
    signals, distances = watched_traces(records)
    previous = read_rule(run_dir, signal_name)
    pairs_rule = None
    if previous is not None:
        pairs_rule = {"threshold": previous.threshold, "consecutive": previous.consecutive,
                      "source": previous.calibration.get("source", "pairs"), **replay_rule(previous, signals, distances, cfg.radius_m)}
    rule = choose_rule(signals, distances, signal_name, cfg.radius_m, tuple(range(1, cfg.max_consecutive + 1)),
                       navigator=navigator, rollouts_dir=str(out), worlds=sorted({r["world_seed"] for r in records}),
                       episode_seed=cfg.rollouts.episodes.seed, max_steps=cfg.rollouts.success.max_steps, previous_rule=pairs_rule,
                       **scoring_of(model))
    path = write_rule(run_dir, rule)
    c = rule.calibration
    print(f"{path}: STOP when {signal_name} ≤ {rule.threshold:.4g} ({rule.consecutive} answer(s) in a row): on {c['rollouts']} "
          f"watched rollouts in training worlds SR {c['sr']:.1%} (ceiling {c['ceiling_sr']:.1%}: ever within {cfg.radius_m:g} m), "
          f"STOP precision {c['stop_precision']:.1%}, early STOPs {c['early_stop_rate']:.1%}"
          + ("" if pairs_rule is None else f"; the rule it replaces ({pairs_rule['source']}, ≤ {pairs_rule['threshold']:.4g}, "
             f"{pairs_rule['consecutive']} in a row) had SR {pairs_rule['sr']:.1%} on them"))
    return {"rule": rule, "path": str(path), "seconds": time.perf_counter() - started}


def _by_distance(values: np.ndarray, distance: np.ndarray) -> list[dict[str, float]]:
    """The signal's median per true-distance bin: what it reads as the goal comes nearer."""
    rows = []
    for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0)):
        inside = (distance >= lo) & (distance < hi)
        if inside.any():
            rows.append({"min_m": lo, "max_m": hi, "pairs": int(inside.sum()), "median": float(np.median(values[inside]))})
    return rows


__all__ = ["CalibrateArrivalConfig", "ON", "ROLLOUTS_DIR", "calibrate_arrival", "calibration_pairs", "default_navigator",
           "training_rollouts", "watched_traces"]
