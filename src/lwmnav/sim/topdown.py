"""Top-down maps of simulator worlds (floor plan, walls, landmarks, trajectories) as PNG."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from lwmnav.config import ConfigError, field, from_dict
from lwmnav.io import atomic_path
from lwmnav.sim.layout import BOX_COLORS, World, WorldConfig, generate_world, is_held_out_seed
from lwmnav.data.trajectory import list_trajectory_dirs, read_manifest, read_traj_data

_BOX_RGB = {
    "blue": (0.0, 0.0, 1.0),
    "green": (0.0, 0.8, 0.0),
    "grey": (0.39, 0.39, 0.39),
    "purple": (0.44, 0.15, 0.76),
    "red": (1.0, 0.0, 0.0),
    "yellow": (0.9, 0.85, 0.0),
}
assert set(_BOX_RGB) == set(BOX_COLORS)


@dataclass
class TopdownMapConfig:
    """A top-down map of one world, optionally with a dataset's trajectories in it.

    Attributes:
        dataset: dataset folder made by ``lwmnav sim generate``; its manifest gives the world
            seed and layout config, and the world's trajectories are drawn.
        world: which world of the dataset: its name (``w0003``) or index (``3``).
        seed: a world seed to draw without a dataset (uses ``layout``).
        layout: world layout config used with ``seed`` (a dataset records its own).
        out: PNG file to write.
        dpi: resolution of the PNG.
        max_trajectories: draw at most this many trajectories (0: all).
        show_nav_grid: shade the navigation grid's free cells for ``robot_radius_m``.
        robot_radius_m: robot radius for the navigation grid.
    """

    dataset: str = field("", help="dataset folder made by `lwmnav sim generate`")
    world: str = field("", help="world of the dataset: name (w0003) or index (3)")
    seed: int = field(-1, help="world seed to draw without a dataset (-1: none)")
    layout: WorldConfig = field(default_factory=WorldConfig, help="world layout config used with `seed`")
    out: str = field("", help="PNG file to write (required)")
    dpi: int = field(120, help="PNG resolution (dots per inch)")
    max_trajectories: int = field(0, help="draw at most this many trajectories (0: all)")
    show_nav_grid: bool = field(False, help="shade the navigation grid's free cells")
    robot_radius_m: float = field(0.25, help="robot radius (m) for the navigation grid")

    def __post_init__(self) -> None:
        if self.dpi < 20:
            raise ConfigError(f"`dpi` must be ≥ 20. Got {self.dpi}")
        if self.max_trajectories < 0:
            raise ConfigError(f"`max_trajectories` must be ≥ 0. Got {self.max_trajectories}")


def render_world_map(
    world: World,
    out: str | Path,
    trajectories: Mapping[str, np.ndarray] | None = None,
    *,
    title: str | None = None,
    dpi: int = 120,
    nav_grid_radius: float | None = None,
) -> Path:
    """Draw ``world`` from above and write a PNG (atomically).

    ``trajectories`` maps names to positions [T, 2] (world frame, metres).
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon, Rectangle

    b = world.bounds
    aspect = b.height / max(b.width, 1e-6)
    fig = Figure(figsize=(9, max(4.0, 9 * aspect + 0.8)))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    textures = sorted({a.floor_texture for a in world.areas if a.kind == "room"})
    palette = matplotlib.colormaps["Pastel1"]
    for area in world.areas:
        r = area.rect
        colour = (0.88, 0.88, 0.88) if area.kind == "corridor" else palette(textures.index(area.floor_texture) % palette.N)
        ax.add_patch(Rectangle((r.min_x, r.min_y), r.width, r.height, facecolor=colour, edgecolor="none", zorder=0))
        if area.kind == "room":
            ax.text(r.min_x + 0.15, r.max_y - 0.15, area.wall_texture, fontsize=6, va="top", color="0.35", zorder=1)
    if nav_grid_radius is not None:
        grid = world.nav_grid(nav_grid_radius)
        ny, nx = grid.free.shape
        extent = (grid.clearance.origin_x, grid.clearance.origin_x + nx * grid.cell,
                  grid.clearance.origin_y, grid.clearance.origin_y + ny * grid.cell)
        shade = np.ma.masked_where(~grid.free, np.ones(grid.free.shape))
        ax.imshow(shade, origin="lower", extent=extent, cmap="Greens", alpha=0.25, vmin=0, vmax=2, zorder=1, interpolation="nearest")
    for seg in world.walls:
        ax.plot(seg[:, 0], seg[:, 1], color="black", linewidth=1.6, solid_capstyle="butt", zorder=3)
    for lm in world.landmarks:
        if lm.kind == "box":
            half_l, half_w = lm.size[0] / 2, lm.size[2] / 2
            c, s = math.cos(lm.yaw), math.sin(lm.yaw)
            corners = [(lm.x + c * dx - s * dy, lm.y + s * dx + c * dy) for dx, dy in
                       ((half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w))]
            ax.add_patch(Polygon(corners, closed=True, facecolor=_BOX_RGB[lm.name], edgecolor="black", linewidth=0.5, zorder=4))
        elif lm.kind == "mesh":
            ax.add_patch(Circle((lm.x, lm.y), lm.radius, facecolor=(0.6, 0.4, 0.2), edgecolor="black", linewidth=0.5, zorder=4))
            ax.text(lm.x, lm.y, lm.name.replace("_", " "), fontsize=5, ha="center", va="center", zorder=5)
        else:
            half = lm.size[0] / 2
            dx, dy = -math.sin(lm.yaw) * half, math.cos(lm.yaw) * half
            ax.plot([lm.x - dx, lm.x + dx], [lm.y - dy, lm.y + dy], color="magenta", linewidth=3.5, zorder=4)
    if trajectories:
        colours = matplotlib.colormaps["tab10"]
        for k, (name, positions) in enumerate(sorted(trajectories.items())):
            positions = np.asarray(positions)
            colour = colours(k % 10)
            ax.plot(positions[:, 0], positions[:, 1], color=colour, linewidth=1.0, label=name, zorder=6)
            ax.plot(*positions[0], marker="o", color=colour, markersize=4, zorder=7)
            ax.plot(*positions[-1], marker="x", color=colour, markersize=5, zorder=7)
        if len(trajectories) <= 12:
            ax.legend(fontsize=6, loc="upper right", framealpha=0.8)
    split = "held-out" if is_held_out_seed(world.seed) else "training"
    ax.set_title(
        title or f"world seed {world.seed} ({split}): {len(world.rooms)} rooms, "
        f"{len(world.areas) - len(world.rooms)} corridors, {len(world.landmarks)} landmarks",
        fontsize=9,
    )
    ax.set_xlim(b.min_x - 0.5, b.max_x + 0.5)
    ax.set_ylim(b.min_y - 0.5, b.max_y + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return out


def _dataset_world(dataset: Path, world: str) -> tuple[int, WorldConfig, str]:
    manifest = read_manifest(dataset)
    if manifest is None or manifest.source != "sim" or "world_seeds" not in manifest.extra:
        raise ConfigError(f"`dataset` ({dataset}) has no simulator manifest (made by `lwmnav sim generate`)")
    seeds = manifest.extra["world_seeds"]
    key = f"w{int(world):04d}" if world.isdigit() else world
    if key not in seeds:
        raise ConfigError(f"`world` must be one of the dataset's worlds {sorted(seeds)}. Got {world!r}")
    layout = from_dict(WorldConfig, manifest.extra.get("generator", {}).get("world", {}))
    return int(seeds[key]), layout, key


def draw_map(cfg: TopdownMapConfig) -> Path:
    """Write the map ``cfg`` asks for; returns the PNG path."""
    if not cfg.out:
        raise ConfigError("`out` must be a PNG file path. Got ''")
    if bool(cfg.dataset) == (cfg.seed >= 0):
        raise ConfigError(f"give either `dataset` (with `world`) or `seed`. Got dataset={cfg.dataset!r}, seed={cfg.seed}")
    if cfg.dataset and not cfg.world:
        raise ConfigError("`world` must name a world of the dataset (e.g. w0003 or 3). Got ''")

    trajectories: dict[str, np.ndarray] = {}
    if cfg.dataset:
        dataset = Path(cfg.dataset)
        seed, layout, key = _dataset_world(dataset, cfg.world)
        for traj_dir in list_trajectory_dirs(dataset):
            if traj_dir.name.startswith(key + "_"):
                trajectories[traj_dir.name] = read_traj_data(traj_dir)[0]
        if cfg.max_trajectories:
            trajectories = dict(sorted(trajectories.items())[: cfg.max_trajectories])
    else:
        seed, layout = cfg.seed, cfg.layout
    world = generate_world(seed, layout)
    return render_world_map(
        world, cfg.out, trajectories, dpi=cfg.dpi, nav_grid_radius=cfg.robot_radius_m if cfg.show_nav_grid else None
    )
