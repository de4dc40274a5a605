"""The GNM trajectory layout, the dataset manifest, keyframe resampling and validation.

A trajectory is a folder with ``0.jpg … T-1.jpg`` and ``traj_data.pkl`` (a pickled dict with
``position`` [T, 2] in metres, world frame, and ``yaw`` [T] in radians): the layout of GNM,
NoMaD and NWM, so their prepared datasets load unchanged. An optional ``collision`` [T] bool
marks keyframe t when the robot touched an obstacle since keyframe t−1 (SPEC §9); the
GNM and NoMaD readers take only the keys they know, so files with it still load there. A
dataset is a folder of trajectory folders plus ``lwmnav_dataset.yaml`` (optional for GNM
datasets).

Over 600 lines because the on-disk format, its safe reading (a restricted unpickler) and
``data check``'s validation of it describe one thing and change together when the format does.
"""

from __future__ import annotations

import _compat_pickle
import dataclasses
import importlib
import io
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import yaml
from PIL import Image

from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_directory, atomic_write_text

MANIFEST_NAME = "lwmnav_dataset.yaml"
TRAJ_DATA_NAME = "traj_data.pkl"
COLLISION_KEY = "collision"


class DataError(LwmnavError, ValueError):
    """A dataset file is missing or malformed; the message names the file and the field."""


@dataclass
class DatasetManifest:
    """What a dataset is: recorded beside its trajectories as ``lwmnav_dataset.yaml``."""

    name: str
    source: str
    metric_waypoint_spacing: float
    image_size: tuple[int, int]
    keyframe_spacing_m: float | None = 0.2
    camera: dict[str, Any] = dataclasses.field(default_factory=dict)
    splits: dict[str, str] = dataclasses.field(default_factory=dict)
    split_seed: int | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    version: int = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.metric_waypoint_spacing, (int, float)) and self.metric_waypoint_spacing > 0):
            raise DataError(
                f"{MANIFEST_NAME}: `metric_waypoint_spacing` must be a positive number of metres. "
                f"Got {self.metric_waypoint_spacing!r}"
            )
        size = tuple(self.image_size) if isinstance(self.image_size, (list, tuple)) else ()
        if len(size) != 2 or not all(isinstance(s, int) and s > 0 for s in size):
            raise DataError(
                f"{MANIFEST_NAME}: `image_size` must be [width, height] in pixels. Got {self.image_size!r}"
            )
        self.image_size = (int(size[0]), int(size[1]))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["image_size"] = list(self.image_size)
        return d


def write_manifest(dataset_dir: Path, manifest: DatasetManifest) -> Path:
    path = Path(dataset_dir) / MANIFEST_NAME
    atomic_write_text(path, yaml.safe_dump(manifest.to_dict(), sort_keys=False))
    return path


def read_manifest(dataset_dir: Path) -> DatasetManifest | None:
    """The dataset's manifest, or None when it has none (a plain GNM dataset)."""
    path = Path(dataset_dir) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise DataError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a mapping of manifest fields, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(DatasetManifest)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise DataError(f"{path}: unknown field(s) {unknown}; known: {sorted(known)}")
    for required in ("name", "source", "metric_waypoint_spacing", "image_size"):
        if required not in data:
            raise DataError(f"{path}: missing field `{required}`")
    try:
        return DatasetManifest(**data)
    except DataError as exc:
        raise DataError(f"{path}: {str(exc).split(': ', 1)[-1]}") from None


# The globals a GNM ``traj_data.pkl`` needs: numpy arrays, dtypes and scalars as numpy 1.x
# (``numpy.core``) and 2.x (``numpy._core``) pickle them, protocol 5's buffer form, and what
# protocols 0–2 use for bytes and the few builtin containers without an opcode of their own.
# Anything else in such a file is not data, and unpickling it could run code.
SAFE_PICKLE_GLOBALS = frozenset(
    {
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy._core.numeric", "_frombuffer"),
        ("_codecs", "encode"),
        ("builtins", "set"),
        ("builtins", "frozenset"),
        ("builtins", "complex"),
        ("builtins", "bytearray"),
        ("collections", "OrderedDict"),
    }
)


