"""Closed-loop navigation in the embedded simulator (SPEC §7): navigators, episodes, metrics.

The deployment API
------------------
A :class:`Navigator` is what runs on a robot, simulated or real::

    nav.reset(goal_image)            # uint8 [H, W, 3]: the picture of where to go
    while not arrived:
        waypoints = nav.act(image)   # uint8 [H, W, 3] current view → float [K, 3]
        follow(waypoints[:2])        # metric (x forward, y left, yaw) in the current robot frame

Learned navigators (:class:`PlannerNavigator`, :class:`PolicyNavigator`) see nothing but the
images. Privileged ones (the :class:`OracleNavigator`, used to check that the benchmark is
solvable) also need the simulator's state: the episode runner calls the optional hook
:meth:`Navigator.bind` with the world, the episode and a function returning the robot's
current world pose before every episode. Its default does nothing, so a learned navigator
never overrides it and a real robot never calls it.

The benchmark
-------------
Episodes come from :func:`lwmnav.sim.sample_episodes` in held-out worlds (episode ``k`` is
episode ``k // worlds`` of world ``k % worlds``), so every navigator gets the same episodes
and the same seed gives the same episodes. At each control step the current view is rendered,
the navigator answers with waypoints, and the robot drives towards the first
``execute_waypoints`` of them, one after the other, with a proportional heading controller
(speed and turn-rate limits, turning in place when the target is far off its heading) in
ticks of ``dt_s`` through :meth:`lwmnav.sim.Robot.step`, so walls and landmarks stop it and
every contact is counted. A control step ends when the last executed waypoint is reached or
after ``max_step_time_s``. On contact the robot slides along the obstacle (Habitat's default,
``slide_on_contact``) and the step goes on; without sliding it stops on contact, as on a
bumper, and the step ends there. Waypoint yaw is not tracked. The episode ends with
success as soon as the robot is within ``success_radius_m`` of the goal position (checked
every tick), or after ``max_steps`` control steps.

Route mode (``subgoal_spacing_m`` > 0) gives the navigator the images of subgoals every
``subgoal_spacing_m`` along the shortest path, one at a time, as ViNT and NoMaD deploy with a
topological route: it starts with the first subgoal's image (:meth:`Navigator.reset`), and
once the robot is within ``subgoal_radius_m`` of the current subgoal the control step ends and
``reset`` is called with the next one (the goal image last). The switch uses the simulator's
pose (known progress along the route, where ViNT localises with its distance head), the
same for every navigator; success is still judged on the goal alone.

Metrics per navigator: SR; SPL = success · L* / max(L*, path taken), L* the episode's
shortest-path length on the navigation grid; mean final distance to the goal; collisions per
episode (contacts: ticks that collide after one that did not); SSIM of the last view to the
goal image; median and p90 time of one ``act`` call. LPIPS is not computed: it needs
pretrained backbone and calibration weights that nothing here ships.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, NamedTuple, Sequence

import numpy as np
import torch

from lwmnav.actions import CandidateSet, to_robot_frame, to_world_frame
from lwmnav.config import ConfigError, field, to_dict
from lwmnav.data.loader import ImageConfig, fit_image, to_tensor
from lwmnav.eval.wm_metrics import Precision, bin_members, check_precision, load_scorer
from lwmnav.io import atomic_write_json, atomic_write_text
from lwmnav.models.policy_api import WaypointPolicy
from lwmnav.sim.episodes import Episode, EpisodeConfig, arc_length, points_along, sample_episodes
from lwmnav.train.trainer import run_crop_aspect
from lwmnav.sim.world import (
    TRAIN_SEED_COUNT,
    Camera,
    Renderer,
    Robot,
    World,
    WorldConfig,
    generate_world,
    held_out_world_seed,
    train_world_seed,
    wrap_angle,
)

PoseFn = Callable[[], Sequence[float]]


# ---------------------------------------------------------------------------------------
# Navigators


def check_image(image: np.ndarray, what: str = "image") -> np.ndarray:
    """Validate a camera image: uint8 [H, W, 3]."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{what} must be uint8 [H, W, 3]; got {image.dtype} {list(image.shape)}")
    return image


def prepare_image(image: np.ndarray, size: int, crop_aspect: float | None = None) -> torch.Tensor:
    """uint8 [H, W, 3] → normalised [3, size, size], as :func:`lwmnav.data.loader.load_image`
    prepares training frames (centre-crop to ``crop_aspect``, bilinear resize)."""
    cfg = ImageConfig(size=(size, size), crop_aspect=crop_aspect)
    return to_tensor(fit_image(check_image(image), cfg), cfg)


