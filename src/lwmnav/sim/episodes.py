"""Closed-loop navigation episodes (design.md §7): a start pose, a goal pose and the goal image.

Start and goal lie on free cells of the world's navigation grid (8-connected, obstacles
inflated by the robot radius plus a margin), in the same connected component, with a
shortest-path distance in ``[min_m, max_m]``. That distance is the grid path length between
the two cell centres, the reference for SPL. Episode ``i`` of a world depends only on
``(seed, world seed, i)``.

Route episodes (``subgoal_spacing_m`` > 0) also carry subgoals: poses every
``subgoal_spacing_m`` along the shortest path, each facing along the path where it lies (the
view a robot driving the route has there), with their images. They are the nodes of the
topological route ViNT and NoMaD deploy with (images recorded on an earlier traversal).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from lwmnav.config import ConfigError, field
from lwmnav.sim.layout import World
from lwmnav.sim.render import Renderer


@dataclass
class EpisodeConfig:
    """How navigation episodes are drawn: the simulator's sampler and the benchmark's
    ``episodes`` section (``lwmnav eval nav --episodes.min-m 3``) are this one class.

    Attributes:
        count: the benchmark: episodes per navigator, spread round-robin over its worlds
            (episode k is episode k // worlds of world k % worlds); :func:`sample_episodes`:
            episodes of its one world.
        min_m / max_m: range of the start→goal shortest-path distance.
        seed: seeds the draw (episode ``i`` depends only on seed, world seed and ``i``).
        robot_radius_m: robot radius the navigation grid is inflated by (the benchmark's disc
            robot has it too).
        margin_m: clearance beyond the radius that start and goal cells keep.
        goal_heading: "arrival" faces along the last step of the shortest path (the view the
            robot has when it arrives); "random" draws the goal yaw uniformly.
        start_heading: "departure" faces the point of the shortest path ``departure_m`` ahead
            (the robot sets off along its route: the goal is ahead, as in the training data's
            (observation, goal) pairs); "random" draws it (the goal is then mostly out of
            view). Both draw the same random numbers, so the start and goal cells do not change.
        departure_m: how far along the path the "departure" heading looks.
        max_tries: start cells tried per episode before giving up.
    """

    count: int = field(100, help="episodes: per navigator in the benchmark (spread round-robin over its worlds), per world when one world is sampled")
    min_m: float = field(1.5, help="shortest allowed start-goal shortest-path distance (m)")
    max_m: float = field(10.0, help="longest allowed start-goal shortest-path distance (m)")
    seed: int = field(0, help="seed of the episode draw (same seed, same episodes)")
    robot_radius_m: float = field(0.25, help="radius (m) of the disc robot, which the grid is inflated by")
    margin_m: float = field(0.05, help="clearance (m) beyond the radius that start and goal keep")
    goal_heading: Literal["arrival", "random"] = field("arrival", help="goal yaw: arrival (along the path's last step) or random")
    start_heading: Literal["departure", "random"] = field("departure", help="start yaw: departure (towards the path point departure_m ahead) or random")
    departure_m: float = field(1.0, help="distance (m) along the path that the departure heading faces")
    max_tries: int = field(50, help="start cells tried per episode before giving up")

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ConfigError(f"`count` must be ≥ 1. Got {self.count}")
        if not 0 <= self.min_m <= self.max_m:
            raise ConfigError(f"`min_m` and `max_m` must satisfy 0 ≤ min_m ≤ max_m. Got {self.min_m}, {self.max_m}")
        if self.max_m <= 0:
            raise ConfigError(f"`max_m` must be > 0. Got {self.max_m}")
        if self.seed < 0:
            raise ConfigError(f"`seed` must be ≥ 0. Got {self.seed}")
        if not 0.05 <= self.robot_radius_m <= 0.5:
            raise ConfigError(f"`robot_radius_m` must be in [0.05, 0.5]. Got {self.robot_radius_m}")
        if self.margin_m < 0:
            raise ConfigError(f"`margin_m` must be ≥ 0. Got {self.margin_m}")
        if self.goal_heading not in ("random", "arrival"):
            raise ConfigError(f"`goal_heading` must be one of ['arrival', 'random']. Got {self.goal_heading!r}")
        if self.start_heading not in ("random", "departure"):
            raise ConfigError(f"`start_heading` must be one of ['departure', 'random']. Got {self.start_heading!r}")
        if self.departure_m <= 0:
            raise ConfigError(f"`departure_m` must be > 0. Got {self.departure_m}")
        if self.max_tries < 1:
            raise ConfigError(f"`max_tries` must be ≥ 1. Got {self.max_tries}")


@dataclass
class Episode:
    """One navigation task. Poses are (x, y, yaw) in the world frame."""

    world_seed: int
    index: int
    start: np.ndarray  # [3]
    goal: np.ndarray  # [3]
    shortest_path_m: float
    shortest_path: np.ndarray  # [K, 2] grid cell centres from start to goal
    goal_image: np.ndarray | None = None  # uint8 [H, W, 3]
    subgoals: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))  # [S, 3] route poses before the goal
    subgoal_images: list[np.ndarray] = dataclasses.field(default_factory=list)  # uint8 [H, W, 3] each


def sample_episode(world: World, index: int, cfg: EpisodeConfig, subgoal_spacing_m: float = 0.0) -> Episode:
    """Episode ``index`` of ``world`` (without its goal image); ``subgoal_spacing_m`` > 0 makes
    it a route episode."""
    grid = world.nav_grid(cfg.robot_radius_m, cfg.margin_m)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, world.seed, index]))
    for _attempt in range(cfg.max_tries):
        start_cell = grid.random_free_cell(rng)
        tree = grid.paths_from(start_cell)
        distance = tree.distance.ravel()
        candidates = np.flatnonzero((distance >= cfg.min_m) & (distance <= cfg.max_m))
        if candidates.size == 0:
            continue
        goal_cell = divmod(int(candidates[rng.integers(candidates.size)]), grid.free.shape[1])
        path, length = tree.path_to(goal_cell)
        start_yaw = float(rng.uniform(-math.pi, math.pi))
        if cfg.start_heading == "departure" and len(path) > 1:
            travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
            ahead = path[min(int(np.searchsorted(travelled, cfg.departure_m)), len(path) - 1)]
            start_yaw = math.atan2(ahead[1] - path[0, 1], ahead[0] - path[0, 0])
        if cfg.goal_heading == "arrival" and len(path) > 1:
            goal_yaw = math.atan2(path[-1, 1] - path[-2, 1], path[-1, 0] - path[-2, 0])
        else:
            goal_yaw = float(rng.uniform(-math.pi, math.pi))
        return Episode(
            world_seed=world.seed,
            index=index,
            start=np.array([*grid.center(*start_cell), start_yaw]),
            goal=np.array([*grid.center(*goal_cell), goal_yaw]),
            shortest_path_m=length,
            shortest_path=path,
            subgoals=route_subgoals(path, subgoal_spacing_m),
        )
    raise ValueError(
        f"world {world.seed}: no start/goal pair with a shortest path in [{cfg.min_m}, {cfg.max_m}] m "
        f"after {cfg.max_tries} tries; the world may be too small for that range"
    )


def arc_length(path: np.ndarray) -> np.ndarray:
    """Distance travelled along the polyline ``path`` [K, 2] at each of its points: [K], from 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def points_along(path: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """Points [n, 2] at ``distances`` along the polyline ``path`` [K, 2] (clamped to its ends)."""
    travelled = arc_length(path)
    return np.stack([np.interp(distances, travelled, path[:, 0]), np.interp(distances, travelled, path[:, 1])], axis=1)


def route_subgoals(path: np.ndarray, spacing_m: float, look_back_m: float = 0.2) -> np.ndarray:
    """Poses [S, 3] every ``spacing_m`` along the polyline ``path`` [K, 2], short of its end.

    Each faces along the path: from the point ``look_back_m`` before it. A subgoal closer
    than half a spacing to the end is left out (the goal itself follows). ``spacing_m`` 0:
    none.
    """
    if spacing_m <= 0 or len(path) < 2:
        return np.zeros((0, 3))
    total = float(arc_length(path)[-1])
    s = spacing_m * np.arange(1, int(total / spacing_m) + 1)
    s = s[s <= total - 0.5 * spacing_m]
    xy, before = points_along(path, s), points_along(path, np.maximum(s - look_back_m, 0.0))
    yaw = np.arctan2(xy[:, 1] - before[:, 1], xy[:, 0] - before[:, 0])
    return np.concatenate([xy, yaw[:, None]], axis=1)


def sample_episodes(world: World, cfg: EpisodeConfig, renderer: Renderer | None = None,
                    subgoal_spacing_m: float = 0.0) -> list[Episode]:
    """``cfg.count`` episodes of ``world``; with a ``renderer``, each carries its goal image
    (and its subgoals' images). ``subgoal_spacing_m`` > 0: route episodes."""
    if renderer is not None and renderer.world is not world:
        raise ValueError("the renderer must render the episodes' world")
    if subgoal_spacing_m < 0:
        raise ConfigError(f"`subgoal_spacing_m` must be ≥ 0 (0: no subgoals). Got {subgoal_spacing_m}")
    episodes = [sample_episode(world, i, cfg, subgoal_spacing_m) for i in range(cfg.count)]
    if renderer is not None:
        for episode in episodes:
            episode.goal_image = renderer.render(episode.goal)
            episode.subgoal_images = [renderer.render(pose) for pose in episode.subgoals]
    return episodes
