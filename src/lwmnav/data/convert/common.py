"""What the RECON and rosbag converters share: image fitting, forward segments, the resumable
process-pool driver, and the summary.

A converter turns one source file into zero or more trajectories. When every trajectory of a
file is written (each atomically, by ``write_trajectory``), a marker
``OUT/.lwmnav_convert/<name>.json`` records them with the settings used; a rerun skips
files whose marker matches, so an interrupted conversion resumes where it stopped. The
folder is hidden, so ``lwmnav data check`` and ``NavDataset`` never see it.

``OUT/.lwmnav_conversion.json`` records which converter and settings own the folder, from the
start of the first run: a conversion into a folder that holds anything else (another dataset,
another converter's output) is refused rather than merged into it.
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from PIL import Image

from lwmnav.config import ConfigError
from lwmnav.data.trajectory import (
    MANIFEST_NAME,
    DataError,
    DatasetManifest,
    fold_contact,
    is_trajectory_dir,
    keyframe_indices,
    read_manifest,
    read_traj_data,
    write_manifest,
    write_trajectory,
)
from lwmnav.io import atomic_write_json
from lwmnav.config import to_dict
from lwmnav.progress import progress_bar

MARKER_DIR = ".lwmnav_convert"
CONVERSION_FILE = ".lwmnav_conversion.json"


class CorruptFrame(Exception):
    """One image or message could not be decoded; it is skipped and counted."""


def quat_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Rotation about z (counter-clockwise, radians) of a quaternion, as NoMaD's ``quat_to_yaw``."""
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def decode_image(data: bytes, target: tuple[int, int] | None = None) -> tuple[Image.Image, str | None]:
    """Encoded image bytes (JPEG, PNG, …) → (RGB PIL image, source format); :class:`CorruptFrame` if unreadable."""
    try:
        im = Image.open(io.BytesIO(bytes(data)))
        fmt = im.format
        if target is not None and fmt == "JPEG":
            # libjpeg decodes at 1/2, 1/4, 1/8 scale for free when the output is much smaller.
            im.draft("RGB", (2 * target[0], 2 * target[1]))
        im.load()
        return im.convert("RGB"), fmt
    except Exception as exc:  # noqa: BLE001 - PIL raises OSError, SyntaxError, ValueError … for bad data
        raise CorruptFrame(f"undecodable image ({type(exc).__name__}: {exc})") from None


