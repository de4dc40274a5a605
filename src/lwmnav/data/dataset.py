"""Datasets on disk → splits → samples → torch loaders.

Splits (design.md §1): test 5 %, the rest halved into A (world model / BC training, poses used)
and B (treated as unlabeled video). Half B's poses are not reachable through the training
API: ``NavDataset.labeled("train_b")`` raises, ``NavDataset.unlabeled("train_b")`` gives
image-only trajectories, and evaluation code asks for poses explicitly with
``NavDataset.poses_for_evaluation``.
"""

from __future__ import annotations

import json
import dataclasses
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Generic, Sequence, TypeVar

import numpy as np

from lwmnav.actions import future_waypoints, to_robot_frame
from lwmnav.data.trajectory import (
    DataError,
    DatasetManifest,
    Trajectory,
    list_trajectory_dirs,
    read_manifest,
    read_name_list,
    read_trajectory,
    write_manifest,
    write_name_list,
)
from lwmnav.config import ConfigError, field
from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_write_json
from lwmnav.actions import NUM_CENTRES

SPLITS = ("train_a", "train_b", "test")
SPLIT_FILES = {"train_a": "splits/train_a.txt", "train_b": "splits/train_b.txt", "test": "splits/test.txt"}


class PoseAccessError(LwmnavError, PermissionError):
    """Training code asked for the poses of a split treated as unlabeled video."""


@dataclass
class Splits:
    train_a: list[str]
    train_b: list[str]
    test: list[str]

    @property
    def train(self) -> list[str]:
        return sorted(self.train_a + self.train_b)

    def __getitem__(self, name: str) -> list[str]:
        if name == "train":
            return self.train
        if name not in SPLITS:
            raise KeyError(f"unknown split {name!r}; expected one of {SPLITS + ('train',)}")
        return getattr(self, name)


def halve(names: Sequence[str], seed: int) -> tuple[list[str], list[str]]:
    """Split training names into halves A and B with a fixed seed (A gets the extra one)."""
    names = sorted(names)
    order = np.random.default_rng(seed).permutation(len(names))
    half = (len(names) + 1) // 2
    a = sorted(names[i] for i in order[:half])
    b = sorted(names[i] for i in order[half:])
    return a, b


def make_splits(names: Sequence[str], seed: int = 0, test_fraction: float = 0.05) -> Splits:
    """Fixed-seed three-way split: ``test_fraction`` test, the rest halved into A and B.

    At least one test trajectory whenever there are three or more trajectories.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ConfigError(f"`test_fraction` must be in [0, 1). Got {test_fraction}")
    names = sorted(set(names))
    n = len(names)
    n_test = int(round(test_fraction * n))
    if test_fraction > 0 and n >= 3:
        n_test = max(1, n_test)
    order = np.random.default_rng(seed).permutation(n)
    test = sorted(names[i] for i in order[:n_test])
    a, b = halve([names[i] for i in order[n_test:]], seed + 1)
    return Splits(train_a=a, train_b=b, test=test)


#: What training needs of half A: two trajectories (counterfactual sequences come from another
#: trajectory) and, for the k-means candidates, as many keyframes with a full horizon ahead as
#: there are candidates, at the horizons of the shipped presets (tiny: 16, lwm-s/lwm-b: 63).
MIN_TRAIN_A_TRAJECTORIES = 2
PRESET_HORIZONS = (16, 63)
#: The shortest trajectory that gives one full waypoint sequence at the shortest preset horizon;
#: a shorter one adds no k-means sample and only partial labels.
MIN_TRAINING_KEYFRAMES = min(PRESET_HORIZONS) + 1


def full_horizon_keyframes(lengths: Sequence[int], horizon: int) -> int:
    """Keyframes with ``horizon`` keyframes after them in their trajectory: k-means's samples."""
    return int(sum(max(0, n - horizon) for n in lengths))


