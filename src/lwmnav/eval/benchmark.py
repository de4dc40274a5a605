"""The closed-loop navigation benchmark in the embedded simulator (``docs/design.md``, "The
benchmark's rules"): its config, the episodes, the controller that drives the robot towards a
navigator's waypoints, the episode runner, and ``lwmnav eval nav`` (``nav.json``, ``nav.md``,
maps; rescoring a saved run).

The benchmark
-------------
Episodes come from :func:`lwmnav.sim.sample_episodes` in held-out worlds (episode ``k`` is
episode ``k // worlds`` of world ``k % worlds``), so every navigator gets the same episodes
and the same seed gives the same episodes. Their shortest paths span the strata easy
1.5–3 m, medium 3–5 m and hard 5–10 m. At each control step the current view is rendered,
the navigator answers (:class:`lwmnav.navigate.api.Answer`), and unless it says STOP the
robot drives towards the first ``execute_waypoints`` of its waypoints, one after the other,
with a proportional heading controller (speed and turn-rate limits, turning in place when
the target is far off its heading) in ticks of ``dt_s`` through :meth:`lwmnav.sim.Robot.step`,
so walls and landmarks stop it and every contact is counted. A control step ends when the
last executed waypoint is reached or after ``max_step_time_s``. By default a motion into an
obstacle ends at the contact and the control step ends there, as on a bumper; with
``slide_on_contact`` the robot slides along it (Habitat's ``allow_sliding``, which lets a
robot wander along walls into goals) and the step goes on. After every control step the
navigator hears the robot's bumper (:meth:`Navigator.sense_contact`: the touching sector of
three over the front half, or None); navigators that see only images ignore it. Before every
answer it also hears the robot's wheel odometry (:meth:`Navigator.sense_odometry`,
:class:`WheelOdometry`: the pose since the start, with ``odometry_noise``). Waypoint yaw is
not tracked.

Success (``success_rule``): by default the episode ends at the navigator's first STOP, and
succeeds when the robot then stands within ``stop_radius_m`` (1 m) of the goal position, as
in Habitat's ImageNav; otherwise it ends after ``max_steps`` control steps, a failure. The
rule ``reach`` is the paper's: success as soon as the robot is within ``success_radius_m``
(0.5 m) of the goal (checked every tick), so that runs compare with earlier results; a STOP
then ends the episode as a failure. Under either rule every record keeps whether the robot
stopped, the nearest it came at any tick (the reach rate), and whether the episode is
NRNS-straight (:func:`is_straight`).

Route mode (``subgoal_spacing_m`` > 0) gives the navigator the images of subgoals every
``subgoal_spacing_m`` along the shortest path, one at a time, as ViNT and NoMaD deploy with a
topological route: it starts with the first subgoal's image (:meth:`Navigator.reset`), and
once the robot is within ``subgoal_radius_m`` of the current subgoal the control step ends and
``reset`` is called with the next one (the goal image last). The switch uses the simulator's
pose (known progress along the route, where ViNT localises with its distance head), the
same for every navigator; success is still judged on the goal alone.

The navigators are in :mod:`lwmnav.navigate`, the metrics, tables and maps in
:mod:`lwmnav.eval.nav_metrics`, LPIPS in :mod:`lwmnav.eval.lpips_metric`.

Over 600 lines because the benchmark's protocol is one piece: its config (some 40 documented
fields and their checks), the episode runner, its worker processes and the files it writes; the
controller, odometry and plan check are :mod:`lwmnav.eval.controller`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence

import numpy as np

from lwmnav.actions import to_world_frame
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.eval.nav_metrics import (
    breakdowns,
    FAILURE_NOTE,
    EpisodeRecord,
    draw_episode,
    failure_table,
    length_table,
    markdown_table,
    nav_metrics,
    shape_table,
    sight_table,
)
from lwmnav.eval.controller import BUMPER_SECTORS, ODOMETRY_STREAM, PLAN_CHECK_M, ControllerConfig, WheelOdometry, drive, plan_blocked
from lwmnav.eval.lpips_metric import LpipsMetric
from lwmnav.eval.nav_resume import PartialRun
from lwmnav.navigate.api import Navigator, as_answer
from lwmnav.navigate.specs import build_navigator
from lwmnav.models.device import DEVICE_HELP, check_device_name, resolve_device
from lwmnav.models.registry import Precision, check_precision
from lwmnav.io import atomic_write_json, atomic_write_text
from lwmnav.machine import cpu_model
from lwmnav.sim.episodes import Episode, EpisodeConfig, sample_episodes
from lwmnav.sim.layout import (
    TRAIN_SEED_COUNT,
    World,
    WorldConfig,
    generate_world,
    held_out_world_seed,
    train_world_seed,
)
from lwmnav.sim.render import Camera, Renderer
from lwmnav.sim.robot import Robot, wrap_angle
from lwmnav.progress import progress_bar


# ---------------------------------------------------------------------------------------
# Config


@dataclass
class CameraConfig:
    """The robot's camera in the benchmark, as in the training dataset (``camera`` section)."""

    image_size: int = field(64, help="rendered view size (px, square); navigators resize to their model's")
    height_m: float = field(0.5, help="camera height (m), as in the training dataset")
    fov_deg: float = field(90.0, help="vertical field of view (deg), as in the training dataset")
    jpeg_quality: int = field(95, help="JPEG quality the views go through, as the dataset's keyframes (0: raw)")

    def __post_init__(self) -> None:
        if not 16 <= self.image_size <= 1024:
            raise ConfigError(f"`image_size` must be in [16, 1024] pixels. Got {self.image_size}")
        if not 0.05 <= self.height_m <= 2.0:
            raise ConfigError(f"`height_m` must be in [0.05, 2.0]. Got {self.height_m}")
        if not 10 <= self.fov_deg <= 150:
            raise ConfigError(f"`fov_deg` must be in [10, 150]. Got {self.fov_deg}")
        if not 0 <= self.jpeg_quality <= 100:
            raise ConfigError(f"`jpeg_quality` must be in [0, 100] (0: raw renders). Got {self.jpeg_quality}")

    @property
    def camera(self) -> Camera:
        return Camera(height_m=self.height_m, fov_deg=self.fov_deg)


