"""The navigation API and its navigators (SPEC §7): what runs on a robot, simulated or real.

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

:func:`build_navigator` makes one from its command-line spec (``oracle``, ``planner:RUN_DIR``, …).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from lwmnav.actions import CandidateSet, to_robot_frame
from lwmnav.config import ConfigError
from lwmnav.data.loader import ImageConfig, context_of, fit_image, to_tensor
from lwmnav.images import check_image
from lwmnav.deploy.goal_memory import GoalMemory
from lwmnav.deploy.runtime import OnnxNavigator
from lwmnav.eval.wm_metrics import Precision, load_scorer
from lwmnav.models.policy_api import WaypointPolicy
from lwmnav.sim.episodes import Episode, points_along
from lwmnav.runs import RunDir
from lwmnav.sim.layout import World

PoseFn = Callable[[], Sequence[float]]


# ---------------------------------------------------------------------------------------
# Navigators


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
    * :meth:`sense_contact` (optional) passes on the robot's bumper after every control step:
      the bearing of the bumper sector that touches an obstacle, or None. Navigators that
      see only images ignore it (the default).
    * :meth:`sense_odometry` (optional) passes on the robot's odometry pose before every
      :meth:`act`; a planner with a goal memory uses it (the others ignore it).
    * :meth:`next_goal` (optional) hands over the next goal image within the same run (route
      mode's subgoals); by default it is :meth:`reset`, a navigator that keeps the robot's
      past views (a world model with ``context_frames``) keeps them.

    Subclasses implement :meth:`reset` and :meth:`act`; only privileged ones override
    :meth:`bind`.
    """

    #: True for navigators that need :meth:`bind` (they cannot run on a real robot).
    privileged: bool = False

    def bind(self, world: World, episode: Episode, pose: PoseFn) -> None:
        """Called by the simulator's episode runner before :meth:`reset` of every episode:
        the world, the episode (start, goal, shortest path) and ``pose()``, the robot's
        current world pose (x, y, yaw). Learned navigators ignore it (the default)."""

    def sense_contact(self, bumper: float | None) -> None:
        """The bumper after a control step: the touching sector's centre bearing (rad, robot
        frame, left positive) or None (:meth:`lwmnav.sim.Robot.bumper` in the simulator, the
        robot's bumper topic on a real one). Called before the next :meth:`act`."""

    def sense_odometry(self, pose: Sequence[float]) -> None:
        """The robot's pose (x, y, yaw) in its odometry frame (any fixed origin: wheel
        odometry, ``/odom`` on a ROS robot), before every :meth:`act`. Navigators without a
        goal memory ignore it (the default)."""

    def reset(self, goal_image: np.ndarray) -> None:
        raise NotImplementedError

    def next_goal(self, goal_image: np.ndarray) -> None:
        self.reset(goal_image)

    def act(self, image: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class BlindNavigator(Navigator):
    """A baseline that checks its images and ignores them: every view gets ``ANSWER``."""

    ANSWER: np.ndarray

    def reset(self, goal_image: np.ndarray) -> None:
        check_image(goal_image, "goal_image")

    def act(self, image: np.ndarray) -> np.ndarray:
        check_image(image)
        return self.ANSWER.copy()


class StillNavigator(BlindNavigator):
    """Never moves: answers every view with one zero waypoint (the lower bound)."""

    ANSWER = np.zeros((1, 3))


class AheadNavigator(BlindNavigator):
    """Drives straight ahead whatever it sees (two waypoints, 0.5 and 1 m ahead). With the
    bumper reflex (``reflex:ahead``) it wanders the world as a bump-and-turn robot does: the
    floor a navigator that looks at the goal has to beat."""

    ANSWER = np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])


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
        goal_cell = self._grid.nearest_free_cell(*episode.goal[:2])  # the goal's own cell when it is free
        if goal_cell is None:
            raise ValueError(f"episode goal {tuple(round(float(v), 2) for v in episode.goal[:2])} is more than 1 m from any "
                             "free cell of the navigation grid: the oracle has no path to it")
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


class ViewHistory:
    """The views of a navigator's last control steps, for a model with past frames
    (``cfg.frame_context``, :class:`lwmnav.data.loader.FrameContext`): one view per step, each
    step driving about ``context_stride`` keyframes."""

    def __init__(self, frames: int):
        self.frames = int(frames)
        self._past: list[torch.Tensor] = []  # the last `frames` views, oldest first

    @classmethod
    def of(cls, model: object) -> "ViewHistory":
        return cls(context_of(model).frames)

    def clear(self) -> None:
        self._past = []

    def observation(self, view: torch.Tensor) -> torch.Tensor:
        """``view`` [3, h, w] with the past ones stacked after it, newest first: [3·(1 + frames), h, w]
        (the oldest repeated until there are enough, as the training data clamps at a
        trajectory's first frame). The view then joins the history."""
        if not self.frames:
            return view
        past = self._past[::-1] or [view]
        stacked = torch.cat([view] + [past[min(k, len(past) - 1)] for k in range(self.frames)])
        self._past = (self._past + [view])[-self.frames:]
        return stacked


