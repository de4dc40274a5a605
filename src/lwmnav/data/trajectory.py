"""The GNM trajectory layout, the dataset manifest and keyframe resampling (their validation,
`lwmnav data check`, is :mod:`lwmnav.data.check`).

A trajectory is a folder with ``0.jpg … T-1.jpg`` and ``traj_data.pkl`` (a pickled dict with
``position`` [T, 2] in metres, world frame, and ``yaw`` [T] in radians): the layout of GNM,
NoMaD and NWM, so their prepared datasets load unchanged. An optional ``collision`` [T] bool
marks keyframe t when the robot touched an obstacle since keyframe t−1 (design.md §9); the
GNM and NoMaD readers take only the keys they know, so files with it still load there. A
dataset is a folder of trajectory folders plus ``lwmnav_dataset.yaml`` (optional for GNM
datasets).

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

from lwmnav.errors import DataError
from lwmnav.io import atomic_directory, atomic_write_text
from lwmnav.config import ConfigError
from lwmnav.progress import progress_bar

MANIFEST_NAME = "lwmnav_dataset.yaml"
TRAJ_DATA_NAME = "traj_data.pkl"
COLLISION_KEY = "collision"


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
    src, dst = Path(src), Path(dst)
    if not spacing_m > 0:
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
