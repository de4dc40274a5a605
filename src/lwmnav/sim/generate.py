"""Exploration datasets like RECON's, in the GNM layout (design.md §1, §8): the explorer of
:mod:`lwmnav.sim.explore` in many worlds, an image rendered at every keyframe's pose, written
by parallel, resumable workers with a manifest.

Everything random is drawn from ``SeedSequence([seed, world_seed, trajectory_index])``
(:func:`trajectory_rng`), so a trajectory's bytes do not depend on which worker made it or in
which order.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.trajectory import DatasetManifest, encode_jpeg, read_manifest, write_manifest, write_trajectory
from lwmnav.sim.explore import ExploreConfig, explore
from lwmnav.sim.layout import (
    HELD_OUT_SEED_START,
    TRAIN_SEED_COUNT,
    World,
    WorldConfig,
    generate_world,
    held_out_world_seed,
    train_world_seed,
)
from lwmnav.sim.render import Camera, Renderer
from lwmnav.progress import progress_bar

SIM_DATASET_VERSION = 1


@dataclass
class GenerateConfig:
    """An exploration dataset: which worlds, how many trajectories, what the camera sees.

    Attributes:
        out: dataset folder to write (trajectory folders + ``lwmnav_dataset.yaml``).
        name: dataset name recorded in the manifest (default: the folder name).
        worlds: number of worlds.
        trajectories: trajectories per world.
        length_m: travelled length of each trajectory (keyframes ≈ length / spacing + 1).
        image_size: image width and height in pixels (one number for square images).
        seed: seeds the exploration (start poses, targets, noise); world layouts depend only
            on their world seed.
        held_out: draw worlds from the held-out seed range (≥ 1 000 000) instead of the
            training range (0 … 999 999).
        first_world: index of the first world within its seed range; datasets with
            disjoint [first_world, first_world + worlds) ranges share no world.
        only: write only these trajectory names; each trajectory is seeded by (seed, world
            seed, index) alone, so it is the one the full dataset holds (``lwmnav demo
            --pretrained`` regenerates the demo's test split this way).
        workers: worker processes (started with ``spawn``); results do not depend on it.
        keyframe_spacing_m: travel between keyframes, also the metric waypoint spacing.
        camera_height_m: camera height above the floor.
        fov_deg: vertical field of view of the camera (horizontal = vertical for square images).
        robot_radius_m: radius of the disc robot used for collisions and planning.
        jpeg_quality: JPEG quality of the keyframe images.
        progress: show a progress bar.
        explore: how the robot drives.
        world: how worlds are laid out.
    """

    out: str = field("", help="dataset folder to write (required)")
    name: str = field("", help="dataset name for the manifest (default: the folder name)")
    worlds: int = field(8, help="number of worlds")
    trajectories: int = field(4, help="trajectories per world")
    length_m: float = field(40.0, help="travelled length (m) of each trajectory")
    image_size: int | tuple[int, int] = field((64, 64), help="image [width, height] in pixels, or one number for square images")
    seed: int = field(0, help="seed of the exploration (starts, targets, noise); world layouts depend only on their world seed")
    held_out: bool = field(False, help="use held-out world seeds (>= 1000000) instead of training seeds")
    first_world: int = field(0, help="index of the first world within its seed range")
    only: list[str] = field(default_factory=list, help="write only these trajectories (names wWWWW_tTTTT among the worlds and "
                            "trajectories above; empty: all); each is the same as in the full dataset")
    workers: int = field(1, help="worker processes (spawn); the output does not depend on it")
    keyframe_spacing_m: float = field(0.2, help="travel (m) between keyframes; also the metric waypoint spacing")
    camera_height_m: float = field(0.5, help="camera height (m) above the floor")
    fov_deg: float = field(90.0, help="vertical field of view (deg) of the camera")
    robot_radius_m: float = field(0.25, help="radius (m) of the disc robot")
    jpeg_quality: int = field(95, help="JPEG quality of keyframe images")
    progress: bool = field(True, help="show a progress bar")
    explore: ExploreConfig = field(default_factory=ExploreConfig, help="how the robot drives")
    world: WorldConfig = field(default_factory=WorldConfig, help="how worlds are laid out")

    def __post_init__(self) -> None:
        if isinstance(self.image_size, int) and not isinstance(self.image_size, bool):
            self.image_size = (self.image_size, self.image_size)
        size = tuple(self.image_size)
        if len(size) != 2 or not all(isinstance(s, int) and 16 <= s <= 1024 for s in size):
            raise ConfigError(f"`image_size` must be a size or [width, height] in 16 … 1024 pixels. Got {self.image_size!r}")
        self.image_size = (int(size[0]), int(size[1]))
        for name in ("worlds", "trajectories", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`{name}` must be ≥ 1. Got {getattr(self, name)}")
        if self.keyframe_spacing_m <= 0:
            raise ConfigError(f"`keyframe_spacing_m` must be > 0. Got {self.keyframe_spacing_m}")
        if self.length_m < self.keyframe_spacing_m:
            raise ConfigError(f"`length_m` must be ≥ `keyframe_spacing_m` ({self.keyframe_spacing_m}). Got {self.length_m}")
        if self.seed < 0:
            raise ConfigError(f"`seed` must be ≥ 0. Got {self.seed}")
        if self.first_world < 0:
            raise ConfigError(f"`first_world` must be ≥ 0. Got {self.first_world}")
        if not self.held_out and self.first_world + self.worlds > TRAIN_SEED_COUNT:
            raise ConfigError(
                f"`first_world` + `worlds` must be ≤ {TRAIN_SEED_COUNT} (the training seed range). "
                f"Got {self.first_world + self.worlds}"
            )
        if not 0.05 <= self.camera_height_m <= 2.0:
            raise ConfigError(f"`camera_height_m` must be in [0.05, 2.0]. Got {self.camera_height_m}")
        if not 10 <= self.fov_deg <= 150:
            raise ConfigError(f"`fov_deg` must be in [10, 150]. Got {self.fov_deg}")
        if not 0.05 <= self.robot_radius_m <= 0.5:
            raise ConfigError(f"`robot_radius_m` must be in [0.05, 0.5]. Got {self.robot_radius_m}")
        if self.robot_radius_m * 2 > self.world.object_clearance_m:
            raise ConfigError(
                f"`robot_radius_m` must be ≤ half of `world.object_clearance_m` ({self.world.object_clearance_m / 2}) "
                f"so the robot fits between landmarks. Got {self.robot_radius_m}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"`jpeg_quality` must be in [1, 100]. Got {self.jpeg_quality}")

    @property
    def camera(self) -> Camera:
        return Camera(height_m=self.camera_height_m, fov_deg=self.fov_deg)

    def world_seeds(self) -> list[int]:
        """Seeds of the dataset's worlds, in order."""
        seed_of = held_out_world_seed if self.held_out else train_world_seed
        return [seed_of(self.first_world + k) for k in range(self.worlds)]


def world_name(world_seed: int) -> str:
    """``w0003``: the world's index within its seed range (training or held-out)."""
    index = world_seed - HELD_OUT_SEED_START if world_seed >= HELD_OUT_SEED_START else world_seed
    return f"w{index:04d}"


def trajectory_name(world_seed: int, trajectory_index: int) -> str:
    return f"{world_name(world_seed)}_t{trajectory_index:04d}"


# ---------------------------------------------------------------------------------------
# Writing the dataset


def trajectory_rng(seed: int, world_seed: int, trajectory_index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, world_seed, trajectory_index]))


