"""Frames → network inputs, and the torch datasets/loaders training and evaluation read.

Per-item randomness comes from (seed, epoch, index), so the same seed gives the same
batches whatever the number of loader workers.

Decoded frames are kept in memory (:class:`FrameCache`): a training run reads each keyframe
many times, and decoding a small JPEG costs far more than copying it. The budget is
``LWMNAV_FRAME_CACHE_MB`` (default 4096 per process; 0 turns the cache off).
"""

from __future__ import annotations

import functools
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.utils.data

from lwmnav.actions import increments as _increments
from lwmnav.config import ConfigError
from lwmnav.data.dataset import LabeledTrajectories, UnlabeledTrajectories, WaypointIndex
from lwmnav.data.trajectory import DataError


class UnreadableFrameError(DataError):
    """A frame that does not decode (missing, truncated, not an image); ``path`` names it, so
    training can skip the sample and count it (``train.bad_frame_budget``)."""

    def __init__(self, path: Path, reason: object):
        super().__init__(f"{path}: unreadable image ({reason})")
        self.path = path


IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class ImageConfig:
    """How frames become network inputs."""

    size: tuple[int, int] = (64, 64)  # (width, height)
    crop_aspect: float | None = None  # width/height to centre-crop to first (NoMaD: 4/3)
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD


class FrameCache:
    """Decoded frames by (file, its size and mtime, image config), up to ``max_bytes``.

    Frames past the budget are decoded every time rather than evicting others: a training
    epoch visits frames in random order, so keeping a fixed subset hits as often as any LRU
    would, without churn. The file's size and mtime are part of the key, so a rewritten file
    is decoded afresh. Each loader worker process holds its own cache.
    """

    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self._frames: dict[tuple, np.ndarray] = {}

    def get(self, path: Path, cfg: ImageConfig) -> np.ndarray:
        """uint8 [H, W, 3], read-only (callers copy before changing it)."""
        if self.max_bytes <= 0:
            return _decode(path, cfg)
        try:
            st = os.stat(path)
        except OSError as exc:
            raise UnreadableFrameError(path, exc) from None
        key = (os.fspath(path), st.st_size, st.st_mtime_ns, cfg.size, cfg.crop_aspect)
        frame = self._frames.get(key)
        if frame is not None:
            self.hits += 1
            return frame
        self.misses += 1
        frame = _decode(path, cfg)
        if self.bytes + frame.nbytes <= self.max_bytes:
            frame.flags.writeable = False
            self._frames[key] = frame
            self.bytes += frame.nbytes
        return frame

    def clear(self) -> None:
        self._frames.clear()
        self.bytes = self.hits = self.misses = 0


def _cache_budget() -> int:
    raw = os.environ.get("LWMNAV_FRAME_CACHE_MB", "4096")
    try:
        mb = float(raw)
    except ValueError:
        raise ValueError(f"LWMNAV_FRAME_CACHE_MB must be a number of megabytes (0 turns the cache off), got {raw!r}") from None
    return int(mb * 2**20)


frame_cache = FrameCache(_cache_budget())


def load_image(path: Path, cfg: ImageConfig) -> np.ndarray:
    """Decode, centre-crop to ``crop_aspect``, resize: uint8 [H, W, 3], through :data:`frame_cache`.

    The array may be the cache's own (read-only); copy it before changing it.
    """
    return frame_cache.get(path, cfg)


def _decode(path: Path, cfg: ImageConfig) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            w, h = cfg.size
            if im.format == "JPEG":
                # Let libjpeg decode at a reduced scale when the target is much smaller.
                im.draft("RGB", (2 * w, 2 * h))
            return fit_image(im.convert("RGB"), cfg)
    except OSError as exc:
        raise UnreadableFrameError(path, exc) from None


