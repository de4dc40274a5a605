"""How close one view is to another, by the world model (design.md §10): the place score that map
building, localisation and the goal's node all use.

For a pair (observation o, goal g) the LWM rates every candidate step (i, j) with a
compatibility C_ij ≈ −log(d_ij + ε), d_ij the distance left from step j of candidate i to
where g was taken. The place score of the pair is the best C over a small fixed set of short
candidates, and from it come

* ``residual_m`` = exp(−C*) − ε: how near to g's pose the model thinks o can get within the
  set's reach (small: g is just ahead of o, or at o);
* ``length_m``: the best candidate's arc length up to its best step plus that residual, the
  estimated length of an edge o → g.

The short set (default 8 candidates × 4 steps, 0.8 m of reach) is the run's own candidate set,
thinned by farthest-point sampling on where the candidates are after those steps: a place
score costs a twelfth of a plan (one encoder pass per pair and 32 candidate tokens instead of
1024), so a windowed localisation fits a control step and a global one over 500 nodes about
a second on 2 cores (``benchmarks/bench_topomap.py``).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from lwmnav.images import check_image
from lwmnav.models.world_model import LABEL_EPS
from lwmnav.data.loader import ImageConfig, fit_image, prepare_image


class PairScores(NamedTuple):
    """Place scores of B (observation, goal) pairs, each [B]."""

    score: np.ndarray  # best compatibility C*
    residual_m: np.ndarray  # exp(−C*) − ε
    length_m: np.ndarray  # arc length of the best candidate to its best step + residual


class PlaceScorer(Protocol):
    """What map building and localisation need from a scorer (the world model, or a test double)."""

    def prepare(self, images: np.ndarray) -> object:
        """uint8 [B, h, w, 3] → whatever :meth:`compare` takes (indexable by node arrays)."""

    def compare(self, obs: object, goals: object) -> PairScores:
        """Place scores of pairs (obs[b], goals[b]) of prepared images."""


def node_image_config(size: int, crop_aspect: float | None):
    """How a map stores a view: centre-cropped to the model's aspect (width / height) and
    resized to ``size`` pixels high at that aspect, so that handing it to a navigator, which
    crops and resizes again, changes nothing."""
    return ImageConfig(size=(max(1, round(size * (crop_aspect or 1.0))), size), crop_aspect=crop_aspect)


def node_image(image: np.ndarray, size: int, crop_aspect: float | None) -> np.ndarray:
    """A camera view (uint8 [H, W, 3]) as a map stores it (:func:`node_image_config`)."""
    return fit_image(check_image(image), node_image_config(size, crop_aspect))


def short_candidates(sequences: np.ndarray, count: int = 8, steps: int = 4) -> np.ndarray:
    """``count`` of the candidate sequences [M, H, 3], cut to their first ``steps``, spread by
    farthest-point sampling on their position at that step (the one that moves least first):
    float [count, steps, 3]."""
    sequences = np.asarray(sequences, dtype=np.float64)
    if sequences.ndim != 3 or sequences.shape[-1] != 3:
        raise ValueError(f"candidates must be [M, H, 3]; got {list(sequences.shape)}")
    steps = min(steps, sequences.shape[1])
    count = min(count, sequences.shape[0])
    ends = sequences[:, steps - 1, :2]
    chosen = [int(np.argmin(np.linalg.norm(ends, axis=1)))]
    gap = np.linalg.norm(ends - ends[chosen[0]], axis=1)
    while len(chosen) < count:
        chosen.append(int(np.argmax(gap)))
        gap = np.minimum(gap, np.linalg.norm(ends - ends[chosen[-1]], axis=1))
    return sequences[chosen, :steps].copy()


class WorldModelPlaceScorer:
    """Place scores from an LWM (:mod:`lwmnav.models.world_model`), batched on the CPU."""

    def __init__(self, model, candidates: np.ndarray, crop_aspect: float | None = None, count: int = 8, steps: int = 4,
                 batch_size: int = 64, device: str = "cpu"):
        import torch

        self.model = model.to(device).eval()
        self.device = device
        self.crop_aspect = crop_aspect
        self.batch_size = batch_size
        self.image_size = int(model.image_size)
        short = short_candidates(candidates, count, steps)
        self.candidates = torch.as_tensor(short, dtype=torch.float32, device=device)
        # Arc length of every candidate up to each of its steps: an edge's length is the path driven.
        hops = np.linalg.norm(np.diff(np.concatenate([np.zeros((len(short), 1, 2)), short[:, :, :2]], axis=1), axis=1), axis=2)
        self.arc_m = np.cumsum(hops, axis=1)

    def prepare(self, images: np.ndarray):
        import torch


        images = np.asarray(images)
        if images.ndim == 3:
            images = images[None]
        return torch.stack([prepare_image(im, self.image_size, self.crop_aspect) for im in images]).to(self.device)

    def compare(self, obs, goals) -> PairScores:
        import torch

        if len(obs) != len(goals):
            raise ValueError(f"compare needs as many observations as goals; got {len(obs)} and {len(goals)}")
        scores = []
        with torch.no_grad():
            for start in range(0, len(obs), self.batch_size):
                o, g = obs[start : start + self.batch_size], goals[start : start + self.batch_size]
                scores.append(self.model.score(o, g, self.candidates).cpu().numpy())  # [b, M, H]
        c = np.concatenate(scores) if scores else np.zeros((0, *self.arc_m.shape))
        flat = c.reshape(len(c), -1)
        best = flat.argmax(axis=1)
        score = flat[np.arange(len(c)), best].astype(np.float64)
        residual = np.maximum(np.exp(-score) - LABEL_EPS, 0.0)
        length = self.arc_m.reshape(-1)[best] + residual
        return PairScores(score, residual, length)


__all__ = ["PairScores", "PlaceScorer", "WorldModelPlaceScorer", "node_image", "node_image_config", "short_candidates"]