class RefusedGlobal(pickle.UnpicklingError):
    """A pickle asked for a global outside :data:`SAFE_PICKLE_GLOBALS`."""

    def __init__(self, qualified: str):
        super().__init__(qualified)
        self.qualified = qualified


class TrajDataUnpickler(pickle.Unpickler):
    """Unpickles plain data and numpy arrays only: a refused global raises :class:`RefusedGlobal`."""

    def find_class(self, module: str, name: str) -> Any:
        # Protocols 0–2 name Python 2's modules (``__builtin__.set``), as pickle's own find_class maps.
        if (module, name) in _compat_pickle.NAME_MAPPING:
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        canonical = "numpy._core" + module[len("numpy.core") :] if module.startswith("numpy.core") else module
        if (canonical, name) not in SAFE_PICKLE_GLOBALS:
            raise RefusedGlobal(f"{module}.{name}")
        if canonical.startswith("numpy._core"):
            # numpy 1.x has no numpy._core (before 1.26) and 2.x warns on numpy.core: take what exists.
            try:
                mod = importlib.import_module(canonical)
            except ImportError:
                mod = importlib.import_module("numpy.core" + canonical[len("numpy._core") :])
            return getattr(mod, name)
        return getattr(importlib.import_module(canonical), name)


def load_pickled_data(path: Path) -> Any:
    """A pickle of plain data and numpy arrays; DataError naming ``path`` for anything else.

    Datasets come from the internet, and ``pickle.load`` would run whatever a crafted file
    asks for; this reader refuses every global but the numpy ones a GNM file needs.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return TrajDataUnpickler(fh).load()
    except RefusedGlobal as exc:
        raise DataError(
            f"{path}: refused to unpickle the global `{exc.qualified}`: a trajectory file may hold only dicts, lists, "
            f"numbers and numpy arrays (a file that needs more is not GNM data, and loading it could run code)"
        ) from None
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is the same user error
        raise DataError(f"{path}: cannot be unpickled ({type(exc).__name__}: {exc})") from None


@dataclass
class Trajectory:
    """Poses of one trajectory; images are read on demand (``image_path``)."""

    name: str
    path: Path
    position: np.ndarray  # [T, 2] float64, metres, world frame
    yaw: np.ndarray  # [T] float64, radians
    collision: np.ndarray | None = None  # [T] bool: in contact at or just before the keyframe; None: not recorded

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def image_path(self, index: int) -> Path:
        return self.path / f"{index}.jpg"

    def path_length(self) -> float:
        return float(np.linalg.norm(np.diff(self.position, axis=0), axis=1).sum()) if len(self) > 1 else 0.0


def read_traj_data(traj_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read and check ``traj_data.pkl``: (position [T, 2], yaw [T]) as float64."""
    position, yaw, _ = read_traj_fields(traj_dir)
    return position, yaw


def checked_collision(value: Any, length: int, where: str) -> np.ndarray:
    """A ``collision`` field as bool [T]; DataError naming ``where`` unless it is T booleans or 0/1 values."""
    try:
        flags = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where}: '{COLLISION_KEY}' is not an array ({exc})") from None
    if flags.ndim == 2 and 1 in flags.shape:
        flags = flags.reshape(-1)
    if flags.ndim != 1 or flags.shape[0] != length:
        raise DataError(f"{where}: '{COLLISION_KEY}' must have shape [T] = [{length}] (one flag per keyframe), got {list(flags.shape)}")
    if flags.dtype == np.bool_:
        return flags.astype(bool)
    if flags.dtype.kind not in "iuf":
        raise DataError(f"{where}: '{COLLISION_KEY}' must hold booleans or 0/1 values, got dtype {flags.dtype}")
    bad = np.flatnonzero((flags != 0) & (flags != 1))
    if bad.size:
        raise DataError(
            f"{where}: '{COLLISION_KEY}' must hold booleans or 0/1 values; keyframe {int(bad[0])} has {flags[bad[0]]!r}"
        )
    return flags == 1