def generate_trajectory(world: World, trajectory_index: int, cfg: GenerateConfig, out_dir: Path) -> dict[str, Any]:
    """Explore, render and write one trajectory folder; returns its statistics."""
    started = time.perf_counter()
    rng = trajectory_rng(cfg.seed, world.seed, trajectory_index)
    run = explore(world, rng, cfg.length_m, cfg.keyframe_spacing_m, cfg.robot_radius_m, cfg.explore)
    renderer = Renderer(world, cfg.image_size, cfg.camera)
    images = (encode_jpeg(renderer.render(pose), cfg.jpeg_quality) for pose in run.keyframes)
    name = trajectory_name(world.seed, trajectory_index)
    write_trajectory(Path(out_dir) / name, images, run.keyframes[:, :2], run.keyframes[:, 2], cfg.jpeg_quality,
                     collision=run.collision)
    return {
        "name": name,
        "keyframes": int(len(run.keyframes)),
        "collisions": run.collisions,
        "contact_keyframes": int(run.collision.sum()),
        "bump_legs": run.bump_legs,
        "perturbed_legs": run.perturbed_legs,
        "complete": run.complete,
        "seconds": time.perf_counter() - started,
    }


# ---------------------------------------------------------------------------------------
# Datasets


def _generator_record(cfg: GenerateConfig) -> dict[str, Any]:
    """The config fields that determine the dataset's content (recorded in the manifest)."""
    record = to_dict(cfg)
    for key in ("out", "name", "workers", "progress"):
        record.pop(key)
    return record


