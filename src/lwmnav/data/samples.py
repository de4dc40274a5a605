"""The sample datasets: what each training run draws from trajectories (design.md §2-§5).

Every one is a :class:`SeededDataset`: an item's randomness comes from (seed, epoch, index),
so the same seed gives the same batches whatever the number of loader workers. Frames are
decoded and prepared by :func:`lwmnav.data.loader.load_tensor`.

- :class:`WorldModelSamples`: observation, goals, ground truth and counterfactual sequences (LWM).
- :class:`UnlabeledPairs`: (observation, goal) pairs of unlabeled video (labelling, GRPO).
- :class:`ActionSamples`: pairs with the next true actions (BC, NoMaD).
- :class:`LabelSamples`: pairs with their pseudo-label tokens (the LWM policy).
- :class:`VideoFrames`, :class:`PosePairs`: encoder pretraining (masked patches, relative pose).
- :class:`FrameWindows`, :class:`FutureFrames`: DINO-WM windows, NWM future frames.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.utils.data

from lwmnav.actions import ActionTokenizer, increments, to_robot_frame
from lwmnav.config import ConfigError
from lwmnav.data.closed_loop import ClosedLoopPairs
from lwmnav.data.labels import LabelSet
from lwmnav.data.dataset import LabeledTrajectories, NavDataset, UnlabeledTrajectories, WaypointIndex
from lwmnav.data.loader import (FrameContext, ImageConfig, checked_mirror, draw_mirror, future_contacts, intended_waypoints, load_observation,
                                load_tensor, mirror_waypoints)
from lwmnav.data.trajectory import DataError



class SeededDataset(torch.utils.data.Dataset):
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


class WorldModelSamples(SeededDataset):
    """Training samples for a world model on a labeled split (design.md §2).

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
        event_sequence: str = "realised",
        context: FrameContext | None = None,
    ):
        self.context = context
        if event_sequence not in ("realised", "intended"):
            raise ConfigError(f"`event_sequence` must be 'realised' or 'intended'. Got {event_sequence!r}")
        self.event_sequence = event_sequence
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
        obs = load_observation(traj, t, self.image, self.context)
        goals = torch.stack([load_tensor(traj.image_path(t + int(g)), self.image) for g in goal_steps])
        sequences = np.concatenate([wp[None], cf_wp])
        if self.events:
            contact, known = future_contacts(traj, t, self.index.horizon)
            known = known & mask
            if self.event_sequence == "intended":  # the event head's own future, as meant (intended_waypoints)
                sequences = np.concatenate([sequences, intended_waypoints(wp, contact, known)[None]])
        if draw_mirror(rng, self.mirror):
            obs, goals, sequences = obs.flip(-1), goals.flip(-1), mirror_waypoints(sequences)
        event_wp = None
        if self.events and self.event_sequence == "intended":
            sequences, event_wp = sequences[:-1], sequences[-1]
        item = {
            "obs": obs,
            "goal": goals,
            "goal_step": torch.from_numpy(goal_steps.astype(np.int64)),
            "waypoints": torch.from_numpy(sequences.astype(np.float32)),
            "mask": torch.from_numpy(np.concatenate([mask[None], cf_mask])),
        }
        if self.events:
            item["contact"] = torch.from_numpy(contact)
            item["contact_mask"] = torch.from_numpy(known)
            if event_wp is not None:
                item["event_waypoints"] = torch.from_numpy(event_wp.astype(np.float32))
        return item


class UnlabeledPairs(SeededDataset):
    """(observation, goal) image pairs from unlabeled video: goal gap in [gap_min, gap_max]."""

    def __init__(self, trajectories: UnlabeledTrajectories, image: ImageConfig, gap_min: int, gap_max: int, stride: int = 1, seed: int = 0,
                 context: FrameContext | None = None):
        self.context = context  # past frames stacked with the observation (a world model's FrameContext)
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
            "obs": load_observation(traj, t, self.image, self.context),
            "goal": load_tensor(traj.image_path(g), self.image),
            "index": torch.tensor(i),
        }


