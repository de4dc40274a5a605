"""Pseudo-labels from unlabeled video (design.md §5, paper §3.3): `lwmnav label`.

For (observation, goal) pairs of a video split (half B by default; its poses are never read
here), a world model scores the 64 candidate sequences; the best ``(i*, j*)`` gives the label:
candidate ``i*`` truncated at step ``j*``, tokenised with the run's 64-token vocabulary.

One labels file per run (:mod:`lwmnav.data.labels`: tokens, pairs, choices, scores; metadata
with the world model's id and config). Labelling goes chunk by chunk and writes a partial file after
each, so an interrupted run resumes where it stopped.

``source: true_poses`` is the upper bound of the paper's Table 2: labels from the split's
true poses. It reads poses through ``poses_for_evaluation`` and the file says so.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from lwmnav.actions import ActionTokenizer, future_waypoints
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import context_of
from lwmnav.arrival import STOP_RADIUS_M, ArrivalError, ArrivalRule, read_rule
from lwmnav.data.labels import STOP_CHOICE, LabelSet, read_labels, save_labels, stop_tokens
from lwmnav.data.samples import UnlabeledPairs
from lwmnav.runs import RunDir, image_preparation
from lwmnav.io import atomic_write_json, file_sha256
from lwmnav.models.device import DEVICE_HELP, check_device_name, on_device
from lwmnav.models.registry import load_scorer
from lwmnav.progress import progress_bar

@dataclass
class LabelConfig:
    """`lwmnav label`: pseudo-label a video split with a world model."""

    world_model: str = field("", help="world-model run folder (`lwmnav train wm`, `train dino-wm` or `train nwm`): scorer, candidates, tokenizer")
    dataset: str = field("", help="dataset folder")
    split: str = field("train_b", help="video split to label (poses are not read)")
    source: Literal["world_model", "true_poses"] = field(
        "world_model", help="world_model: the model's best candidate; true_poses: the upper bound from the split's poses"
    )
    tokenizer: str = field("", help="token vocabulary file (default: WORLD_MODEL/tokenizer.safetensors)")
    gap_min: int = field(1, help="smallest goal gap in keyframes (1: the last metre before a goal is in the data)")
    gap_max: int = field(0, help="largest goal gap in keyframes (0: the candidates' horizon)")
    stride: int = field(1, help="take an observation every `stride` keyframes")
    max_pairs: int = field(0, help="label at most this many pairs, evenly spread (0: all)")
    batch_size: int = field(32, help="pairs scored per forward pass")
    chunk: int = field(1024, help="pairs between partial saves (resume granularity)")
    seed: int = field(0, help="seed of the pair draw")
    stop: bool = field(False, help="label STOP (the empty sequence) where the world model's arrival rule (WORLD_MODEL/arrival.json, `lwmnav calibrate arrival`) places the goal within 1 m; true_poses: where the true goal is within 1 m")
    out: str = field("", help="labels file (default: WORLD_MODEL/labels_SPLIT.safetensors)")
    device: str = field("auto", help=DEVICE_HELP)

    def __post_init__(self) -> None:
        if not self.dataset:
            raise ConfigError("`dataset` must name a dataset folder. Got ''")
        if self.source not in ("world_model", "true_poses"):
            raise ConfigError(f"`source` must be world_model or true_poses. Got {self.source!r}")
        if not self.world_model and not (self.source == "true_poses" and self.tokenizer and self.out and self.gap_max):
            raise ConfigError(
                "`world_model` must name a world-model run folder (true_poses without one needs `tokenizer`, `out` and `gap_max`)"
            )
        if self.gap_min < 1 or (self.gap_max and self.gap_max < self.gap_min):
            raise ConfigError(f"need 1 ≤ `gap_min` ≤ `gap_max`. Got {self.gap_min}, {self.gap_max}")
        if self.batch_size < 1 or self.chunk < 1 or self.stride < 1 or self.max_pairs < 0:
            raise ConfigError("`batch_size`, `chunk` and `stride` must be ≥ 1 and `max_pairs` ≥ 0")
        check_device_name(self.device)

    def out_path(self) -> Path:
        return Path(self.out) if self.out else RunDir(self.world_model).labels_file(self.split)

    def tokenizer_path(self) -> Path:
        return Path(self.tokenizer) if self.tokenizer else RunDir(self.world_model).tokenizer_file


def file_id(path: Path) -> str:
    """Content id of a weights file: sha256 of its bytes (first 16 hex digits)."""
    return file_sha256(path)[:16]


def _stop_rule(cfg: LabelConfig, model) -> tuple[ArrivalRule | None, dict]:
    """What ``--stop`` labels STOP by: the world model's arrival rule, or for true poses a true
    goal within the STOP radius; and its record for the labels' metadata."""
    if cfg.source != "world_model":
        return None, {"true_distance_m": STOP_RADIUS_M}
    rule = read_rule(cfg.world_model, "still_compatibility", model) if hasattr(model, "still_distance") else None
    if rule is None:
        raise ArrivalError(f"`stop` labels STOP by the world model's arrival rule; {cfg.world_model} has no LWM arrival.json "
                           f"(make it with `lwmnav calibrate arrival --run {cfg.world_model} --dataset DATA`)")
    return rule, {"signal": rule.signal, "threshold": rule.threshold}