def read_traj_fields(traj_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Read and check ``traj_data.pkl``: (position [T, 2], yaw [T], collision [T] bool or None)."""
    path = Path(traj_dir) / TRAJ_DATA_NAME
    if not path.is_file():
        raise DataError(f"{path}: missing (every trajectory folder needs {TRAJ_DATA_NAME})")
    data = load_pickled_data(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a dict with keys 'position' and 'yaw', got {type(data).__name__}")
    for key in ("position", "yaw"):
        if key not in data:
            raise DataError(f"{path}: missing key '{key}' (keys present: {sorted(map(str, data))})")
    try:
        position = np.asarray(data["position"], dtype=np.float64)
        yaw = np.asarray(data["yaw"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{path}: 'position'/'yaw' are not numeric arrays ({exc})") from None
    if position.ndim != 2 or position.shape[1] < 2:
        raise DataError(f"{path}: 'position' must have shape [T, 2], got {list(position.shape)}")
    # Some GNM converters store [T, 3]; only x, y are used.
    position = position[:, :2]
    yaw = yaw.reshape(-1) if yaw.ndim == 2 and 1 in yaw.shape else yaw
    if yaw.ndim != 1:
        raise DataError(f"{path}: 'yaw' must have shape [T], got {list(yaw.shape)}")
    if yaw.shape[0] != position.shape[0]:
        raise DataError(
            f"{path}: 'position' has {position.shape[0]} rows but 'yaw' has {yaw.shape[0]}; they must match"
        )
    if position.shape[0] == 0:
        raise DataError(f"{path}: empty trajectory ('position' has 0 rows)")
    if not np.isfinite(position).all():
        bad = int(np.flatnonzero(~np.isfinite(position).all(axis=1))[0])
        raise DataError(f"{path}: 'position' has a non-finite value (NaN/inf) at keyframe {bad}")
    if not np.isfinite(yaw).all():
        bad = int(np.flatnonzero(~np.isfinite(yaw))[0])
        raise DataError(f"{path}: 'yaw' has a non-finite value (NaN/inf) at keyframe {bad}")
    collision = None
    if data.get(COLLISION_KEY) is not None:
        collision = checked_collision(data[COLLISION_KEY], position.shape[0], str(path))
    return position, yaw, collision


def read_trajectory(traj_dir: Path) -> Trajectory:
    traj_dir = Path(traj_dir)
    position, yaw, collision = read_traj_fields(traj_dir)
    return Trajectory(name=traj_dir.name, path=traj_dir, position=position, yaw=yaw, collision=collision)


def fold_contact(collision: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Contact flags of the kept samples ``keep`` (sorted indices into ``collision``).

    A kept sample is in contact when any sample since the previous kept one was, so a bump
    between two keyframes is not lost when the samples in between are dropped. The first
    kept sample has its own flag: what came before it is not part of the trajectory.
    """
    flags = np.asarray(collision, dtype=bool)
    keep = np.asarray(keep, dtype=np.int64)
    out = flags[keep].copy()
    if len(keep) > 1:
        counts = np.concatenate([[0], np.cumsum(flags)])
        out[1:] = counts[keep[1:] + 1] > counts[keep[:-1] + 1]
    return out


def encode_jpeg(image: np.ndarray, quality: int = 95) -> bytes:
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise DataError(f"images must be uint8 [H, W, 3]; got {image.dtype} {list(image.shape)}")
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def write_trajectory(
    traj_dir: Path,
    images: Iterable[np.ndarray | bytes],
    position: np.ndarray,
    yaw: np.ndarray,
    jpeg_quality: int = 95,
    collision: np.ndarray | None = None,
) -> Trajectory:
    """Write one trajectory in the GNM layout, atomically (the folder appears complete or not at all).

    ``images`` are uint8 [H, W, 3] arrays or already-encoded JPEG bytes. ``collision`` (bool
    [T]) is written as the file's ``collision`` key only when given.
    """
    traj_dir = Path(traj_dir)
    position = np.asarray(position, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    if position.ndim != 2 or position.shape[1] != 2 or yaw.shape != (position.shape[0],):
        raise DataError(
            f"{traj_dir}: position must be [T, 2] and yaw [T]; got {list(position.shape)} and {list(yaw.shape)}"
        )
    if position.shape[0] == 0:
        raise DataError(f"{traj_dir}: refusing to write an empty trajectory")
    fields: dict[str, np.ndarray] = {"position": position, "yaw": yaw}
    if collision is not None:
        collision = fields[COLLISION_KEY] = checked_collision(collision, position.shape[0], str(traj_dir))
    with atomic_directory(traj_dir) as tmp:
        count = 0
        for i, img in enumerate(images):
            data = img if isinstance(img, (bytes, bytearray)) else encode_jpeg(img, jpeg_quality)
            (tmp / f"{i}.jpg").write_bytes(data)
            count += 1
        if count != position.shape[0]:
            raise DataError(f"{traj_dir}: {count} images for {position.shape[0]} poses; they must match")
        with (tmp / TRAJ_DATA_NAME).open("wb") as fh:
            pickle.dump(fields, fh)
    return Trajectory(name=traj_dir.name, path=traj_dir, position=position, yaw=yaw, collision=collision)


def is_trajectory_dir(path: Path) -> bool:
    return path.is_dir() and (path / TRAJ_DATA_NAME).exists() and not path.name.startswith(".")


def looks_like_trajectory_dir(path: Path) -> bool:
    """A visible folder with a traj_data.pkl or frames: a trajectory, or one that lost its poses."""
    return (
        path.is_dir()
        and not path.name.startswith(".")
        and path.name not in ("splits", "data_splits")
        and ((path / TRAJ_DATA_NAME).exists() or any(path.glob("*.jpg")))
    )


def list_trajectory_dirs(dataset_dir: Path) -> list[Path]:
    """Trajectory folders of a dataset, sorted by name (hidden temp folders excluded).

    A folder of frames without traj_data.pkl is refused rather than skipped: `data check`
    reports it as an error, and training on the rest would quietly lose its data.
    """
    dataset_dir = Path(dataset_dir)
    if not dataset_dir.is_dir():
        raise DataError(f"{dataset_dir}: dataset folder does not exist")
    folders = sorted(p for p in dataset_dir.iterdir() if looks_like_trajectory_dir(p))
    incomplete = [p for p in folders if not (p / TRAJ_DATA_NAME).exists()]
    if incomplete:
        raise DataError(
            f"{incomplete[0] / TRAJ_DATA_NAME}: missing, though the folder holds frames"
            + (f" (and {len(incomplete) - 1} more such folder(s))" if len(incomplete) > 1 else "")
            + f"; every trajectory folder needs its {TRAJ_DATA_NAME}: restore it, or move the folder out of {dataset_dir}"
        )
    return folders


def keyframe_indices(position: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices of raw samples kept as keyframes: a new one after ≥ ``spacing_m`` of travel.

    Travel is path length along the raw samples since the previous keyframe, so a robot that
    turns in place or stands still produces no new keyframes.
    """
    if spacing_m <= 0:
        raise ValueError(f"`keyframe_spacing_m` must be > 0. Got {spacing_m}")
    position = np.asarray(position, dtype=np.float64)
    if len(position) == 0:
        return np.zeros(0, dtype=np.int64)
    step = np.linalg.norm(np.diff(position[:, :2], axis=0), axis=1)
    keep = [0]
    travelled = 0.0
    for i, d in enumerate(step, start=1):
        travelled += d
        if travelled >= spacing_m - 1e-9:  # float sums of exact steps land a hair short
            keep.append(i)
            travelled = 0.0
    return np.asarray(keep, dtype=np.int64)


# ---------------------------------------------------------------------------------------
# Validation (`lwmnav data check`)


@dataclass
class Problem:
    path: str
    message: str
    severity: str = "error"  # "error" or "warning"

    def __str__(self) -> str:
        return f"[{self.severity}] {self.path}: {self.message}"


@dataclass
class CheckReport:
    dataset: str
    problems: list[Problem]
    trajectories: int
    keyframes: int
    path_length_m: float
    spacing: dict[str, float]
    collision_trajectories: int = 0  # trajectories whose traj_data.pkl has a `collision` field
    contact_keyframes: int = 0  # keyframes flagged as in contact, over those trajectories
    training: dict[str, Any] = dataclasses.field(default_factory=dict)  # split sizes (dataset.split_sizes); {} when not measured

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    def summary(self) -> str:
        lines = [
            f"dataset      {self.dataset}",
            f"trajectories {self.trajectories}",
            f"keyframes    {self.keyframes}",
            f"path length  {self.path_length_m:.1f} m",
        ]
        if self.spacing:
            s = self.spacing
            lines.append(
                f"spacing      median {s['median']:.3f} m, mean {s['mean']:.3f} m, "
                f"p5 {s['p5']:.3f} m, p95 {s['p95']:.3f} m, max {s['max']:.3f} m"
            )
        lines.append(
            f"collision    field in {self.collision_trajectories} of {self.trajectories} trajectories, "
            f"{self.contact_keyframes} contact keyframe(s)"
        )
        if self.training:
            t = self.training
            full = ", ".join(f"{c} with a full {h}-keyframe future" for h, c in t["full_horizon_keyframes"].items())
            lines.append(
                f"training     test {t['test']}, half A {t['train_a']}, half B {t['train_b']} trajectories; half A: {full} "
                f"(training needs ≥ {t['min_train_a']} trajectories and ≥ {t['min_sequences']} such keyframes)"
            )
        n_err = len(self.errors)
        n_warn = len(self.problems) - n_err
        lines.append(f"problems     {n_err} error(s), {n_warn} warning(s)")
        return "\n".join(lines)


#: Image modes the loader converts to RGB, and what the conversion costs the model.
IMAGE_MODE_NOTES = {
    "L": "grayscale: the model sees three equal channels",
    "LA": "grayscale with alpha: the model sees three equal channels",
    "1": "black and white: the model sees three equal channels",
    "P": "palette colours: converted to RGB",
    "RGBA": "RGBA: the alpha channel is dropped",
    "CMYK": "CMYK: PIL's conversion to RGB only approximates the colours",
    "YCbCr": "YCbCr: converted to RGB",
}


def _numbered_images(traj_dir: Path) -> list[int]:
    return sorted(int(p.stem) for p in Path(traj_dir).glob("*.jpg") if p.stem.isdigit())


def check_trajectory(
    traj_dir: Path, max_jump_m: float, verify_images: bool = True
) -> tuple[list[Problem], Trajectory | None, dict[tuple[int, int], int]]:
    """Problems of one trajectory folder, its trajectory (None when its poses do not load) and
    how many frames have each (width, height) (empty without ``verify_images``).

    Every check runs whatever the others find: a pose error does not hide a missing image.
    """
    traj_dir = Path(traj_dir)
    problems: list[Problem] = []
    traj = None
    try:
        traj = read_trajectory(traj_dir)
    except DataError as exc:
        path, _, rest = str(exc).partition(": ")
        problems.append(Problem(path, rest))
    present = _numbered_images(traj_dir)
    if traj is not None:
        n, why = len(traj), f"traj_data.pkl has {len(traj)} keyframes"
    else:
        # Without poses the frame count is unknown; the numbering must still be 0 … last.
        n, why = (present[-1] + 1 if present else 0), f"images 0 … {present[-1] if present else 0} are numbered"
    sizes: dict[tuple[int, int], int] = {}
    modes: dict[str, list[Path]] = {}
    for i in range(n):
        img_path = traj_dir / f"{i}.jpg"
        if not img_path.is_file():
            problems.append(Problem(str(img_path), f"missing image ({why})"))
            continue
        if verify_images:
            try:
                with Image.open(img_path) as im:
                    im.load()
                    sizes[im.size] = sizes.get(im.size, 0) + 1
                    modes.setdefault(im.mode, []).append(img_path)
            except Exception as exc:  # noqa: BLE001
                problems.append(Problem(str(img_path), f"unreadable image ({type(exc).__name__}: {exc})"))
    for mode, paths in sorted(modes.items()):
        if mode != "RGB":
            note = IMAGE_MODE_NOTES.get(mode, f"mode {mode}: converted to RGB")
            problems.append(
                Problem(str(paths[0]), f"{len(paths)} of {n} frame(s) of {traj_dir.name} are not RGB ({note}); "
                        "convert them to RGB JPEGs if that is not intended", "warning")
            )
    if len(sizes) > 1:
        listed = ", ".join(f"{w}x{h} ({c})" for (w, h), c in sorted(sizes.items(), key=lambda kv: -kv[1]))
        problems.append(
            Problem(str(traj_dir), f"frames have {len(sizes)} sizes: {listed}; the loader resizes each to the model's input, "
                    "so the odd ones are distorted", "warning")
        )
    if traj is not None:
        extra = traj.image_path(n)
        if extra.exists():
            problems.append(
                Problem(str(extra), f"more images than poses (traj_data.pkl has {n}); extra images are ignored", "warning")
            )
        if n > 1:
            jumps = np.linalg.norm(np.diff(traj.position, axis=0), axis=1)
            for i in np.flatnonzero(jumps > max_jump_m)[:5]:
                problems.append(
                    Problem(
                        str(traj_dir / TRAJ_DATA_NAME),
                        f"'position' jumps {jumps[i]:.2f} m between keyframes {i} and {i + 1} (limit {max_jump_m:.2f} m)",
                    )
                )
        if n < 2:
            problems.append(Problem(str(traj_dir / TRAJ_DATA_NAME), f"only {n} keyframe(s); no sample can be drawn", "warning"))
    return problems, traj, sizes


def _size_problems(dataset_dir: Path, manifest: DatasetManifest | None, sizes: dict[str, dict[tuple[int, int], int]]) -> list[Problem]:
    """Frames whose size differs from the manifest's ``image_size``, or, without one, from the other trajectories'."""
    main_size = {name: max(s.items(), key=lambda kv: kv[1])[0] for name, s in sizes.items() if s}
    if not main_size:
        return []
    if manifest is not None:
        expected = tuple(manifest.image_size)
        off = sorted(name for name, size in main_size.items() if size != expected)
        if not off:
            return []
        found = sorted({main_size[n] for n in off})
        return [Problem(
            str(dataset_dir / MANIFEST_NAME),
            f"{len(off)} trajectory(ies) have frames of {', '.join(f'{w}x{h}' for w, h in found)} but `image_size` is "
            f"{expected[0]}x{expected[1]}, e.g. {off[:3]}; correct the manifest or convert the frames",
            "warning",
        )]
    counts: dict[tuple[int, int], list[str]] = {}
    for name, size in sorted(main_size.items()):
        counts.setdefault(size, []).append(name)
    if len(counts) < 2:
        return []
    listed = ", ".join(f"{w}x{h} ({len(v)} trajectories, e.g. {v[0]})" for (w, h), v in sorted(counts.items(), key=lambda kv: -len(kv[1])))
    return [Problem(str(dataset_dir), f"frames have several sizes across trajectories: {listed}", "warning")]


def _spacing_problem(dataset_dir: Path, manifest: DatasetManifest | None, median_step: float | None) -> Problem | None:
    """The measured keyframe step against the manifest's spacing, the models' action scale."""
    if manifest is None or not median_step:
        return None
    spacing = manifest.metric_waypoint_spacing
    if 0.5 <= median_step / spacing <= 2.0:
        return None
    return Problem(
        str(dataset_dir / MANIFEST_NAME),
        f"the median keyframe step is {median_step:.3f} m but `metric_waypoint_spacing` is {spacing} m (the models' "
        f"action scale); set it to the measured {median_step:.3f} m, or resample the dataset with "
        f"`lwmnav data resample --keyframe-spacing {spacing}`",
        "warning",
    )


def check_dataset(dataset_dir: Path, max_jump_m: float | None = None, verify_images: bool = True) -> CheckReport:
    """Validate every trajectory of a dataset, and whether it is large enough to train on; never
    raises for per-file problems."""
    dataset_dir = Path(dataset_dir)
    problems: list[Problem] = []
    manifest = None
    try:
        manifest = read_manifest(dataset_dir)
    except DataError as exc:
        problems.append(Problem(str(dataset_dir / MANIFEST_NAME), str(exc).split(": ", 1)[-1]))
    if max_jump_m is None:
        spacing = manifest.metric_waypoint_spacing if manifest else 0.25
        max_jump_m = max(2.0, 10.0 * spacing)
    if not dataset_dir.is_dir():
        problems.append(Problem(str(dataset_dir), "dataset folder does not exist"))
        return CheckReport(str(dataset_dir), problems, 0, 0, 0.0, {})
    candidates = sorted(
        p for p in dataset_dir.iterdir() if p.is_dir() and not p.name.startswith(".") and p.name not in ("splits", "data_splits")
    )
    trajs: list[Trajectory] = []
    sizes: dict[str, dict[tuple[int, int], int]] = {}
    for d in candidates:
        if not looks_like_trajectory_dir(d):
            continue  # not a trajectory folder (e.g. a user's notes); ignored
        p, traj, frame_sizes = check_trajectory(d, max_jump_m, verify_images)
        problems.extend(p)
        sizes[d.name] = frame_sizes
        if traj is not None:
            trajs.append(traj)
    if not candidates or (not trajs and not problems):
        problems.append(Problem(str(dataset_dir), "no trajectory folders found (folders with traj_data.pkl)"))
    problems.extend(_size_problems(dataset_dir, manifest, sizes))
    names = {t.name for t in trajs} | {d.name for d in candidates}
    if manifest is not None:
        for split, rel in manifest.splits.items():
            split_path = dataset_dir / rel
            if not split_path.is_file():
                problems.append(Problem(str(split_path), f"split list '{split}' named in the manifest is missing"))
                continue
            listed = read_name_list(split_path)
            missing = [n for n in listed if n not in names]
            if missing:
                problems.append(
                    Problem(str(split_path), f"{len(missing)} listed trajectory name(s) not in the dataset, e.g. {missing[:3]}")
                )
    steps = np.concatenate([np.linalg.norm(np.diff(t.position, axis=0), axis=1) for t in trajs if len(t) > 1] or [np.zeros(0)])
    spacing_stats = {}
    if steps.size:
        spacing_stats = {
            "median": float(np.median(steps)),
            "mean": float(steps.mean()),
            "p5": float(np.percentile(steps, 5)),
            "p95": float(np.percentile(steps, 95)),
            "max": float(steps.max()),
        }
    moving = steps[steps > 0]
    spacing_problem = _spacing_problem(dataset_dir, manifest, float(np.median(moving)) if moving.size else None)
    if spacing_problem is not None:
        problems.append(spacing_problem)
    training: dict[str, Any] = {}
    if trajs and not [p for p in problems if p.severity == "error"]:
        training, size_problems = _training_sizes(dataset_dir)
        problems.extend(size_problems)
    return CheckReport(
        dataset=str(dataset_dir),
        problems=problems,
        trajectories=len(trajs),
        keyframes=int(sum(len(t) for t in trajs)),
        path_length_m=float(sum(t.path_length() for t in trajs)),
        spacing=spacing_stats,
        collision_trajectories=sum(t.collision is not None for t in trajs),
        contact_keyframes=int(sum(t.collision.sum() for t in trajs if t.collision is not None)),
        training=training,
    )


def _training_sizes(dataset_dir: Path) -> tuple[dict[str, Any], list[Problem]]:
    """The split training would use (the same NavDataset rules) and whether it is large enough."""
    from lwmnav.data.dataset import NavDataset

    try:
        ds = NavDataset(dataset_dir)
    except DataError as exc:
        path, _, rest = str(exc).partition(": ")
        return {}, [Problem(path, rest)]
    where = str(dataset_dir / MANIFEST_NAME) if ds.manifest.splits else str(dataset_dir)
    return ds.split_sizes(), [Problem(where, m, "warning") for m in ds.split_size_problems()]


def read_name_list(path: Path) -> list[str]:
    return [line.strip() for line in Path(path).read_text().splitlines() if line.strip() and not line.startswith("#")]


def write_name_list(path: Path, names: Sequence[str]) -> None:
    atomic_write_text(Path(path), "".join(f"{n}\n" for n in names))


def resample_trajectory(traj: Trajectory, out_dir: Path, spacing_m: float) -> Trajectory:
    """Write ``traj`` keeping a keyframe after every ``spacing_m`` of travel (images copied as-is)."""
    keep = keyframe_indices(traj.position, spacing_m)
    images = (traj.image_path(int(i)).read_bytes() for i in keep)
    collision = fold_contact(traj.collision, keep) if traj.collision is not None else None
    return write_trajectory(out_dir, images, traj.position[keep], traj.yaw[keep], collision=collision)


def resample_dataset(src: Path, dst: Path, spacing_m: float, progress: bool = True) -> dict[str, int]:
    """Keyframe-resample every trajectory of ``src`` into ``dst`` (resumable: done ones are skipped)."""
    from lwmnav.progress import progress_bar

    src, dst = Path(src), Path(dst)
    if not spacing_m > 0:
        from lwmnav.config import ConfigError

        raise ConfigError(f"`--keyframe-spacing` must be > 0 metres of travel between keyframes. Got {spacing_m}")
    if src.resolve() == dst.resolve():
        raise DataError(f"{dst}: resampling in place would overwrite the source; choose another output folder")
    dirs = list_trajectory_dirs(src)
    if not dirs:
        raise DataError(f"{src}: no trajectory folders (folders with traj_data.pkl)")
    before = after = skipped = 0
    for d in progress_bar(dirs, desc="resample", unit="traj", disable=not progress):
        traj = read_trajectory(d)
        before += len(traj)
        out = dst / d.name
        if is_trajectory_dir(out):
            skipped += 1
            after += len(read_trajectory(out))
            continue
        after += len(resample_trajectory(traj, out, spacing_m))
    manifest = read_manifest(src)
    if manifest is None:
        from PIL import Image

        with Image.open(read_trajectory(dirs[0]).image_path(0)) as im:
            size = im.size
        manifest = DatasetManifest(name=src.name, source="gnm", metric_waypoint_spacing=spacing_m, image_size=size)
    manifest.keyframe_spacing_m = spacing_m
    manifest.metric_waypoint_spacing = spacing_m
    manifest.splits = {}
    write_manifest(dst, manifest)
    return {"trajectories": len(dirs), "keyframes_before": before, "keyframes_after": after, "skipped": skipped}