def encode_jpeg(im: Image.Image, quality: int) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def forward_segments(position: np.ndarray, yaw: np.ndarray, min_forward_m: float) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges in which every step moves forward, as NoMaD's ``filter_backwards``.

    A step i-1 → i is forward when its displacement along the heading at i-1 is at least
    ``min_forward_m`` (NoMaD: 1e-5 m); reversing, standing still and turning in place end a
    segment. A segment keeps both ends of its forward steps, so it has ≥ 2 samples.
    """
    position = np.asarray(position, dtype=np.float64)
    n = len(position)
    if n < 2:
        return []
    d = np.diff(position[:, :2], axis=0)
    along = d[:, 0] * np.cos(yaw[:-1]) + d[:, 1] * np.sin(yaw[:-1])
    forward = along >= min_forward_m
    segments = []
    i = 0
    while i < n - 1:
        if not forward[i]:
            i += 1
            continue
        j = i
        while j < n - 1 and forward[j]:
            j += 1
        segments.append((i, j + 1))
        i = j
    return segments


@dataclass
class FileResult:
    """What converting one source file produced (also the content of its resume marker)."""

    source: str
    trajectories: list[str] = dataclasses.field(default_factory=list)
    frames: int = 0  # keyframes written
    samples: int = 0  # (image, pose) samples before cutting and keyframe resampling
    corrupt_frames: int = 0  # images that could not be decoded, skipped
    corrupt_poses: int = 0  # pose samples that could not be read or were not finite, skipped
    unpaired: int = 0  # images without a pose close enough in time, skipped
    not_forward: int = 0  # samples outside forward-moving segments (reversing, standing, turning in place)
    short_dropped: int = 0  # samples in segments shorter than `min_frames`, dropped
    short_segments: int = 0  # segments shorter than `min_frames`, dropped
    image_size: list[int] | None = None  # [width, height] of the written frames
    contact_frames: int | None = None  # keyframes written with the collision flag set; None: no collision source


def finish_trajectories(
    out_dir: Path,
    base_name: str,
    frames: Sequence[bytes],
    position: np.ndarray,
    yaw: np.ndarray,
    segments: Sequence[tuple[int, int]],
    keyframe_spacing: float,
    min_frames: int,
    result: FileResult,
    numbered: bool,
    collision: np.ndarray | None = None,
) -> None:
    """Keyframe-resample each segment, drop short ones, write the rest as ``base_name_k`` (numbered) or ``base_name``.

    ``base_name_k`` (k = 0, 1, … over the written segments) is NoMaD's naming of cut bags;
    RECON files are not cut and keep NoMaD's name, the file's stem. ``collision`` (bool, one
    per frame) becomes each trajectory's contact flags, folded over the frames that
    resampling drops (:func:`fold_contact`).
    """
    if collision is not None and result.contact_frames is None:
        result.contact_frames = 0
    if not numbered and len(segments) > 1:
        raise ValueError(f"{base_name}: {len(segments)} segments need numbered names")
    for start, stop in segments:
        idx = np.arange(start, stop)
        if keyframe_spacing > 0:
            idx = idx[keyframe_indices(position[idx], keyframe_spacing)]
        if len(idx) < min_frames:
            result.short_dropped += stop - start
            result.short_segments += 1
            continue
        name = f"{base_name}_{len(result.trajectories)}" if numbered else base_name
        flags = fold_contact(collision, idx) if collision is not None else None
        write_trajectory(out_dir / name, (frames[i] for i in idx), position[idx], yaw[idx], collision=flags)
        if flags is not None:
            result.contact_frames += int(flags.sum())
        result.trajectories.append(name)
        result.frames += len(idx)
        if result.image_size is None:
            with Image.open(io.BytesIO(frames[idx[0]])) as im:
                result.image_size = list(im.size)


@dataclass
class ConvertSummary:
    out: str
    files: int = 0
    converted: int = 0
    already_done: int = 0
    failed: dict[str, str] = dataclasses.field(default_factory=dict)
    trajectories: int = 0
    frames: int = 0
    samples: int = 0
    corrupt_frames: int = 0
    corrupt_poses: int = 0
    unpaired: int = 0
    not_forward: int = 0
    short_dropped: int = 0
    short_segments: int = 0
    contact_frames: int | None = None  # None: no file had a collision source
    seconds: float = 0.0
    warnings: list[str] = dataclasses.field(default_factory=list)

    def add(self, r: FileResult) -> None:
        self.trajectories += len(r.trajectories)
        for key in ("frames", "samples", "corrupt_frames", "corrupt_poses", "unpaired", "not_forward", "short_dropped",
                    "short_segments"):
            setattr(self, key, getattr(self, key) + getattr(r, key))
        if r.contact_frames is not None:
            self.contact_frames = (self.contact_frames or 0) + r.contact_frames

    def text(self) -> str:
        lines = [
            f"{self.out}: {self.files} file(s): {self.converted} converted, {self.already_done} already done, "
            f"{len(self.failed)} failed",
            f"  trajectories {self.trajectories}, frames {self.frames} (from {self.samples} samples)",
            f"  skipped {self.corrupt_frames} corrupt frame(s), {self.corrupt_poses} corrupt pose(s), "
            f"{self.unpaired} frame(s) without a pose in time",
            f"  dropped {self.not_forward} sample(s) not moving forward, {self.short_dropped} in "
            f"{self.short_segments} segment(s) shorter than min_frames",
        ]
        if self.contact_frames is not None:
            lines.append(f"  collision field written: {self.contact_frames} contact keyframe(s)")
        lines.append(f"  {self.seconds:.1f} s")
        lines += [f"  failed: {src}: {msg}" for src, msg in sorted(self.failed.items())]
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


@dataclass(frozen=True)
class Job:
    """One source file to convert: picklable, so it can go to a worker process."""

    path: str
    name: str  # base trajectory name, unique per file
    source: str  # path relative to the input, for messages and markers
    out: str
    settings: dict[str, Any]


def source_name(path: Path, root: Path) -> str:
    """A trajectory base name from a source path relative to the input root: ``a/b/run1.bag`` → ``a_b_run1``."""
    rel = path.relative_to(root) if path != root else Path(path.name)
    parts = list(rel.parts)
    if path.is_file():
        parts[-1] = Path(parts[-1]).stem
    return "_".join(parts)


def make_jobs(paths: Sequence[Path], root: Path, out: Path, settings: dict[str, Any]) -> list[Job]:
    return [
        Job(str(p), source_name(p, root), str(p.relative_to(root)) if p != root else p.name, str(out), settings)
        for p in paths
    ]


def _marker_path(out: Path, name: str) -> Path:
    return out / MARKER_DIR / f"{name}.json"


def _read_marker(out: Path, job: Job) -> FileResult | None:
    path = _marker_path(out, job.name)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        settings, result = data["settings"], FileResult(**data["result"])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: unreadable resume marker ({exc}); delete it to convert {job.source} again") from None
    if settings != job.settings:
        raise _settings_changed(out, settings, job.settings)
    if not all(is_trajectory_dir(out / t) for t in result.trajectories):
        return None  # a trajectory was removed since: convert the file again
    return result


def _settings_changed(out: Path, then: dict[str, Any], now: dict[str, Any]) -> ConfigError:
    diff = sorted(k for k in set(then) | set(now) if then.get(k) != now.get(k))
    changes = ", ".join(f"{k}: {then.get(k)!r} then, {now.get(k)!r} now" for k in diff)
    return ConfigError(
        f"{out} was converted with other settings ({changes}); convert into a new --out folder, or delete {out} to start over"
    )


def _converted_content(out: Path) -> list[Path]:
    """What a folder holds besides the conversion record and an empty marker folder."""
    if not out.is_dir():
        return []
    entries = [p for p in out.iterdir() if p.name != CONVERSION_FILE]
    return [p for p in entries if not (p.name == MARKER_DIR and p.is_dir() and not any(p.iterdir()))]


def _legacy_same_conversion(out: Path, converter: str, settings: dict[str, Any]) -> bool:
    """Whether a folder without a conversion record is an earlier run of this conversion (made
    before the record existed): its manifest names the converter, or its markers its settings."""
    try:
        manifest = read_manifest(out)
    except DataError:
        manifest = None
    if manifest is not None:
        if manifest.extra.get("converter") != converter:
            return False
        if manifest.extra.get("settings") != settings:
            raise _settings_changed(out, manifest.extra.get("settings") or {}, settings)
        return True
    markers = sorted((out / MARKER_DIR).glob("*.json")) if (out / MARKER_DIR).is_dir() else []
    for marker in markers:
        try:
            then = json.loads(marker.read_text())["settings"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError):
            return False
        if then != settings:
            raise _settings_changed(out, then, settings)
    return bool(markers)


def claim_output(out: Path, converter: str, settings: dict[str, Any]) -> None:
    """Refuse an output folder that holds anything but an earlier run of this conversion; record
    the conversion in it (before any file is converted, so an interrupted run is recognised)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: exists and is not a folder; --out must name a dataset folder (new or empty)")
    content = _converted_content(out)
    record = out / CONVERSION_FILE
    if record.is_file():
        try:
            data = json.loads(record.read_text())
            then_converter, then_settings = data["converter"], data["settings"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise DataError(f"{record}: unreadable conversion record ({exc}); delete it if {out} holds only this conversion") from None
        if content and then_converter != converter:
            raise DataError(
                f"{out}: holds a dataset converted by `{then_converter}`, not `{converter}`; convert into a new or empty --out folder"
            )
        if content and then_settings != settings:
            raise _settings_changed(out, then_settings, settings)
    elif content and not _legacy_same_conversion(out, converter, settings):
        shown = sorted(p.name for p in content)[:3]
        raise DataError(
            f"{out}: holds {len(content)} file(s) or folder(s) that are not an earlier run of this conversion, e.g. {shown}; "
            "convert into a new or empty --out folder (a finished or interrupted run of the same conversion resumes)"
        )
    atomic_write_json(record, {"converter": converter, "settings": settings})


def _run_job(convert: Callable[[Job], FileResult], job: Job) -> FileResult:
    result = convert(job)
    atomic_write_json(
        _marker_path(Path(job.out), job.name), {"settings": job.settings, "result": dataclasses.asdict(result)}
    )
    return result


def run_conversion(
    convert: Callable[[Job], FileResult],
    jobs: list[Job],
    out: Path,
    workers: int,
    progress: bool,
    manifest: Callable[[list[FileResult]], DatasetManifest],
    desc: str,
    converter: str,
) -> ConvertSummary:
    """Convert ``jobs`` (skipping those already done) with ``workers`` processes; write the manifest.

    ``converter`` names the conversion (the manifest's ``extra.converter``); ``out`` must be
    new, empty, or an earlier run of the same conversion with the same settings.

    A file that fails is reported in ``summary.failed`` and the others go on; when every
    file fails the first error is raised, so a wrong topic or key stops the run plainly.
    """
    t0 = time.perf_counter()
    out = Path(out)
    summary = ConvertSummary(out=str(out), files=len(jobs))
    names = [j.name for j in jobs]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise DataError(f"several input files map to the same trajectory name(s) {clash[:3]}; rename or move them")
    if jobs:
        claim_output(out, converter, jobs[0].settings)
    results: dict[str, FileResult] = {}
    todo = []
    for job in jobs:
        done = _read_marker(out, job)
        if done is None:
            todo.append(job)
        else:
            results[job.name] = done
            summary.already_done += 1
    errors: dict[str, BaseException] = {}
    bar = progress_bar(total=len(todo), desc=desc, unit="file", disable=not progress)
    try:
        if workers == 1 or len(todo) <= 1:
            for job in todo:
                try:
                    results[job.name] = _run_job(convert, job)
                except Exception as exc:  # noqa: BLE001 - one bad file must not stop the others
                    errors[job.source] = exc
                bar.update()
        else:
            import multiprocessing

            # spawn: workers start clean (no inherited threads or open files of the parent).
            with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(_run_job, convert, job): job for job in todo}
                try:
                    for fut in as_completed(futures):
                        job = futures[fut]
                        try:
                            results[job.name] = fut.result()
                        except Exception as exc:  # noqa: BLE001
                            errors[job.source] = exc
                        bar.update()
                except BaseException:
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    finally:
        bar.close()
    summary.converted = len(todo) - len(errors)
    summary.failed = {
        src: str(e) if isinstance(e, (DataError, ConfigError)) else f"{type(e).__name__}: {e}" for src, e in errors.items()
    }
    if jobs and len(errors) == len(jobs):
        first = errors[sorted(errors)[0]]
        more = f" (and {len(errors) - 1} more file(s) failed)" if len(errors) > 1 else ""
        if isinstance(first, (DataError, ConfigError, FileNotFoundError)):
            raise type(first)(f"{first}{more}") from None
        raise DataError(f"{sorted(errors)[0]}: {type(first).__name__}: {first}{more}") from first
    ordered = [results[j.name] for j in jobs if j.name in results]
    for r in ordered:
        summary.add(r)
    if summary.trajectories == 0:
        raise DataError(
            f"{out}: no trajectory written from {len(jobs)} file(s) ({summary.samples} samples, "
            f"{summary.corrupt_frames} corrupt frames, {summary.corrupt_poses} corrupt poses, "
            f"{summary.unpaired} without a pose in time, {summary.not_forward} not moving forward, "
            f"{summary.short_dropped} in segments shorter than min_frames)"
        )
    m = manifest(ordered)
    sizes = {tuple(r.image_size) for r in ordered if r.image_size}
    if len(sizes) > 1:
        summary.warnings.append(f"frames have several sizes {sorted(sizes)}; the manifest records {list(m.image_size)}")
    measured = measured_spacing(out, [t for r in ordered for t in r.trajectories])
    if measured and not 0.5 <= measured / m.metric_waypoint_spacing <= 2.0:
        summary.warnings.append(
            f"median keyframe step is {measured:.3f} m but the manifest records metric_waypoint_spacing "
            f"{m.metric_waypoint_spacing} m; set --metric-waypoint-spacing (0: the measured median)"
        )
    existing = read_manifest(out) if (out / MANIFEST_NAME).exists() else None
    if existing is not None:
        # Split lists written by `lwmnav data split` on an earlier, partial conversion stay.
        m.splits, m.split_seed = existing.splits, existing.split_seed
    write_manifest(out, m)
    summary.seconds = time.perf_counter() - t0
    return summary