def _world_model_labels(model, obs: torch.Tensor, goal: torch.Tensor, cand_t: torch.Tensor, candidates, tokenizer: ActionTokenizer,
                        stop_rule: ArrivalRule | None) -> list[tuple[np.ndarray, tuple[int, int], float]]:
    """(tokens, (i*, j*), score) of a batch: the best candidate prefix, or STOP where the
    arrival rule reads standing still (scored in the same pass, the last candidate) as arrived."""
    if stop_rule is not None:
        s, still = model.score_with_still(obs, goal, cand_t)
    else:
        s = model.score(obs, goal, cand_t)
    s = s.float()
    out = []
    for k, f in enumerate(s.flatten(1).argmax(dim=1).tolist()):
        i, j = divmod(f, s.shape[2])
        if stop_rule is not None and float(still[k]) <= stop_rule.threshold:
            out.append((stop_tokens(tokenizer), (STOP_CHOICE, -1), float(-torch.log(still[k]))))
        else:
            out.append((tokenizer.encode(candidates.sequences[i, : j + 1]), (i, j), float(s[k, i, j])))
    return out


def _true_pose_label(traj, t: int, g: int, tokenizer: ActionTokenizer, stop: bool) -> tuple[np.ndarray, tuple[int, int]]:
    """The upper bound's label from the true poses: the path to the goal, or with ``stop`` STOP
    where the true goal lies within the STOP radius."""
    wp, _ = future_waypoints(traj.position, traj.yaw, t, g - t)
    if stop and float(np.hypot(*wp[-1, :2])) <= STOP_RADIUS_M:
        return stop_tokens(tokenizer), (STOP_CHOICE, -1)
    return tokenizer.encode(wp), (-1, g - t - 1)


def _pad_tokens(tokens: np.ndarray, length: int, pad: int) -> np.ndarray:
    out = np.full(length, pad, dtype=np.int64)
    out[: len(tokens)] = tokens
    return out


def _select_pairs(pairs: UnlabeledPairs, max_pairs: int) -> np.ndarray:
    n = len(pairs)
    if not max_pairs or max_pairs >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_pairs).round().astype(np.int64))