def split_sizes(splits: Splits, lengths: dict[str, int]) -> dict:
    """Trajectories per split and half A's full-horizon keyframes at the preset horizons."""
    a = [lengths[n] for n in splits.train_a]
    return {
        "test": len(splits.test), "train_a": len(splits.train_a), "train_b": len(splits.train_b),
        "full_horizon_keyframes": {h: full_horizon_keyframes(a, h) for h in PRESET_HORIZONS},
        "min_train_a": MIN_TRAIN_A_TRAJECTORIES, "min_sequences": NUM_CENTRES,
    }


def split_size_problems(splits: Splits, lengths: dict[str, int]) -> list[str]:
    """What the split is too small for, with the minimum and what to change (empty: large enough)."""
    sizes = split_sizes(splits, lengths)
    out = []
    if sizes["train_a"] < MIN_TRAIN_A_TRAJECTORIES:
        out.append(
            f"half A (train_a) has {sizes['train_a']} trajectory(ies); training needs ≥ {MIN_TRAIN_A_TRAJECTORIES} "
            "(counterfactual sequences come from other trajectories): add trajectories"
        )
    need = sizes["min_sequences"]
    short = {h: c for h, c in sizes["full_horizon_keyframes"].items() if c < need}
    if short:
        counted = ", ".join(f"{c} with a {h}-keyframe future" for h, c in short.items())
        out.append(
            f"half A has too few keyframes for the k-means candidates ({counted}; each horizon H needs ≥ {need} "
            "keyframes with H keyframes after them): add more or longer trajectories, or train with a shorter "
            "horizon (--model.horizon) or fewer candidates"
        )
    if sizes["test"] == 0:
        out.append("the test split is empty: eval wm / eval policy have nothing to score (split with --test-fraction > 0)")
    elif sizes["test"] == 1:
        out.append(
            "the test split has 1 trajectory: ACC3/ACC5 take their distractors from other test trajectories, so eval wm "
            "reports no ACC (it needs ≥ 2 test trajectories: raise --test-fraction)"
        )
    if sizes["train_b"] == 0:
        out.append("half B (train_b) is empty: pseudo-labelling and the LWM policy have no unlabeled video to use")
    return out


def find_gnm_split_dir(root: Path) -> Path | None:
    """``root/data_splits/<name>`` when a dataset ships exactly one GNM split folder."""
    base = Path(root) / "data_splits"
    if not base.is_dir():
        return None
    found = sorted(d for d in base.iterdir() if (d / "train" / "traj_names.txt").is_file())
    if len(found) > 1:
        raise DataError(
            f"{base}: several GNM split folders {[d.name for d in found]}; name one with split_dir=…"
        )
    return found[0] if found else None


T = TypeVar("T")


class SplitView(Generic[T]):
    """The trajectories of one split, by position or by name."""

    def __init__(self, split: str, trajectories: list[T]):
        self.split = split
        self.trajectories = trajectories
        self.names = [t.name for t in trajectories]
        self._index = {n: i for i, n in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.trajectories)

    def __getitem__(self, i: int) -> T:
        return self.trajectories[i]

    def by_name(self, name: str) -> T:
        try:
            return self.trajectories[self._index[name]]
        except KeyError:
            raise KeyError(f"trajectory {name!r} is not in split {self.split!r}") from None


class LabeledTrajectories(SplitView[Trajectory]):
    """Trajectories of one split with their poses (half A, test, or evaluation access)."""


@dataclass(frozen=True)
class UnlabeledTrajectory:
    """A trajectory seen as video: its frames, no poses."""

    name: str
    path: Path
    num_frames: int

    def image_path(self, index: int) -> Path:
        if not 0 <= index < self.num_frames:
            raise IndexError(f"frame {index} outside {self.name} ({self.num_frames} frames)")
        return self.path / f"{index}.jpg"


class UnlabeledTrajectories(SplitView[UnlabeledTrajectory]):
    """Trajectories of one split as video only: frames, no poses."""


