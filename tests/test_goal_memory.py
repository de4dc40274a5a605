"""The goal remembered by odometry (issue #21): the memory, the planner that uses it, the
simulated wheel odometry that feeds it, and the `memory:` spec."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lwmnav.config import ConfigError
from lwmnav.navigate.goal_memory import GoalMemory
from lwmnav.navigate.reflex import BumperReflex
from lwmnav.eval.benchmark import NavConfig, WheelOdometry, run_episode
from lwmnav.navigate.api import Navigator
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.navigate.specs import build_navigator
from lwmnav.models.world_model import Plan
from lwmnav.sim.episodes import Episode
from lwmnav.eval.benchmark import CameraConfig, ControllerConfig, SuccessConfig

from test_sim import box_room_world


def test_the_memory_answers_only_while_the_remembered_goal_is_out_of_the_gate():
    memory = GoalMemory(gate_deg=30.0, steps=3, arrive_m=0.3)
    memory.observe([1.0, 0.0])
    assert memory.recall() is None  # no odometry yet: nothing was remembered
    memory.sense_odometry([0.0, 0.0, 0.0])
    memory.observe([1.0, 0.0])  # the goal 1 m ahead
    memory.sense_odometry([0.3, 0.0, 0.0])
    assert memory.recall() is None  # straight ahead, in view: the view decides
    memory.sense_odometry([0.5, 0.5, 0.0])  # moved left of it: the goal is 45° to the right
    np.testing.assert_allclose(memory.recall(), [0.5, -0.5], atol=1e-12)
    memory.sense_odometry([0.5, 0.5, math.pi / 2])  # turned left: the goal is behind on the right
    np.testing.assert_allclose(memory.recall(), [-0.5, -0.5], atol=1e-12)
    assert memory.recalls == 2
    memory.recall()
    assert memory.recall() is None and memory.recalls == 3  # `steps` answers, then forgotten
    memory.sense_odometry([0.0, 0.0, 0.0])
    assert memory.recall() is None  # it stays forgotten until the next observation


def test_a_goal_reached_by_memory_alone_is_forgotten_and_reset_clears_it():
    memory = GoalMemory()
    memory.sense_odometry([0.0, 0.0, 0.0])
    memory.observe([0.0, 0.2])  # 90° left but within arrive_m: the memory was wrong
    assert memory.recall() is None
    memory.observe([0.0, 1.0])
    assert memory.recall() is not None
    memory.reset()
    assert memory.recall() is None and memory.recalls == 0
    with pytest.raises(ValueError, match="gate_deg"):
        GoalMemory(gate_deg=0.0)
    with pytest.raises(ValueError, match="steps"):
        GoalMemory(steps=0)
    with pytest.raises(ValueError, match="odometry"):
        memory.sense_odometry([0.0, float("nan"), 0.0])


class AlwaysAhead(torch.nn.Module):
    """A world model whose plan points at the first candidate whatever it sees, as the LWM
    does once the goal is out of view; ``risk`` marks candidates as certain collisions."""

    image_size = 16

    def __init__(self, risk: torch.Tensor | None = None):
        super().__init__()
        self.risk = risk

    def plan(self, obs, goal, candidates, **_):
        scores = torch.zeros(candidates.shape[:2])
        scores[0, -1] = 1.0
        return Plan(candidates[0], candidates[0, -1], scores, 0, candidates.shape[1] - 1, self.risk)


def fan_of_candidates() -> torch.Tensor:
    """Straight ahead, 90° left, 90° right and back-left: two steps each, 0.5 m apart."""
    directions = [0.0, math.pi / 2, -math.pi / 2, 3 * math.pi / 4]
    return torch.tensor([[[0.5 * k * math.cos(a), 0.5 * k * math.sin(a), a] for k in (1, 2)] for a in directions])


def test_the_planner_drives_towards_the_remembered_goal_avoiding_what_the_head_marks():
    image = np.zeros((16, 16, 3), np.uint8)
    candidates = fan_of_candidates()
    plain = PlannerNavigator(AlwaysAhead(), candidates)
    plain.reset(image)
    plain.sense_odometry([0.0, 0.0, 0.0])  # ignored without a memory
    np.testing.assert_array_equal(plain.act(image).waypoints, candidates[0].numpy())

    nav = PlannerNavigator(AlwaysAhead(), candidates, memory=GoalMemory())
    nav.reset(image)
    nav.sense_odometry([0.0, 0.0, 0.0])
    np.testing.assert_array_equal(nav.act(image).waypoints, candidates[0].numpy())  # remembers (1, 0)
    nav.sense_odometry([1.0, -1.0, 0.0])  # drove right of it: the goal is 1 m to the left
    np.testing.assert_allclose(nav.act(image).waypoints, candidates[1].numpy())  # 90° left, both steps
    assert nav.memory.recalls == 1

    # The same with the left turn marked a certain collision: the nearest clear prefix instead.
    risk = torch.zeros(4, 2)
    risk[1] = -7.0
    careful = PlannerNavigator(AlwaysAhead(risk), candidates, memory=GoalMemory())
    careful.reset(image)
    careful.sense_odometry([0.0, 0.0, 0.0])
    careful.act(image)
    careful.sense_odometry([1.0, -1.0, 0.0])
    np.testing.assert_allclose(careful.act(image).waypoints, candidates[3, :1].numpy())  # back-left's first step
    careful.reset(image)
    careful.sense_odometry([1.0, -1.0, 0.0])
    np.testing.assert_array_equal(careful.act(image).waypoints, candidates[0].numpy())  # a new goal: nothing remembered


def test_wheel_odometry_is_the_pose_since_the_start_and_its_noise_grows_with_the_distance():
    start = np.array([2.0, 1.0, math.pi / 2])
    path = [start + [0.0, 0.5 * k, 0.1 * k] for k in range(1, 11)]
    exact = WheelOdometry(start, 0.0, np.random.default_rng(0))
    for pose in path:
        exact.update(pose)
    # 5 m up the world's y axis is 5 m ahead of the start; the yaw turned by 1 rad
    last = path[-1]
    c, s = math.cos(start[2]), math.sin(start[2])
    d = last[:2] - start[:2]
    np.testing.assert_allclose(exact.pose, [c * d[0] + s * d[1], -s * d[0] + c * d[1], 1.0], atol=1e-9)

    def error(noise, steps, seed):
        odo = WheelOdometry(start, noise, np.random.default_rng(seed))
        for pose in path[:steps]:
            odo.update(pose)
        return float(np.hypot(*(odo.pose[:2] - [0.5 * steps, 0.0])))  # the exact odometry drives straight ahead

    assert error(0.0, 10, 0) == pytest.approx(0.0, abs=1e-9)
    assert error(0.05, 10, 1) > 0 and error(0.05, 10, 1) == error(0.05, 10, 1)  # seeded
    short, long = (np.mean([error(0.05, steps, seed) for seed in range(50)]) for steps in (2, 10))
    assert 0 < short < long < 0.5  # a few centimetres after 1 m, more after 5 m
    still = WheelOdometry(start, 0.5, np.random.default_rng(2))
    still.update(start)
    np.testing.assert_array_equal(still.pose, np.zeros(3))  # no motion, no error


class Recorder(Navigator):
    def __init__(self):
        self.odometry = []

    def sense_odometry(self, pose):
        self.odometry.append(np.array(pose))

    def reset(self, goal_image):
        pass

    def act(self, image):
        return np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])


def test_the_episode_runner_passes_the_odometry_before_every_answer_through_the_reflex():
    world = box_room_world()
    episode = Episode(world_seed=world.seed, index=0, start=np.array([0.0, 0.0, 0.5]), goal=np.array([4.5, 3.0, 0.0]),
                      shortest_path_m=5.0, shortest_path=np.array([[0.0, 0.0], [4.5, 3.0]]), goal_image=np.zeros((16, 16, 3), np.uint8))
    cfg = NavConfig(progress=False, success=SuccessConfig(max_steps=4), camera=CameraConfig(image_size=16, jpeg_quality=0), controller=ControllerConfig(odometry_noise=0.0))
    inner = Recorder()
    record = run_episode(BumperReflex(inner), world, episode, cfg)
    assert len(inner.odometry) == record.steps == 4
    np.testing.assert_array_equal(inner.odometry[0], np.zeros(3))
    start = np.array(record.path[0])
    for odo, pose in zip(inner.odometry, record.path, strict=False):  # the pose each answer was asked at
        c, s = math.cos(start[2]), math.sin(start[2])
        d = np.array(pose[:2]) - start[:2]
        np.testing.assert_allclose(odo[:2], [c * d[0] + s * d[1], -s * d[0] + c * d[1]], atol=1e-3)  # the path is rounded
    noisy = Recorder()
    run_episode(noisy, world, episode, NavConfig(progress=False, success=SuccessConfig(max_steps=4), camera=CameraConfig(image_size=16, jpeg_quality=0)))
    again = Recorder()
    run_episode(again, world, episode, NavConfig(progress=False, success=SuccessConfig(max_steps=4), camera=CameraConfig(image_size=16, jpeg_quality=0)))
    assert not np.allclose(noisy.odometry[-1], inner.odometry[-1])  # the default has noise …
    np.testing.assert_array_equal(noisy.odometry[-1], again.odometry[-1])  # … drawn from the episode's seed
    with pytest.raises(ConfigError, match="odometry_noise"):
        NavConfig(controller=ControllerConfig(odometry_noise=-0.1))


def test_memory_specs_wrap_a_planner_only():
    with pytest.raises(ConfigError, match="wraps a planner"):
        build_navigator("memory:still")
    with pytest.raises(ConfigError, match="memory"):
        build_navigator("memory:")
    with pytest.raises(ConfigError, match="integer"):
        build_navigator("memory:steps=many:still")