class ActionSamples(SeededDataset):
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
        obs = load_tensor(traj.image_path(t), self.image)
        goal = load_tensor(traj.image_path(g), self.image)
        if draw_mirror(self.rng(key, stream=1), self.mirror):  # pair() owns stream 0
            obs, goal, wp = obs.flip(-1), goal.flip(-1), mirror_waypoints(wp)
        return {
            "obs": obs,
            "goal": goal,
            "waypoints": torch.from_numpy(wp.astype(np.float32)),
            "increments": torch.from_numpy(increments(wp).astype(np.float32)),
            "mask": torch.from_numpy(mask),
            "gap": torch.tensor(g - t, dtype=torch.int64),
        }


def mirrored_label_tokens(labels: LabelSet) -> np.ndarray:
    """Every label path mirrored (y → −y) and tokenised again with its vocabulary, padded as
    the original: [N, H+2]."""
    tokenizer = ActionTokenizer(labels.centres)
    out = np.full_like(labels.tokens, tokenizer.pad)
    for n, tokens in enumerate(labels.tokens):
        if int(tokens[1]) == tokenizer.end:  # STOP has no path to mirror
            out[n] = tokens
            continue
        encoded = tokenizer.encode(mirror_waypoints(tokenizer.decode(tokens)))
        out[n, : len(encoded)] = encoded
    return out


class LabelSamples(SeededDataset):
    """Policy training items from a labels file: observation, goal, tokens (teacher forcing).

    With ``mirror`` > 0 an item is mirrored left-right with that probability: both images
    flipped and the label path's y negated, then tokenised again with the labels'
    vocabulary (its centres are not symmetric, so the mirrored tokens carry their own
    quantisation error, as every label does).
    """

    def __init__(self, labels: LabelSet, dataset: NavDataset, image: ImageConfig, mirror: float = 0.0, seed: int = 0,
                 context: FrameContext | None = None):
        self.context = context  # past frames stacked with the observation (the policy's FrameContext)
        split = labels.meta.get("split", "train_b")
        video = dataset.unlabeled(split)
        have = {t.name for t in video.trajectories}
        missing = [n for n in labels.names if n not in have]
        if missing:
            raise ConfigError(f"labels name trajectories {missing[:3]} that the dataset's split {split!r} does not have")
        self.labels = labels
        self.video = video
        self.image = image
        self.mirror, self.seed = checked_mirror(mirror), seed
        # Tokenising costs ~0.2 ms a label; every label is drawn many times, so once here.
        self.mirrored_tokens = mirrored_label_tokens(labels) if self.mirror else None

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        n = self.split_key(key)[1]
        ti, t, g = (int(v) for v in self.labels.pairs[n])
        traj = self.video.by_name(self.labels.names[ti])
        obs = load_observation(traj, t, self.image, self.context)
        goal = load_tensor(traj.image_path(g), self.image)
        tokens = self.labels.tokens[n]
        if draw_mirror(self.rng(key), self.mirror):
            obs, goal, tokens = obs.flip(-1), goal.flip(-1), self.mirrored_tokens[n]
        return {"obs": obs, "goal": goal, "tokens": torch.from_numpy(np.ascontiguousarray(tokens))}


class VideoFrames(SeededDataset):
    """Frames of unlabeled videos; with ``pairs``, a second frame of the same video a random
    gap ahead (redrawn every epoch: pretraining has no per-pair label to keep fixed)."""

    def __init__(self, videos: list[UnlabeledTrajectories], image: ImageConfig, pairs: bool, gap_min: int, gap_max: int, stride: int, seed: int):
        self.videos = [v for split in videos for v in split.trajectories]
        self.image, self.pairs, self.gap_min, self.gap_max, self.seed = image, pairs, gap_min, gap_max, seed
        last = gap_min if pairs else 0
        self.entries = np.asarray(
            [(vi, t) for vi, v in enumerate(self.videos) for t in range(0, v.num_frames - last, stride)], dtype=np.int64
        ).reshape(-1, 2)
        if not len(self.entries):
            raise DataError(f"no video with more than {last} frames in splits {[s.split for s in videos]}")

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, key) -> dict:
        rng = self.rng(key)
        i = self.split_key(key)[1]
        vi, t = (int(v) for v in self.entries[i])
        video = self.videos[vi]
        item = {"image": load_tensor(video.image_path(t), self.image), "mask_seed": torch.tensor(int(rng.integers(2**31)))}
        if self.pairs:
            gap = int(rng.integers(self.gap_min, min(self.gap_max, video.num_frames - 1 - t) + 1))
            item["view"] = load_tensor(video.image_path(t + gap), self.image)
        return item