def measured_spacing(out: Path, names: Sequence[str]) -> float | None:
    """Median positive keyframe step over the written trajectories (what GNM records as the spacing)."""
    steps = []
    for n in names:
        position, _ = read_traj_data(Path(out) / n)
        if len(position) > 1:
            steps.append(np.linalg.norm(np.diff(position, axis=0), axis=1))
    s = np.concatenate(steps) if steps else np.zeros(0)
    s = s[s > 0]
    return float(np.median(s)) if s.size else None


def check_common(cfg: Any) -> None:
    """Checks shared by the converter configs (fields ``input``, ``out``, ``workers`` …)."""
    if not cfg.input:
        raise ConfigError("`input` must name the raw data (a file or a folder). Got ''")
    if not cfg.out:
        raise ConfigError("`out` must name the output dataset folder. Got ''")
    if cfg.workers < 0:
        raise ConfigError(f"`workers` must be ≥ 0 (0: one per CPU core). Got {cfg.workers}")
    if cfg.keyframe_spacing < 0:
        raise ConfigError(f"`keyframe_spacing` must be ≥ 0 metres (0: keep every sample). Got {cfg.keyframe_spacing}")
    if cfg.metric_waypoint_spacing < 0:
        raise ConfigError(f"`metric_waypoint_spacing` must be ≥ 0 metres. Got {cfg.metric_waypoint_spacing}")
    if cfg.min_frames < 1:
        raise ConfigError(f"`min_frames` must be ≥ 1. Got {cfg.min_frames}")
    if cfg.crop_aspect < 0:
        raise ConfigError(f"`crop_aspect` must be ≥ 0 (width / height; 0: no crop). Got {cfg.crop_aspect}")
    if cfg.image_size is not None and not all(s > 0 for s in cfg.image_size):
        raise ConfigError(f"`image_size` must be [width, height] in pixels. Got {list(cfg.image_size)}")
    if not 1 <= cfg.jpeg_quality <= 100:
        raise ConfigError(f"`jpeg_quality` must be in [1, 100]. Got {cfg.jpeg_quality}")


def resolve_workers(workers: int) -> int:
    import os

    return workers or (os.cpu_count() or 1)


def settings_of(cfg: Any, exclude: Sequence[str] = ("input", "out", "workers", "progress")) -> dict[str, Any]:
    """The config fields that decide the output (JSON-plain), compared on resume."""
    return {k: v for k, v in to_dict(cfg).items() if k not in exclude}


def spacing_for_manifest(cfg: Any, results: list[FileResult], out: Path) -> float:
    """The manifest's metric waypoint spacing: the keyframe spacing, else the configured one, else the measured median."""
    if cfg.keyframe_spacing > 0:
        return float(cfg.keyframe_spacing)
    if cfg.metric_waypoint_spacing > 0:
        return float(cfg.metric_waypoint_spacing)
    measured = measured_spacing(out, [t for r in results for t in r.trajectories])
    if measured is None:
        raise DataError(f"{out}: every written step is zero metres; cannot measure a waypoint spacing")
    return measured
