"""World-model planning metrics (design.md §3): PE, OE, ACC3, ACC5 and their controls.

Every model that has the scoring interface ``score(obs, goal, candidates) → C [B, M, H]`` is
scored on the same sample list, the same candidate set and the same ACC candidate sets.
Controls on the same samples: random (i, j), oracle (closest (i, j) in the set), prior (the
single (i, j) best on average over half-A samples, whatever the images), shuffled goal (the
model planning with another sample's goal image).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np
import torch

from lwmnav.actions import CandidateSet, future_waypoints, wrap_angle
from lwmnav.models.device import DEVICE_HELP, check_device_name, on_device
from lwmnav.models.registry import Precision, check_precision, load_scorer
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.dataset import (
    EvalSample,
    LabeledTrajectories,
    NavDataset,
    check_samples_for_split,
    eval_samples_path,
    find_eval_samples,
    goal_pose_in_robot_frame,
    make_eval_samples,
    read_eval_samples,
    write_eval_samples,
)
from lwmnav.eval.breakdowns import bearing_table, by_goal_bearing, defined_mean
from lwmnav.data.loader import FrameContext, ImageConfig, context_of, future_contacts, intended_waypoints, load_observation
from lwmnav.data.trajectory import DataError
from lwmnav.io import atomic_write_json, atomic_write_text
from lwmnav.models.world_model import LABEL_EPS
from lwmnav.runs import RunDir
from lwmnav.progress import progress_bar


class Scorer(Protocol):
    def score(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor: ...


@dataclass
class EvalWMConfig:
    """`lwmnav eval wm`: planning metrics of a trained world model."""

    checkpoint: str = field("", help="world-model run folder (from `lwmnav train wm`)")
    dataset: str = field("", help="dataset folder (its test split is scored)")
    samples: str = field("", help="sample list JSON (default: DATASET/eval_samples_{split}_h{H}.json, written if missing)")
    split: str = field("test", help="split to score")
    gap_min: int = field(5, help="smallest goal gap, when the sample list is made here")
    gap_max: int = field(0, help="largest goal gap, when the sample list is made here (0: the horizon)")
    stride: int = field(5, help="observation stride, when the sample list is made here")
    batch_size: int = field(16, help="samples scored per forward pass")
    seed: int = field(0, help="seed of the sample list and of the random control")
    limit: int = field(0, help="score only this many samples, evenly spaced over the list (0: all; for slow planners such as NWM)")
    precision: Precision = field("float32", help="inference precision of an LWM: float32 or bfloat16 (faster on CPUs with AMX)")
    device: str = field("auto", help=DEVICE_HELP)
    out: str = field("", help="output JSON (default: CHECKPOINT/eval_wm.json); a Markdown table is written beside it")

    def __post_init__(self) -> None:
        if not self.checkpoint or not self.dataset:
            raise ConfigError("`checkpoint` and `dataset` must both be given")
        if self.limit < 0:
            raise ConfigError(f"`limit` must be ≥ 0. Got {self.limit}")
        check_precision(self.precision)
        check_device_name(self.device)


def spaced_subset(count: int, limit: int) -> list[int] | None:
    """Indices of ``limit`` samples evenly spaced over a list of ``count`` (each trajectory keeps its share); None: all."""
    if not limit or limit >= count:
        return None
    return sorted(set(np.linspace(0, count - 1, limit).round().astype(int).tolist()))


def _images(trajs: LabeledTrajectories, refs: list[tuple[str, int]], image: ImageConfig, context: FrameContext | None = None) -> torch.Tensor:
    """Frames (or with ``context`` observations with their past frames) → [B, C, H, W]."""
    return torch.stack([load_observation(trajs.by_name(n), i, image, context) for n, i in refs])


def acc_sequences(trajs: LabeledTrajectories, sample: EvalSample, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The ACC candidate set of a sample: its ground-truth sequence, then its 4 distractors
    (ACC3 uses the first 2): waypoints [5, H, 3] and validity masks [5, H]."""
    traj = trajs.by_name(sample.traj)
    seqs = [future_waypoints(traj.position, traj.yaw, sample.t, horizon)]
    for name, t in sample.distractors[:4]:
        other = trajs.by_name(name)
        seqs.append(future_waypoints(other.position, other.yaw, t, horizon))
    return np.stack([w for w, _ in seqs]), np.stack([m for _, m in seqs])