class PosePairs(SeededDataset):
    """(frame, later frame, relative pose) pairs of half A; the gap is redrawn every epoch.

    With ``cross`` > 0 and ``groups`` (each trajectory's frame, :meth:`NavDataset.shared_frame_groups`),
    that share of the pairs takes its second frame from another trajectory in the same frame,
    any keyframe within ``cross_radius_m`` of the first: robots that pass the same place from
    other directions. A trajectory's own later frames are almost always ahead of it; in closed
    loop the goal is as often beside or behind the robot, seen from another heading.

    With ``reverse`` > 0, that share of the pairs is read backwards: the later frame is the
    observation and the earlier one the goal, whose pose is then the first frame's in the later
    frame's robot frame (behind it, for a robot that drove forwards): both directions of a pair.

    With ``closed_loop`` (:class:`~lwmnav.data.closed_loop.ClosedLoopPairs`) and
    ``closed_loop_share`` > 0, that share of the items is one of its pairs instead, drawn at
    random: a state a navigator visited with the goal image it was given (mirroring applies
    to them as to the others).
    """

    def __init__(
        self, trajectories: LabeledTrajectories, image: ImageConfig, gap_min: int, gap_max: int, stride: int, seed: int, mirror: float = 0.0,
        cross: float = 0.0, groups: list[str] | None = None, cross_radius_m: float = 3.0, reverse: float = 0.0,
        closed_loop: ClosedLoopPairs | None = None, closed_loop_share: float = 0.0,
    ):
        self.trajectories, self.image, self.gap_min, self.gap_max, self.seed = trajectories, image, gap_min, gap_max, seed
        self.mirror = checked_mirror(mirror)
        self.entries = np.asarray(
            [(ti, t) for ti, tr in enumerate(trajectories.trajectories) for t in range(0, len(tr) - gap_min, stride)], dtype=np.int64
        ).reshape(-1, 2)
        if not len(self.entries):
            raise DataError(f"split {trajectories.split!r} has no trajectory longer than {gap_min} keyframes")
        if not 0.0 <= cross <= 1.0:
            raise ConfigError(f"the share of cross-trajectory pairs must be in [0, 1]. Got {cross}")
        if cross and (groups is None or len(groups) != len(trajectories.trajectories)):
            raise ConfigError(f"split {trajectories.split!r}: cross-trajectory pairs (data.cross_trajectory) need trajectories "
                              "that share a frame, as a simulator dataset's share their world's; this dataset's trajectories each "
                              "have their own odometry")
        if cross_radius_m <= 0:
            raise ConfigError(f"cross_radius_m must be > 0. Got {cross_radius_m}")
        if not 0.0 <= reverse <= 1.0:
            raise ConfigError(f"the share of reversed pairs must be in [0, 1]. Got {reverse}")
        self.cross, self.cross_radius_m, self.reverse = float(cross), float(cross_radius_m), float(reverse)
        if not 0.0 <= closed_loop_share <= 1.0:
            raise ConfigError(f"the share of closed-loop pairs must be in [0, 1]. Got {closed_loop_share}")
        if closed_loop_share and closed_loop is None:
            raise ConfigError("closed-loop pairs (data.closed_loop_share > 0) need a closed-loop pairs folder (data.closed_loop)")
        self.closed_loop, self.closed_loop_share = closed_loop, float(closed_loop_share)
        # every keyframe of each frame group: positions [N, 2] and (trajectory, keyframe) [N, 2]
        self._group_of: list[str] = list(groups) if cross and groups is not None else []
        self._keyframes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name in sorted(set(self._group_of)):
            members = [ti for ti, g in enumerate(self._group_of) if g == name]
            trajs = [trajectories.trajectories[ti] for ti in members]
            self._keyframes[name] = (np.concatenate([tr.position for tr in trajs]),
                                     np.concatenate([np.stack([np.full(len(tr), ti), np.arange(len(tr))], axis=1) for ti, tr in zip(members, trajs)]))

    def _cross_view(self, rng: np.random.Generator, ti: int, t: int):
        """(trajectory, keyframe) of another trajectory's keyframe near keyframe t, or None."""
        positions, owners = self._keyframes[self._group_of[ti]]
        near = np.flatnonzero((np.linalg.norm(positions - self.trajectories[ti].position[t], axis=1) <= self.cross_radius_m)
                              & (owners[:, 0] != ti))
        if not len(near):
            return None
        oi, g = owners[near[int(rng.integers(len(near)))]]
        return self.trajectories[int(oi)], int(g)

    def __len__(self) -> int:
        return len(self.entries)

    def _dataset_pair(self, rng: np.random.Generator, key) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
        ti, t = (int(v) for v in self.entries[self.split_key(key)[1]])
        traj = self.trajectories[ti]
        g = t + int(rng.integers(self.gap_min, min(self.gap_max, len(traj) - 1 - t) + 1))
        other = self._cross_view(rng, ti, t) if self.cross and rng.random() < self.cross else None
        seen, g = (traj, g) if other is None else other
        first, second = (traj, t), (seen, g)
        if self.reverse and rng.random() < self.reverse:  # drawn only when asked: other runs keep their pairs
            first, second = second, first
        (a, i), (b, j) = first, second
        pose = to_robot_frame(a.position[i], float(a.yaw[i]), b.position[j : j + 1], b.yaw[j : j + 1])[0]
        return load_tensor(a.image_path(i), self.image), load_tensor(b.image_path(j), self.image), pose

    def __getitem__(self, key) -> dict:
        rng = self.rng(key)
        if self.closed_loop_share and rng.random() < self.closed_loop_share:  # drawn only when asked: other runs keep their pairs
            image, view, pose = self.closed_loop.pair(int(rng.integers(len(self.closed_loop))), self.image)
        else:
            image, view, pose = self._dataset_pair(rng, key)
        if draw_mirror(rng, self.mirror):
            image, view, pose = image.flip(-1), view.flip(-1), mirror_waypoints(pose)
        return {
            "image": image,
            "view": view,
            "pose": torch.tensor([pose[0], pose[1], np.cos(pose[2]), np.sin(pose[2])], dtype=torch.float32),
        }


