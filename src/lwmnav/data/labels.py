"""Pseudo-label files (``lwmnav label``'s output, design.md §5): one labels file per run
(safetensors: tokens, pairs, choices, scores; metadata with the world model's id and config),
read by policy training and by the label samples (:mod:`lwmnav.data.samples`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lwmnav.actions import ActionTokenizer
from lwmnav.io import load_arrays, save_arrays

LABELS_KIND = "pseudo_labels"
#: the choice recorded for a STOP label (the empty sequence: [START] [END])
STOP_CHOICE = -2


@dataclass
class LabelSet:
    """A labels file in memory: ``tokens[n]`` = [START] actions… [END] [PAD]… for pair ``n``."""

    tokens: np.ndarray  # [N, H+2] int64
    pairs: np.ndarray  # [N, 3] int64: (trajectory index into names, observation frame, goal frame)
    choices: np.ndarray  # [N, 2] int64: (i*, j*); (-1, gap-1) for true_poses; (STOP_CHOICE, -1) for STOP
    scores: np.ndarray  # [N] float32: the winning compatibility (nan for true_poses)
    names: list[str]
    centres: np.ndarray  # [64, 2] the vocabulary the tokens index
    meta: dict

    def __len__(self) -> int:
        return len(self.tokens)

    def decoded(self, n: int) -> np.ndarray:
        return ActionTokenizer(self.centres).decode(self.tokens[n])


def save_labels(path: Path, labels: LabelSet) -> None:
    arrays = {
        "tokens": labels.tokens.astype(np.int64),
        "pairs": labels.pairs.astype(np.int64),
        "choices": labels.choices.astype(np.int64),
        "scores": labels.scores.astype(np.float32),
        "centres": labels.centres.astype(np.float64),
    }
    save_arrays(path, arrays, {"kind": LABELS_KIND, "names": json.dumps(labels.names), "meta": json.dumps(labels.meta)})


def read_labels(path: str | Path) -> LabelSet:
    arrays, meta = load_arrays(Path(path), LABELS_KIND, ["tokens", "pairs", "choices", "scores", "centres"],
                               what="labels file (make one with `lwmnav label`)")
    return LabelSet(
        arrays["tokens"], arrays["pairs"], arrays["choices"], arrays["scores"], json.loads(meta["names"]), arrays["centres"], json.loads(meta["meta"])
    )


def stop_tokens(tokenizer: ActionTokenizer) -> np.ndarray:
    """The STOP label: [START] [END], no action."""
    return np.array([tokenizer.start, tokenizer.end], dtype=np.int64)


def is_stop(tokens: np.ndarray, tokenizer: ActionTokenizer) -> bool:
    return len(tokens) > 1 and int(tokens[1]) == tokenizer.end


__all__ = ["LABELS_KIND", "LabelSet", "STOP_CHOICE", "is_stop", "read_labels", "save_labels", "stop_tokens"]
