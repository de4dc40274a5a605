"""`lwmnav data check`: a GNM-layout dataset validated file by file, as a report of errors and
warnings (which file, which field, what was expected), and what training will find in it."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from lwmnav.data.trajectory import (
    MANIFEST_NAME,
    TRAJ_DATA_NAME,
    DataError,
    DatasetManifest,
    Trajectory,
    looks_like_trajectory_dir,
    read_manifest,
    read_name_list,
    read_trajectory,
)
from lwmnav.data.dataset import NavDataset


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
    try:
        ds = NavDataset(dataset_dir)
    except DataError as exc:
        path, _, rest = str(exc).partition(": ")
        return {}, [Problem(path, rest)]
    where = str(dataset_dir / MANIFEST_NAME) if ds.manifest.splits else str(dataset_dir)
    return ds.split_sizes(), [Problem(where, m, "warning") for m in ds.split_size_problems()]


__all__ = ["CheckReport", "Problem", "check_dataset", "check_trajectory"]
