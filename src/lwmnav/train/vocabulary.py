"""Fit the action artefacts every model shares: the 64 candidate sequences and the token vocabulary.

Both are fitted on half A's ground-truth waypoints (the only poses training may read) and
saved beside the model artefacts (``candidates.safetensors``, ``tokenizer.safetensors``).
``vocabulary.json`` records what they were fitted on: the fitting settings and a fingerprint
of half A (its trajectories' names, poses and the manifest's waypoint spacing). A training run
refits artefacts whose record differs from its own data and settings, and says so; a resumed
run refuses them instead, since the run it continues was trained on other data.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lwmnav.actions import NUM_CENTRES, ActionTokenizer, CandidateSet, increments
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.errors import LwmnavError
from lwmnav.data.dataset import NavDataset, WaypointIndex
from lwmnav.io import atomic_write_json
from lwmnav.runs import CANDIDATES_FILE, TOKENIZER_FILE, VOCABULARY_FILE, RunDir


@dataclass
class VocabularyConfig:
    """`lwmnav actions fit`: k-means candidates and action tokens from half A."""

    dataset: str = field("", help="dataset folder")
    out: str = field("", help="output folder for candidates.safetensors, tokenizer.safetensors, vocabulary.json")
    horizon: int = field(63, help="waypoint horizon H = K-1 of the candidate sequences")
    centres: int = field(NUM_CENTRES, help="number of candidate sequences and of action tokens")
    stride: int = field(1, help="take every `stride`-th keyframe's sequence for clustering")
    seed: int = field(0, help="k-means seed")

    def __post_init__(self) -> None:
        if not self.dataset:
            raise ConfigError("`dataset` must name a dataset folder. Got ''")
        if not self.out:
            raise ConfigError("`out` must name an output folder. Got ''")
        if self.horizon < 1 or self.centres < 2 or self.stride < 1:
            raise ConfigError(
                f"need `horizon` ≥ 1, `centres` ≥ 2, `stride` ≥ 1. Got {self.horizon}, {self.centres}, {self.stride}"
            )


def dataset_fingerprint(ds: NavDataset) -> str:
    """A hash of what the artefacts are fitted on: half A's trajectory names and poses, and the
    manifest's waypoint spacing. Another dataset, a changed split or resampled poses change it."""
    digest = hashlib.sha256(repr(float(ds.manifest.metric_waypoint_spacing)).encode())
    for traj in sorted(ds.labeled("train_a").trajectories, key=lambda t: t.name):
        digest.update(f"{traj.name}:{len(traj)}".encode())
        digest.update(np.ascontiguousarray(traj.position, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(traj.yaw, dtype=np.float64).tobytes())
    return digest.hexdigest()[:16]


def artefact_binding(cfg: VocabularyConfig, ds: NavDataset) -> dict:
    """What ``vocabulary.json`` records the artefacts were fitted on."""
    return {"dataset_fingerprint": dataset_fingerprint(ds), "horizon": cfg.horizon, "centres": cfg.centres,
            "stride": cfg.stride, "seed": cfg.seed}


class ArtefactMismatchError(LwmnavError):
    """A resumed run's action artefacts were fitted on other data or settings than it is given."""


def ensure_vocabulary(cfg: VocabularyConfig, resume: bool = False) -> None:
    """The run folder's candidates and tokens, fitted on ``cfg.dataset`` with ``cfg``'s settings:
    fitted when missing, refitted (with a note saying why) when fitted on something else, and
    refused with an ArtefactMismatchError when ``resume`` continues a run on such artefacts."""
    run = RunDir(cfg.out)
    out = run.path
    ds = NavDataset(cfg.dataset)
    expected = artefact_binding(cfg, ds)
    if run.candidates_file.is_file() and run.tokenizer_file.is_file():
        recorded = _recorded_binding(run.vocabulary_file)
        if recorded == expected:
            return
        if recorded is None:
            if resume:
                return  # written before the record existed: they are what the resumed run started with
            reason = f"{VOCABULARY_FILE} does not record what they were fitted on"
        else:
            reason = "; ".join(f"{k}: {recorded.get(k)!r} → {v!r}" for k, v in expected.items() if recorded.get(k) != v)
            reason = f"fitted on other data or settings ({reason})"
        if resume:
            raise ArtefactMismatchError(f"{out}: {CANDIDATES_FILE} and {TOKENIZER_FILE} were {reason}, so the run cannot "
                                        "resume on them; pass --train.overwrite to train a new run on this data")
        print(f"{out}: refitting {CANDIDATES_FILE} and {TOKENIZER_FILE}: {reason}", flush=True)
    fit_vocabulary(cfg, ds)


def _recorded_binding(path: Path) -> dict | None:
    try:
        binding = json.loads(path.read_text()).get("fitted_on")
    except (OSError, ValueError, AttributeError):
        return None
    return binding if isinstance(binding, dict) else None


def fit_vocabulary(cfg: VocabularyConfig, ds: NavDataset | None = None) -> dict:
    """Fit, save, and measure both artefacts; returns (and writes) the measurements."""
    start = time.perf_counter()
    ds = NavDataset(cfg.dataset) if ds is None else ds
    train = WaypointIndex(ds.labeled("train_a"), cfg.horizon, stride=cfg.stride)
    sequences = train.all_waypoints(full_only=True)
    candidates = CandidateSet.fit(sequences, k=cfg.centres, seed=cfg.seed)
    train_inc = increments(sequences).reshape(-1, 2)
    tokenizer = ActionTokenizer.fit(train_inc, k=cfg.centres, seed=cfg.seed)
    run = RunDir(cfg.out)
    candidates.save(run.candidates_file)
    tokenizer.save(run.tokenizer_file)

    quantisation = np.sqrt(((train_inc[:, None] - tokenizer.centres[None]) ** 2).sum(-1).min(1))
    # Round-trip error of the tokenizer on test sequences, the error labels inherit.
    test_errors = []
    if ds.splits.test:
        test = WaypointIndex(ds.labeled("test"), cfg.horizon, stride=max(1, cfg.stride))
        for i in range(len(test)):
            wp, mask = test.waypoints(i)
            path = wp[mask]
            decoded = tokenizer.decode(tokenizer.encode(path))
            test_errors.append(np.linalg.norm(decoded[:, :2] - path[:, :2], axis=1).max())
    stats = {
        "config": to_dict(cfg),
        "fitted_on": artefact_binding(cfg, ds),
        "train_sequences": int(len(sequences)),
        "candidate_final_displacement_m": {
            "median": float(np.median(np.linalg.norm(candidates.sequences[:, -1, :2], axis=1))),
            "max": float(np.linalg.norm(candidates.sequences[:, -1, :2], axis=1).max()),
        },
        "token_centre_spacing_m": tokenizer.centre_spacing(),
        "token_covering_radius_m": float(quantisation.max()),
        "test_roundtrip_max_error_m": (
            {"median": float(np.median(test_errors)), "p95": float(np.percentile(test_errors, 95)), "max": float(np.max(test_errors))}
            if test_errors
            else None
        ),
        "seconds": time.perf_counter() - start,
    }
    atomic_write_json(run.vocabulary_file, stats)
    return stats