class NavDataset:
    """A dataset folder: manifest, trajectories and their three-way split.

    Splits come from, in order: the manifest's split lists; a GNM ``data_splits/<name>``
    folder (its ``test`` list, its ``train`` list halved into A/B with ``split_seed``);
    otherwise a fixed-seed split of all trajectories (``write_splits`` records it).
    """

    def __init__(
        self,
        root: str | Path,
        split_seed: int = 0,
        test_fraction: float = 0.05,
        split_dir: str | Path | None = None,
        metric_waypoint_spacing: float | None = None,
    ):
        self.root = Path(root)
        dirs = list_trajectory_dirs(self.root)
        if not dirs:
            raise DataError(f"{self.root}: no trajectory folders (folders with traj_data.pkl)")
        self._trajectories: dict[str, Trajectory] = {d.name: read_trajectory(d) for d in dirs}
        manifest = read_manifest(self.root)
        if manifest is None:
            manifest = self._infer_manifest(metric_waypoint_spacing)
        elif metric_waypoint_spacing is not None:
            manifest.metric_waypoint_spacing = float(metric_waypoint_spacing)
        self.manifest: DatasetManifest = manifest
        self.splits = self._load_splits(split_seed, test_fraction, split_dir)

    def shared_frame_groups(self) -> dict[str, str] | None:
        """Trajectory name → the name of the frame its poses are in, where several trajectories
        share one: a simulator dataset's trajectories ``wNNNN_tMMMM`` are all in world NNNN's
        frame. None for datasets whose trajectories each have their own odometry (GNM, RECON,
        rosbags), where poses of two trajectories cannot be compared."""
        worlds = self.manifest.extra.get("world_seeds") if self.manifest.source == "sim" else None
        if not isinstance(worlds, dict):
            return None
        groups = {name: name.split("_", 1)[0] for name in self._trajectories}
        return groups if all(g in worlds for g in groups.values()) else None

    def _infer_manifest(self, spacing: float | None) -> DatasetManifest:
        from PIL import Image

        first = next(iter(self._trajectories.values()))
        try:
            with Image.open(first.image_path(0)) as im:
                size = im.size
        except OSError as exc:
            raise DataError(f"{first.image_path(0)}: cannot read the first image to infer the image size ({exc})") from None
        if spacing is None:
            steps = np.concatenate(
                [np.linalg.norm(np.diff(t.position, axis=0), axis=1) for t in self._trajectories.values() if len(t) > 1]
                or [np.ones(1)]
            )
            # Without a manifest the spacing is unknown; the median keyframe step is the
            # quantity GNM's `metric_waypoint_spacing` records.
            spacing = float(np.median(steps[steps > 0])) if (steps > 0).any() else 1.0
        return DatasetManifest(
            name=self.root.name,
            source="gnm",
            metric_waypoint_spacing=spacing,
            image_size=(int(size[0]), int(size[1])),
            keyframe_spacing_m=None,
        )

    def _load_splits(self, seed: int, test_fraction: float, split_dir: str | Path | None) -> Splits:
        names = set(self._trajectories)

        def checked(listing: list[str], source: Path) -> list[str]:
            missing = [n for n in listing if n not in names]
            if missing:
                raise DataError(
                    f"{source}: {len(missing)} trajectory name(s) not found in {self.root}, e.g. {missing[:3]}"
                )
            return sorted(listing)

        if all(s in self.manifest.splits for s in SPLITS):
            lists = {s: checked(read_name_list(self.root / self.manifest.splits[s]), self.root / self.manifest.splits[s]) for s in SPLITS}
            return Splits(**lists)
        gnm_dir = Path(split_dir) if split_dir is not None else find_gnm_split_dir(self.root)
        if gnm_dir is not None:
            train_file = gnm_dir / "train" / "traj_names.txt"
            test_file = gnm_dir / "test" / "traj_names.txt"
            if not train_file.is_file():
                raise DataError(f"{train_file}: missing (a GNM split folder has train/traj_names.txt)")
            train = checked(read_name_list(train_file), train_file)
            test = checked(read_name_list(test_file), test_file) if test_file.is_file() else []
            a, b = halve(train, seed + 1)
            return Splits(train_a=a, train_b=b, test=test)
        return make_splits(sorted(names), seed, test_fraction)

    def write_splits(self, seed: int | None = None) -> None:
        """Record the current splits and manifest in the dataset folder."""
        for split in SPLITS:
            write_name_list(self.root / SPLIT_FILES[split], self.splits[split])
        self.manifest.splits = dict(SPLIT_FILES)
        if seed is not None:
            self.manifest.split_seed = seed
        write_manifest(self.root, self.manifest)

    @property
    def names(self) -> list[str]:
        return sorted(self._trajectories)

    def split_sizes(self) -> dict:
        return split_sizes(self.splits, {n: len(t) for n, t in self._trajectories.items()})

    def split_size_problems(self) -> list[str]:
        """What this dataset's split is too small for (see :func:`split_size_problems`)."""
        return split_size_problems(self.splits, {n: len(t) for n, t in self._trajectories.items()})

    def labeled(self, split: str) -> LabeledTrajectories:
        """Trajectories with poses, for training on half A or for test-time metrics."""
        if split == "train_b":
            raise PoseAccessError(
                "half B (train_b) is unlabeled video: training code may not read its poses. "
                "Use unlabeled('train_b') for its frames; evaluation code uses poses_for_evaluation('train_b')."
            )
        if split == "train":
            raise PoseAccessError("'train' includes half B; ask for labeled('train_a')")
        return LabeledTrajectories(split, [self._trajectories[n] for n in self.splits[split]])

    def unlabeled(self, split: str) -> UnlabeledTrajectories:
        return UnlabeledTrajectories(
            split, [UnlabeledTrajectory(n, self._trajectories[n].path, len(self._trajectories[n])) for n in self.splits[split]]
        )

    def poses_for_evaluation(self, split: str) -> LabeledTrajectories:
        """Poses of any split, half B included: only evaluation code may call this."""
        return LabeledTrajectories(split, [self._trajectories[n] for n in self.splits[split]])


