"""RECON hdf5 → the GNM layout (`lwmnav data convert recon`).

RECON (Shah et al., 2021) ships one hdf5 file per trajectory with ``jackal/position`` [T, 3]
(odometry, metres), ``jackal/yaw`` [T] (radians) and ``images/rgb_left`` (one encoded JPEG
per step). As NoMaD's ``process_recon.py``, every file becomes one trajectory named by the
file's stem, its positions the x, y of ``jackal/position``; unlike it, unreadable frames are
skipped and counted, and keyframe resampling (``keyframe_spacing``) is optional. RECON's
per-step collision flags (``collision/any``, else the OR of ``collision/physical``, ``close``,
``flipped``, ``stuck`` and ``outside_geofence`` that the file has) become the trajectory's
``collision`` field; a file with none of them gets no such field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from lwmnav.config import field
from lwmnav.data.convert.common import (
    ConvertSummary,
    CorruptFrame,
    FileResult,
    Job,
    check_common,
    decode_image,
    encode_jpeg,
    finish_trajectories,
    make_jobs,
    resolve_workers,
    run_conversion,
    settings_of,
    spacing_for_manifest,
)
from lwmnav.images import crop_and_resize
from lwmnav.data.trajectory import DataError, DatasetManifest, fold_contact
from lwmnav.data.trajectory import checked_collision

POSITION_KEY = "jackal/position"
YAW_KEY = "jackal/yaw"
IMAGE_KEY = "images/rgb_left"
COLLISION_ANY_KEY = "collision/any"
COLLISION_PART_KEYS = tuple(
    f"collision/{k}" for k in ("physical", "close", "flipped", "stuck", "outside_geofence")
)
RECON_SPACING_M = 0.25  # GNM/NoMaD's data_config.yaml: recon metric_waypoint_spacing
HDF5_SUFFIXES = (".hdf5", ".h5")


@dataclass
class ReconConvertConfig:
    """`lwmnav data convert recon`: RECON hdf5 files → a dataset in the GNM layout."""

    input: str = field("", help="RECON folder (recon_release, searched recursively for *.hdf5) or one .hdf5 file")
    out: str = field("", help="output dataset folder (resumable: files already converted are skipped)")
    keyframe_spacing: float = field(0.0, help="keep a keyframe after this many metres of travel (0: every step, as NoMaD)")
    metric_waypoint_spacing: float = field(
        RECON_SPACING_M, help="spacing recorded in the manifest when not resampling (0: the measured median step)"
    )
    image_size: tuple[int, int] | None = field(
        None, help="[width, height] to resize frames to (null: RECON's JPEG frames are copied unchanged)"
    )
    crop_aspect: float = field(0.0, help="centre-crop frames to this width/height before resizing (0: no crop)")
    min_frames: int = field(2, help="drop trajectories with fewer keyframes than this")
    jpeg_quality: int = field(95, help="JPEG quality of re-encoded frames")
    workers: int = field(1, help="files converted in parallel (processes; 0: one per CPU core)")
    progress: bool = field(True, help="show a progress bar")

    def __post_init__(self) -> None:
        check_common(self)


def find_recon_files(root: Path) -> list[Path]:
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such RECON file or folder")
    files = sorted(p for p in root.rglob("*") if p.suffix in HDF5_SUFFIXES and p.is_file())
    if not files:
        raise DataError(f"{root}: no {'/'.join(HDF5_SUFFIXES)} files found (RECON ships recon_release/*.hdf5)")
    return files


def _frame_bytes(value) -> bytes:
    """One step of ``images/rgb_left`` as bytes: RECON stores fixed-length byte strings; vlen and opaque forms also occur."""
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if isinstance(value, np.void):
        return value.tobytes()
    if isinstance(value, np.ndarray) and value.dtype == np.uint8 and value.ndim == 1:
        return value.tobytes()
    raise CorruptFrame(f"not encoded image bytes ({type(value).__name__})")


def _read_collision(fh, path: Path, length: int) -> np.ndarray | None:
    """RECON's contact flags per step: ``collision/any``, else the OR of the parts present; None without any."""
    keys = [COLLISION_ANY_KEY] if COLLISION_ANY_KEY in fh else [k for k in COLLISION_PART_KEYS if k in fh]
    if not keys:
        return None
    flags = np.zeros(length, dtype=bool)
    for key in keys:
        flags |= checked_collision(fh[key][()], length, f"{path}: `{key}`")
    return flags