class FrameWindows(SeededDataset):
    """DINO-WM's training windows on a labeled split: ``frames`` [T+1, 3, s, s] (keyframes t…t+T)
    and ``waypoints`` [T, 3] (keyframes t+1…t+T in the robot frame of t), T = ``history``."""

    def __init__(self, trajectories: LabeledTrajectories, image: ImageConfig, history: int, stride: int = 1, seed: int = 0):
        # min_future = history: every window is whole, so every prediction has a true target.
        self.index = WaypointIndex(trajectories, history, stride=stride, min_future=history)
        self.image = image
        self.history = history
        self.seed = seed

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        i = self.split_key(key)[1]
        ti, t = (int(v) for v in self.index.entries[i])
        traj = self.index.trajectories[ti]
        wp, _ = self.index.waypoints(i)
        frames = [load_tensor(traj.image_path(t + k), self.image) for k in range(self.history + 1)]
        return {"frames": torch.stack(frames), "waypoints": torch.from_numpy(wp.astype(np.float32))}


class FutureFrames(SeededDataset):
    """NWM's training pairs on a labeled split: ``obs`` (keyframe t), ``target`` (keyframe t+k),
    ``waypoint`` [3] (keyframe t+k in the robot frame of t) and ``offset`` k, drawn per
    (seed, epoch, index) uniformly in [1, min(horizon, keyframes left)]."""

    def __init__(self, trajectories: LabeledTrajectories, image: ImageConfig, horizon: int, stride: int = 1, seed: int = 0):
        self.index = WaypointIndex(trajectories, horizon, stride=stride, min_future=1)
        self.image = image
        self.seed = seed

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        i = self.split_key(key)[1]
        ti, t = (int(v) for v in self.index.entries[i])
        traj = self.index.trajectories[ti]
        wp, mask = self.index.waypoints(i)
        k = int(self.rng(key).integers(1, int(mask.sum()) + 1))
        return {
            "obs": load_tensor(traj.image_path(t), self.image),
            "target": load_tensor(traj.image_path(t + k), self.image),
            "waypoint": torch.from_numpy(wp[k - 1].astype(np.float32)),
            "offset": torch.tensor(k, dtype=torch.int64),
        }


__all__ = [
    "ActionSamples",
    "FrameWindows",
    "FutureFrames",
    "LabelSamples",
    "PosePairs",
    "SeededDataset",
    "UnlabeledPairs",
    "VideoFrames",
    "WorldModelSamples",
    "mirrored_label_tokens",
]
