"""Frames → network inputs (decode, crop, resize, normalise, cache) and the helpers the sample
datasets of :mod:`lwmnav.data.samples` share (mirroring, contact flags, loader start method).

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

from lwmnav.config import ConfigError
from lwmnav.data.trajectory import DataError
from lwmnav.images import check_image, crop_and_resize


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
            return decode_frame(path, cfg)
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
        frame = decode_frame(path, cfg)
        if self.bytes + frame.nbytes <= self.max_bytes:
            frame.flags.writeable = False
            self._frames[key] = frame
            self.bytes += frame.nbytes
        return frame

    def clear(self) -> None:
        self._frames.clear()
        self.bytes = self.hits = self.misses = 0


def cache_budget_bytes() -> int:
    """The frame cache's budget from ``LWMNAV_FRAME_CACHE_MB`` (default 4096 MB; 0 turns it off)."""
    raw = os.environ.get("LWMNAV_FRAME_CACHE_MB", "4096")
    try:
        mb = float(raw)
    except ValueError:
        raise ValueError(f"LWMNAV_FRAME_CACHE_MB must be a number of megabytes (0 turns the cache off), got {raw!r}") from None
    return int(mb * 2**20)


frame_cache = FrameCache(cache_budget_bytes())


def load_image(path: Path, cfg: ImageConfig) -> np.ndarray:
    """Decode, centre-crop to ``crop_aspect``, resize: uint8 [H, W, 3], through :data:`frame_cache`.

    The array may be the cache's own (read-only); copy it before changing it.
    """
    return frame_cache.get(path, cfg)


def decode_frame(path: Path, cfg: ImageConfig) -> np.ndarray:
    """Decode, centre-crop and resize a frame file, bypassing the cache (:class:`UnreadableFrameError` if it does not decode)."""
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
    """An RGB PIL image (or uint8 [H, W, 3] array) prepared as ``cfg`` says (:func:`crop_and_resize`): uint8 [H, W, 3]."""
    from PIL import Image

    if isinstance(im, np.ndarray):
        im = Image.fromarray(np.ascontiguousarray(im))
    return np.array(crop_and_resize(im, cfg.size, cfg.crop_aspect), dtype=np.uint8)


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


def load_tensor(path: Path, cfg: ImageConfig) -> torch.Tensor:
    """A frame file as a network input: :func:`load_image` then :func:`to_tensor`, [3, H, W]."""
    return to_tensor(load_image(path, cfg), cfg)


@dataclass(frozen=True)
class FrameContext:
    """Past frames stacked with an observation (NoMaD's context: ``frames`` 3 gives 4 images).

    The observation tensor of a model with context is [3·(1 + frames), H, W]: the current frame
    first, then the frames ``stride``, 2·``stride``, … keyframes before it, each clamped to the
    trajectory's first frame (a robot that has just started has seen nothing older).
    """

    frames: int = 0
    stride: int = 1

    def __post_init__(self) -> None:
        if self.frames < 0 or self.stride < 1:
            raise ConfigError(f"need `context_frames` ≥ 0 and `context_stride` ≥ 1. Got {self.frames}, {self.stride}")

    @property
    def channels(self) -> int:
        return 3 * (1 + self.frames)

    def indices(self, t: int) -> list[int]:
        """Keyframes of the observation at ``t``, newest first."""
        return [int(t)] + [max(0, int(t) - k * self.stride) for k in range(1, self.frames + 1)]


def context_of(model: object) -> FrameContext:
    """The past frames a model reads (``model.cfg.frame_context``); none for models without."""
    context = getattr(getattr(model, "cfg", None), "frame_context", None)
    return context if isinstance(context, FrameContext) else FrameContext()


def load_observation(traj, t: int, cfg: ImageConfig, context: FrameContext | None = None) -> torch.Tensor:
    """Keyframe ``t`` of ``traj`` as an observation: [3, H, W], or with ``context`` the frames of
    :meth:`FrameContext.indices` stacked channel-wise, [3·(1 + frames), H, W]."""
    if context is None or not context.frames:
        return load_tensor(traj.image_path(t), cfg)
    return torch.cat([load_tensor(traj.image_path(i), cfg) for i in context.indices(t)])


def mirror_waypoints(waypoints: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """The same path in the left-right mirrored world: y and yaw change sign (x forward, y left).
    A copy, of the same kind as ``waypoints`` (numpy array or torch tensor)."""
    out = waypoints.clone() if isinstance(waypoints, torch.Tensor) else np.array(waypoints, copy=True)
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
    """Contact flags of keyframes t+1 … t+H (design.md §9: keyframe k is flagged when the robot
    touched an obstacle between k−1 and k) and where they are known: [H] bool each. A
    trajectory without the field knows none."""
    idx = np.arange(t + 1, t + 1 + horizon)
    collision = getattr(traj, "collision", None)
    if collision is None:
        return np.zeros(horizon, dtype=bool), np.zeros(horizon, dtype=bool)
    known = idx < len(collision)
    return np.asarray(collision, dtype=bool)[np.minimum(idx, len(collision) - 1)] & known, known


def intended_waypoints(waypoints: np.ndarray, contact: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The own future ``waypoints`` [H, 3] (robot frame) as the robot meant to drive it: from
    the first known contact on, the motion before it carried on at constant body-frame
    velocity instead of what the obstacle let through.

    Odometry records the realised motion, and an obstacle changes it: pushing head-on
    shortens the steps, sliding turns them sideways. An event head trained on realised
    sequences learns those shapes as the sign of a contact (a planner's candidates never
    show them); trained on the intended motion it has to see the obstacle in the image.
    The step before the contact is the intent (the observation's own pose before the first
    step, straight ahead at the realised first step's length for a contact at the first step).
    """
    wp = np.array(waypoints, dtype=np.float64, copy=True)
    hits = np.flatnonzero(np.asarray(contact, dtype=bool) & np.asarray(known, dtype=bool))
    if not len(hits):
        return wp.astype(np.asarray(waypoints).dtype)
    j = int(hits[0])
    poses = np.vstack([[0.0, 0.0, 0.0], wp])  # poses[k + 1] is step k; poses[0] the observation
    if j == 0:
        step, turn = np.array([float(np.hypot(*wp[0, :2])), 0.0]), 0.0
    else:
        prev, last = poses[j - 1], poses[j]
        c, s = np.cos(prev[2]), np.sin(prev[2])
        d = last[:2] - prev[:2]
        step, turn = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]]), float(last[2] - prev[2])
    for k in range(j, len(wp)):
        x, y, yaw = poses[k]
        c, s = np.cos(yaw), np.sin(yaw)
        poses[k + 1] = (x + c * step[0] - s * step[1], y + s * step[0] + c * step[1], yaw + turn)
    out = poses[1:]
    out[:, 2] = np.arctan2(np.sin(out[:, 2]), np.cos(out[:, 2]))
    return out.astype(np.asarray(waypoints).dtype)


def loader_start_method() -> str | None:
    """Worker start method: fork is fastest, but a process that imported MiniWorld hangs on fork."""
    return "spawn" if "miniworld" in sys.modules or "pyglet" in sys.modules else None


def prepare_image(image: np.ndarray, size: int, crop_aspect: float | None = None) -> torch.Tensor:
    """A camera image, uint8 [H, W, 3] → normalised [3, size, size], as :func:`load_image`
    prepares training frames (centre-crop to ``crop_aspect``, bilinear resize)."""
    cfg = ImageConfig(size=(size, size), crop_aspect=crop_aspect)
    return to_tensor(fit_image(check_image(image), cfg), cfg)