class PlannerNavigator(Navigator):
    """A world model planning every step: the best (i*, j*) of the candidate sequences
    (``plan`` of the LWM, DINO-WM or NWM), i.e. candidate i* up to step j*.

    Images are resized to the model's ``image_size`` (centre-cropped first to
    ``crop_aspect`` when the model was trained so). The goal image is prepared once per
    :meth:`reset`; :attr:`last_plan` keeps the latest plan (scores included).
    """

    def __init__(self, world_model: torch.nn.Module, candidates: CandidateSet | np.ndarray | torch.Tensor,
                 device: str = "cpu", crop_aspect: float | None = None, contact_weight: float | None = None,
                 memory: GoalMemory | None = None):
        self.model = world_model.to(device).eval()
        # λ of contact-aware selection (SPEC §9) for an LWM with an event head; None: the model's own
        self.contact_weight = contact_weight
        # the goal remembered by odometry while it is out of view (lwmnav.deploy.goal_memory)
        self.memory = memory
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
        self.history = ViewHistory.of(world_model)

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return prepare_image(image, self.image_size, self.crop_aspect).to(self.device)

    def sense_odometry(self, pose: Sequence[float]) -> None:
        if self.memory is not None:
            self.memory.sense_odometry(pose)

    def reset(self, goal_image: np.ndarray) -> None:
        """A new run towards ``goal_image``: past views and the goal memory start afresh."""
        self.history.clear()
        self.next_goal(goal_image)

    def next_goal(self, goal_image: np.ndarray) -> None:
        """The next goal of the same run: the past views stay (the robot has not moved), the
        goal memory, which held the previous goal, starts afresh."""
        self._goal = self._tensor(check_image(goal_image, "goal_image"))
        if self.memory is not None:
            self.memory.reset()

    def act(self, image: np.ndarray) -> np.ndarray:
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        options = {} if self.contact_weight is None else {"contact_weight": self.contact_weight}
        plan = self.model.plan(self.history.observation(self._tensor(image)), self._goal, self.candidates, **options)
        self.last_plan = plan
        remembered = None if self.memory is None else self.memory.recall()
        if remembered is None:
            if self.memory is not None:
                self.memory.observe(plan.goal_pose[:2].detach().cpu().double().numpy())
            return plan.waypoints.detach().cpu().double().numpy()
        return self._towards(remembered, plan).detach().cpu().double().numpy()

    def _towards(self, goal_xy: np.ndarray, plan) -> torch.Tensor:
        """The candidate prefix (i, j) ending nearest ``goal_xy`` (robot frame), less its contact
        term where the plan has one: the remembered goal in place of the view's."""
        target = torch.as_tensor(goal_xy, dtype=self.candidates.dtype, device=self.candidates.device)
        scores = -torch.linalg.vector_norm(self.candidates[..., :2] - target, dim=-1)
        if plan.risk is not None:
            scores = scores + plan.risk.to(scores)
        i, j = divmod(int(torch.argmax(scores)), scores.shape[1])
        return self.candidates[i, : j + 1]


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
        self.history = ViewHistory.of(policy)

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return prepare_image(image, int(self.policy.image_size), self.crop_aspect).to(self.device)

    def reset(self, goal_image: np.ndarray) -> None:
        """A new run towards ``goal_image``: past views start afresh."""
        self.history.clear()
        self.next_goal(goal_image)

    def next_goal(self, goal_image: np.ndarray) -> None:
        self._goal = self._tensor(check_image(goal_image, "goal_image"))[None]

    def act(self, image: np.ndarray) -> np.ndarray:
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        with torch.no_grad():
            out = self.policy.predict(self.history.observation(self._tensor(image))[None], self._goal)
        n = max(1, int(out.lengths[0]))
        return out.waypoints[0, :n].detach().cpu().double().numpy()


class OnnxRuntimeNavigator(OnnxNavigator, Navigator):
    """A file from ``lwmnav export onnx`` run by onnxruntime (:class:`lwmnav.deploy.runtime.OnnxNavigator`,
    which a robot uses without torch), as a :class:`Navigator` of the simulator's benchmark."""


# ---------------------------------------------------------------------------------------
# Navigator specs (the command line's --navigators)

