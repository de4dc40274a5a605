"""Fit the action artefacts every model shares: the 64 candidate sequences and the token vocabulary.

Both are fitted on half A's ground-truth waypoints (the only poses training may read) and
saved beside the model artefacts (``candidates.safetensors``, ``tokenizer.safetensors``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lwmnav.actions import NUM_CENTRES, ActionTokenizer, CandidateSet, increments
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.dataset import NavDataset, WaypointIndex
from lwmnav.io import atomic_write_json

CANDIDATES_FILE = "candidates.safetensors"
TOKENIZER_FILE = "tokenizer.safetensors"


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


def fit_vocabulary(cfg: VocabularyConfig) -> dict:
    """Fit, save, and measure both artefacts; returns (and writes) the measurements."""
    start = time.perf_counter()
    ds = NavDataset(cfg.dataset)
    train = WaypointIndex(ds.labeled("train_a"), cfg.horizon, stride=cfg.stride)
    sequences = train.all_waypoints(full_only=True)
    candidates = CandidateSet.fit(sequences, k=cfg.centres, seed=cfg.seed)
    train_inc = increments(sequences).reshape(-1, 2)
    tokenizer = ActionTokenizer.fit(train_inc, k=cfg.centres, seed=cfg.seed)
    out = Path(cfg.out)
    candidates.save(out / CANDIDATES_FILE)
    tokenizer.save(out / TOKENIZER_FILE)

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
    atomic_write_json(out / "vocabulary.json", stats)
    return stats
