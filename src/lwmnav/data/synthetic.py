"""Small synthetic GNM datasets (smooth random drives, textured frames) for tests and benchmarks.

The frames depend on the pose (a colour field over the world seen through the heading), so
image content changes smoothly along a trajectory, as real video does. They carry no
navigation signal worth learning: use the simulator (``lwmnav sim generate``) for that.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lwmnav.actions import wrap_angle
from lwmnav.data.trajectory import DatasetManifest, write_manifest, write_trajectory


def smooth_drive(
    rng: np.random.Generator, length: int, spacing: float = 0.2, speed_jitter: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A unicycle path with slowly varying curvature, ``length`` poses ``spacing`` metres apart.

    ``speed_jitter`` > 0 varies the step length smoothly (fixed-rate recordings of a robot
    whose speed changes, as in RECON), by up to that fraction of ``spacing``.
    """
    curvature = np.cumsum(rng.normal(0.0, 0.08, size=length))
    curvature = np.clip(curvature - curvature.mean(), -0.8, 0.8)
    yaw = np.cumsum(np.concatenate([[rng.uniform(-np.pi, np.pi)], curvature[1:] * spacing]))
    speed = np.cumsum(rng.normal(0.0, 0.3, size=length - 1))
    speed = 1.0 + speed_jitter * np.tanh(speed - speed.mean())
    steps = (spacing * speed)[:, None] * np.stack([np.cos(yaw[:-1]), np.sin(yaw[:-1])], axis=1)
    position = np.concatenate([rng.uniform(-5, 5, size=(1, 2)), steps]).cumsum(axis=0)
    return position, wrap_angle(yaw)


def render_frame(x: float, y: float, yaw: float, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    u = np.linspace(-0.6, 0.6, w)[None, :]
    v = np.linspace(0.0, 1.0, h)[:, None]
    ang = yaw - u  # columns look along different bearings
    px = x + 3.0 * np.cos(ang) * (1 + v)
    py = y + 3.0 * np.sin(ang) * (1 + v)
    r = 0.5 + 0.5 * np.sin(0.9 * px + 0.3 * py)
    g = 0.5 + 0.5 * np.sin(0.7 * py - 0.2 * px + 1.0)
    b = 0.5 + 0.5 * np.cos(0.5 * (px + py)) * v
    return (np.stack([r, g, b], axis=-1) * 255).astype(np.uint8)


WALL_M = 6.0


def write_synthetic_dataset(
    root: Path,
    num_trajectories: int = 6,
    length: int = 80,
    image_size: tuple[int, int] = (64, 64),
    seed: int = 0,
    spacing: float = 0.2,
    collision: bool = True,
) -> Path:
    """``collision``: flag the keyframes outside a 12 m square as contacts (design.md §9), so the
    event head has labels to train on; the frames show no wall."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    for k in range(num_trajectories):
        n = int(rng.integers(max(2, length // 2), length + 1)) if k % 3 == 2 else length
        position, yaw = smooth_drive(rng, n, spacing)
        frames = (render_frame(px, py, pyaw, image_size) for (px, py), pyaw in zip(position, yaw))
        contact = (np.abs(position) > WALL_M).any(axis=1) if collision else None
        write_trajectory(root / f"traj_{k:03d}", frames, position, yaw, collision=contact)
    write_manifest(
        root,
        DatasetManifest(
            name=root.name,
            source="synthetic",
            metric_waypoint_spacing=spacing,
            image_size=image_size,
            keyframe_spacing_m=spacing,
        ),
    )
    return root
