"""The embedded simulator: procedural MiniWorld worlds, a unicycle robot, exploration datasets
and navigation episodes (design.md §8).

World frame: x/y in metres, yaw in radians counter-clockwise from +x ("x forward, y left" in
the robot frame); see :mod:`lwmnav.sim.layout` for the mapping to MiniWorld's X/Z axes.
Training worlds use seeds 0 … 999 999 and held-out worlds seeds ≥ 1 000 000
(:func:`train_world_seed`, :func:`held_out_world_seed`).

Importing this package does not load OpenGL; the first render does (headless, through EGL).
"""

from lwmnav.sim.episodes import Episode, EpisodeConfig, route_subgoals, sample_episode, sample_episodes
from lwmnav.sim.explore import Exploration, ExploreConfig, explore
from lwmnav.sim.generate import GenerateConfig, generate_dataset, generate_trajectory, trajectory_name, world_name
from lwmnav.sim.topdown import TopdownMapConfig, draw_map, render_world_map
from lwmnav.sim.layout import (
    HELD_OUT_SEED_START,
    TRAIN_SEED_COUNT,
    Area,
    Landmark,
    Portal,
    Rect,
    World,
    WorldConfig,
    generate_world,
    held_out_world_seed,
    is_held_out_seed,
    train_world_seed,
)
from lwmnav.sim.navgrid import NavGrid
from lwmnav.sim.render import Camera, Renderer, render
from lwmnav.sim.robot import Robot, StepResult, wrap_angle

__all__ = [
    "HELD_OUT_SEED_START",
    "TRAIN_SEED_COUNT",
    "Area",
    "Camera",
    "Episode",
    "EpisodeConfig",
    "Exploration",
    "ExploreConfig",
    "GenerateConfig",
    "Landmark",
    "TopdownMapConfig",
    "NavGrid",
    "Portal",
    "Rect",
    "Renderer",
    "Robot",
    "StepResult",
    "World",
    "WorldConfig",
    "draw_map",
    "explore",
    "generate_dataset",
    "generate_trajectory",
    "generate_world",
    "held_out_world_seed",
    "is_held_out_seed",
    "render",
    "render_world_map",
    "sample_episode",
    "route_subgoals",
    "sample_episodes",
    "train_world_seed",
    "trajectory_name",
    "world_name",
    "wrap_angle",
]
