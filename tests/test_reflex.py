"""The simulated bumper and the bumper reflex (issue #21)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lwmnav.config import ConfigError
from lwmnav.eval.benchmark import NavConfig, run_episode
from lwmnav.navigate.api import Navigator
from lwmnav.navigate.privileged import StillNavigator
from lwmnav.navigate.specs import build_navigator
from lwmnav.navigate.reflex import BumperReflex, escape_heading, intended_heading
from lwmnav.sim.episodes import Episode
from lwmnav.sim.robot import Robot
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig

from test_sim import box_room_world

FRONT, LEFT, RIGHT = 0.0, math.pi / 3, -math.pi / 3


def test_the_bumper_reports_the_touching_sector_and_nothing_in_the_open():
    world = box_room_world()  # walls at x, y = ±5
    assert Robot(world, (0.0, 0.0, 0.0)).bumper() is None
    assert Robot(world, (4.74, 2.0, 0.0)).bumper() == pytest.approx(FRONT)  # east wall ahead
    assert Robot(world, (4.74, 2.0, -math.pi / 2)).bumper() == pytest.approx(LEFT)  # facing south: the east wall is on the left
    assert Robot(world, (4.74, 2.0, math.pi / 2)).bumper() == pytest.approx(RIGHT)
    assert Robot(world, (4.74, 2.0, math.radians(-20))).bumper() == pytest.approx(FRONT)
    assert Robot(world, (4.74, 2.0, math.radians(-40))).bumper() == pytest.approx(LEFT)
    assert Robot(world, (4.70, 2.0, 0.0)).bumper() is None  # 5 cm off the wall: not touching
    # a contact behind the front half reads as the nearest front sector
    assert Robot(world, (4.74, 2.0, math.pi)).bumper() in (pytest.approx(LEFT), pytest.approx(RIGHT))
    with pytest.raises(ValueError, match="sector"):
        Robot(world, (0.0, 0.0, 0.0)).bumper(sectors=0)


def test_a_sliding_robot_pinned_against_a_wall_presses_its_bumper():
    world = box_room_world()
    robot = Robot(world, (4.0, 2.0, 0.0), slide=True)
    assert robot.step(0.5, 0.0, 3.0).collided
    assert robot.bumper() == pytest.approx(FRONT)


def test_the_escape_turns_away_from_the_contact_towards_where_the_navigator_was_going():
    assert intended_heading(np.array([[0.05, 0.0, 0.0], [0.3, 0.3, 0.0]])) == pytest.approx(math.pi / 4)
    assert intended_heading(np.array([[0.1, -0.1, 0.0]])) == pytest.approx(-math.pi / 4)  # none far enough: the last
    assert intended_heading(np.zeros((1, 3))) == 0.0
    # wall ahead, the navigator wants to go left: turn 110° left, not right
    assert escape_heading(FRONT, math.radians(20), 110.0) == pytest.approx(math.radians(110))
    assert escape_heading(FRONT, math.radians(-5), 110.0) == pytest.approx(math.radians(-110))
    # an obstacle on the left: away from it to the right, even for a navigator heading straight on
    assert escape_heading(LEFT, 0.0, 110.0) == pytest.approx(math.radians(60 - 110))


class Scripted(Navigator):
    """Always answers the same waypoints; remembers what it was told."""

    def __init__(self, answer):
        self.answer = np.asarray(answer, dtype=np.float64)
        self.bumpers: list = []
        self.acts = 0

    def reset(self, goal_image):
        self.bumpers.clear()

    def sense_contact(self, bumper):
        self.bumpers.append(bumper)

    def act(self, image):
        self.acts += 1
        return self.answer


def test_the_reflex_answers_one_escape_after_a_contact_then_hands_back():
    inner = Scripted([[0.3, 0.1, 0.0], [0.6, 0.2, 0.0]])
    nav = BumperReflex(inner, escape_deg=110.0, escape_m=0.4)
    image = np.zeros((8, 8, 3), dtype=np.uint8)
    nav.reset(image)
    np.testing.assert_array_equal(nav.act(image).waypoints, inner.answer)
    nav.sense_contact(FRONT)
    escape = nav.act(image).waypoints
    assert escape.shape == (1, 3) and math.hypot(*escape[0, :2]) == pytest.approx(0.4)
    assert math.atan2(escape[0, 1], escape[0, 0]) == pytest.approx(math.radians(110))  # the navigator heads left
    np.testing.assert_array_equal(nav.act(image).waypoints, inner.answer)  # the contact is used once
    assert nav.escapes == 1 and inner.acts == 3 and inner.bumpers == [FRONT]  # the navigator saw every view and the bumper
    nav.reset(image)
    assert nav.escapes == 0
    with pytest.raises(ValueError, match="escape_deg"):
        BumperReflex(inner, escape_deg=45.0)


def test_the_episode_runner_feeds_the_bumper_and_the_reflex_gets_a_pinned_robot_off_the_wall():
    world = box_room_world()
    # Goal behind the box at (3, 0): driving straight at it pins the robot against the box.
    episode = Episode(world_seed=world.seed, index=0, start=np.array([0.0, 0.0, 0.0]), goal=np.array([4.5, 0.0, 0.0]),
                      shortest_path_m=5.0, shortest_path=np.array([[0.0, 0.0], [4.5, 0.0]]), goal_image=np.zeros((16, 16, 3), np.uint8))
    cfg = NavConfig(progress=False, success=SuccessConfig(max_steps=8), camera=CameraConfig(image_size=16, jpeg_quality=0))
    straight = Scripted([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])
    pinned = run_episode(straight, world, episode, cfg)
    assert pinned.ended_in_contact and pinned.collision_steps >= 6
    assert straight.bumpers[-1] == pytest.approx(FRONT) and straight.bumpers[0] is None
    escaping = BumperReflex(Scripted([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    freed = run_episode(escaping, world, episode, cfg)
    assert escaping.escapes >= 1 and freed.collision_steps < pinned.collision_steps
    assert max(p[1] for p in freed.path) - min(p[1] for p in freed.path) > 0.2  # it left the line into the box


def test_reflex_specs_wrap_any_navigator():
    name, nav = build_navigator("reflex:still")
    assert name == "reflex:still" and isinstance(nav, BumperReflex) and isinstance(nav.navigator, StillNavigator)
    name, nav = build_navigator("careful=reflex:oracle")
    assert name == "careful" and nav.privileged
    with pytest.raises(ConfigError, match="reflex"):
        build_navigator("reflex:")
    _, tuned = build_navigator("reflex:escape_deg=90:escape_m=0.6:still")
    assert (tuned.escape_deg, tuned.escape_m) == (90.0, 0.6) and isinstance(tuned.navigator, StillNavigator)
    with pytest.raises(ConfigError, match="escape_deg"):
        build_navigator("reflex:escape_deg=45:still")
    with pytest.raises(ConfigError, match="number"):
        build_navigator("reflex:escape_m=far:still")


def test_the_blind_floor_drives_ahead_and_the_reflex_turns_it_off_walls():
    name, ahead = build_navigator("ahead")
    image = np.zeros((8, 8, 3), dtype=np.uint8)
    ahead.reset(image)
    answer = ahead.act(image).waypoints
    assert name == "ahead" and answer.shape == (2, 3) and (answer[:, 1:] == 0).all() and answer[-1, 0] == 1.0
    world = box_room_world()
    episode = Episode(world_seed=world.seed, index=0, start=np.array([0.0, 0.0, 0.0]), goal=np.array([-4.0, 4.0, 0.0]),
                      shortest_path_m=5.7, shortest_path=np.array([[0.0, 0.0], [-4.0, 4.0]]), goal_image=np.zeros((16, 16, 3), np.uint8))
    cfg = NavConfig(progress=False, success=SuccessConfig(max_steps=10), camera=CameraConfig(image_size=16, jpeg_quality=0))
    blind = run_episode(ahead, world, episode, cfg)
    assert blind.ended_in_contact  # straight into the box and pinned there
    _, bumping = build_navigator("reflex:ahead")
    freed = run_episode(bumping, world, episode, cfg)
    assert bumping.escapes >= 1 and freed.collision_steps < blind.collision_steps
    with pytest.raises(ConfigError, match="takes no run folder"):
        build_navigator("ahead:runs/x")