# ---------------------------------------------------------------------------------------
# Samples


class WaypointIndex:
    """Every (trajectory, keyframe) of a labeled split that has a future, and its waypoints."""

    def __init__(self, trajectories: LabeledTrajectories, horizon: int, stride: int = 1, min_future: int = 1):
        if horizon < 1:
            raise ValueError(f"`horizon` must be ≥ 1. Got {horizon}")
        self.trajectories = trajectories
        self.horizon = horizon
        entries = [
            (ti, t)
            for ti, traj in enumerate(trajectories.trajectories)
            for t in range(0, len(traj) - min_future, stride)
        ]
        if not entries:
            raise DataError(
                f"split {trajectories.split!r} has no keyframe with {min_future} future keyframe(s) "
                f"({len(trajectories)} trajectories)"
            )
        self.entries = np.asarray(entries, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.entries)

    def waypoints(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        ti, t = self.entries[i]
        traj = self.trajectories[int(ti)]
        return future_waypoints(traj.position, traj.yaw, int(t), self.horizon)

    def all_waypoints(self, full_only: bool = True) -> np.ndarray:
        """Stacked waypoint sequences [N, H, 3] (only fully valid ones by default), for k-means."""
        out = []
        for i in range(len(self)):
            wp, mask = self.waypoints(i)
            if not full_only or mask.all():
                out.append(wp)
        if not out:
            raise DataError(
                f"split {self.trajectories.split!r} has no trajectory longer than the horizon ({self.horizon} keyframes), "
                "so no keyframe has a full waypoint sequence: add longer trajectories or train with a shorter horizon "
                "(--model.horizon)"
            )
        return np.stack(out)

    def counterfactuals(self, rng: np.random.Generator, exclude_traj: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """``count`` waypoint sequences from trajectories other than ``exclude_traj``."""
        others = np.flatnonzero(self.entries[:, 0] != exclude_traj)
        if count and not len(others):
            raise DataError(f"split {self.trajectories.split!r} needs ≥ 2 trajectories for counterfactual sequences")
        picks = rng.choice(others, size=count, replace=len(others) < count) if count else []
        wps, masks = zip(*(self.waypoints(int(i)) for i in picks)) if count else ((), ())
        return (
            np.stack(wps) if count else np.zeros((0, self.horizon, 3)),
            np.stack(masks) if count else np.zeros((0, self.horizon), dtype=bool),
        )


@dataclass
class SplitConfig:
    """`lwmnav data split`: the fixed-seed three-way split of a dataset."""

    dataset: str = field("", help="dataset folder")
    seed: int = field(0, help="seed of the split")
    test_fraction: float = field(0.05, help="fraction of trajectories held out for testing")

    def __post_init__(self) -> None:
        if not self.dataset:
            raise ConfigError("`dataset` must name a dataset folder. Got ''")
        if not 0.0 <= self.test_fraction < 1.0:
            raise ConfigError(f"`test_fraction` must be in [0, 1). Got {self.test_fraction}")


@dataclass
class EvalSamplesConfig:
    """`lwmnav data samples`: the standard test sample list every model is scored on (design.md §3)."""

    dataset: str = field("", help="dataset folder")
    out: str = field("", help="output JSON file (default: DATASET/eval_samples_{split}_h{horizon}.json, the list eval reads)")
    split: str = field("test", help="split to draw from (test, train_a, train_b)")
    horizon: int = field(63, help="waypoint horizon H = K-1")
    stride: int = field(5, help="observation keyframes every `stride` keyframes")
    gap_min: int = field(5, help="smallest goal gap in keyframes")
    gap_max: int = field(40, help="largest goal gap in keyframes (≤ horizon)")
    distractors: int = field(4, help="sequences from other trajectories per sample (ACC3 uses 2, ACC5 4)")
    seed: int = field(0, help="seed of the goal gaps and distractors")

    def __post_init__(self) -> None:
        if not self.dataset:
            raise ConfigError("`dataset` must name a dataset folder. Got ''")
        if self.split not in SPLITS:
            raise ConfigError(f"`split` must be one of {list(SPLITS)}. Got {self.split!r}")
        if self.stride < 1:
            raise ConfigError(f"`stride` must be ≥ 1. Got {self.stride}")
        if not 1 <= self.gap_min <= self.gap_max <= self.horizon:
            raise ConfigError(
                f"`gap_min`/`gap_max` must satisfy 1 ≤ gap_min ≤ gap_max ≤ horizon ({self.horizon}). "
                f"Got {self.gap_min}, {self.gap_max}"
            )


@dataclass
class EvalSample:
    """One standard test sample: observation keyframe, goal keyframe, fixed distractors."""

    traj: str
    t: int
    goal: int
    distractors: list[tuple[str, int]] = dataclasses.field(default_factory=list)
    shuffled_goal: int = -1  # index of the sample whose goal image the shuffled-goal control uses

    @property
    def gap(self) -> int:
        return self.goal - self.t


def make_eval_samples(
    trajectories: LabeledTrajectories,
    horizon: int,
    stride: int,
    gap_min: int,
    gap_max: int,
    seed: int,
    num_distractors: int = 4,
) -> list[EvalSample]:
    """design.md §3 test samples: every trajectory, observations on a fixed stride, one goal each
    at a fixed-seed gap in [gap_min, gap_max] (≤ horizon), plus fixed distractor sequences
    from other trajectories (ACC3 uses the first 2, ACC5 all 4)."""
    if not 1 <= gap_min <= gap_max <= horizon:
        # eval wm makes its list here from the user's gap_min/gap_max and the run's horizon
        raise ConfigError(f"`gap_min`/`gap_max` must satisfy 1 ≤ gap_min ≤ gap_max ≤ horizon ({horizon}). Got {gap_min}, {gap_max}")
    rng = np.random.default_rng(seed)
    samples: list[EvalSample] = []
    pool = [(ti, t) for ti, tr in enumerate(trajectories.trajectories) for t in range(len(tr) - 1)]
    for ti, traj in enumerate(trajectories.trajectories):
        others = [p for p in pool if p[0] != ti]
        for t in range(0, len(traj) - gap_min, stride):
            hi = min(gap_max, len(traj) - 1 - t)
            gap = int(rng.integers(gap_min, hi + 1))
            distractors = []
            if others and num_distractors:
                for k in rng.choice(len(others), size=num_distractors, replace=len(others) < num_distractors):
                    oti, ot = others[int(k)]
                    distractors.append((trajectories.names[oti], int(ot)))
            samples.append(EvalSample(traj.name, t, t + gap, distractors))
    if not samples:
        raise DataError(f"split {trajectories.split!r} has no trajectory with more than {gap_min} keyframes")
    # Shuffled-goal partner: a fixed-seed derangement (a cycle through a random order).
    order = rng.permutation(len(samples))
    for k, i in enumerate(order):
        samples[i].shuffled_goal = int(order[(k + 1) % len(order)])
    return samples


def eval_samples_path(dataset_dir: Path, split: str, horizon: int) -> Path:
    """Where a dataset's standard sample list for ``split`` and ``horizon`` lives: one file per
    split and horizon, so scoring another split never reuses the test split's list."""
    return Path(dataset_dir) / f"eval_samples_{split}_h{horizon}.json"


def legacy_eval_samples_path(dataset_dir: Path, horizon: int) -> Path:
    """The test split's list as lwmnav named it before lists were keyed by split."""
    return Path(dataset_dir) / f"eval_samples_h{horizon}.json"


def find_eval_samples(dataset_dir: Path, split: str, horizon: int) -> Path | None:
    """The existing standard sample list of ``split`` and ``horizon`` (the older test-split name too), or None."""
    path = eval_samples_path(dataset_dir, split, horizon)
    if path.is_file():
        return path
    legacy = legacy_eval_samples_path(dataset_dir, horizon)
    if split == "test" and legacy.is_file():
        return legacy
    return None


def samples_split(meta: dict) -> str | None:
    """The split a sample list was drawn from, as its meta records it (eval's or `data samples`' form)."""
    split = meta.get("split", meta.get("config", {}).get("split") if isinstance(meta.get("config"), dict) else None)
    return split if isinstance(split, str) else None


def check_samples_for_split(path: Path, samples: list[EvalSample], meta: dict, trajectories: SplitView) -> None:
    """DataError unless every trajectory a sample list names is in ``trajectories``' split."""
    made_for = samples_split(meta)
    names = set(trajectories.names)
    foreign = sorted({s.traj for s in samples if s.traj not in names} | {d[0] for s in samples for d in s.distractors if d[0] not in names})
    if (made_for is not None and made_for != trajectories.split) or foreign:
        what = f"was drawn from split {made_for!r}" if made_for else "names trajectories"
        raise DataError(
            f"{path}: the sample list {what} and cannot score split {trajectories.split!r}"
            + (f" ({len(foreign)} of its trajectories are not in that split, e.g. {foreign[:3]})" if foreign else "")
            + f"; give --samples a list of that split, or leave --samples out to use the dataset's "
            f"eval_samples_{trajectories.split}_h{{H}}.json"
        )


def write_eval_samples(path: Path, samples: list[EvalSample], meta: dict) -> None:
    atomic_write_json(Path(path), {"meta": meta, "samples": [asdict(s) for s in samples]})


def read_eval_samples(path: Path) -> tuple[list[EvalSample], dict]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        samples = [
            EvalSample(s["traj"], int(s["t"]), int(s["goal"]), [tuple(d) for d in s["distractors"]], int(s["shuffled_goal"]))
            for s in data["samples"]
        ]
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such sample list") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: not a valid sample list ({type(exc).__name__}: {exc})") from None
    if not samples:
        raise DataError(f"{path}: the sample list has no samples; delete it, or write it again with `lwmnav data samples`")
    return samples, data.get("meta", {})


def goal_pose_in_robot_frame(traj: Trajectory, t: int, goal: int) -> np.ndarray:
    """The goal keyframe's pose (x, y, θ) in the robot frame of keyframe t."""
    return to_robot_frame(traj.position[t], float(traj.yaw[t]), traj.position[goal : goal + 1], traj.yaw[goal : goal + 1])[0]