NAVIGATOR_SPECS = (
    "oracle",
    "still",
    "ahead",
    "planner:RUN_DIR[:contact_weight=λ]",
    "policy:RUN_DIR",
    "bc:RUN_DIR",
    "nomad:RUN_DIR",
    "onnx:FILE.onnx[:threads=N]",
    "reflex[:escape_deg=D][:escape_m=M]:SPEC",
    "memory[:gate_deg=D][:steps=N]:SPEC",
)
_POLICY_KINDS = ("policy", "bc", "nomad")


def _spec_error(spec: str, why: str) -> ConfigError:
    return ConfigError(
        f"navigator spec {spec!r}: {why}. Valid forms: {', '.join(NAVIGATOR_SPECS)}, each optionally "
        f"prefixed with NAME= (e.g. lwm-planner=planner:runs/demo/wm)"
    )


def split_name(spec: str) -> tuple[str, str]:
    """``NAME=SPEC`` → (NAME, SPEC); a spec without a name → ("", SPEC). An '=' after the first
    ':' belongs to the spec (a run folder or an option may hold one)."""
    raw = spec.strip()
    if "=" in raw and ":" not in raw.split("=", 1)[0]:
        name, raw = (part.strip() for part in raw.split("=", 1))
        if not name:
            raise _spec_error(spec, "the name before '=' is empty")
        return name, raw
    return "", raw


def build_navigator(spec: str, device: str = "cpu", *, robot_radius_m: float = 0.25, precision: Precision = "float32") -> tuple[str, Navigator]:
    """A navigator from its spec, and its name.

    Specs: ``oracle``, ``still``, ``ahead`` (blind, straight ahead), ``planner:RUN_DIR`` (a
    world-model run folder from ``lwmnav train wm``, ``train dino-wm`` or ``train nwm``: its
    model and candidate set;
    ``planner:RUN_DIR:contact_weight=0`` plans an LWM with an event head by another λ, 0 by
    compatibility alone), ``policy:RUN_DIR`` / ``bc:RUN_DIR`` /
    ``nomad:RUN_DIR`` (a policy run folder, loaded by
    :func:`lwmnav.train.policy.load_policy_run`), ``onnx:FILE.onnx[:threads=N]`` (a file
    from ``lwmnav export onnx``, run by onnxruntime), ``reflex:SPEC`` (that navigator with a
    bumper reflex, :class:`lwmnav.deploy.reflex.BumperReflex`; ``reflex:escape_deg=90:SPEC`` and
    ``escape_m=`` set its escape), ``memory:SPEC`` (the planner of SPEC with a goal
    remembered by odometry while out of view, :class:`lwmnav.deploy.goal_memory.GoalMemory`;
    ``memory:gate_deg=30:steps=20:SPEC`` sets it). ``NAME=SPEC`` names it; the default name
    is ``oracle``, ``still``, ``ahead`` or ``KIND:<run folder name>``. ``precision`` is that of an LWM
    planner (:func:`lwmnav.eval.wm_metrics.load_scorer`).
    """
    name, raw = split_name(spec)
    kind, _, arg = raw.partition(":")
    kind = kind.strip().lower()
    if kind == "reflex":
        return _reflex_navigator(spec, name, arg, device, robot_radius_m, precision)
    if kind == "memory":
        return _memory_navigator(spec, name, arg, device, robot_radius_m, precision)
    if kind in ("oracle", "still", "ahead"):
        if arg:
            raise _spec_error(spec, f"`{kind}` takes no run folder")
        nav: Navigator = (OracleNavigator(robot_radius_m=robot_radius_m) if kind == "oracle"
                          else StillNavigator() if kind == "still" else AheadNavigator())
        return name or kind, nav
    if kind == "onnx":
        return _onnx_navigator(spec, name, arg)
    if kind not in ("planner", *_POLICY_KINDS):
        raise _spec_error(spec, f"unknown navigator kind {kind!r}")
    if not arg.strip():
        raise _spec_error(spec, f"`{kind}` needs a run folder after the colon")
    contact_weight = None
    if kind == "planner":
        arg, value = _trailing_option(arg, "contact_weight")
        if value is not None:
            try:
                contact_weight = float(value)
            except ValueError:
                raise _spec_error(spec, f"contact_weight must be a number ≥ 0, got {value!r}") from None
            if contact_weight < 0:
                raise _spec_error(spec, f"contact_weight must be ≥ 0, got {contact_weight}")
    run_dir = Path(arg.strip())
    if not run_dir.is_dir():
        raise FileNotFoundError(f"navigator spec {spec!r}: run folder {run_dir} does not exist")
    default_name = f"{kind}:{run_dir.name}"
    run = RunDir(run_dir)
    if kind == "planner":
        model, _ = load_scorer(run_dir, precision)  # the LWM, DINO-WM or NWM of the run folder
        candidates = run.candidates()
        if contact_weight is not None and not getattr(getattr(model, "cfg", None), "event_head", False):
            raise _spec_error(spec, f"contact_weight needs an LWM with an event head; {run_dir} has none")
        return name or default_name, PlannerNavigator(model, candidates, device, run.crop_aspect, contact_weight)
    from lwmnav.train.policy import load_policy_run

    policy = load_policy_run(run_dir)
    return name or default_name, PolicyNavigator(policy, device, run.crop_aspect)