def fit_image(im, cfg: ImageConfig) -> np.ndarray:
    """An RGB PIL image (or uint8 [H, W, 3] array) centre-cropped to ``crop_aspect`` and resized: uint8 [H, W, 3]."""
    from PIL import Image

    if isinstance(im, np.ndarray):
        im = Image.fromarray(np.ascontiguousarray(im))
    if cfg.crop_aspect is not None:
        iw, ih = im.size
        if iw / ih > cfg.crop_aspect:
            cw = int(round(ih * cfg.crop_aspect))
            left = (iw - cw) // 2
            im = im.crop((left, 0, left + cw, ih))
        else:
            ch = int(round(iw / cfg.crop_aspect))
            top = (ih - ch) // 2
            im = im.crop((0, top, iw, top + ch))
    if im.size != tuple(cfg.size):
        im = im.resize(tuple(cfg.size), Image.BILINEAR)
    return np.array(im, dtype=np.uint8)


@functools.lru_cache(maxsize=16)
def _normaliser(mean: tuple[float, ...], std: tuple[float, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """(scale, offset) with x/255·scale + offset = (x/255 − mean)/std."""
    scale = 1.0 / (255.0 * torch.tensor(std, dtype=torch.float32))
    offset = -torch.tensor(mean, dtype=torch.float32) / torch.tensor(std, dtype=torch.float32)
    return scale.view(3, 1, 1), offset.view(3, 1, 1)


def to_tensor(image: np.ndarray, cfg: ImageConfig) -> torch.Tensor:
    """uint8 [H, W, 3] → normalised float32 [3, H, W] (ImageNet mean/std by default)."""
    scale, offset = _normaliser(tuple(cfg.mean), tuple(cfg.std))
    x = torch.tensor(image).permute(2, 0, 1).float()  # a copy: cached frames are read-only
    return torch.addcmul(offset, x, scale)


class _SeededDataset(torch.utils.data.Dataset):
    """Per-item randomness from (seed, epoch, index): identical with any worker count.

    Items are addressed by an index (the epoch set by ``set_epoch``) or by an
    ``(epoch, index)`` pair, as the trainer's sampler yields them.
    """

    seed: int = 0
    epoch: int = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def split_key(self, key: int | tuple[int, int]) -> tuple[int, int]:
        if isinstance(key, (tuple, list)):
            return int(key[0]), int(key[1])
        return self.epoch, int(key)

    def rng(self, key: int | tuple[int, int], stream: int = 0) -> np.random.Generator:
        """The item's generator; another ``stream`` gives an independent one for the same item."""
        epoch, index = self.split_key(key)
        return np.random.default_rng([self.seed, epoch, index] + ([stream] if stream else []))


def mirror_waypoints(waypoints: np.ndarray) -> np.ndarray:
    """The same path in the left-right mirrored world: y and yaw change sign (x forward, y left)."""
    out = np.array(waypoints, copy=True)
    out[..., 1:3] *= -1
    return out


def checked_mirror(probability: float, name: str = "mirror") -> float:
    """``probability`` if it is one; ``name`` is the field the error names (``data.mirror`` in a config)."""
    if not 0.0 <= probability <= 1.0:
        raise ConfigError(f"`{name}` is a probability in [0, 1]. Got {probability}")
    return float(probability)


def draw_mirror(rng: np.random.Generator, probability: float) -> bool:
    """Whether to mirror an item. Draws nothing when ``probability`` is 0, so that turning
    mirroring off leaves every other draw of a seed (and its results) as before."""
    return bool(probability) and bool(rng.random() < probability)


def future_contacts(traj, t: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Contact flags of keyframes t+1 … t+H (SPEC §9: keyframe k is flagged when the robot
    touched an obstacle between k−1 and k) and where they are known: [H] bool each. A
    trajectory without the field knows none."""
    idx = np.arange(t + 1, t + 1 + horizon)
    collision = getattr(traj, "collision", None)
    if collision is None:
        return np.zeros(horizon, dtype=bool), np.zeros(horizon, dtype=bool)
    known = idx < len(collision)
    return np.asarray(collision, dtype=bool)[np.minimum(idx, len(collision) - 1)] & known, known


class WorldModelSamples(_SeededDataset):
    """Training samples for a world model on a labeled split (SPEC §2).

    Each item: the observation image, ``goals_per_obs`` goal images at random steps
    ``g ≤ K_gt`` of the ground truth, the ground-truth waypoints and ``counterfactuals``
    sequences from other trajectories (metres, robot frame) with validity masks.

    With ``mirror`` > 0 an item is mirrored left-right with that probability: both images
    flipped horizontally and every sequence's y and yaw negated. The labels (distances to
    the goal pose) are unchanged by the mirroring, so the item stays exact; it doubles the
    views of each place the model sees.
    """

    def __init__(
        self,
        trajectories: LabeledTrajectories,
        image: ImageConfig,
        horizon: int = 63,
        counterfactuals: int = 15,
        goals_per_obs: int = 1,
        stride: int = 1,
        seed: int = 0,
        mirror: float = 0.0,
        events: bool = False,
    ):
        self.index = WaypointIndex(trajectories, horizon, stride=stride, min_future=1)
        self.image = image
        self.counterfactuals = counterfactuals
        self.goals_per_obs = goals_per_obs
        self.seed = seed
        self.mirror = checked_mirror(mirror)
        self.events = events
        if events and not any(getattr(traj, "collision", None) is not None for traj in trajectories.trajectories):
            raise DataError(
                f"split {trajectories.split!r} has no trajectory with a 'collision' field in its traj_data.pkl: "
                "the event head has nothing to learn from (record contacts, or set model.event_head: false)"
            )

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        rng = self.rng(key)
        i = self.split_key(key)[1]
        ti, t = (int(v) for v in self.index.entries[i])
        traj = self.index.trajectories[ti]
        wp, mask = self.index.waypoints(i)
        valid = int(mask.sum())
        goal_steps = rng.integers(1, valid + 1, size=self.goals_per_obs)  # g in 1..K_gt
        cf_wp, cf_mask = self.index.counterfactuals(rng, ti, self.counterfactuals)
        obs = to_tensor(load_image(traj.image_path(t), self.image), self.image)
        goals = torch.stack([to_tensor(load_image(traj.image_path(t + int(g)), self.image), self.image) for g in goal_steps])
        sequences = np.concatenate([wp[None], cf_wp])
        if draw_mirror(rng, self.mirror):
            obs, goals, sequences = obs.flip(-1), goals.flip(-1), mirror_waypoints(sequences)
        item = {
            "obs": obs,
            "goal": goals,
            "goal_step": torch.from_numpy(goal_steps.astype(np.int64)),
            "waypoints": torch.from_numpy(sequences.astype(np.float32)),
            "mask": torch.from_numpy(np.concatenate([mask[None], cf_mask])),
        }
        if self.events:
            contact, known = future_contacts(traj, t, self.index.horizon)
            item["contact"] = torch.from_numpy(contact)
            item["contact_mask"] = torch.from_numpy(known & mask)
        return item


class UnlabeledPairs(_SeededDataset):
    """(observation, goal) image pairs from unlabeled video: goal gap in [gap_min, gap_max]."""

    def __init__(self, trajectories: UnlabeledTrajectories, image: ImageConfig, gap_min: int, gap_max: int, stride: int = 1, seed: int = 0):
        if not 1 <= gap_min <= gap_max:
            raise ValueError(f"need 1 ≤ gap_min ≤ gap_max; got {gap_min}, {gap_max}")
        self.trajectories = trajectories
        self.image = image
        self.gap_min, self.gap_max = gap_min, gap_max
        self.seed = seed
        self.entries = np.asarray(
            [(ti, t) for ti, tr in enumerate(trajectories.trajectories) for t in range(0, tr.num_frames - gap_min, stride)],
            dtype=np.int64,
        ).reshape(-1, 2)
        if not len(self.entries):
            raise DataError(f"split {trajectories.split!r} has no video longer than {gap_min} frames")

    def __len__(self) -> int:
        return len(self.entries)

    def pair(self, i: int) -> tuple[int, int, int]:
        """(trajectory index, observation frame, goal frame) of item ``i`` (fixed per seed)."""
        ti, t = (int(v) for v in self.entries[i])
        n = self.trajectories[ti].num_frames
        rng = np.random.default_rng([self.seed, int(i)])  # fixed across epochs: labels are per pair
        gap = int(rng.integers(self.gap_min, min(self.gap_max, n - 1 - t) + 1))
        return ti, t, t + gap

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        i = self.split_key(key)[1]
        ti, t, g = self.pair(i)
        traj = self.trajectories[ti]
        return {
            "obs": to_tensor(load_image(traj.image_path(t), self.image), self.image),
            "goal": to_tensor(load_image(traj.image_path(g), self.image), self.image),
            "index": torch.tensor(i),
        }


def loader_start_method() -> str | None:
    """Worker start method: fork is fastest, but a process that imported MiniWorld hangs on fork."""
    return "spawn" if "miniworld" in sys.modules or "pyglet" in sys.modules else None


def make_loader(dataset, batch_size: int, workers: int = 0, shuffle: bool = True, seed: int = 0, drop_last: bool = False):
    generator = torch.Generator()
    generator.manual_seed(seed)
    kwargs = {}
    if workers > 0:
        kwargs = {"persistent_workers": True, "prefetch_factor": 4, "multiprocessing_context": loader_start_method()}
    return torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle,
        num_workers=workers,
        generator=generator,
        drop_last=drop_last,
        **kwargs,
    )


# ---------------------------------------------------------------------------------------
# Ground-truth actions for the behaviour-cloning baselines (BC, NoMaD; SPEC §5)

class ActionSamples(_SeededDataset):
    """(observation, goal) pairs of a labeled split (half A) with the next ``horizon`` true actions.

    Each item: ``obs`` and ``goal`` images, the goal ``gap`` keyframes ahead (drawn per
    (seed, epoch, index) in ``[gap_min, min(gap_max, frames left)]``; the temporal-distance
    label), ``waypoints`` [H, 3] (metres, robot frame of the observation, padded past the
    trajectory's end), their ``increments`` [H, 2] and ``mask`` [H] (True: a real step).
    As in GNM/NoMaD the actions are the next H steps whatever the goal's distance.
    ``mirror`` > 0 mirrors an item left-right with that probability, as in
    :class:`WorldModelSamples`.
    """

    def __init__(
        self,
        trajectories: LabeledTrajectories,
        image: ImageConfig,
        gap_min: int = 1,
        gap_max: int = 20,
        horizon: int = 8,
        stride: int = 1,
        seed: int = 0,
        mirror: float = 0.0,
    ):
        if not 1 <= gap_min <= gap_max:
            raise ValueError(f"need 1 ≤ gap_min ≤ gap_max; got {gap_min}, {gap_max}")
        self.mirror = checked_mirror(mirror)
        if stride < 1:
            raise ValueError(f"`stride` must be ≥ 1. Got {stride}")
        self.index = WaypointIndex(trajectories, horizon, stride=stride, min_future=gap_min)
        self.image = image
        self.gap_min, self.gap_max = gap_min, gap_max
        self.seed = seed

    def __len__(self) -> int:
        return len(self.index)

    def pair(self, key: int | tuple[int, int]) -> tuple[int, int, int]:
        """(trajectory index, observation keyframe, goal keyframe) of an item."""
        i = self.split_key(key)[1]
        ti, t = (int(v) for v in self.index.entries[i])
        left = len(self.index.trajectories[ti]) - 1 - t
        gap = int(self.rng(key).integers(self.gap_min, min(self.gap_max, left) + 1))
        return ti, t, t + gap

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        i = self.split_key(key)[1]
        ti, t, g = self.pair(key)
        traj = self.index.trajectories[ti]
        wp, mask = self.index.waypoints(i)
        obs = to_tensor(load_image(traj.image_path(t), self.image), self.image)
        goal = to_tensor(load_image(traj.image_path(g), self.image), self.image)
        if draw_mirror(self.rng(key, stream=1), self.mirror):  # pair() owns stream 0
            obs, goal, wp = obs.flip(-1), goal.flip(-1), mirror_waypoints(wp)
        return {
            "obs": obs,
            "goal": goal,
            "waypoints": torch.from_numpy(wp.astype(np.float32)),
            "increments": torch.from_numpy(_increments(wp).astype(np.float32)),
            "mask": torch.from_numpy(mask),
            "gap": torch.tensor(g - t, dtype=torch.int64),
        }
