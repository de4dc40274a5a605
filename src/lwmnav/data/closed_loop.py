"""Closed-loop pose pairs: states a navigator visited in closed loop, each with the goal image it
was given and the goal's true pose in the state's robot frame (design.md §4, the DAgger-style
lever of the encoder's pose pretraining).

The dataset's own pairs are a trajectory's frame and a later frame of it: the goal is almost
always ahead, seen along the way the robot drove. A navigator in closed loop sees the goal from
wherever its plans took it: turned away, against a wall, beside or past the goal. This folder
holds those states as pose pairs, read by :class:`lwmnav.data.samples.PosePairs` beside the
dataset's pairs (``--data.closed-loop``). ``lwmnav data closed-loop`` writes it from the
rollouts of ``eval nav`` in training worlds (:mod:`lwmnav.eval.closed_loop_pairs`).

Layout::

    pairs.json       {"kind": "lwmnav closed-loop pairs", "source": ..., "pairs": [{"image", "goal", "pose", ...}]}
    states/NNNNNN.jpg   the view at each visited state
    goals/NNNN.jpg      each episode's goal image
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lwmnav.data.loader import ImageConfig, load_tensor
from lwmnav.data.trajectory import DataError

PAIRS_FILE = "pairs.json"
KIND = "lwmnav closed-loop pairs"


class ClosedLoopPairs:
    """The pose pairs of a closed-loop pairs folder: ``pair(i, image)`` gives (view of the
    state, goal image, goal pose (x, y, θ) in the state's robot frame)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        path = self.folder / PAIRS_FILE
        if not path.is_file():
            raise DataError(f"{path}: missing; a closed-loop pairs folder is written by `lwmnav data closed-loop`")
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: not readable as JSON ({exc})") from None
        if not isinstance(data, dict) or data.get("kind") != KIND:
            raise DataError(f"{path}: `kind` must be {KIND!r}; this file is not a closed-loop pairs list")
        pairs = data.get("pairs")
        if not isinstance(pairs, list) or not pairs:
            raise DataError(f"{path}: `pairs` must be a non-empty list of pairs")
        for n, p in enumerate(pairs):
            if not (isinstance(p, dict) and isinstance(p.get("image"), str) and isinstance(p.get("goal"), str)
                    and isinstance(p.get("pose"), list) and len(p["pose"]) == 3):
                raise DataError(f"{path}: pair {n} needs `image` and `goal` (file names) and `pose` [x, y, θ]. Got {p!r}")
            for key in ("image", "goal"):
                if not (self.folder / p[key]).is_file():
                    raise DataError(f"{path}: pair {n}'s {key} {p[key]!r} is missing from {self.folder}")
        self.meta: dict[str, Any] = {k: v for k, v in data.items() if k != "pairs"}
        self.pairs = pairs
        self.poses = np.asarray([p["pose"] for p in pairs], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.pairs)

    def pair(self, i: int, image: ImageConfig) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
        p = self.pairs[i]
        return load_tensor(self.folder / p["image"], image), load_tensor(self.folder / p["goal"], image), self.poses[i]


__all__ = ["ClosedLoopPairs", "KIND", "PAIRS_FILE"]