@dataclass
class SuccessConfig:
    """When an episode ends and whether it succeeded (``success`` section).

    ``rule`` "stop" (default): the episode ends at the navigator's first STOP and succeeds when
    the robot then stands within ``stop_radius_m`` of the goal (Habitat's ImageNav); "reach":
    it succeeds as soon as the robot is within ``reach_radius_m`` (the paper's rule,
    comparable with earlier results). ``reach_radius_m`` also gives the reach rate under either
    rule. ``max_steps`` control steps (``act`` calls) are the budget.
    """

    rule: Literal["stop", "reach"] = field("stop", help="stop: success is STOP within stop_radius_m (Habitat's ImageNav); reach: within reach_radius_m at any moment (the paper's rule)")
    stop_radius_m: float = field(1.0, help="stop rule: a STOP within this distance (m) of the goal succeeds")
    reach_radius_m: float = field(0.5, help="reach rule (and the reach rate): within this distance (m) of the goal at any moment")
    max_steps: int = field(80, help="control steps (act calls) per episode: 80 steps of the nominal 0.4 m are 32 m, over 3x the hardest stratum's 10 m")

    def __post_init__(self) -> None:
        if self.rule not in ("stop", "reach"):
            raise ConfigError(f"`rule` must be stop or reach. Got {self.rule!r}")
        for name in ("stop_radius_m", "reach_radius_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if self.max_steps < 1:
            raise ConfigError(f"`max_steps` must be ≥ 1. Got {self.max_steps}")


@dataclass
class RouteConfig:
    """Route mode (``route`` section): subgoal images along the shortest path, handed over one
    at a time, as ViNT and NoMaD deploy with a topological route."""

    subgoal_spacing_m: float = field(0.0, help="a subgoal image every this many metres along the shortest path (0: goal image only)")
    subgoal_radius_m: float = field(0.5, help="the next subgoal is given within this distance (m) of the current one")

    def __post_init__(self) -> None:
        if self.subgoal_spacing_m < 0:
            raise ConfigError(f"`subgoal_spacing_m` must be ≥ 0 (0: no subgoals). Got {self.subgoal_spacing_m}")
        if self.subgoal_radius_m <= 0:
            raise ConfigError(f"`subgoal_radius_m` must be > 0. Got {self.subgoal_radius_m}")


#: ``eval nav``'s flat fields before they moved into sections: old name → new dotted path.
#: Old flags, presets and saved nav.json configs still load (design.md §7).
RENAMED_NAV_FIELDS = {
    "episodes": "episodes.count", "min_m": "episodes.min_m", "max_m": "episodes.max_m", "seed": "episodes.seed",
    "goal_heading": "episodes.goal_heading", "start_heading": "episodes.start_heading",
    "robot_radius_m": "episodes.robot_radius_m", "margin_m": "episodes.margin_m",
    "image_size": "camera.image_size", "camera_height_m": "camera.height_m", "fov_deg": "camera.fov_deg",
    "jpeg_quality": "camera.jpeg_quality",
    **{name: f"controller.{name}" for name in ("execute_waypoints", "dt_s", "max_step_time_s", "max_speed_mps", "max_turn_rate",
                                                "heading_gain", "speed_gain", "turn_in_place_deg", "waypoint_tolerance_m",
                                                "slide_on_contact", "odometry_noise")},
    "success_rule": "success.rule", "stop_radius_m": "success.stop_radius_m", "success_radius_m": "success.reach_radius_m",
    "max_steps": "success.max_steps",
    "subgoal_spacing_m": "route.subgoal_spacing_m", "subgoal_radius_m": "route.subgoal_radius_m",
}


@dataclass
class NavConfig:
    """Closed-loop navigation benchmark in the embedded simulator (design.md §7), one section
    per concern: ``episodes`` (the draw, :class:`lwmnav.sim.EpisodeConfig`), ``camera``,
    ``controller`` (:class:`lwmnav.eval.controller.ControllerConfig`), ``success`` (the rule and
    the step budget) and ``route``; the worlds and the outputs are top-level fields.

    Attributes:
        worlds: number of worlds the episodes are spread over (episode k is episode
            k // worlds of world k % worlds).
        first_world: index of the first world within its seed range.
        held_out: held-out world seeds (≥ 1 000 000); false uses training worlds (to measure
            the generalisation gap).
        length_edges_m: inner edges of the shortest-path strata SR is also broken down by
            (the outer edges are ``episodes.min_m`` and ``episodes.max_m``): easy, medium, hard.
        floor: the row that is the vision-free floor; the tables give SR against it.
        maps: top-down PNGs of the first episodes, every navigator's path drawn.
        lpips_backbone: a torchvision AlexNet state dict (``features.*``); given, every episode
            records the smallest LPIPS of any view to the goal image, and each navigator the mean
            of it over its successful episodes (the paper's metric). Empty: no LPIPS.
        out: output folder (nav.json, nav.md, maps/).
        progress: show a progress bar.
        workers: processes running the worlds side by side.
        world: how worlds are laid out (as in the training dataset).

    The fields were flat before they moved into sections; :data:`RENAMED_NAV_FIELDS` says where
    each went, and the old names still load.
    """

    renamed_fields = RENAMED_NAV_FIELDS

    episodes: EpisodeConfig = field(default_factory=EpisodeConfig, help="the episode draw")
    camera: CameraConfig = field(default_factory=CameraConfig, help="the robot's camera")
    controller: ControllerConfig = field(default_factory=ControllerConfig, help="how the robot drives through the waypoints")
    success: SuccessConfig = field(default_factory=SuccessConfig, help="when an episode ends and whether it succeeded")
    route: RouteConfig = field(default_factory=RouteConfig, help="route mode: subgoal images handed over along the shortest path")
    worlds: int = field(10, help="number of worlds the episodes are spread over")
    first_world: int = field(0, help="index of the first world within its seed range")
    held_out: bool = field(True, help="use held-out world seeds (>= 1000000); false: training worlds")
    length_edges_m: list[float] = field(default_factory=lambda: [3.0, 5.0],
                                        help="inner edges (m) of the shortest-path strata SR is broken down by (3, 5: easy 1.5-3, medium 3-5, hard 5-10 m)")
    floor: str = field("", help="the navigator row that is the vision-free floor (e.g. the blind robot); tables give every SR against it")
    maps: int = field(4, help="top-down PNGs of the first episodes with every navigator's path")
    lpips_backbone: str = field("", help="torchvision AlexNet state dict (features.*) for LPIPS to the goal image (empty: no LPIPS)")
    out: str = field("runs/eval-nav", help="output folder (nav.json, nav.md, maps/)")
    progress: bool = field(True, help="show a progress bar")
    workers: int = field(1, help="processes running the worlds side by side (spawn, one torch thread each; eval nav's navigator specs only); the records do not depend on it for deterministic navigators")
    world: WorldConfig = field(default_factory=WorldConfig, help="how worlds are laid out")

    def __post_init__(self) -> None:
        for name in ("worlds", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`{name}` must be ≥ 1. Got {getattr(self, name)}")
        for name in ("first_world", "maps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"`{name}` must be ≥ 0. Got {getattr(self, name)}")
        if not self.held_out and self.first_world + self.worlds > TRAIN_SEED_COUNT:
            raise ConfigError(f"`first_world` + `worlds` must be ≤ {TRAIN_SEED_COUNT} for training worlds. "
                              f"Got {self.first_world + self.worlds}")
        if list(self.length_edges_m) != sorted(set(self.length_edges_m)):
            raise ConfigError(f"`length_edges_m` must be increasing. Got {self.length_edges_m}")

    @property
    def reach_radius_m(self) -> float | None:
        """The radius at which reaching the goal ends the episode (the reach rule), else None."""
        return self.success.reach_radius_m if self.success.rule == "reach" else None

    def episode_config(self, count: int) -> EpisodeConfig:
        """The episode draw for one world of ``count`` episodes."""
        return dataclasses.replace(self.episodes, count=count)

    def world_seeds(self) -> list[int]:
        seed_of = held_out_world_seed if self.held_out else train_world_seed
        return [seed_of(self.first_world + k) for k in range(self.worlds)]


@dataclass
class EvalNavConfig(NavConfig):
    """`lwmnav eval nav`: the navigators (specs, see :func:`build_navigator`) and the benchmark."""

    navigators: list[str] = field(default_factory=lambda: ["oracle", "still"],
                                  help="navigator specs: oracle, still, ahead[:stop_m=D|median], planner:RUN[:contact_weight=λ], policy:RUN, bc:RUN, nomad:RUN[:seed=N], onnx:FILE.onnx[:threads=N][:seed=N], reflex:SPEC, memory:planner:RUN, search:SPEC, blindfold:SPEC (NAME=SPEC names one)")
    device: str = field("auto", help="the learned navigators' " + DEVICE_HELP)
    precision: Precision = field("float32", help="inference precision of LWM planners: float32 or bfloat16 (faster on CPUs with AMX)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.navigators:
            raise ConfigError("`navigators` must list at least one navigator spec. Got []")
        check_precision(self.precision)
        check_device_name(self.device)

    @property
    def torch_device(self) -> str:
        """:attr:`device` as torch names it on this machine ("auto" resolved)."""
        return str(resolve_device(self.device))


# ---------------------------------------------------------------------------------------
# Episodes


def nav_episodes(cfg: NavConfig, render_goals: bool = True) -> list[tuple[World, Episode]]:
    """The benchmark's episodes in order: episode k is episode k // worlds of world k % worlds
    (goal images rendered at ``cfg.camera.image_size`` when ``render_goals``)."""
    seeds = cfg.world_seeds()
    count = cfg.episodes.count
    per_world = [len(range(w, count, cfg.worlds)) for w in range(cfg.worlds)]
    by_world: list[list[Episode]] = []
    worlds: list[World] = []
    for w, seed in enumerate(seeds):
        world = generate_world(seed, cfg.world)
        worlds.append(world)
        if per_world[w] == 0:
            by_world.append([])
            continue
        renderer = Renderer(world, cfg.camera.image_size, cfg.camera.camera) if render_goals else None
        by_world.append(sample_episodes(world, cfg.episode_config(per_world[w]), renderer, cfg.route.subgoal_spacing_m))
    return [(worlds[k % cfg.worlds], by_world[k % cfg.worlds][k // cfg.worlds]) for k in range(count)]


def median_path_m(episodes: Sequence[tuple[World, Episode]]) -> float:
    """The median shortest path of the episodes (to the mm): the blind floor's stop distance
    (``ahead:stop_m=median``), a constant of the benchmark, not of an episode."""
    return round(float(np.median([ep.shortest_path_m for _, ep in episodes])), 3)


def camera_image(image: np.ndarray, quality: int) -> np.ndarray:
    """A render as the camera delivers it: through JPEG at ``quality``, as the dataset's keyframes (0: raw)."""
    if not quality:
        return image
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    buf.seek(0)
    with Image.open(buf) as im:
        return np.array(im.convert("RGB"))


def _ssim(a: np.ndarray, b: np.ndarray) -> float:
    from skimage.metrics import structural_similarity

    if a.shape != b.shape:
        from PIL import Image

        a = np.asarray(Image.fromarray(a).resize((b.shape[1], b.shape[0]), Image.BILINEAR))
    return float(structural_similarity(a, b, channel_axis=2, data_range=255))


#: NRNS's straight episodes: shortest/Euclidean below this ratio, goal view within this angle of the start heading
STRAIGHT_RATIO = 1.2
STRAIGHT_DEG = 45.0


def is_straight(world: World, episode: Episode) -> bool:
    """NRNS's straight episode: shortest path / Euclidean distance < ``STRAIGHT_RATIO`` and the
    goal view's heading within ``STRAIGHT_DEG`` of the start heading (a blind robot solves
    these; only vision solves the curved ones)."""
    euclid = float(np.linalg.norm(np.asarray(episode.goal[:2], dtype=np.float64) - np.asarray(episode.start[:2], dtype=np.float64)))
    ratio = float(episode.shortest_path_m) / euclid if euclid > 0 else math.inf
    turn = abs(wrap_angle(float(episode.goal[2]) - float(episode.start[2])))
    return bool(ratio < STRAIGHT_RATIO and math.degrees(turn) <= STRAIGHT_DEG)


def run_episode(navigator: Navigator, world: World, episode: Episode, cfg: NavConfig, renderer: Renderer | None = None,
                name: str = "", position: int = 0, lpips: LpipsMetric | None = None) -> EpisodeRecord:
    """One closed-loop episode of ``navigator`` (see the module docstring for the rules);
    with ``lpips``, the record holds the smallest LPIPS of any view (the start's included) to
    the goal image."""
    renderer = renderer or Renderer(world, cfg.camera.image_size, cfg.camera.camera)
    robot = Robot(world, episode.start, radius=cfg.episodes.robot_radius_m, slide=cfg.controller.slide_on_contact)
    goal_xy = np.asarray(episode.goal[:2], dtype=np.float64)
    goal_image = episode.goal_image if episode.goal_image is not None else renderer.render(episode.goal)
    goal_image = camera_image(goal_image, cfg.camera.jpeg_quality)
    # Route mode: the subgoals' images, then the goal's, handed over one at a time.
    subgoal_images = episode.subgoal_images
    if len(subgoal_images) != len(episode.subgoals):
        subgoal_images = [renderer.render(pose) for pose in episode.subgoals]
    route_xy = [np.asarray(pose[:2], dtype=np.float64) for pose in episode.subgoals]
    route_images = [camera_image(im, cfg.camera.jpeg_quality) for im in subgoal_images] + [goal_image]
    current = 0  # index into route_images; route_xy[current] while a subgoal is current
    navigator.bind(world, episode, lambda: robot.pose)
    navigator.reset(route_images[0])
    # Only navigators that remember the goal read the odometry; its noise has its own stream.
    sense_odometry = getattr(navigator, "sense_odometry", None)
    odometry = WheelOdometry(robot.pose, cfg.controller.odometry_noise, np.random.default_rng(
        np.random.SeedSequence([cfg.episodes.seed, int(episode.world_seed), int(episode.index), ODOMETRY_STREAM])))
    who = name or type(navigator).__name__

    path = [list(robot.pose)]
    act_ms: list[float] = []
    goal_distances: list[float | None] = []
    travelled, contacts, collision_steps, in_contact = 0.0, 0, 0, False
    plans_checked = plans_blocked = 0
    closest = math.hypot(goal_xy[0] - robot.x, goal_xy[1] - robot.y)
    reached = cfg.reach_radius_m is not None and closest <= cfg.reach_radius_m  # the reach rule ends the episode at once
    stopped = False
    view = camera_image(renderer.render(robot.pose), cfg.camera.jpeg_quality)
    views = [view] if lpips is not None else None
    steps = 0
    while not reached and steps < cfg.success.max_steps:
        if sense_odometry is not None:
            sense_odometry(odometry.pose)
        t0 = time.perf_counter()
        answer = as_answer(navigator.act(view), f"navigator {who}")
        act_ms.append(1000 * (time.perf_counter() - t0))
        goal_distances.append(None if answer.goal_distance_m is None else float(f"{answer.goal_distance_m:.5g}"))
        steps += 1
        if answer.stop:
            stopped = True
            break
        waypoints = answer.waypoints
        if not in_contact:  # pinned against a wall, every answer would touch it
            plans_checked += 1
            plans_blocked += plan_blocked(world, robot.pose, waypoints, cfg.episodes.robot_radius_m)
        executed = waypoints[: cfg.controller.execute_waypoints]
        targets = to_world_frame(np.array(robot.pose[:2]), robot.yaw, executed)[:, :2]
        subgoal_xy = route_xy[current] if current < len(route_xy) else None
        moved = drive(robot, targets, cfg.controller, goal_xy, in_contact, cfg.reach_radius_m, subgoal_xy, cfg.route.subgoal_radius_m)
        travelled += moved.travelled_m
        contacts += moved.contacts
        collision_steps += int(moved.in_contact)
        closest = min(closest, moved.closest_m)
        in_contact, reached = moved.in_contact, moved.reached_goal
        if moved.reached_subgoal and not reached:
            current += 1
            getattr(navigator, "next_goal", navigator.reset)(route_images[current])
        if not reached:
            navigator.sense_contact(robot.bumper(BUMPER_SECTORS))
        path.append(list(robot.pose))
        odometry.update(robot.pose)
        view = camera_image(renderer.render(robot.pose), cfg.camera.jpeg_quality)
        if views is not None:
            views.append(view)
    final = math.hypot(goal_xy[0] - robot.x, goal_xy[1] - robot.y)
    success = reached if cfg.success.rule == "reach" else stopped and final <= cfg.success.stop_radius_m
    shortest = float(episode.shortest_path_m)
    spl = float(success) * shortest / max(shortest, travelled) if shortest > 0 else float(success)
    return EpisodeRecord(
        navigator=who,
        episode=position,
        world_seed=int(episode.world_seed),
        index=int(episode.index),
        start=[round(float(v), 4) for v in episode.start],
        goal=[round(float(v), 4) for v in episode.goal],
        shortest_path_m=shortest,
        start_distance_m=float(np.linalg.norm(np.asarray(episode.start[:2]) - goal_xy)),
        success=bool(success),
        spl=spl,
        steps=steps,
        path_length_m=travelled,
        final_distance_m=final,
        collisions=contacts,
        collision_steps=collision_steps,
        ssim=_ssim(view, goal_image),
        act_ms_median=float(np.median(act_ms)) if act_ms else 0.0,
        act_ms_p90=float(np.percentile(act_ms, 90)) if act_ms else 0.0,
        path=[[round(float(v), 4) for v in p] for p in path],
        subgoals=len(route_xy),
        subgoals_reached=len(route_xy) if success else current,
        plans_checked=plans_checked,
        plans_blocked=plans_blocked,
        goal_in_sight=world.line_of_sight(episode.start, episode.goal),
        ended_in_contact=bool(in_contact),
        lpips_min=lpips.min_distance(views, goal_image) if lpips is not None else None,
        stopped=stopped,
        closest_m=float(closest),
        straight=is_straight(world, episode),
        success_rule=cfg.success.rule,
        goal_distances=goal_distances,
        act_ms=act_ms,
    )


# ---------------------------------------------------------------------------------------
# Outputs


def _summary_lines(cfg: NavConfig, seeds: Sequence[int], maps: Sequence[str]) -> list[str]:
    split = "held-out" if cfg.held_out else "training"
    ep, ok, route, ctl = cfg.episodes, cfg.success, cfg.route, cfg.controller
    return [
        f"{ep.count} episodes per navigator in {len(seeds)} {split} worlds (seeds {seeds[0]}…{seeds[-1]}), "
        f"shortest path {ep.min_m:g}–{ep.max_m:g} m, start heading {ep.start_heading}, goal heading {ep.goal_heading}, seed {ep.seed}; "
        + (f"route mode: subgoal images every {route.subgoal_spacing_m:g} m along the shortest path, the next one given "
           f"within {route.subgoal_radius_m:g} m of the current one; " if route.subgoal_spacing_m > 0 else "")
        + (f"success: STOP within {ok.stop_radius_m:g} m of the goal in ≤ {ok.max_steps} control steps (the episode ends at "
           f"the first STOP); reach: within {ok.reach_radius_m:g} m at any moment; "
           if ok.rule == "stop" else
           f"success (reach rule): within {ok.reach_radius_m:g} m of the goal at any moment in ≤ {ok.max_steps} control steps; ")
        + ("the robot slides along obstacles; " if ctl.slide_on_contact else "no sliding: a motion into an obstacle ends at the contact; ")
        + f"{ctl.execute_waypoints} waypoint(s) executed per step, views {cfg.camera.image_size}×{cfg.camera.image_size} px.",
        "SPL = success × shortest / max(shortest, path taken) (Habitat's); STOP precision is the share of STOPs within "
        f"{ok.stop_radius_m:g} m; early STOPs stopped farther; arrived, no STOP timed out after being within {ok.stop_radius_m:g} m; "
        "closest dist. is the nearest the robot came to the goal "
        "(at the end of a control step); collisions are contacts with walls or landmarks; steps in contact are the "
        f"control steps that ended against one; plans into obstacles: answers, given clear of obstacles, whose first "
        f"{PLAN_CHECK_M:g} m would touch one; SSIM compares the last view with the goal image; "
        + ("LPIPS is the smallest of any view to the goal image, averaged over the successful episodes (AlexNet "
           f"backbone {Path(cfg.lpips_backbone).name}); " if cfg.lpips_backbone else "")
        + "step ms is one `act` call (image in, waypoints out).",
        *([""] + [f"![{Path(m).stem}]({m})" for m in maps] if maps else []),
    ]


def run_world(cfg: NavConfig, navigators: Mapping[str, Navigator], episodes: Sequence[tuple[World, Episode]], w: int,
              lpips: LpipsMetric | None = None, bar=None) -> dict[str, dict[int, EpisodeRecord]]:
    """Every navigator on the episodes of world ``w`` (episode k with k % worlds == w):
    name → {k: record}. The shared MiniWorld scene is built once for the world."""
    ks = list(range(w, len(episodes), cfg.worlds))
    world = episodes[ks[0]][0]
    renderer = Renderer(world, cfg.camera.image_size, cfg.camera.camera)
    out: dict[str, dict[int, EpisodeRecord]] = {}
    for name, navigator in navigators.items():
        if bar is not None:
            bar.set_postfix_str(f"{name}, world {world.seed}")
        out[name] = {}
        for k in ks:
            out[name][k] = run_episode(navigator, world, episodes[k][1], cfg, renderer, name, k, lpips)
            if bar is not None:
                bar.update(1)
    return out


_WORKER: dict[str, Any] = {}


def _nav_worker_init(cfg: NavConfig, specs: dict[str, str]) -> None:
    """A worker of ``eval nav --workers N``: its own navigators (built from their specs), episodes and LPIPS."""
    import torch

    torch.set_num_threads(1)
    episodes = nav_episodes(cfg)
    navigators = {}
    for name, spec in specs.items():
        _, navigators[name] = build_navigator(spec, getattr(cfg, "torch_device", "cpu"), robot_radius_m=cfg.episodes.robot_radius_m,
                                              precision=getattr(cfg, "precision", "float32"), fov_deg=cfg.camera.fov_deg,
                                              median_path_m=median_path_m(episodes))
    _WORKER.update(cfg=cfg, navigators=navigators, episodes=episodes,
                   lpips=LpipsMetric(cfg.lpips_backbone) if cfg.lpips_backbone else None)


def _nav_worker_world(w: int) -> tuple[int, dict[str, dict[int, EpisodeRecord]]]:
    return w, run_world(_WORKER["cfg"], _WORKER["navigators"], _WORKER["episodes"], w, _WORKER["lpips"])


def run_eval_nav(cfg: NavConfig, navigators: Mapping[str, Navigator], specs: Mapping[str, str] | None = None,
                 episodes: Sequence[tuple[World, Episode]] | None = None) -> dict[str, Any]:
    """Run every navigator on the same episodes; write ``nav.json``, ``nav.md`` and maps into
    ``cfg.out``; print the table. Returns what ``nav.json`` holds.

    With ``specs`` (name → navigator spec, as ``eval nav`` has them) and ``cfg.workers`` > 1
    the worlds are shared out over that many processes, each building its own navigators."""
    if not navigators:
        raise ConfigError("`navigators` must hold at least one navigator to evaluate. Got none")
    start_time = time.perf_counter()
    out = Path(cfg.out)
    lpips = LpipsMetric(cfg.lpips_backbone) if cfg.lpips_backbone else None  # a wrong file fails before any episode
    episodes = nav_episodes(cfg) if episodes is None else episodes
    records: dict[str, list[EpisodeRecord | None]] = {name: [None] * len(episodes) for name in navigators}

    def keep(world_records: Mapping[str, Mapping[int, EpisodeRecord]]) -> None:
        for name, by_episode in world_records.items():
            for k, record in by_episode.items():
                records[name][k] = record

    partial = PartialRun(out, cfg, specs, list(navigators))
    finished = partial.load()
    for world_records in finished.values():
        keep(world_records)
    # episodes read back count as done, not in the rate: it says how fast this start runs
    bar = progress_bar(total=len(episodes) * len(navigators), desc="eval nav", unit="episode", disable=not cfg.progress,
                       initial=sum(len(v) for world_records in finished.values() for v in world_records.values()))
    worlds = [w for w in range(cfg.worlds) if w < len(episodes) and w not in finished]
    if specs is not None and cfg.workers > 1 and len(worlds) > 1:
        import multiprocessing

        # Forking a process that has loaded MiniWorld's OpenGL context hangs; spawn starts clean.
        context = multiprocessing.get_context("spawn")
        with context.Pool(min(cfg.workers, len(worlds)), initializer=_nav_worker_init, initargs=(cfg, dict(specs))) as pool:
            for w, world_records in pool.imap_unordered(_nav_worker_world, worlds):
                keep(world_records)
                partial.save(w, world_records)
                bar.update(sum(len(v) for v in world_records.values()))
    else:
        for w in worlds:
            world_records = run_world(cfg, navigators, episodes, w, lpips, bar)
            keep(world_records)
            partial.save(w, world_records)
    bar.close()
    done = {name: [r for r in recs if r is not None] for name, recs in records.items()}
    metrics = {name: nav_metrics(recs, cfg.success.reach_radius_m, cfg.success.stop_radius_m) for name, recs in done.items()}

    maps = []
    for k in range(min(cfg.maps, len(episodes))):
        maps.append(draw_episode(out, k, *episodes[k], {name: done[name][k] for name in navigators}))
    result = {
        "config": to_dict(cfg),
        "navigators": list(navigators),
        "metrics": metrics,
        **breakdowns(done, cfg),
        "episodes": [
            {"episode": k, "world_seed": ep.world_seed, "index": ep.index, "start": ep.start.tolist(), "goal": ep.goal.tolist(),
             "shortest_path_m": ep.shortest_path_m, "subgoals": ep.subgoals.tolist()}
            for k, (_, ep) in enumerate(episodes)
        ],
        "records": [r.to_json() for name in navigators for r in done[name]],
        "maps": maps,
        "seconds": time.perf_counter() - start_time,
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count()},
        **partial.record(),
    }
    atomic_write_json(out / "nav.json", result)
    partial.remove()
    print(write_nav_markdown(cfg, result, out / "nav.md"))
    return result


def write_nav_markdown(cfg: NavConfig, result: Mapping[str, Any], path: Path) -> str:
    """nav.md from what nav.json holds; returns the main table."""
    table = markdown_table(result["metrics"], route=cfg.route.subgoal_spacing_m > 0, floor=cfg.floor)
    seeds = sorted({e["world_seed"] for e in result["episodes"]})
    atomic_write_text(path, "# Closed-loop navigation\n\n" + "\n".join([table, "", *nav_tables(cfg, result)]) + "\n"
                      + "\n".join(_summary_lines(cfg, seeds, result["maps"])) + "\n")
    return table


def nav_tables(cfg: NavConfig, result: Mapping[str, Any]) -> list[str]:
    """The strata, straight/curved, sight and failure tables of a nav.json (each where the
    file has it), the lines that follow the main table in nav.md and in the demo report."""
    floor = cfg.floor if cfg.floor in result["metrics"] else ""
    lines: list[str] = []
    if "sr_by_length" in result:
        lines += ["SR (%) by shortest-path stratum" + (f" (against the floor, {floor})" if floor else "") + ":", "",
                  length_table(result["sr_by_length"], floor), ""]
    if "by_shape" in result:
        lines += ["SR on NRNS's straight episodes (shortest path / Euclidean < 1.2, goal view within 45° of the start heading: a "
                  "blind robot solves these) and curved ones (only vision does):", "", shape_table(result["by_shape"], floor), ""]
    if "by_sight" in result:
        lines += ["Goal in line of sight at the start, occluded, and all episodes:", "", sight_table(result["by_sight"]), "",
                  "Failed episodes by class:", "", failure_table(result["failures"]), "", FAILURE_NOTE, ""]
    return lines


NAV_JSON_NAMES = ("nav.json", "nav.json.gz")


def nav_json_file(folder: str | Path) -> Path | None:
    """The ``nav.json`` a run folder holds, or the ``nav.json.gz`` a results folder keeps instead; None if neither."""
    return next((f for f in (Path(folder) / name for name in NAV_JSON_NAMES) if f.is_file()), None)


def read_nav_json(path: str | Path) -> dict[str, Any]:
    """A saved ``nav.json``, or the gzip-compressed ``nav.json.gz`` that results folders keep; given a
    folder, the one of the two it holds."""
    import gzip
    import json

    path = Path(path)
    if path.is_dir():
        found = nav_json_file(path)
        if found is None:
            raise FileNotFoundError(f"{path}: no {' or '.join(NAV_JSON_NAMES)} in this folder")
        path = found
    if path.suffix == ".gz":
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            return json.load(fh)
    return json.loads(path.read_text())


def eval_nav(cfg: EvalNavConfig) -> dict[str, Any]:
    """`lwmnav eval nav`: build the navigators from their specs and run the benchmark (the
    command's topomap mode is :func:`lwmnav.eval_nav.eval_nav_modes`)."""
    episodes = nav_episodes(cfg)
    median_m = median_path_m(episodes)
    navigators: dict[str, Navigator] = {}
    specs: dict[str, str] = {}
    for spec in cfg.navigators:
        name, nav = build_navigator(spec, cfg.torch_device, robot_radius_m=cfg.episodes.robot_radius_m, precision=cfg.precision, fov_deg=cfg.camera.fov_deg,
                                    median_path_m=median_m)
        if name in navigators:
            raise ConfigError(f"`navigators` must have distinct names; {name!r} appears twice (name one with NAME=SPEC)")
        navigators[name], specs[name] = nav, spec
    return run_eval_nav(cfg, navigators, specs, episodes)


__all__ = [
    "CameraConfig",
    "ControllerConfig",
    "EvalNavConfig",
    "RENAMED_NAV_FIELDS",
    "RouteConfig",
    "SuccessConfig",
    "camera_image",
    "EpisodeRecord",
    "NavConfig",
    "PLAN_CHECK_M",
    "eval_nav",
    "nav_episodes",
    "plan_blocked",
    "read_nav_json",
    "run_episode",
    "run_eval_nav",
    "write_nav_markdown",
]