# Fields that may change between runs on one folder: they add worlds or trajectories (`only`
# too: its trajectories are the full dataset's, and datasets written before it lack the key).
_EXTENDABLE = ("worlds", "trajectories", "first_world", "only")


def _check_resumable(out: Path, record: dict[str, Any]) -> dict[str, int]:
    """Existing world seeds of a dataset being resumed; refuses a folder made differently."""
    manifest = read_manifest(out)
    if manifest is None:
        return {}
    previous = manifest.extra.get("generator")
    if manifest.source != "sim" or not isinstance(previous, dict):
        raise ConfigError(f"`out` ({out}) holds a dataset not made by `lwmnav sim generate`; choose another folder")
    changed = [
        f"{key}: {previous.get(key)!r} -> {record[key]!r}"
        for key in record
        if key not in _EXTENDABLE and previous.get(key) != record[key]
    ]
    if changed:
        raise ConfigError(
            f"`out` ({out}) was generated with a different config ({'; '.join(changed)}); "
            "use another folder or the same settings to resume"
        )
    return dict(manifest.extra.get("world_seeds", {}))


def build_manifest(cfg: GenerateConfig, world_seeds: dict[str, int], name: str) -> DatasetManifest:
    return DatasetManifest(
        name=name,
        source="sim",
        metric_waypoint_spacing=cfg.keyframe_spacing_m,
        image_size=cfg.image_size,  # type: ignore[arg-type]
        keyframe_spacing_m=cfg.keyframe_spacing_m,
        camera=cfg.camera.describe(cfg.image_size),  # type: ignore[arg-type]
        extra={
            "sim_dataset_version": SIM_DATASET_VERSION,
            "held_out": cfg.held_out,
            "world_seeds": dict(sorted(world_seeds.items())),
            "robot_radius_m": cfg.robot_radius_m,
            "frame": "world x/y in metres, yaw in radians counter-clockwise from +x; MiniWorld X = x, Z = -y, dir = yaw",
            "generator": _generator_record(cfg),
        },
    )


# Worker processes keep the world they last built: consecutive tasks usually share it.
_WORKER: dict[str, Any] = {}


def _worker_init(cfg: GenerateConfig, out: str) -> None:
    _WORKER.clear()
    _WORKER.update(cfg=cfg, out=Path(out), world=None)


def _worker_run(task: tuple[int, int]) -> dict[str, Any]:
    world_seed, trajectory_index = task
    cfg: GenerateConfig = _WORKER["cfg"]
    world = _WORKER["world"]
    if world is None or world.seed != world_seed:
        world = generate_world(world_seed, cfg.world)
        _WORKER["world"] = world
    return generate_trajectory(world, trajectory_index, cfg, _WORKER["out"])