class Navigator:
    """Image-goal navigation behind one interface, for the simulator and for a real robot.

    * :meth:`reset` starts a new task with the goal image (uint8 [H, W, 3]).
    * :meth:`act` takes the current camera image (uint8 [H, W, 3]) and returns waypoints
      float [K, 3], K ≥ 1: metric (x forward, y left, yaw) in the robot frame of that image
      (:mod:`lwmnav.actions`). The caller drives towards the first few of them and calls
      :meth:`act` again.
    * :meth:`bind` (optional, simulator only) hands a privileged navigator the ground truth.

    Subclasses implement :meth:`reset` and :meth:`act`; only privileged ones override
    :meth:`bind`.
    """

    #: True for navigators that need :meth:`bind` (they cannot run on a real robot).
    privileged: bool = False

    def bind(self, world: World, episode: Episode, pose: PoseFn) -> None:
        """Called by the simulator's episode runner before :meth:`reset` of every episode:
        the world, the episode (start, goal, shortest path) and ``pose()``, the robot's
        current world pose (x, y, yaw). Learned navigators ignore it (the default)."""

    def reset(self, goal_image: np.ndarray) -> None:
        raise NotImplementedError

    def act(self, image: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class StillNavigator(Navigator):
    """Never moves: answers every view with one zero waypoint (the lower bound)."""

    def reset(self, goal_image: np.ndarray) -> None:
        check_image(goal_image, "goal_image")

    def act(self, image: np.ndarray) -> np.ndarray:
        check_image(image)
        return np.zeros((1, 3))


class OracleNavigator(Navigator):
    """Follows the navigation grid's shortest path to the goal (privileged: needs :meth:`bind`).

    One Dijkstra run from the goal cell per episode (steps near walls cost more, so the path
    keeps to the middle of doorways); each :meth:`act` reads the path from the robot's
    current cell, shortcuts it where the straight line keeps ``comfort_m`` of clearance, and
    returns ``waypoints`` points ``spacing_m`` apart along it. It succeeds on every sampled
    episode (the benchmark is solvable). Its SPL comes out at 1: the reference length is the
    8-connected grid path to the goal, a little longer than the shortcut path it drives, and
    it stops ``success_radius_m`` short of the goal.
    """

    privileged = True

    def __init__(self, robot_radius_m: float = 0.25, margin_m: float = 0.05, comfort_m: float = 0.3,
                 spacing_m: float = 0.2, waypoints: int = 8):
        if spacing_m <= 0 or waypoints < 1:
            raise ValueError(f"need spacing_m > 0 and waypoints ≥ 1. Got {spacing_m}, {waypoints}")
        self.robot_radius_m = robot_radius_m
        self.margin_m = margin_m
        self.comfort_m = comfort_m
        self.spacing_m = spacing_m
        self.waypoints = waypoints
        self._pose: PoseFn | None = None

    def bind(self, world: World, episode: Episode, pose: PoseFn) -> None:
        self._grid = world.nav_grid(self.robot_radius_m, self.margin_m)
        goal_cell = self._grid.cell_of(*episode.goal[:2])
        if not self._grid.is_free_cell(*goal_cell):
            goal_cell = self._grid.nearest_free_cell(*episode.goal[:2])
        self._tree = self._grid.paths_from(goal_cell, comfort_m=self.comfort_m)
        self._goal = np.asarray(episode.goal[:2], dtype=np.float64)
        self._pose = pose

    def reset(self, goal_image: np.ndarray) -> None:
        check_image(goal_image, "goal_image")
        if self._pose is None:
            raise RuntimeError("OracleNavigator is privileged: the episode runner must call bind(world, episode, pose) first")

    def act(self, image: np.ndarray) -> np.ndarray:
        check_image(image)
        if self._pose is None:
            raise RuntimeError("OracleNavigator is privileged: the episode runner must call bind(world, episode, pose) first")
        x, y, yaw = (float(v) for v in self._pose())
        grid = self._grid
        cell = grid.nearest_free_cell(x, y, max_m=1.5)
        if cell is None or not np.isfinite(self._tree.distance[cell]):
            points = np.array([[x, y], self._goal])  # off the grid: head straight for the goal
        else:
            path = self._tree.path_to(cell)[0][::-1]  # robot's cell → goal
            # Only the stretch the waypoints reach matters (plus room for shortcuts).
            steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
            reach = int(np.searchsorted(np.cumsum(steps), self.waypoints * self.spacing_m + 2.0)) + 1
            points = np.vstack([[x, y], path[1 : reach + 1]]) if len(path) > 1 else np.vstack([[x, y], path])
            points = grid.shortcut(points, min_clearance=grid.robot_radius + min(self.comfort_m, 0.2))
        xy = _resample(points, self.spacing_m, self.waypoints)
        delta = np.diff(np.vstack([[x, y], xy]), axis=0)
        heading = np.arctan2(delta[:, 1], delta[:, 0])
        for j in range(1, len(heading)):  # points piled up at the goal keep the last heading
            if not delta[j].any():
                heading[j] = heading[j - 1]
        return to_robot_frame(np.array([x, y]), yaw, xy, heading)


def _resample(points: np.ndarray, spacing: float, count: int) -> np.ndarray:
    """``count`` points every ``spacing`` metres along a polyline from its first point (the
    last ones stay at its end)."""
    return points_along(points, spacing * np.arange(1, count + 1))


class PlannerNavigator(Navigator):
    """A world model planning every step: the best (i*, j*) of the candidate sequences
    (``plan`` of the LWM, DINO-WM or NWM), i.e. candidate i* up to step j*.

    Images are resized to the model's ``image_size`` (centre-cropped first to
    ``crop_aspect`` when the model was trained so). The goal image is prepared once per
    :meth:`reset`; :attr:`last_plan` keeps the latest plan (scores included).
    """

    def __init__(self, world_model: torch.nn.Module, candidates: CandidateSet | np.ndarray | torch.Tensor,
                 device: str = "cpu", crop_aspect: float | None = None):
        self.model = world_model.to(device).eval()
        seqs = candidates.sequences if isinstance(candidates, CandidateSet) else candidates
        seqs = torch.as_tensor(np.asarray(seqs) if not isinstance(seqs, torch.Tensor) else seqs).float()
        if seqs.dim() != 3 or seqs.shape[-1] != 3:
            raise ValueError(f"candidates must be [M, H, 3]; got {list(seqs.shape)}")
        self.candidates = seqs.to(device)
        self.device = device
        self.crop_aspect = crop_aspect
        self.image_size = int(world_model.image_size)
        self._goal: torch.Tensor | None = None
        self.last_plan = None

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return prepare_image(image, self.image_size, self.crop_aspect).to(self.device)

    def reset(self, goal_image: np.ndarray) -> None:
        self._goal = self._tensor(check_image(goal_image, "goal_image"))

    def act(self, image: np.ndarray) -> np.ndarray:
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        plan = self.model.plan(self._tensor(image), self._goal, self.candidates)
        self.last_plan = plan
        return plan.waypoints.detach().cpu().double().numpy()


class PolicyNavigator(Navigator):
    """Any :class:`lwmnav.models.policy_api.WaypointPolicy` (LWM policy, BC, NoMaD): its
    real waypoints ``waypoints[0, :lengths[0]]`` for the current view and the goal."""

    def __init__(self, policy: WaypointPolicy, device: str = "cpu", crop_aspect: float | None = None):
        if not isinstance(policy, WaypointPolicy):
            raise TypeError(f"policy must have `image_size` and `predict(obs, goal)`; got {type(policy).__name__}")
        if isinstance(policy, torch.nn.Module):
            policy = policy.to(device).eval()
        self.policy = policy
        self.device = device
        self.crop_aspect = crop_aspect
        self._goal: torch.Tensor | None = None

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return prepare_image(image, int(self.policy.image_size), self.crop_aspect).to(self.device)

    def reset(self, goal_image: np.ndarray) -> None:
        self._goal = self._tensor(check_image(goal_image, "goal_image"))[None]

    def act(self, image: np.ndarray) -> np.ndarray:
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        with torch.no_grad():
            out = self.policy.predict(self._tensor(image)[None], self._goal)
        n = max(1, int(out.lengths[0]))
        return out.waypoints[0, :n].detach().cpu().double().numpy()


# ---------------------------------------------------------------------------------------
# Navigator specs (the command line's --navigators)

NAVIGATOR_SPECS = (
    "oracle",
    "still",
    "planner:RUN_DIR",
    "policy:RUN_DIR",
    "bc:RUN_DIR",
    "nomad:RUN_DIR",
)
_POLICY_KINDS = ("policy", "bc", "nomad")


def _spec_error(spec: str, why: str) -> ConfigError:
    return ConfigError(
        f"navigator spec {spec!r}: {why}. Valid forms: {', '.join(NAVIGATOR_SPECS)}, each optionally "
        f"prefixed with NAME= (e.g. lwm-planner=planner:runs/demo/wm)"
    )


def build_navigator(spec: str, device: str = "cpu", *, robot_radius_m: float = 0.25, precision: Precision = "float32") -> tuple[str, Navigator]:
    """A navigator from its spec, and its name.

    Specs: ``oracle``, ``still``, ``planner:RUN_DIR`` (a world-model run folder from
    ``lwmnav train wm``, ``train dino-wm`` or ``train nwm``: its model and candidate set), ``policy:RUN_DIR`` / ``bc:RUN_DIR`` /
    ``nomad:RUN_DIR`` (a policy run folder, loaded by
    :func:`lwmnav.train.policy.load_policy_run`). ``NAME=SPEC`` names it; the default name
    is ``oracle``, ``still`` or ``KIND:<run folder name>``. ``precision`` is that of an LWM
    planner (:func:`lwmnav.eval.wm_metrics.load_scorer`).
    """
    raw = spec.strip()
    name = ""
    if "=" in raw and ":" not in raw.split("=", 1)[0]:  # NAME=SPEC (a run folder may hold '=')
        name, raw = (part.strip() for part in raw.split("=", 1))
        if not name:
            raise _spec_error(spec, "the name before '=' is empty")
    kind, _, arg = raw.partition(":")
    kind = kind.strip().lower()
    if kind in ("oracle", "still"):
        if arg:
            raise _spec_error(spec, f"`{kind}` takes no run folder")
        nav: Navigator = OracleNavigator(robot_radius_m=robot_radius_m) if kind == "oracle" else StillNavigator()
        return name or kind, nav
    if kind not in ("planner", *_POLICY_KINDS):
        raise _spec_error(spec, f"unknown navigator kind {kind!r}")
    if not arg.strip():
        raise _spec_error(spec, f"`{kind}` needs a run folder after the colon")
    run_dir = Path(arg.strip())
    if not run_dir.is_dir():
        raise FileNotFoundError(f"navigator spec {spec!r}: run folder {run_dir} does not exist")
    default_name = f"{kind}:{run_dir.name}"
    if kind == "planner":
        from lwmnav.train.vocabulary import CANDIDATES_FILE

        model, _ = load_scorer(run_dir, precision)  # the LWM, DINO-WM or NWM of the run folder
        candidates = CandidateSet.load(run_dir / CANDIDATES_FILE)
        return name or default_name, PlannerNavigator(model, candidates, device, run_crop_aspect(run_dir))
    from lwmnav.train.policy import load_policy_run

    policy = load_policy_run(run_dir)
    return name or default_name, PolicyNavigator(policy, device, run_crop_aspect(run_dir))


# ---------------------------------------------------------------------------------------
# Config


@dataclass
class NavConfig:
    """Closed-loop navigation benchmark in the embedded simulator (SPEC §7).

    Attributes:
        episodes: episodes per navigator; episode k is episode k // worlds of world k % worlds.
        worlds: number of worlds the episodes are spread over.
        first_world: index of the first world within its seed range.
        held_out: held-out world seeds (≥ 1 000 000); false uses training worlds (to measure
            the generalisation gap).
        min_m / max_m: range of the start→goal shortest-path distance.
        goal_heading: goal yaw: "arrival" faces along the shortest path's last step (the view
            a robot arriving along the path has), "random" draws it.
        start_heading: start yaw: "departure" faces the shortest path's point 1 m ahead (a
            robot setting off along its route: the goal is ahead, as in the training data's
            (observation, goal) pairs), "random" draws it (the goal is then mostly out of view).
        seed: seed of the episode draw (same seed → same episodes).
        robot_radius_m / margin_m: the disc robot, and the clearance start and goal keep.
        image_size / camera_height_m / fov_deg: the camera, as in the training dataset.
        jpeg_quality: the views and the goal image go through JPEG at this quality, as the
            dataset's keyframes did (0: raw renders).
        max_steps: control steps (``act`` calls) per episode.
        execute_waypoints: waypoints of each answer the robot drives through.
        dt_s: controller tick.
        max_step_time_s: longest a control step drives before the navigator is asked again.
        max_speed_mps / max_turn_rate: the robot's limits.
        heading_gain: ω = gain · heading error (rad/s per rad), clipped to the turn rate.
        speed_gain: v ≤ gain · distance to the last executed waypoint (slows down onto it).
        turn_in_place_deg: heading error above which the robot stops and turns in place.
        waypoint_tolerance_m: a waypoint counts as reached within this distance.
        success_radius_m: success within this distance of the goal position.
        subgoal_spacing_m: route mode: a subgoal image every this many metres along the
            shortest path, handed over one at a time (0: the goal image only).
        subgoal_radius_m: route mode: the next subgoal's image is given once the robot is
            within this distance of the current subgoal.
        slide_on_contact: on contact, slide along the obstacle and drive on (Habitat's
            ``allow_sliding``); false: stop on contact and end the control step.
        length_edges_m: inner edges of the shortest-path-length bins SR is also broken down
            by (the outer edges are ``min_m`` and ``max_m``).
        maps: top-down PNGs of the first episodes, every navigator's path drawn.
        out: output folder (nav.json, nav.md, maps/).
        progress: show a progress bar.
        world: how worlds are laid out (as in the training dataset).
    """

    episodes: int = field(100, help="episodes per navigator (spread round-robin over the worlds)")
    worlds: int = field(10, help="number of worlds the episodes are spread over")
    first_world: int = field(0, help="index of the first world within its seed range")
    held_out: bool = field(True, help="use held-out world seeds (>= 1000000); false: training worlds")
    min_m: float = field(2.0, help="shortest allowed start-goal shortest-path distance (m)")
    max_m: float = field(8.0, help="longest allowed start-goal shortest-path distance (m)")
    goal_heading: Literal["arrival", "random"] = field("arrival", help="goal yaw: arrival (along the path's last step) or random")
    start_heading: Literal["departure", "random"] = field("departure", help="start yaw: departure (towards the path 1 m ahead) or random")
    seed: int = field(0, help="seed of the episode draw (same seed, same episodes)")
    robot_radius_m: float = field(0.25, help="radius (m) of the disc robot")
    margin_m: float = field(0.05, help="clearance (m) beyond the radius that start and goal keep")
    image_size: int = field(64, help="rendered view size (px, square); navigators resize to their model's")
    camera_height_m: float = field(0.5, help="camera height (m), as in the training dataset")
    fov_deg: float = field(90.0, help="vertical field of view (deg), as in the training dataset")
    jpeg_quality: int = field(95, help="JPEG quality the views go through, as the dataset's keyframes (0: raw)")
    max_steps: int = field(100, help="control steps (act calls) per episode")
    execute_waypoints: int = field(2, help="waypoints of each answer the robot drives through")
    dt_s: float = field(0.1, help="controller tick (s)")
    max_step_time_s: float = field(2.0, help="longest (s) a control step drives before the navigator is asked again")
    max_speed_mps: float = field(0.5, help="top speed (m/s)")
    max_turn_rate: float = field(1.5, help="top turn rate (rad/s)")
    heading_gain: float = field(2.0, help="turn rate per radian of heading error (1/s)")
    speed_gain: float = field(1.5, help="speed per metre to the last executed waypoint (1/s)")
    turn_in_place_deg: float = field(60.0, help="heading error (deg) above which the robot turns in place")
    waypoint_tolerance_m: float = field(0.1, help="a waypoint counts as reached within this distance (m)")
    success_radius_m: float = field(0.5, help="success within this distance (m) of the goal position")
    subgoal_spacing_m: float = field(0.0, help="route mode: a subgoal image every this many metres along the shortest path (0: goal image only)")
    subgoal_radius_m: float = field(0.5, help="route mode: the next subgoal is given within this distance (m) of the current one")
    slide_on_contact: bool = field(True, help="on contact slide along the obstacle and drive on (Habitat's allow_sliding); false: stop")
    length_edges_m: list[float] = field(default_factory=lambda: [3.0, 4.0, 6.0],
                                        help="inner edges (m) of the shortest-path-length bins SR is broken down by")
    maps: int = field(4, help="top-down PNGs of the first episodes with every navigator's path")
    out: str = field("runs/eval-nav", help="output folder (nav.json, nav.md, maps/)")
    progress: bool = field(True, help="show a progress bar")
    world: WorldConfig = field(default_factory=WorldConfig, help="how worlds are laid out")

    def __post_init__(self) -> None:
        for name in ("episodes", "worlds", "max_steps", "execute_waypoints"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`{name}` must be ≥ 1. Got {getattr(self, name)}")
        for name in ("first_world", "seed", "maps", "margin_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"`{name}` must be ≥ 0. Got {getattr(self, name)}")
        if not 0 <= self.min_m <= self.max_m or self.max_m <= 0:
            raise ConfigError(f"`min_m` and `max_m` must satisfy 0 ≤ min_m ≤ max_m, max_m > 0. Got {self.min_m}, {self.max_m}")
        if not 0.05 <= self.robot_radius_m <= 0.5:
            raise ConfigError(f"`robot_radius_m` must be in [0.05, 0.5]. Got {self.robot_radius_m}")
        if not 16 <= self.image_size <= 1024:
            raise ConfigError(f"`image_size` must be in [16, 1024] pixels. Got {self.image_size}")
        if not 0.05 <= self.camera_height_m <= 2.0:
            raise ConfigError(f"`camera_height_m` must be in [0.05, 2.0]. Got {self.camera_height_m}")
        if not 10 <= self.fov_deg <= 150:
            raise ConfigError(f"`fov_deg` must be in [10, 150]. Got {self.fov_deg}")
        if not 0 <= self.jpeg_quality <= 100:
            raise ConfigError(f"`jpeg_quality` must be in [0, 100] (0: raw renders). Got {self.jpeg_quality}")
        if not 0 < self.dt_s <= 0.5:
            raise ConfigError(f"`dt_s` must be in (0, 0.5]. Got {self.dt_s}")
        if self.max_step_time_s < self.dt_s:
            raise ConfigError(f"`max_step_time_s` must be ≥ `dt_s` ({self.dt_s}). Got {self.max_step_time_s}")
        for name in ("max_speed_mps", "max_turn_rate", "heading_gain", "speed_gain", "waypoint_tolerance_m", "success_radius_m",
                     "subgoal_radius_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if not 0 < self.turn_in_place_deg <= 180:
            raise ConfigError(f"`turn_in_place_deg` must be in (0, 180]. Got {self.turn_in_place_deg}")
        if not self.held_out and self.first_world + self.worlds > TRAIN_SEED_COUNT:
            raise ConfigError(f"`first_world` + `worlds` must be ≤ {TRAIN_SEED_COUNT} for training worlds. "
                              f"Got {self.first_world + self.worlds}")
        if list(self.length_edges_m) != sorted(set(self.length_edges_m)):
            raise ConfigError(f"`length_edges_m` must be increasing. Got {self.length_edges_m}")
        self.episode_config(1)  # the episode sampler's config checks the fields it takes (the headings)

    @property
    def camera(self) -> Camera:
        return Camera(height_m=self.camera_height_m, fov_deg=self.fov_deg)

    def episode_config(self, count: int) -> EpisodeConfig:
        return EpisodeConfig(count=count, min_m=self.min_m, max_m=self.max_m, seed=self.seed,
                             robot_radius_m=self.robot_radius_m, margin_m=self.margin_m,
                             goal_heading=self.goal_heading, start_heading=self.start_heading,
                             subgoal_spacing_m=self.subgoal_spacing_m)

    def world_seeds(self) -> list[int]:
        seed_of = held_out_world_seed if self.held_out else train_world_seed
        return [seed_of(self.first_world + k) for k in range(self.worlds)]


@dataclass
class EvalNavConfig(NavConfig):
    """`lwmnav eval nav`: the navigators (specs, see :func:`build_navigator`) and the benchmark."""

    navigators: list[str] = field(default_factory=lambda: ["oracle", "still"],
                                  help="navigator specs: oracle, still, planner:RUN, policy:RUN, bc:RUN, nomad:RUN (NAME=SPEC names one)")
    device: str = field("cpu", help="torch device of the learned navigators")
    precision: Precision = field("float32", help="inference precision of LWM planners: float32 or bfloat16 (faster on CPUs with AMX)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.navigators:
            raise ConfigError("`navigators` must list at least one navigator spec. Got []")
        check_precision(self.precision)


# ---------------------------------------------------------------------------------------
# Episodes


def nav_episodes(cfg: NavConfig, render_goals: bool = True) -> list[tuple[World, Episode]]:
    """The benchmark's episodes in order: episode k is episode k // worlds of world k % worlds
    (goal images rendered at ``cfg.image_size`` when ``render_goals``)."""
    seeds = cfg.world_seeds()
    per_world = [len(range(w, cfg.episodes, cfg.worlds)) for w in range(cfg.worlds)]
    by_world: list[list[Episode]] = []
    worlds: list[World] = []
    for w, seed in enumerate(seeds):
        world = generate_world(seed, cfg.world)
        worlds.append(world)
        if per_world[w] == 0:
            by_world.append([])
            continue
        renderer = Renderer(world, cfg.image_size, cfg.camera) if render_goals else None
        by_world.append(sample_episodes(world, cfg.episode_config(per_world[w]), renderer))
    return [(worlds[k % cfg.worlds], by_world[k % cfg.worlds][k // cfg.worlds]) for k in range(cfg.episodes)]


def _camera_image(image: np.ndarray, quality: int) -> np.ndarray:
    if not quality:
        return image
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    buf.seek(0)
    with Image.open(buf) as im:
        return np.array(im.convert("RGB"))


@dataclass
class EpisodeRecord:
    """What happened in one episode (poses world frame, metres and radians)."""

    navigator: str
    episode: int  # position in the benchmark's episode list
    world_seed: int
    index: int  # episode index within its world
    start: list[float]
    goal: list[float]
    shortest_path_m: float
    start_distance_m: float
    success: bool
    spl: float
    steps: int
    path_length_m: float
    final_distance_m: float
    collisions: int  # contacts: ticks that collide after one that did not
    collision_steps: int  # control steps that ended in a collision
    ssim: float
    act_ms_median: float
    act_ms_p90: float
    path: list[list[float]]  # pose after every control step, the start first
    subgoals: int = 0  # route mode: subgoals before the goal
    subgoals_reached: int = 0
    plans_checked: int = 0  # answers given with the robot clear of obstacles
    plans_blocked: int = 0  # of those, answers whose first PLAN_CHECK_M pass through an obstacle
    act_ms: list[float] = dataclasses.field(default_factory=list, repr=False)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("act_ms")
        return d


class _Drive(NamedTuple):
    travelled_m: float
    contacts: int  # ticks that collided after one that did not
    in_contact: bool  # the last tick collided
    reached_goal: bool
    reached_subgoal: bool = False


def _drive(robot: Robot, targets: np.ndarray, cfg: NavConfig, goal_xy: np.ndarray, in_contact: bool,
           subgoal_xy: np.ndarray | None = None) -> _Drive:
    """One control step: drive towards ``targets`` [n, 2] (world frame) one after the other.

    It ends when the last target is reached, after ``max_step_time_s``, when the robot is
    within ``success_radius_m`` of the goal or within ``subgoal_radius_m`` of ``subgoal_xy``
    (route mode), or on a collision when the robot stops on contact (``slide_on_contact`` false).
    ``in_contact`` says whether the previous step ended against an obstacle (pushing on
    against it is not a new contact).
    """
    ticks = int(math.ceil(cfg.max_step_time_s / cfg.dt_s - 1e-9))
    turn_threshold = math.radians(cfg.turn_in_place_deg)
    k = 0
    travelled, contacts = 0.0, 0
    for _ in range(ticks):
        while k < len(targets) and math.hypot(targets[k, 0] - robot.x, targets[k, 1] - robot.y) < cfg.waypoint_tolerance_m:
            k += 1
        if k >= len(targets):
            break
        dx, dy = targets[k, 0] - robot.x, targets[k, 1] - robot.y
        error = wrap_angle(math.atan2(dy, dx) - robot.yaw)
        omega = max(-cfg.max_turn_rate, min(cfg.max_turn_rate, cfg.heading_gain * error))
        if abs(error) > turn_threshold:
            v = 0.0  # turn in place
        else:
            v = cfg.max_speed_mps * math.cos(error)
            if k == len(targets) - 1:
                v = min(v, cfg.speed_gain * math.hypot(dx, dy))  # slow down onto the last one
        result = robot.step(v, omega, cfg.dt_s)
        travelled += result.distance_m
        if result.collided and not in_contact:
            contacts += 1
        in_contact = result.collided
        if math.hypot(goal_xy[0] - robot.x, goal_xy[1] - robot.y) <= cfg.success_radius_m:
            return _Drive(travelled, contacts, in_contact, True)
        if subgoal_xy is not None and math.hypot(subgoal_xy[0] - robot.x, subgoal_xy[1] - robot.y) <= cfg.subgoal_radius_m:
            return _Drive(travelled, contacts, in_contact, False, True)
        if in_contact and not cfg.slide_on_contact:
            break
    return _Drive(travelled, contacts, in_contact, False)


#: how much of each answer :func:`plan_blocked` checks: what the robot drives in a step or two
PLAN_CHECK_M = 1.0


def plan_blocked(world: World, pose: Sequence[float], waypoints: np.ndarray, radius: float,
                 check_m: float = PLAN_CHECK_M, spacing_m: float = 0.05) -> bool:
    """Whether the robot, driving the polyline from its position through ``waypoints`` (robot
    frame), would come within ``radius`` of a wall or landmark in the first ``check_m``.

    The simulator's ground truth, read by the benchmark only: it tells a plan that heads into
    an obstacle (the goal lies beyond a wall) from one that finds the way round.
    """
    xy = to_world_frame(np.asarray(pose[:2], dtype=np.float64), float(pose[2]), np.asarray(waypoints, dtype=np.float64))[:, :2]
    points = np.vstack([np.asarray(pose[:2], dtype=np.float64)[None], xy])
    length = min(float(arc_length(points)[-1]), check_m)
    if length <= 0:
        return False
    s = np.linspace(spacing_m, length, max(1, int(math.ceil(length / spacing_m))))
    return any(world.clearance(float(x), float(y)) < radius for x, y in points_along(points, s))


def _ssim(a: np.ndarray, b: np.ndarray) -> float:
    from skimage.metrics import structural_similarity

    if a.shape != b.shape:
        from PIL import Image

        a = np.asarray(Image.fromarray(a).resize((b.shape[1], b.shape[0]), Image.BILINEAR))
    return float(structural_similarity(a, b, channel_axis=2, data_range=255))


def run_episode(navigator: Navigator, world: World, episode: Episode, cfg: NavConfig, renderer: Renderer | None = None,
                name: str = "", position: int = 0) -> EpisodeRecord:
    """One closed-loop episode of ``navigator`` (see the module docstring for the rules)."""
    renderer = renderer or Renderer(world, cfg.image_size, cfg.camera)
    robot = Robot(world, episode.start, radius=cfg.robot_radius_m, slide=cfg.slide_on_contact)
    goal_xy = np.asarray(episode.goal[:2], dtype=np.float64)
    goal_image = episode.goal_image if episode.goal_image is not None else renderer.render(episode.goal)
    goal_image = _camera_image(goal_image, cfg.jpeg_quality)
    # Route mode: the subgoals' images, then the goal's, handed over one at a time.
    subgoal_images = episode.subgoal_images
    if len(subgoal_images) != len(episode.subgoals):
        subgoal_images = [renderer.render(pose) for pose in episode.subgoals]
    route_xy = [np.asarray(pose[:2], dtype=np.float64) for pose in episode.subgoals]
    route_images = [_camera_image(im, cfg.jpeg_quality) for im in subgoal_images] + [goal_image]
    current = 0  # index into route_images; route_xy[current] while a subgoal is current
    navigator.bind(world, episode, lambda: robot.pose)
    navigator.reset(route_images[0])

    path = [list(robot.pose)]
    act_ms: list[float] = []
    travelled, contacts, collision_steps, in_contact = 0.0, 0, 0, False
    plans_checked = plans_blocked = 0
    success = math.hypot(goal_xy[0] - robot.x, goal_xy[1] - robot.y) <= cfg.success_radius_m
    view = _camera_image(renderer.render(robot.pose), cfg.jpeg_quality)
    steps = 0
    while not success and steps < cfg.max_steps:
        t0 = time.perf_counter()
        waypoints = navigator.act(view)
        act_ms.append(1000 * (time.perf_counter() - t0))
        waypoints = np.asarray(waypoints, dtype=np.float64)
        if waypoints.ndim != 2 or waypoints.shape[1] != 3 or not np.isfinite(waypoints).all():
            raise ValueError(f"navigator {name or type(navigator).__name__} returned waypoints of shape "
                             f"{list(waypoints.shape)}; expected finite [K, 3]")
        steps += 1
        if not in_contact:  # pinned against a wall, every answer would touch it
            plans_checked += 1
            plans_blocked += plan_blocked(world, robot.pose, waypoints, cfg.robot_radius_m)
        executed = waypoints[: cfg.execute_waypoints]
        if len(executed):
            targets = to_world_frame(np.array(robot.pose[:2]), robot.yaw, executed)[:, :2]
            subgoal_xy = route_xy[current] if current < len(route_xy) else None
            drive = _drive(robot, targets, cfg, goal_xy, in_contact, subgoal_xy)
            travelled += drive.travelled_m
            contacts += drive.contacts
            collision_steps += int(drive.in_contact)
            in_contact, success = drive.in_contact, drive.reached_goal
            if drive.reached_subgoal and not success:
                current += 1
                navigator.reset(route_images[current])
        path.append(list(robot.pose))
        view = _camera_image(renderer.render(robot.pose), cfg.jpeg_quality)
    final = math.hypot(goal_xy[0] - robot.x, goal_xy[1] - robot.y)
    shortest = float(episode.shortest_path_m)
    spl = float(success) * shortest / max(shortest, travelled) if shortest > 0 else float(success)
    return EpisodeRecord(
        navigator=name or type(navigator).__name__,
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
        act_ms=act_ms,
    )


# ---------------------------------------------------------------------------------------
# Metrics and outputs


def nav_metrics(records: Sequence[EpisodeRecord]) -> dict[str, float]:
    """SR, SPL, final distance, collisions, SSIM and act time of one navigator's episodes."""
    if not records:
        raise ValueError("no episodes to score")
    times = [t for r in records for t in r.act_ms]
    goal_distance = [np.linalg.norm(np.asarray(r.path)[:, :2] - np.asarray(r.goal[:2]), axis=1) for r in records]
    return {
        "episodes": len(records),
        "sr": float(np.mean([r.success for r in records])),
        "spl": float(np.mean([r.spl for r in records])),
        "final_distance_m": float(np.mean([r.final_distance_m for r in records])),
        "start_distance_m": float(np.mean([r.start_distance_m for r in records])),
        "collisions_per_episode": float(np.mean([r.collisions for r in records])),
        # how failures look: pinned against an obstacle, or never near the goal
        "contact_step_fraction": float(np.mean([r.collision_steps / max(r.steps, 1) for r in records])),
        "closest_distance_m": float(np.mean([d.min() for d in goal_distance])),
        # answers (given clear of obstacles) whose first PLAN_CHECK_M run into one
        # (None for records older than the check)
        "blocked_plan_fraction": (sum(r.plans_blocked for r in records) / checked) if (checked := sum(r.plans_checked for r in records)) else None,
        "ssim": float(np.mean([r.ssim for r in records])),
        "path_length_m": float(np.mean([r.path_length_m for r in records])),
        "steps": float(np.mean([r.steps for r in records])),
        "step_ms_median": float(np.median(times)) if times else 0.0,
        "step_ms_p90": float(np.percentile(times, 90)) if times else 0.0,
        # route mode: subgoals and the goal reached, as a fraction of all of them
        "route_progress": float(np.mean([(r.subgoals_reached + r.success) / (r.subgoals + 1) for r in records])),
    }


def length_bins(cfg: NavConfig) -> list[tuple[float, float]]:
    """The shortest-path-length bins: ``min_m``, the inner edges inside (min_m, max_m), ``max_m``."""
    edges = [cfg.min_m, *[e for e in cfg.length_edges_m if cfg.min_m < e < cfg.max_m], cfg.max_m]
    return list(zip(edges[:-1], edges[1:]))


def sr_by_length(records: Sequence[EpisodeRecord], bins: Sequence[tuple[float, float]]) -> list[dict[str, float]]:
    """SR per shortest-path-length bin [lo, hi) (the last bin includes hi); None for an empty bin
    (nav.json stays valid JSON, as for ``blocked_plan_fraction``)."""
    success = np.array([r.success for r in records], dtype=np.float64)
    rows = []
    for (lo, hi), inside in zip(bins, bin_members([r.shortest_path_m for r in records], bins)):
        rows.append({"min_m": lo, "max_m": hi, "episodes": int(inside.sum()),
                     "sr": float(success[inside].mean()) if inside.any() else None})
    return rows


def length_table(by_length: Mapping[str, Sequence[Mapping[str, float]]]) -> str:
    """SR (%) per navigator and shortest-path-length bin, with the episodes per bin."""
    first = next(iter(by_length.values()))
    heads = [f"{b['min_m']:g}–{b['max_m']:g} m ({b['episodes']} ep.)" for b in first]
    lines = ["| navigator | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for name, rows in by_length.items():
        lines.append(f"| {name} | " + " | ".join("—" if not b["episodes"] else f"{100 * b['sr']:.0f}" for b in rows) + " |")
    return "\n".join(lines)


def _percent(fraction: float | None) -> str:
    return "—" if fraction is None else f"{100 * fraction:.0f}"


def markdown_table(metrics: Mapping[str, Mapping[str, float]], route: bool = False) -> str:
    """One row per navigator: SR, SPL, final and closest distance, collisions, steps spent in
    contact, SSIM, time per control step (and with ``route``, the fraction of subgoals and goal
    reached)."""
    lines = [
        "| navigator | SR (%) | SPL | final dist. (m) | closest dist. (m) | collisions / ep. | steps in contact (%) "
        "| plans into obstacles (%) | SSIM | step ms (median) | step ms (p90) |" + (" route progress (%) |" if route else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if route else ""),
    ]
    for name, m in metrics.items():
        lines.append(
            f"| {name} | {100 * m['sr']:.1f} | {m['spl']:.3f} | {m['final_distance_m']:.2f} | {m['closest_distance_m']:.2f} | "
            f"{m['collisions_per_episode']:.2f} | {100 * m['contact_step_fraction']:.0f} | "
            f"{_percent(m.get('blocked_plan_fraction'))} | {m['ssim']:.3f} | "
            f"{m['step_ms_median']:.1f} | {m['step_ms_p90']:.1f} |"
            + (f" {100 * m['route_progress']:.1f} |" if route else "")
        )
    return "\n".join(lines)


def _summary_lines(cfg: NavConfig, seeds: Sequence[int], maps: Sequence[str]) -> list[str]:
    split = "held-out" if cfg.held_out else "training"
    return [
        f"{cfg.episodes} episodes per navigator in {len(seeds)} {split} worlds (seeds {seeds[0]}…{seeds[-1]}), "
        f"shortest path {cfg.min_m:g}–{cfg.max_m:g} m, start heading {cfg.start_heading}, goal heading {cfg.goal_heading}, seed {cfg.seed}; "
        + (f"route mode: subgoal images every {cfg.subgoal_spacing_m:g} m along the shortest path, the next one given "
           f"within {cfg.subgoal_radius_m:g} m of the current one; " if cfg.subgoal_spacing_m > 0 else "")
        + f"success within {cfg.success_radius_m:g} m in ≤ {cfg.max_steps} control steps, "
        f"{cfg.execute_waypoints} waypoint(s) executed per step, views {cfg.image_size}×{cfg.image_size} px.",
        "SPL = success × shortest / max(shortest, path taken); closest dist. is the nearest the robot came to the goal "
        "(at the end of a control step); collisions are contacts with walls or landmarks; steps in contact are the "
        f"control steps that ended against one; plans into obstacles: answers, given clear of obstacles, whose first "
        f"{PLAN_CHECK_M:g} m would touch one; SSIM compares the last view with the goal image; step ms is one `act` "
        "call (image in, waypoints out).",
        *([""] + [f"![{Path(m).stem}]({m})" for m in maps] if maps else []),
    ]


def run_eval_nav(cfg: NavConfig, navigators: Mapping[str, Navigator]) -> dict[str, Any]:
    """Run every navigator on the same episodes; write ``nav.json``, ``nav.md`` and maps into
    ``cfg.out``; print the table. Returns what ``nav.json`` holds."""
    from tqdm import tqdm

    if not navigators:
        raise ValueError("no navigators to evaluate")
    start_time = time.perf_counter()
    out = Path(cfg.out)
    episodes = nav_episodes(cfg)
    records: dict[str, list[EpisodeRecord | None]] = {name: [None] * len(episodes) for name in navigators}
    bar = tqdm(total=len(episodes) * len(navigators), desc="eval nav", unit="episode", disable=not cfg.progress)
    # World by world: the shared MiniWorld scene is rebuilt only when the world changes.
    order = sorted(range(len(episodes)), key=lambda k: (k % cfg.worlds, k))
    for w in range(cfg.worlds):
        ks = [k for k in order if k % cfg.worlds == w]
        if not ks:
            continue
        world = episodes[ks[0]][0]
        renderer = Renderer(world, cfg.image_size, cfg.camera)
        for name, navigator in navigators.items():
            bar.set_postfix_str(f"{name}, world {world.seed}")
            for k in ks:
                records[name][k] = run_episode(navigator, world, episodes[k][1], cfg, renderer, name, k)
                bar.update(1)
    bar.close()
    done = {name: [r for r in recs if r is not None] for name, recs in records.items()}
    metrics = {name: nav_metrics(recs) for name, recs in done.items()}

    maps = []
    for k in range(min(cfg.maps, len(episodes))):
        maps.append(_draw_episode(out, k, *episodes[k], {name: done[name][k] for name in navigators}))
    result = {
        "config": to_dict(cfg),
        "navigators": list(navigators),
        "metrics": metrics,
        "sr_by_length": {name: sr_by_length(recs, length_bins(cfg)) for name, recs in done.items()},
        "episodes": [
            {"episode": k, "world_seed": ep.world_seed, "index": ep.index, "start": ep.start.tolist(), "goal": ep.goal.tolist(),
             "shortest_path_m": ep.shortest_path_m, "subgoals": ep.subgoals.tolist()}
            for k, (_, ep) in enumerate(episodes)
        ],
        "records": [r.to_json() for name in navigators for r in done[name]],
        "maps": maps,
        "seconds": time.perf_counter() - start_time,
    }
    atomic_write_json(out / "nav.json", result)
    print(_write_nav_markdown(cfg, result, out / "nav.md"))
    return result


def _write_nav_markdown(cfg: NavConfig, result: Mapping[str, Any], path: Path) -> str:
    """nav.md from what nav.json holds; returns the main table."""
    table = markdown_table(result["metrics"], route=cfg.subgoal_spacing_m > 0)
    seeds = sorted({e["world_seed"] for e in result["episodes"]})
    atomic_write_text(path, "# Closed-loop navigation\n\n" + table + "\n\n"
                      + "SR (%) by shortest-path length:\n\n" + length_table(result["sr_by_length"]) + "\n\n"
                      + "\n".join(_summary_lines(cfg, seeds, result["maps"])) + "\n")
    return table


def rescore_nav(path: str | Path) -> dict[str, Any]:
    """Recompute the metrics of a saved ``nav.json`` from its episode records and rewrite it
    and ``nav.md`` beside it (for runs older than a metric; no episode is run again).

    The records keep each episode's median and p90 ``act`` time, not every call, so the
    step-time columns are carried over from the file as they were.
    """
    import json

    from lwmnav.config import from_dict

    path = Path(path)
    try:
        result = json.loads(path.read_text())
        cfg = from_dict(EvalNavConfig, result["config"])
        fields = {f.name for f in dataclasses.fields(EpisodeRecord)}
        records = {name: [EpisodeRecord(**{k: v for k, v in r.items() if k in fields}) for r in result["records"] if r["navigator"] == name]
                   for name in result["navigators"]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a readable nav.json of `lwmnav eval nav` ({type(exc).__name__}: {exc})") from None
    for name, recs in records.items():
        old = result["metrics"].get(name, {})
        result["metrics"][name] = {**nav_metrics(recs), **{k: old[k] for k in ("step_ms_median", "step_ms_p90") if k in old}}
    result["sr_by_length"] = {name: sr_by_length(recs, length_bins(cfg)) for name, recs in records.items()}
    atomic_write_json(path, result)
    print(_write_nav_markdown(cfg, result, path.with_name("nav.md")))
    return result


def _draw_episode(out: Path, k: int, world: World, episode: Episode, recs: Mapping[str, EpisodeRecord]) -> str:
    from lwmnav.sim.topdown import render_world_map

    paths = {name: np.asarray(r.path)[:, :2] for name, r in recs.items()}
    paths["shortest path"] = episode.shortest_path
    outcome = ", ".join(f"{name} {'reached' if r.success else 'failed'}" for name, r in recs.items())
    rel = f"maps/episode_{k:03d}.png"
    render_world_map(world, out / rel, paths, dpi=90,
                     title=f"episode {k} (world {world.seed}, #{episode.index}), shortest path "
                           f"{episode.shortest_path_m:.1f} m: {outcome}")
    return rel


def eval_nav(cfg: EvalNavConfig) -> dict[str, Any]:
    """`lwmnav eval nav`: build the navigators from their specs and run the benchmark."""
    navigators: dict[str, Navigator] = {}
    for spec in cfg.navigators:
        name, nav = build_navigator(spec, cfg.device, robot_radius_m=cfg.robot_radius_m, precision=cfg.precision)
        if name in navigators:
            raise ConfigError(f"`navigators` must have distinct names; {name!r} appears twice (name one with NAME=SPEC)")
        navigators[name] = nav
    return run_eval_nav(cfg, navigators)


__all__ = [
    "EvalNavConfig",
    "EpisodeRecord",
    "NAVIGATOR_SPECS",
    "NavConfig",
    "Navigator",
    "OracleNavigator",
    "PlannerNavigator",
    "PolicyNavigator",
    "StillNavigator",
    "build_navigator",
    "check_image",
    "eval_nav",
    "length_bins",
    "length_table",
    "markdown_table",
    "nav_episodes",
    "nav_metrics",
    "plan_blocked",
    "prepare_image",
    "rescore_nav",
    "run_episode",
    "run_eval_nav",
    "sr_by_length",
]
