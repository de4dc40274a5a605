"""The exploring robot of the simulator's datasets (design.md §1, §8, §9).

The robot drives smooth, noisy unicycle paths towards random reachable targets: each leg
plans a shortest path on the world's navigation grid, shortcuts it, and follows it with a
pure-pursuit controller whose steering and speed carry slowly varying (Ornstein–Uhlenbeck)
noise. Some legs are perturbed (DART-style), some drive into an obstacle, slide, back up and
turn away. A keyframe is kept each time ``spacing_m`` of travel has accumulated along the
simulated path (the rule of :func:`lwmnav.data.trajectory.keyframe_indices`).

Every draw comes from the generator it is given; :mod:`lwmnav.sim.generate` seeds it per
trajectory and renders and writes the dataset.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lwmnav.config import ConfigError, field
from lwmnav.data.trajectory import fold_contact
from lwmnav.sim.layout import World
from lwmnav.sim.robot import Robot, wrap_angle

# Exploration gives up on a trajectory after this many legs in a row that got nowhere.
_MAX_FRUITLESS_LEGS = 10
_BACKOFF_SPEED_MPS = 0.2
_AHEAD_TRIES = 4


@dataclass
class ExploreConfig:
    """How the exploring robot drives.

    Attributes:
        dt_s: control period; one pose is simulated per period, so keyframes lie at
            ``keyframe_spacing_m`` … ``keyframe_spacing_m + max speed · dt_s`` of travel.
        speed_mps: [min, max] cruise speed; each leg draws one.
        max_turn_rate: largest |ω| (rad/s), also the turn-in-place rate.
        min_turn_radius_m: tightest arc while moving; below it the robot turns in place.
        turn_in_place_deg: heading error above which the robot stops and turns in place
            (until the error is below a third of it).
        lookahead_m: pure-pursuit lookahead distance along the planned path.
        steer_noise: standard deviation (rad/s) of the steering noise.
        speed_noise: relative standard deviation of the speed noise.
        noise_time_s: correlation time of both noises (larger = smoother wandering).
        target_distance_m: [min, max] shortest-path distance to a leg's random target.
        goal_tolerance_m: a target counts as reached within this distance.
        plan_margin_m: extra clearance (beyond the robot radius) the planner keeps from walls.
        comfort_m: clearance beyond the robot radius the planner prefers: steps closer to a
            wall cost more, so paths keep to the middle of doorways and corridors, and path
            shortcuts must keep this clearance.
        backoff_m: after a collision the robot reverses this far, straight, then replans
            (reversing moves away from whatever it drove into).
        perturb_share: share of legs driven with DART-style noise injection: the steering
            noise is ``perturb_gain`` times larger while the expert controller keeps
            correcting, so the data shows the robot off its path, near walls, and how it
            gets back.
        perturb_gain: factor on the steering noise of a perturbed leg.
        bump_share: share of legs that drive straight into a wall or landmark seen ahead
            (at ``bump_distance_m``), touch it, reverse ``recovery_backoff_m`` and turn away
            by 90–180° before the next leg, as RECON's robot bumps and recovers.
        bump_distance_m: [min, max] distance (m) to the obstacle a bump leg drives into.
        recovery_backoff_m: how far (m) a bump leg reverses after the contact.
        bump_slide_m: [min, max] distance (m) a bump leg keeps pushing after the contact,
            sliding along the obstacle (as the benchmark's robot does, Habitat's
            ``allow_sliding``) before it reverses; [0, 0]: it reverses at once.
    """

    dt_s: float = field(0.025, help="control period (s); one pose is simulated per period")
    speed_mps: tuple[float, float] = field((0.4, 0.8), help="[min, max] cruise speed (m/s); each leg draws one")
    max_turn_rate: float = field(1.2, help="largest turn rate (rad/s), also used to turn in place")
    min_turn_radius_m: float = field(0.5, help="tightest arc (m) while moving")
    turn_in_place_deg: float = field(60.0, help="heading error (deg) above which the robot stops and turns in place")
    lookahead_m: float = field(0.6, help="pure-pursuit lookahead distance (m)")
    steer_noise: float = field(0.3, help="std of the steering noise (rad/s)")
    speed_noise: float = field(0.1, help="relative std of the speed noise")
    noise_time_s: float = field(0.7, help="correlation time (s) of the steering and speed noise")
    target_distance_m: tuple[float, float] = field((3.0, 15.0), help="[min, max] path distance (m) to each random target")
    goal_tolerance_m: float = field(0.3, help="a target counts as reached within this distance (m)")
    plan_margin_m: float = field(0.1, help="clearance (m) beyond the robot radius the planner keeps from walls")
    comfort_m: float = field(0.35, help="clearance (m) beyond the robot radius the planner prefers (keeps to the middle of doorways)")
    backoff_m: float = field(0.15, help="distance (m) the robot reverses after a collision before replanning")
    perturb_share: float = field(0.0, help="share of legs with DART-style noise injection (steering noise x perturb_gain, the controller keeps correcting)")
    perturb_gain: float = field(3.0, help="factor on the steering noise of a perturbed leg")
    bump_share: float = field(0.0, help="share of legs that drive into an obstacle ahead, touch it, back up and turn away")
    bump_distance_m: tuple[float, float] = field((0.4, 2.5), help="[min, max] distance (m) to the obstacle a bump leg drives into")
    recovery_backoff_m: float = field(0.4, help="distance (m) a bump leg reverses after touching the obstacle")
    bump_slide_m: tuple[float, float] = field((0.0, 0.0), help="[min, max] distance (m) a bump leg slides along the obstacle after touching it, before it reverses ([0, 0]: none)")

    def __post_init__(self) -> None:
        if not 0 < self.dt_s <= 0.2:
            raise ConfigError(f"`dt_s` must be in (0, 0.2]. Got {self.dt_s}")
        lo, hi = self.speed_mps
        if not 0 < lo <= hi:
            raise ConfigError(f"`speed_mps` must be [min, max] with 0 < min ≤ max. Got {list(self.speed_mps)}")
        for name in ("max_turn_rate", "min_turn_radius_m", "lookahead_m", "noise_time_s", "goal_tolerance_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if not 0 < self.turn_in_place_deg < 180:
            raise ConfigError(f"`turn_in_place_deg` must be in (0, 180). Got {self.turn_in_place_deg}")
        for name in ("steer_noise", "speed_noise", "plan_margin_m", "comfort_m", "backoff_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"`{name}` must be ≥ 0. Got {getattr(self, name)}")
        t_lo, t_hi = self.target_distance_m
        if not 0 < t_lo <= t_hi:
            raise ConfigError(f"`target_distance_m` must be [min, max] with 0 < min ≤ max. Got {list(self.target_distance_m)}")
        for name in ("perturb_share", "bump_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"`{name}` must be in [0, 1]. Got {getattr(self, name)}")
        if self.perturb_share + self.bump_share > 1:
            raise ConfigError(f"`perturb_share` + `bump_share` must be ≤ 1. Got {self.perturb_share} + {self.bump_share}")
        if self.perturb_gain < 1:
            raise ConfigError(f"`perturb_gain` must be ≥ 1. Got {self.perturb_gain}")
        b_lo, b_hi = self.bump_distance_m
        if not 0 < b_lo <= b_hi:
            raise ConfigError(f"`bump_distance_m` must be [min, max] with 0 < min ≤ max. Got {list(self.bump_distance_m)}")
        if self.recovery_backoff_m <= 0:
            raise ConfigError(f"`recovery_backoff_m` must be > 0. Got {self.recovery_backoff_m}")
        s_lo, s_hi = self.bump_slide_m
        if not 0 <= s_lo <= s_hi:
            raise ConfigError(f"`bump_slide_m` must be [min, max] with 0 ≤ min ≤ max. Got {list(self.bump_slide_m)}")


# ---------------------------------------------------------------------------------------
# One exploration trajectory


@dataclass
class Exploration:
    """The outcome of one exploration run.

    ``keyframes`` [T, 3] are (x, y, yaw) poses every ``spacing`` of travel; ``path`` [N, 3] is
    every simulated pose (one per control period) and ``keyframe_index`` [T] points into it.
    ``collision`` [T] flags the keyframes whose preceding control periods touched an
    obstacle (design.md §9); ``contact`` [N] flags the control periods themselves.
    """

    keyframes: np.ndarray
    path: np.ndarray
    keyframe_index: np.ndarray
    collisions: int
    legs: int
    complete: bool
    collision: np.ndarray
    contact: np.ndarray
    bump_legs: int = 0
    perturbed_legs: int = 0


def explore(
    world: World,
    rng: np.random.Generator,
    length_m: float,
    spacing_m: float = 0.2,
    robot_radius: float = 0.25,
    config: ExploreConfig | None = None,
) -> Exploration:
    """Drive a noisy unicycle robot towards random reachable targets until ``length_m`` of
    travel give ``floor(length_m / spacing_m) + 1`` keyframes (or the time budget runs out)."""
    config = config or ExploreConfig()
    grid = world.nav_grid(robot_radius, config.plan_margin_m)
    start = grid.random_free_cell(rng)
    robot = Robot(world, (*grid.center(*start), float(rng.uniform(-math.pi, math.pi))), robot_radius)
    wanted = int(math.floor(length_m / spacing_m + 1e-9)) + 1
    dt = config.dt_s
    # Enough time to travel the length at a tenth of the slowest cruise speed.
    max_steps = int(length_m / (0.1 * config.speed_mps[0]) / dt) + 1000
    noise_decay = math.exp(-dt / config.noise_time_s)
    noise_scale = math.sqrt(1 - noise_decay**2)
    turn_threshold = math.radians(config.turn_in_place_deg)

    record = _KeyframeRecorder(robot.pose, spacing_m)
    collisions = 0
    legs = 0
    bump_legs = perturbed_legs = 0
    fruitless_legs = 0
    steer_noise = 0.0
    speed_noise = 0.0
    while record.keyframes < wanted and record.steps < max_steps and fruitless_legs < _MAX_FRUITLESS_LEGS:
        # No draw when both shares are 0, so such datasets stay as they were before bumps existed.
        kind_draw = float(rng.random()) if config.bump_share or config.perturb_share else 1.0
        if kind_draw < config.bump_share:
            heading = _obstacle_ahead(world, robot, rng, config)
            if heading is not None:
                legs += 1
                bump_legs += 1
                travelled, touched = _bump_and_recover(robot, record, rng, config, heading, wanted)
                collisions += touched
                fruitless_legs = fruitless_legs + 1 if travelled < 0.05 else 0
                continue
        perturbed = config.bump_share <= kind_draw < config.bump_share + config.perturb_share
        perturbed_legs += perturbed
        steer_std = config.steer_noise * (config.perturb_gain if perturbed else 1.0)
        leg = _plan_leg(grid, robot, rng, config)
        if leg is None:
            break
        legs += 1
        points, cumulative = leg
        end_x, end_y = points[-1]
        cruise = float(rng.uniform(*config.speed_mps))
        segment = 0
        turning = False
        leg_travel = 0.0
        progress_mark, progress_step = 0.0, record.steps
        while record.keyframes < wanted and record.steps < max_steps:
            x, y, yaw = robot.x, robot.y, robot.yaw
            if math.hypot(end_x - x, end_y - y) < config.goal_tolerance_m:
                break
            segment, along = _project(points, cumulative, segment, x, y)
            look_x, look_y = _point_at(points, cumulative, min(along + config.lookahead_m, cumulative[-1]))
            heading_error = wrap_angle(math.atan2(look_y - y, look_x - x) - yaw)
            steer_noise = noise_decay * steer_noise + noise_scale * steer_std * float(rng.standard_normal())
            speed_noise = noise_decay * speed_noise + noise_scale * config.speed_noise * float(rng.standard_normal())
            if abs(heading_error) > turn_threshold or (turning and abs(heading_error) > turn_threshold / 3):
                turning = True
                v, omega = 0.0, math.copysign(config.max_turn_rate, heading_error)
            else:
                turning = False
                v = min(config.speed_mps[1], max(0.0, cruise * (1 + speed_noise) * max(0.3, math.cos(heading_error))))
                distance = max(math.hypot(look_x - x, look_y - y), 1e-3)
                omega = 2 * v * math.sin(heading_error) / distance + steer_noise
                limit = min(config.max_turn_rate, v / config.min_turn_radius_m)
                omega = max(-limit, min(limit, omega))
            result = robot.step(v, omega, dt)
            record.add(robot.pose, result.collided)
            leg_travel += result.distance_m
            if result.collided:
                collisions += 1
                for _ in range(int(math.ceil(config.backoff_m / (_BACKOFF_SPEED_MPS * dt)))):
                    backing = robot.step(-_BACKOFF_SPEED_MPS, 0.0, dt)
                    record.add(robot.pose, backing.collided)
                    leg_travel += backing.distance_m
                    if backing.collided or record.keyframes >= wanted:
                        break
                break  # replan from where the robot ended up
            if record.steps - progress_step >= int(5.0 / dt):
                if leg_travel - progress_mark < 0.1:
                    break  # stuck: pick another target
                progress_mark, progress_step = leg_travel, record.steps
        fruitless_legs = fruitless_legs + 1 if leg_travel < 0.05 else 0
    poses = np.asarray(record.path, dtype=np.float64)
    index = np.asarray(record.keyframe_index, dtype=np.int64)
    contact = np.asarray(record.contact, dtype=bool)
    return Exploration(
        keyframes=poses[index],
        path=poses,
        keyframe_index=index,
        collisions=collisions,
        legs=legs,
        complete=len(index) >= wanted,
        collision=fold_contact(contact, index),  # contact[0] is the start: never flagged
        contact=contact,
        bump_legs=bump_legs,
        perturbed_legs=perturbed_legs,
    )


def _obstacle_ahead(world: World, robot: Robot, rng: np.random.Generator, config: ExploreConfig) -> float | None:
    """A heading within ±45° of the robot's along which an obstacle lies at a distance in
    ``bump_distance_m`` (ray marched at 5 cm with the robot's disc), or None."""
    lo, hi = config.bump_distance_m
    for _attempt in range(_AHEAD_TRIES * 2):
        heading = robot.yaw + float(rng.uniform(-math.pi / 4, math.pi / 4))
        c, s = math.cos(heading), math.sin(heading)
        d = 0.05
        while d <= hi + 0.05 and world.disc_free(robot.x + d * c, robot.y + d * s, robot.radius):
            d += 0.05
        if lo <= d <= hi + 0.05:
            return heading
    return None


def _bump_and_recover(robot: Robot, record: "_KeyframeRecorder", rng: np.random.Generator, config: ExploreConfig,
                      heading: float, wanted: int) -> tuple[float, int]:
    """Turn to ``heading``, drive straight until the robot touches what lies there, reverse
    ``recovery_backoff_m``, turn away by 90–180°: (distance travelled, contacts)."""
    dt = config.dt_s
    travelled = 0.0
    for _ in range(int(math.pi / (config.max_turn_rate * dt)) + 2):
        error = wrap_angle(heading - robot.yaw)
        if abs(error) < config.max_turn_rate * dt:
            break
        robot.step(0.0, math.copysign(config.max_turn_rate, error), dt)
        record.add(robot.pose)
    speed = float(rng.uniform(*config.speed_mps))
    touched = False
    for _ in range(int((config.bump_distance_m[1] + 0.5) / (speed * dt)) + 1):
        if record.keyframes >= wanted:
            return travelled, 0
        result = robot.step(speed, 0.0, dt)
        record.add(robot.pose, result.collided)
        travelled += result.distance_m
        if result.collided:
            touched = True
            break
    if not touched:
        return travelled, 0
    if config.bump_slide_m[1] > 0:
        # Keep pushing, sliding along the obstacle: the contact states a closed-loop robot
        # that slides (the benchmark's, Habitat's) spends its failures in.
        slide_m, slid = float(rng.uniform(*config.bump_slide_m)), 0.0
        robot.slide = True
        try:
            for _ in range(int(slide_m / (speed * dt)) + 1):
                if slid >= slide_m or record.keyframes >= wanted:
                    break
                result = robot.step(speed, 0.0, dt)
                record.add(robot.pose, result.collided)
                slid += result.distance_m
                travelled += result.distance_m
                if result.distance_m < 1e-4:
                    break  # head-on: nothing to slide along
        finally:
            robot.slide = False
    reversed_m = 0.0
    while reversed_m < config.recovery_backoff_m and record.keyframes < wanted:
        backing = robot.step(-_BACKOFF_SPEED_MPS, 0.0, dt)
        record.add(robot.pose, backing.collided)
        reversed_m += backing.distance_m
        travelled += backing.distance_m
        if backing.collided or backing.distance_m < 1e-4:
            break
    turn = float(rng.uniform(math.pi / 2, math.pi)) * (1 if rng.random() < 0.5 else -1)
    for _ in range(int(abs(turn) / (config.max_turn_rate * dt))):
        robot.step(0.0, math.copysign(config.max_turn_rate, turn), dt)
        record.add(robot.pose)
    return travelled, 1


class _KeyframeRecorder:
    """Every simulated pose, and a keyframe each time ≥ ``spacing`` of travel has accumulated
    since the previous one (the rule of :func:`lwmnav.data.trajectory.keyframe_indices`)."""

    def __init__(self, pose: tuple[float, float, float], spacing: float):
        self.path = [pose]
        self.contact = [False]
        self.keyframe_index = [0]
        self.spacing = spacing
        self._travelled = 0.0

    @property
    def steps(self) -> int:
        return len(self.path) - 1

    @property
    def keyframes(self) -> int:
        return len(self.keyframe_index)

    def add(self, pose: tuple[float, float, float], contact: bool = False) -> None:
        previous = self.path[-1]
        self.path.append(pose)
        self.contact.append(bool(contact))
        self._travelled += math.hypot(pose[0] - previous[0], pose[1] - previous[1])
        if self._travelled >= self.spacing:
            self.keyframe_index.append(len(self.path) - 1)
            self._travelled = 0.0


def _plan_leg(
    grid: Any, robot: Robot, rng: np.random.Generator, config: ExploreConfig
) -> tuple[list[tuple[float, float]], list[float]] | None:
    """A shortcut shortest path from the robot to a random target, with cumulative lengths
    (plain Python lists: the controller reads them every control period)."""
    cell = grid.nearest_free_cell(robot.x, robot.y)
    if cell is None:
        return None
    distance = grid.distance_field(cell).ravel()
    lo, hi = config.target_distance_m
    candidates = np.flatnonzero((distance >= lo) & (distance <= hi))
    if candidates.size == 0:
        candidates = np.flatnonzero(np.isfinite(distance) & (distance > 2 * config.goal_tolerance_m))
        if candidates.size == 0:
            return None
    # Prefer a target ahead, as a driver exploring would: fewer stops to turn in place.
    for _attempt in range(_AHEAD_TRIES):
        target = divmod(int(candidates[rng.integers(candidates.size)]), grid.free.shape[1])
        tx, ty = grid.center(*target)
        if abs(wrap_angle(math.atan2(ty - robot.y, tx - robot.x) - robot.yaw)) < math.pi / 2:
            break
    points, _ = grid.paths_from(cell, comfort_m=config.comfort_m).path_to(target)
    points = np.vstack([[robot.x, robot.y], points[1:]]) if len(points) > 1 else points
    points = grid.shortcut(points, min_clearance=grid.robot_radius + config.comfort_m)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(steps)])
    return [(float(x), float(y)) for x, y in points], cumulative.tolist()


def _project(points: list[tuple[float, float]], cumulative: list[float], segment: int, x: float, y: float) -> tuple[int, float]:
    """Nearest point on the path's next few segments: (segment index, arc length along the path).

    Searching forward only keeps the progress monotone where the path doubles back.
    """
    best = (segment, cumulative[segment], math.inf)
    for k in range(segment, min(segment + 3, len(points) - 1)):
        ax, ay = points[k]
        bx, by = points[k + 1]
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / length2))
        d = math.hypot(ax + t * dx - x, ay + t * dy - y)
        if d < best[2]:
            best = (k, cumulative[k] + t * math.sqrt(length2), d)
    return best[0], best[1]


def _point_at(points: list[tuple[float, float]], cumulative: list[float], s: float) -> tuple[float, float]:
    """The point at arc length ``s`` along the path."""
    k = max(0, min(bisect.bisect_right(cumulative, s) - 1, len(points) - 2))
    span = cumulative[k + 1] - cumulative[k]
    t = 0.0 if span == 0 else (s - cumulative[k]) / span
    (ax, ay), (bx, by) = points[k], points[k + 1]
    return ax + t * (bx - ax), ay + t * (by - ay)


__all__ = ["Exploration", "ExploreConfig", "explore"]