def label_video(cfg: LabelConfig, progress: bool = True) -> dict:
    """Write the labels file; returns a summary (also written as a JSON beside it)."""

    start_time = time.perf_counter()
    out = cfg.out_path()
    partial = out.with_name(out.name + ".partial")
    tokenizer = ActionTokenizer.load(cfg.tokenizer_path())
    ds = NavDataset(cfg.dataset)
    video = ds.unlabeled(cfg.split)

    model = candidates = None
    meta: dict = {"label_config": to_dict(cfg), "source": cfg.source, "dataset": str(cfg.dataset), "split": cfg.split}
    horizon = cfg.gap_max
    image = image_preparation(64, None)  # true_poses reads no images
    if cfg.world_model:
        candidates = RunDir(cfg.world_model).candidates()
        horizon = candidates.horizon
    if cfg.source == "world_model":
        run = RunDir(cfg.world_model)
        model, image_size = load_scorer(run.path)  # any world model with the scoring interface: LWM, DINO-WM, NWM
        model = on_device(model, cfg.device)
        image = run.image(image_size)  # the frames as the world model saw them in training
        config_file = run.model_config_file(run.model_kind("world_model", "wm_baseline"))
        meta["world_model"] = {"run": str(run.path), "id": file_id(run.model_file), "config": config_file.read_text()}
    else:
        meta["world_model"] = None
        meta["warning"] = "upper bound: labels from the split's true poses (poses_for_evaluation)"
    stop_rule, meta["stop"] = _stop_rule(cfg, model) if cfg.stop else (None, None)
    gap_max = cfg.gap_max or horizon
    if gap_max > horizon:
        raise ConfigError(f"`gap_max` ({gap_max}) exceeds the candidates' horizon {horizon}")
    # an LWM with past frames sees them here too
    pairs = UnlabeledPairs(video, image, cfg.gap_min, gap_max, stride=cfg.stride, seed=cfg.seed, context=context_of(model))
    selected = _select_pairs(pairs, cfg.max_pairs)
    meta.update(horizon=horizon, gap_min=cfg.gap_min, gap_max=gap_max, tokenizer_id=file_id(cfg.tokenizer_path()))
    length = horizon + 2

    tokens = np.empty((len(selected), length), dtype=np.int64)
    pair_arr = np.asarray([pairs.pair(int(i)) for i in selected], dtype=np.int64).reshape(-1, 3)
    choices = np.empty((len(selected), 2), dtype=np.int64)
    scores = np.full(len(selected), np.nan, dtype=np.float32)
    done = 0
    if partial.is_file():
        prev = read_labels(partial)
        if prev.meta.get("label_config") == meta["label_config"] and np.array_equal(prev.pairs, pair_arr[: len(prev)]):
            done = len(prev)
            tokens[:done], choices[:done], scores[:done] = prev.tokens, prev.choices, prev.scores
            print(f"{partial}: resuming after {done} of {len(selected)} pairs")
        else:
            print(f"{partial}: made with another config; starting over")

    names = [t.name for t in video.trajectories]

    def snapshot(n: int) -> LabelSet:
        return LabelSet(tokens[:n], pair_arr[:n], choices[:n], scores[:n], names, tokenizer.centres, meta)

    truth = ds.poses_for_evaluation(cfg.split) if cfg.source == "true_poses" else None
    cand_t = torch.from_numpy(candidates.sequences).float() if candidates is not None else None
    bar = progress_bar(total=len(selected), initial=done, desc="label", unit="pair", disable=not progress)
    while done < len(selected):
        stop = min(len(selected), done + cfg.chunk)
        for lo in range(done, stop, cfg.batch_size):
            hi = min(stop, lo + cfg.batch_size)
            if truth is not None:
                for n in range(lo, hi):
                    ti, t, g = (int(v) for v in pair_arr[n])
                    label, choices[n] = _true_pose_label(truth.by_name(names[ti]), t, g, tokenizer, cfg.stop)
                    tokens[n] = _pad_tokens(label, length, tokenizer.pad)
            else:
                batch = [pairs[int(i)] for i in selected[lo:hi]]
                obs = torch.stack([b["obs"] for b in batch])
                goal = torch.stack([b["goal"] for b in batch])
                for k, (label, choice, score) in enumerate(_world_model_labels(model, obs, goal, cand_t, candidates, tokenizer, stop_rule)):
                    tokens[lo + k], choices[lo + k], scores[lo + k] = _pad_tokens(label, length, tokenizer.pad), choice, score
            bar.update(hi - lo)
        done = stop
        if done < len(selected):
            save_labels(partial, snapshot(done))
    bar.close()
    labels = snapshot(done)
    save_labels(out, labels)
    partial.unlink(missing_ok=True)

    summary = {"labels": str(out), "pairs": int(done), "seconds": time.perf_counter() - start_time, **{k: meta[k] for k in ("source", "split", "gap_min", "gap_max")}}
    lengths = (labels.tokens < tokenizer.num_actions).sum(axis=1)
    summary["label_steps"] = {"mean": float(lengths.mean()), "min": int(lengths.min()), "max": int(lengths.max())}
    summary["stop_labels"] = int((labels.choices[:, 0] == STOP_CHOICE).sum())
    atomic_write_json(out.with_suffix(".json"), summary)
    return summary