def padded_acc_sequences(trajs: LabeledTrajectories, sample: EvalSample, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`acc_sequences` padded to 5 with all-invalid sequences, so that samples with fewer
    distractors batch with the others (their padding never counts: see the ACC rows)."""
    wp, mask = acc_sequences(trajs, sample, horizon)
    missing = 5 - len(wp)
    if missing:
        wp = np.concatenate([wp, np.zeros((missing, horizon, 3))])
        mask = np.concatenate([mask, np.zeros((missing, horizon), dtype=bool)])
    return wp, mask


def prior_index(candidates: np.ndarray, trajs: LabeledTrajectories, horizon: int, gap_min: int, gap_max: int, seed: int) -> tuple[int, int]:
    """The single (i, j) closest to the goal on average over half-A samples (no images used)."""
    samples = make_eval_samples(trajs, horizon, stride=3, gap_min=gap_min, gap_max=gap_max, seed=seed + 17, num_distractors=0)
    total = np.zeros(candidates.shape[:2])
    for s in samples:
        goal = goal_pose_in_robot_frame(trajs.by_name(s.traj), s.t, s.goal)
        total += np.linalg.norm(candidates[..., :2] - goal[:2], axis=-1)
    return tuple(int(v) for v in np.unravel_index(np.argmin(total), total.shape))  # type: ignore[return-value]


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    r = spearmanr(a, b).statistic
    return float(r) if np.isfinite(r) else 0.0


def evaluate_world_model(
    model: Scorer,
    candidates: CandidateSet,
    dataset: NavDataset,
    samples: list[EvalSample],
    image: ImageConfig,
    split: str = "test",
    batch_size: int = 16,
    seed: int = 0,
    progress: bool = True,
    only: list[int] | None = None,
) -> dict:
    """PE/OE/ACC3/ACC5, the four controls and Spearman(C, −log d) on ``samples`` (or the
    indices ``only`` of it; shuffled goals still come from the whole list)."""
    trajs = dataset.poses_for_evaluation(split)
    cand = candidates.sequences
    horizon = candidates.horizon
    cand_t = torch.from_numpy(cand).float()
    if not samples:
        raise DataError("the sample list is empty: nothing to score (make it again with `lwmnav data samples`)")
    gaps = [s.gap for s in samples]
    if max(gaps) > horizon:
        raise DataError(
            f"the sample list has goal gaps up to {max(gaps)} keyframes but the model's candidates reach {horizon}; "
            f"use the list of horizon {horizon} (eval_samples_{split}_h{horizon}.json) or make one with `lwmnav data samples --horizon {horizon}`"
        )
    prior = prior_index(cand, dataset.labeled("train_a"), horizon, min(gaps), max(gaps), seed)
    rng = np.random.default_rng(seed)
    rows: dict[str, list[float]] = {k: [] for k in (
        "pe", "oe", "pe_random", "oe_random", "pe_oracle", "oe_oracle", "pe_prior", "oe_prior", "pe_shuffled", "oe_shuffled",
        "acc3", "acc5", "spearman")}
    goals: list[np.ndarray] = []
    with_events = bool(getattr(getattr(model, "cfg", None), "event_head", False))
    context = context_of(model)
    event_rows: list[tuple[np.ndarray, np.ndarray]] = []  # per sample: contact by step j (known steps), p_j
    intended_rows: list[tuple[np.ndarray, np.ndarray]] = []  # the same, p_j of the own future as meant (intended_waypoints)
    start = time.perf_counter()
    score_seconds = 0.0
    scored = samples if only is None else [samples[i] for i in only]
    for lo in progress_bar(range(0, len(scored), batch_size), desc="eval wm", unit="batch", disable=not progress):
        batch = scored[lo : lo + batch_size]
        obs = _images(trajs, [(s.traj, s.t) for s in batch], image, context)
        goal = _images(trajs, [(s.traj, s.goal) for s in batch], image)
        shuffled = _images(trajs, [(samples[s.shuffled_goal].traj, samples[s.shuffled_goal].goal) for s in batch], image)
        t0 = time.perf_counter()
        scores = model.score(obs, goal, cand_t).float().numpy()
        score_seconds += time.perf_counter() - t0
        scores_shuffled = model.score(obs, shuffled, cand_t).float().numpy()
        acc_wp, acc_mask = zip(*(padded_acc_sequences(trajs, s, horizon) for s in batch))
        acc_t = torch.from_numpy(np.stack(acc_wp)).float()
        if with_events:
            # the ACC set's first sequence is the observation's own future: the one whose contacts are known
            acc_c, acc_p = model.score_events(obs, goal, acc_t)
            acc_scores = acc_c.float().numpy()
            flags = [future_contacts(trajs.by_name(s.traj), s.t, horizon) for s in batch]
            valid = [known & acc_mask[k][0] for k, (_, known) in enumerate(flags)]
            meant = np.stack([intended_waypoints(acc_wp[k][0], contact, valid[k]) for k, (contact, _) in enumerate(flags)])
            _, meant_p = model.score_events(obs, goal, torch.from_numpy(meant[:, None]).float())
            for k, (contact, _) in enumerate(flags):
                by_step = np.cumsum(contact & valid[k])[valid[k]] > 0
                event_rows.append((by_step, acc_p[k, 0].float().numpy()[valid[k]]))
                intended_rows.append((by_step, meant_p[k, 0].float().numpy()[valid[k]]))
        else:
            acc_scores = model.score(obs, goal, acc_t).float().numpy()
        for k, s in enumerate(batch):
            g = goal_pose_in_robot_frame(trajs.by_name(s.traj), s.t, s.goal)
            goals.append(g)
            d = np.linalg.norm(cand[..., :2] - g[:2], axis=-1)  # [M, H]

            def errors(i: int, j: int) -> tuple[float, float]:
                return float(d[i, j]), float(abs(wrap_angle(cand[i, j, 2] - g[2])))

            for key, (i, j) in {
                "": np.unravel_index(np.argmax(scores[k]), d.shape),
                "_random": (rng.integers(d.shape[0]), rng.integers(d.shape[1])),
                "_oracle": np.unravel_index(np.argmin(d), d.shape),
                "_prior": prior,
                "_shuffled": np.unravel_index(np.argmax(scores_shuffled[k]), d.shape),
            }.items():
                pe, oe = errors(int(i), int(j))
                rows["pe" + key].append(pe)
                rows["oe" + key].append(oe)
            seq_scores = np.where(acc_mask[k], acc_scores[k], -np.inf).max(axis=1)
            # Strictly highest: a tie (e.g. NWM's unscored −inf steps everywhere) is not a success.
            # A sample without its 2 (ACC3) or 4 (ACC5) distractors would win against nothing:
            # NaN, left out of the mean (a test split of one trajectory has none).
            n_seq = 1 + len(s.distractors[:4])
            rows["acc3"].append(float(seq_scores[0] > seq_scores[1:3].max()) if n_seq >= 3 else float("nan"))
            rows["acc5"].append(float(seq_scores[0] > seq_scores[1:5].max()) if n_seq >= 5 else float("nan"))
            finite = np.isfinite(scores[k].ravel())  # NWM scores only some steps
            rows["spearman"].append(_spearman(scores[k].ravel()[finite], -np.log(d.ravel()[finite] + LABEL_EPS)))
    metrics = {k: float(np.mean(v)) for k, v in rows.items() if k not in ("acc3", "acc5")}
    for k in ("acc3", "acc5"):
        metrics[k] = defined_mean(rows[k])
        metrics[f"{k}_samples"] = int(np.count_nonzero(~np.isnan(rows[k])))
        excluded = len(scored) - metrics[f"{k}_samples"]
        if excluded:
            need = 2 if k == "acc3" else 4
            print(f"eval wm: {excluded} of {len(scored)} sample(s) have fewer than {need} distractors and are left out of "
                  f"{k.upper()}" + ("" if metrics[k] is not None else f", so {k.upper()} is not reported")
                  + " (distractors come from other trajectories of the split: use a split with more trajectories)")
    if with_events:
        metrics["events"] = event_metrics(event_rows)
        metrics["events_intended"] = event_metrics(intended_rows)
    metrics["pe_median"] = float(np.median(rows["pe"]))
    metrics["by_goal_bearing"] = by_goal_bearing(np.asarray(goals), {k: rows[k] for k in ("pe", "pe_oracle", "pe_prior", "acc3", "acc5")})
    metrics["samples"] = len(scored)
    metrics["prior_index"] = list(prior)
    metrics["seconds"] = time.perf_counter() - start
    metrics["score_ms_per_sample"] = 1000 * score_seconds / len(scored)
    return metrics


def event_metrics(rows: Sequence[tuple[np.ndarray, np.ndarray]], threshold: float = 0.5) -> dict:
    """The event head against the test samples' own futures (design.md §9): every known (sample,
    step j) pair is one case, positive when the robot touched an obstacle by step j. AUROC of
    p over the cases, precision and recall of p ≥ ``threshold``, and the same per sample at its
    last known step (would the sequence as a whole touch?). None where a class is empty."""
    from sklearn.metrics import roc_auc_score

    def scores(labels: np.ndarray, p: np.ndarray) -> dict:
        positives = int(labels.sum())
        predicted = p >= threshold
        both = labels.size and 0 < positives < labels.size
        return {
            "cases": int(labels.size),
            "positives": positives,
            "auroc": float(roc_auc_score(labels, p)) if both else None,
            "precision": float((labels & predicted).sum() / predicted.sum()) if predicted.any() else None,
            "recall": float((labels & predicted).sum() / positives) if positives else None,
        }

    rows = [(y, p) for y, p in rows if len(y)]
    steps = scores(np.concatenate([y for y, _ in rows]), np.concatenate([p for _, p in rows])) if rows else scores(np.zeros(0, bool), np.zeros(0))
    last = scores(np.array([y[-1] for y, _ in rows], dtype=bool), np.array([p[-1] for _, p in rows])) if rows else steps
    return {"threshold": threshold, **steps, "by_sequence": last}


def event_lines(events: dict, intended: dict | None = None) -> list[str]:
    """The event head's rows of an eval wm table: on the own futures as driven, and (``intended``)
    as meant (:func:`lwmnav.data.loader.intended_waypoints`)."""
    def fmt(value: float | None, percent: bool = False) -> str:
        return "—" if value is None else (f"{100 * value:.1f} %" if percent else f"{value:.3f}")

    seq = events["by_sequence"]
    return [f"Event head (P(contact by step j) on the samples' own futures, {events['cases']} known steps, "
            f"{events['positives']} after a contact): AUROC {fmt(events['auroc'])}, precision {fmt(events['precision'], True)}, "
            f"recall {fmt(events['recall'], True)} at p ≥ {events['threshold']:g}; per sequence ({seq['cases']}, "
            f"{seq['positives']} touching): AUROC {fmt(seq['auroc'])}, precision {fmt(seq['precision'], True)}, "
            f"recall {fmt(seq['recall'], True)}"] + (
        [f"The same on the own futures as meant (the motion before a contact carried on through it, as a planner's "
         f"candidates are): AUROC {fmt(intended['auroc'])} per step, {fmt(intended['by_sequence']['auroc'])} per sequence; "
         f"precision {fmt(intended['precision'], True)}, recall {fmt(intended['recall'], True)}"] if intended else [])


def percent_or_absent(value: float | None) -> str:
    """An ACC as a percentage, or "—" when no sample had its full candidate set."""
    return "—" if value is None else f"{100 * value:.1f} %"


def markdown_table(metrics: dict, name: str) -> str:
    deg = 180 / np.pi
    lines = [
        f"| {name} | PE (m) | OE (°) |",
        "|---|---|---|",
        f"| model | {metrics['pe']:.3f} (median {metrics['pe_median']:.3f}) | {metrics['oe'] * deg:.1f} |",
        f"| shuffled goal | {metrics['pe_shuffled']:.3f} | {metrics['oe_shuffled'] * deg:.1f} |",
        f"| prior (one (i, j) for all) | {metrics['pe_prior']:.3f} | {metrics['oe_prior'] * deg:.1f} |",
        f"| random candidate | {metrics['pe_random']:.3f} | {metrics['oe_random'] * deg:.1f} |",
        f"| oracle (best in set) | {metrics['pe_oracle']:.3f} | {metrics['oe_oracle'] * deg:.1f} |",
        "",
        f"ACC3 {percent_or_absent(metrics['acc3'])} (chance 33.3 %), ACC5 {percent_or_absent(metrics['acc5'])} (chance 20 %), "
        f"Spearman(C, −log d) {metrics['spearman']:.3f}, {metrics['samples']} samples",
    ]
    for k in ("acc3", "acc5"):
        counted = metrics.get(f"{k}_samples", metrics["samples"])
        if counted < metrics["samples"]:
            lines.append(f"{k.upper()} over {counted} of {metrics['samples']} samples (the others lack their distractors)")
    if metrics.get("events"):
        lines += [""] + event_lines(metrics["events"], metrics.get("events_intended"))
    if metrics.get("by_goal_bearing"):
        columns = {"pe": "PE (m)", "pe_oracle": "oracle PE (m)", "pe_prior": "prior PE (m)", "acc3": "ACC3 (%)", "acc5": "ACC5 (%)"}
        lines += ["", "By the goal's bearing from the observation (a 90° camera sees up to 45°):", "",
                  bearing_table(metrics["by_goal_bearing"], columns)]
    return "\n".join(lines)


def standard_samples(cfg, ds: NavDataset, horizon: int) -> tuple[list[EvalSample], Path]:
    """The fixed test sample list (design.md §3) that every evaluation of a dataset shares.

    ``cfg`` names ``samples``, ``dataset``, ``split``, ``gap_min``, ``gap_max``, ``stride``
    and ``seed``; the list is DATASET/eval_samples_{split}_h{H}.json (for the test split, the
    older eval_samples_h{H}.json when only that exists) unless ``samples`` names one, and is
    written there the first time. A list drawn from another split is refused.
    """
    found = find_eval_samples(cfg.dataset, cfg.split, horizon)
    path = Path(cfg.samples) if cfg.samples else (found or eval_samples_path(cfg.dataset, cfg.split, horizon))
    if path.is_file():
        samples, meta = read_eval_samples(path)
        check_samples_for_split(path, samples, meta, ds.poses_for_evaluation(cfg.split))
        return samples, path
    gap_max = cfg.gap_max or horizon
    samples = make_eval_samples(ds.poses_for_evaluation(cfg.split), horizon, cfg.stride, min(cfg.gap_min, gap_max), gap_max, cfg.seed)
    meta = {"split": cfg.split, "horizon": horizon, "gap_min": cfg.gap_min, "gap_max": gap_max, "stride": cfg.stride, "seed": cfg.seed}
    write_eval_samples(path, samples, meta)
    return samples, path


def run_eval_wm(cfg: EvalWMConfig) -> dict:
    run = RunDir(cfg.checkpoint)
    model, size = load_scorer(run.path, cfg.precision)
    model = on_device(model, cfg.device)
    candidates = run.candidates()
    horizon = candidates.horizon
    ds = NavDataset(cfg.dataset)
    samples, samples_path = standard_samples(cfg, ds, horizon)
    image = run.image(size)
    metrics = evaluate_world_model(model, candidates, ds, samples, image, cfg.split, cfg.batch_size, cfg.seed,
                                   only=spaced_subset(len(samples), cfg.limit))
    result = {"checkpoint": str(run.path), "dataset": str(cfg.dataset), "samples_file": str(samples_path), "config": to_dict(cfg), "metrics": metrics}
    out = Path(cfg.out) if cfg.out else run.eval_file("wm")
    atomic_write_json(out, result)
    atomic_write_text(out.with_suffix(".md"), markdown_table(metrics, run.path.name) + "\n")
    return result