def _read_recon(path: Path):
    """(position [T, 2], yaw [T], images, collision [T] or None): ``images`` a sequence of JPEG bytes or a uint8
    [T, H, W, 3] array."""
    import h5py

    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise DataError(f"{path}: not a readable hdf5 file ({exc})") from None
    with fh:
        missing = [k for k in (POSITION_KEY, YAW_KEY, IMAGE_KEY) if k not in fh]
        if missing:
            present: list[str] = []
            fh.visit(lambda name: present.append(name) if isinstance(fh[name], h5py.Dataset) else None)
            raise DataError(f"{path}: missing RECON key(s) {missing}; the file has {sorted(present)}")
        position = np.asarray(fh[POSITION_KEY][()], dtype=np.float64)
        yaw = np.asarray(fh[YAW_KEY][()], dtype=np.float64)
        images_ds = fh[IMAGE_KEY]
        if images_ds.dtype == np.uint8 and images_ds.ndim == 4:
            images = images_ds[()]
        elif images_ds.ndim == 1:
            images = list(images_ds[()])
        else:
            raise DataError(
                f"{path}: `{IMAGE_KEY}` must hold one encoded JPEG per step (or uint8 [T, H, W, 3]); "
                f"got {images_ds.dtype} {list(images_ds.shape)}"
            )
        collision = _read_collision(fh, path, len(fh[POSITION_KEY]))
    if position.ndim != 2 or position.shape[1] < 2:
        raise DataError(f"{path}: `{POSITION_KEY}` must have shape [T, 3] (x, y, z); got {list(position.shape)}")
    if yaw.ndim == 2 and yaw.shape[1] == 1:
        yaw = yaw[:, 0]
    if yaw.ndim != 1:
        raise DataError(f"{path}: `{YAW_KEY}` must have shape [T]; got {list(yaw.shape)}")
    lengths = {POSITION_KEY: len(position), YAW_KEY: len(yaw), IMAGE_KEY: len(images)}
    if len(set(lengths.values())) != 1:
        raise DataError(f"{path}: the per-step keys have different lengths {lengths}; they must match")
    return position[:, :2], yaw, images, collision


def convert_recon_file(job: Job) -> FileResult:
    s = job.settings
    size = tuple(s["image_size"]) if s["image_size"] else None
    crop = float(s["crop_aspect"])
    reencode = size is not None or crop > 0
    position, yaw, images, collision = _read_recon(Path(job.path))
    result = FileResult(source=job.source, samples=len(position))
    frames: list[bytes] = []
    keep: list[int] = []
    for i in range(len(position)):
        if not (np.isfinite(position[i]).all() and np.isfinite(yaw[i])):
            result.corrupt_poses += 1
            continue
        try:
            if isinstance(images, np.ndarray):
                data = encode_jpeg(crop_and_resize(Image.fromarray(images[i]), size, crop or None), s["jpeg_quality"])
            else:
                data = _frame_bytes(images[i])
                im, fmt = decode_image(data, size)  # decoded even when copied: a corrupt frame is found here
                if reencode or fmt != "JPEG":
                    data = encode_jpeg(crop_and_resize(im, size, crop or None), s["jpeg_quality"])
        except CorruptFrame:
            result.corrupt_frames += 1
            continue
        frames.append(data)
        keep.append(i)
    idx = np.asarray(keep, dtype=np.int64)
    # A step skipped for a corrupt frame or pose keeps its contact: it moves to the next kept step.
    flags = fold_contact(collision, idx) if collision is not None and len(idx) else None
    finish_trajectories(
        Path(job.out), job.name, frames, position[idx], yaw[idx], [(0, len(frames))] if frames else [],
        float(s["keyframe_spacing"]), int(s["min_frames"]), result, numbered=False, collision=flags,
    )
    return result


def convert_recon(cfg: ReconConvertConfig) -> ConvertSummary:
    root = Path(cfg.input)
    out = Path(cfg.out)
    files = find_recon_files(root)
    settings = settings_of(cfg)
    jobs = make_jobs(files, root, out, settings)

    def manifest(results: list[FileResult]) -> DatasetManifest:
        size = next((r.image_size for r in results if r.image_size), None)
        return DatasetManifest(
            name=out.name,
            source="recon",
            metric_waypoint_spacing=spacing_for_manifest(cfg, results, out),
            image_size=tuple(size),
            keyframe_spacing_m=cfg.keyframe_spacing or None,
            extra={"converter": "lwmnav data convert recon", "settings": settings},
        )

    return run_conversion(convert_recon_file, jobs, out, resolve_workers(cfg.workers), cfg.progress, manifest, "recon",
                          converter="lwmnav data convert recon")
