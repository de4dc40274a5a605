"""Action geometry: robot frames, waypoints, increments, k-means candidates and action tokens.

Conventions (design.md §1): world poses are (x, y, yaw) in metres and radians, yaw
counter-clockwise. A waypoint ``w_j = (x_j, y_j, θ_j)`` is expressed in the robot frame of
the observation keyframe: x forward, y left, θ the relative yaw wrapped to (-π, π].
Increments are ``Δw_j = w_j − w_{j−1}`` (xy, frame of the observation), ``w_0 = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lwmnav.errors import DataError
from lwmnav.io import load_arrays, save_arrays

NUM_CENTRES = 64


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap radians to (-π, π]."""
    wrapped = np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    # np.mod maps +π to -π; the interval is closed at +π.
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def wrap_heading(angle: float) -> float:
    """One angle wrapped to (-π, π], exactly.

    The scalar twin of :func:`wrap_angle`, kept apart on purpose: ``math.remainder`` is exact,
    where the array version's ``(a + π) mod 2π − π`` rounds (about 1.5 % of angles come out one
    ulp apart), and either one in the other's place would change the simulated robot's
    integrated poses, and so every generated dataset, in their last bits.
    """
    wrapped = math.remainder(angle, 2 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def to_robot_frame(
    origin_xy: np.ndarray, origin_yaw: float, xy: np.ndarray, yaw: np.ndarray | None = None
) -> np.ndarray:
    """World poses → the robot frame at (origin_xy, origin_yaw): [N, 3] (x fwd, y left, θ)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    c, s = np.cos(origin_yaw), np.sin(origin_yaw)
    d = xy - np.asarray(origin_xy, dtype=np.float64).reshape(1, 2)
    local_x = c * d[:, 0] + s * d[:, 1]
    local_y = -s * d[:, 0] + c * d[:, 1]
    if yaw is None:
        theta = np.zeros(len(xy))
    else:
        theta = wrap_angle(np.asarray(yaw, dtype=np.float64).reshape(-1) - origin_yaw)
    return np.stack([local_x, local_y, theta], axis=1)


def to_world_frame(origin_xy: np.ndarray, origin_yaw: float, local: np.ndarray) -> np.ndarray:
    """Robot-frame poses [N, 3] (or [N, 2]) at (origin_xy, origin_yaw) → world poses [N, 3]."""
    local = np.asarray(local, dtype=np.float64)
    c, s = np.cos(origin_yaw), np.sin(origin_yaw)
    x = origin_xy[0] + c * local[:, 0] - s * local[:, 1]
    y = origin_xy[1] + s * local[:, 0] + c * local[:, 1]
    theta = wrap_angle(origin_yaw + (local[:, 2] if local.shape[1] > 2 else 0.0))
    return np.stack([x, y, np.broadcast_to(theta, x.shape)], axis=1)


def future_waypoints(position: np.ndarray, yaw: np.ndarray, t: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints ``w_1 … w_H`` after keyframe ``t`` in its robot frame, and their validity mask.

    Past the trajectory's end the sequence is padded with its last real waypoint (the robot
    stays put) and the mask is False there.
    """
    n = len(position)
    if not 0 <= t < n:
        raise IndexError(f"keyframe {t} outside a trajectory of {n} keyframes")
    idx = np.arange(t + 1, t + 1 + horizon)
    mask = idx < n
    idx = np.minimum(idx, n - 1)
    wp = to_robot_frame(position[t], float(yaw[t]), position[idx], yaw[idx])
    if t == n - 1:
        wp[:] = 0.0  # no future at the last keyframe: "stay" (all masked)
    return wp, mask


def increments(waypoints: np.ndarray) -> np.ndarray:
    """``Δw_j = w_j − w_{j−1}`` (xy) with ``w_0 = 0``: [..., H, 2]."""
    xy = np.asarray(waypoints)[..., :2]
    prev = np.concatenate([np.zeros_like(xy[..., :1, :]), xy[..., :-1, :]], axis=-2)
    return xy - prev


def sequence_features(waypoints: np.ndarray) -> np.ndarray:
    """[N, H, 3] → [N, H*4] with yaw as (cos, sin), the space k-means clusters in (design.md §3)."""
    wp = np.asarray(waypoints, dtype=np.float64)
    return np.concatenate([wp[..., :2], np.cos(wp[..., 2:3]), np.sin(wp[..., 2:3])], axis=-1).reshape(len(wp), -1)


def _kmeans(features: np.ndarray, k: int, seed: int, counted: str = "", fix: str = "") -> np.ndarray:
    """k-means centres; ``counted`` says what a sample is and ``fix`` how to get more, for the error."""
    from sklearn.cluster import KMeans

    if len(features) < k:
        raise DataError(
            f"k-means with {k} centres needs at least {k} samples" + (f" ({counted})" if counted else "")
            + f"; got {len(features)}" + (f". {fix}" if fix else "")
        )
    km = KMeans(n_clusters=k, n_init=4, random_state=seed)
    km.fit(features)
    return km.cluster_centers_


@dataclass
class CandidateSet:
    """The k-means candidate action sequences the planner scores: ``sequences`` [K, H, 3]."""

    sequences: np.ndarray

    @classmethod
    def fit(cls, waypoints: np.ndarray, k: int = NUM_CENTRES, seed: int = 0) -> "CandidateSet":
        """Cluster training waypoint sequences [N, H, 3] (metres, robot frame) into ``k``."""
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 3 or wp.shape[-1] != 3:
            raise ValueError(f"waypoints must be [N, H, 3]; got {list(wp.shape)}")
        h = wp.shape[1]
        centres = _kmeans(
            sequence_features(wp), k, seed,
            counted=f"waypoint sequences of {h} steps: one per half-A keyframe with {h} keyframes after it in its trajectory",
            fix="Add more or longer trajectories to half A, train with a shorter horizon (--model.horizon), "
            "or fit fewer candidates (`lwmnav actions fit --centres`)",
        ).reshape(k, h, 4)
        theta = np.arctan2(centres[..., 3], centres[..., 2])
        return cls(np.concatenate([centres[..., :2], theta[..., None]], axis=-1))

    @property
    def horizon(self) -> int:
        return int(self.sequences.shape[1])

    def __len__(self) -> int:
        return int(self.sequences.shape[0])

    def save(self, path: Path) -> None:
        _save_arrays(path, {"sequences": self.sequences}, {"kind": "candidate_set"})

    @classmethod
    def load(cls, path: Path) -> "CandidateSet":
        arrays, _ = _load_arrays(path, "candidate_set", ["sequences"])
        return cls(arrays["sequences"].astype(np.float64))


@dataclass
class ActionTokenizer:
    """64 increment tokens (k-means centres over training Δw, xy) plus [START], [END], [PAD]."""

    centres: np.ndarray  # [K, 2] metres

    @property
    def num_actions(self) -> int:
        return int(self.centres.shape[0])

    @property
    def start(self) -> int:
        return self.num_actions

    @property
    def end(self) -> int:
        return self.num_actions + 1

    @property
    def pad(self) -> int:
        return self.num_actions + 2

    @property
    def vocab_size(self) -> int:
        return self.num_actions + 3

    @classmethod
    def fit(cls, increments_xy: np.ndarray, k: int = NUM_CENTRES, seed: int = 0) -> "ActionTokenizer":
        inc = np.asarray(increments_xy, dtype=np.float64).reshape(-1, 2)
        return cls(_kmeans(inc, k, seed, counted="waypoint increments of half A's sequences",
                           fix="Add more or longer trajectories to half A, or fit fewer tokens (`lwmnav actions fit --centres`)"))

    def encode(self, waypoints: np.ndarray, add_special: bool = True) -> np.ndarray:
        """Waypoints [L, ≥2] (robot frame) → tokens, carrying each step's quantisation error.

        The error carry makes the decoded path track the true one: the position error is
        the last step's residual, bounded by the vocabulary's resolution, as long as the
        increments lie inside the centres' hull. A robot that stays faster (or turns tighter)
        than every centre for many steps builds up error the vocabulary cannot express.
        """
        inc = increments(np.asarray(waypoints, dtype=np.float64))
        tokens = np.empty(len(inc), dtype=np.int64)
        carry = np.zeros(2)
        for j, delta in enumerate(inc):
            target = delta + carry
            tok = int(np.argmin(((self.centres - target) ** 2).sum(axis=1)))
            tokens[j] = tok
            carry = target - self.centres[tok]
        if add_special:
            tokens = np.concatenate([[self.start], tokens, [self.end]])
        return tokens

    def decode(self, tokens: np.ndarray) -> np.ndarray:
        """Tokens → waypoints [L, 3]; special tokens are skipped and decoding stops at [END].

        Positions are the cumulative sum of the centres; a step's yaw is its increment's heading.
        """
        steps = []
        for tok in np.asarray(tokens).reshape(-1):
            tok = int(tok)
            if tok == self.end:
                break
            if tok in (self.start, self.pad):
                continue
            if not 0 <= tok < self.num_actions:
                raise ValueError(f"token {tok} is outside the vocabulary of {self.vocab_size}")
            steps.append(self.centres[tok])
        if not steps:
            return np.zeros((0, 3))
        inc = np.asarray(steps)
        xy = np.cumsum(inc, axis=0)
        theta = np.arctan2(inc[:, 1], inc[:, 0])
        return np.concatenate([xy, theta[:, None]], axis=1)

    def centre_spacing(self) -> float:
        """Median distance from each centre to its nearest other centre (metres)."""
        d = np.linalg.norm(self.centres[:, None] - self.centres[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        return float(np.median(d.min(axis=1)))

    def save(self, path: Path) -> None:
        _save_arrays(path, {"centres": self.centres}, {"kind": "action_tokenizer"})

    @classmethod
    def load(cls, path: Path) -> "ActionTokenizer":
        arrays, _ = _load_arrays(path, "action_tokenizer", ["centres"])
        return cls(arrays["centres"].astype(np.float64))


def _save_arrays(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, str]) -> None:
    save_arrays(path, {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}, meta)


def _load_arrays(path: Path, kind: str, keys: list[str]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    return load_arrays(path, kind, keys)