def _trailing_option(arg: str, key: str) -> tuple[str, str | None]:
    """``REST:key=VALUE`` → (REST, VALUE); anything else → (arg, None)."""
    rest, _, option = arg.rpartition(":")
    if rest and option.strip().startswith(f"{key}="):
        return rest, option.split("=", 1)[1].strip()
    return arg, None


def _reflex_navigator(spec: str, name: str, arg: str, device: str, robot_radius_m: float,
                      precision: Precision) -> tuple[str, Navigator]:
    """``reflex[:escape_deg=D][:escape_m=M]:SPEC``: the navigator of SPEC with a bumper reflex.
    Its options lead, because SPEC may end in options of its own."""
    from lwmnav.deploy.reflex import BumperReflex

    options, arg = _leading_options(spec, "reflex", arg, {"escape_deg": float, "escape_m": float})
    inner_name, inner = build_navigator(arg, device, robot_radius_m=robot_radius_m, precision=precision)
    try:
        return name or f"reflex:{inner_name}", BumperReflex(inner, **options)
    except ValueError as exc:
        raise _spec_error(spec, str(exc)) from None


def _memory_navigator(spec: str, name: str, arg: str, device: str, robot_radius_m: float,
                      precision: Precision) -> tuple[str, Navigator]:
    """``memory[:gate_deg=D][:steps=N]:SPEC``: the planner of SPEC with a goal memory
    (:class:`lwmnav.deploy.goal_memory.GoalMemory`)."""
    options, arg = _leading_options(spec, "memory", arg, {"gate_deg": float, "steps": int})
    inner_name, inner = build_navigator(arg, device, robot_radius_m=robot_radius_m, precision=precision)
    if not isinstance(inner, PlannerNavigator):
        raise _spec_error(spec, f"`memory` remembers a world model's goal estimate, so it wraps a planner "
                                f"(planner:RUN_DIR); {arg.strip()!r} is a {type(inner).__name__}")
    try:
        inner.memory = GoalMemory(**options)
    except ValueError as exc:
        raise _spec_error(spec, str(exc)) from None
    return name or f"memory:{inner_name}", inner


def _leading_options(spec: str, kind: str, arg: str, types: dict[str, type]) -> tuple[dict, str]:
    """``key=VALUE:…:SPEC`` → ({key: VALUE}, SPEC) for the keys of ``types``. A wrapper's
    options lead, because the SPEC it wraps may end in options of its own."""
    options = {}
    while True:
        option, _, rest = arg.partition(":")
        key, _, value = option.strip().partition("=")
        if key not in types:
            break
        try:
            options[key] = types[key](value)
        except ValueError:
            kind_of = "an integer" if types[key] is int else "a number"
            raise _spec_error(spec, f"{key} must be {kind_of}, got {value!r}") from None
        arg = rest
    if not arg.strip():
        raise _spec_error(spec, f"`{kind}` needs the spec of the navigator it wraps after the colon")
    return options, arg


def _onnx_navigator(spec: str, name: str, arg: str) -> tuple[str, Navigator]:
    """``onnx:FILE[:threads=N]``: N onnxruntime intra-op threads (default: one per physical core)."""
    threads = None
    arg, value = _trailing_option(arg, "threads")
    if value is not None:
        if not value.isdigit() or int(value) < 1:
            raise _spec_error(spec, f"threads must be an integer ≥ 1, got {value!r}")
        threads = int(value)
    file = Path(arg.strip())
    if not arg.strip():
        raise _spec_error(spec, "`onnx` needs a .onnx file after the colon")
    if not file.is_file():
        raise FileNotFoundError(f"navigator spec {spec!r}: ONNX file {file} does not exist")
    return name or f"onnx:{file.stem}", OnnxRuntimeNavigator(file, intra_op_threads=threads)


__all__ = [
    "NAVIGATOR_SPECS",
    "AheadNavigator",
    "Navigator",
    "OnnxRuntimeNavigator",
    "OracleNavigator",
    "PlannerNavigator",
    "PolicyNavigator",
    "PoseFn",
    "StillNavigator",
    "build_navigator",
    "check_image",
    "prepare_image",
    "split_name",
]