def _run_tasks(cfg: GenerateConfig, out: Path, tasks: list[tuple[int, int]]) -> Iterator[dict[str, Any]]:
    if cfg.workers == 1 or len(tasks) <= 1:
        _worker_init(cfg, str(out))
        for task in tasks:
            yield _worker_run(task)
        _WORKER.clear()
        return
    workers = min(cfg.workers, len(tasks))
    # Forking a process that has loaded MiniWorld's OpenGL context hangs; spawn starts clean.
    context = multiprocessing.get_context("spawn")
    chunk = max(1, min(cfg.trajectories, len(tasks) // (2 * workers)))
    with context.Pool(workers, initializer=_worker_init, initargs=(cfg, str(out))) as pool:
        yield from pool.imap_unordered(_worker_run, tasks, chunksize=chunk)


def generate_dataset(cfg: GenerateConfig) -> dict[str, Any]:
    """Write (or resume) an exploration dataset: trajectory folders + ``lwmnav_dataset.yaml``.

    Trajectory folders appear atomically, so an existing one is complete and is skipped.
    Returns a summary: trajectories written and skipped, keyframes, seconds, keyframes/s.
    """
    if not cfg.out:
        raise ConfigError("`out` must be a dataset folder path. Got ''")
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"`out` must be a folder. Got the file {out}")
    record = _generator_record(cfg)
    world_seeds = _check_resumable(out, record)
    world_seeds.update({world_name(seed): seed for seed in cfg.world_seeds()})
    all_tasks = [(seed, t) for seed in cfg.world_seeds() for t in range(cfg.trajectories)]
    if cfg.only:
        unknown = sorted(set(cfg.only) - {trajectory_name(*task) for task in all_tasks})
        if unknown:
            raise ConfigError(f"`only` names trajectories outside the {cfg.worlds} worlds x {cfg.trajectories} trajectories given: {unknown[:5]}")
        all_tasks = [task for task in all_tasks if trajectory_name(*task) in set(cfg.only)]
    name = cfg.name or out.resolve().name
    out.mkdir(parents=True, exist_ok=True)
    # Written first so that a partial dataset already says what it is.
    write_manifest(out, build_manifest(cfg, world_seeds, name))

    tasks = [task for task in all_tasks if not (out / trajectory_name(*task)).exists()]
    skipped = len(all_tasks) - len(tasks)
    started = time.perf_counter()
    keyframes = 0
    collisions = 0
    incomplete: list[str] = []
    with progress_bar(total=len(tasks), unit="traj", desc=f"sim {name}", disable=not cfg.progress or not tasks) as bar:
        for result in _run_tasks(cfg, out, tasks):
            keyframes += result["keyframes"]
            collisions += result["collisions"]
            if not result["complete"]:
                incomplete.append(result["name"])
            bar.set_postfix(keyframes=keyframes, refresh=False)
            bar.update(1)
    seconds = time.perf_counter() - started
    summary = {
        "out": str(out),
        "worlds": cfg.worlds,
        "trajectories": len(tasks),
        "skipped": skipped,
        "keyframes": keyframes,
        "collisions": collisions,
        "short_trajectories": incomplete,
        "seconds": round(seconds, 3),
        "keyframes_per_s": round(keyframes / seconds, 1) if seconds > 0 and keyframes else 0.0,
        "workers": cfg.workers,
    }
    print(
        f"{out}: wrote {len(tasks)} trajectories ({keyframes} keyframes) in {seconds:.1f} s "
        f"({summary['keyframes_per_s']} keyframes/s, {cfg.workers} worker(s)); "
        f"skipped {skipped} already complete; {cfg.worlds} {'held-out' if cfg.held_out else 'training'} worlds"
        + (f"; {len(incomplete)} trajectories shorter than {cfg.length_m} m" if incomplete else "")
    )
    return summary


__all__ = ["GenerateConfig", "SIM_DATASET_VERSION", "build_manifest", "generate_dataset", "generate_trajectory", "trajectory_name",
           "trajectory_rng", "world_name"]
