"""The simulator's contact flags (design.md §9): exploration with bumps and recoveries records the
robot's contacts, per control period and per keyframe."""

import numpy as np
import pytest

from lwmnav.config import ConfigError
from lwmnav.data.trajectory import fold_contact
from lwmnav.sim.explore import ExploreConfig, explore
from lwmnav.sim.layout import generate_world, train_world_seed

RADIUS = 0.25


@pytest.fixture(scope="module")
def world():
    return generate_world(train_world_seed(0))


@pytest.fixture(scope="module")
def bumpy(world):
    return explore(world, np.random.default_rng(3), 30.0, 0.2, RADIUS, ExploreConfig(bump_share=0.8, perturb_share=0.2))


def test_contact_flags_match_the_robots_contacts(world, bumpy):
    assert bumpy.bump_legs >= 2 and bumpy.collision.sum() >= 2
    gap = np.array([world.clearance(x, y) - RADIUS for x, y, _ in bumpy.path])
    # a flagged control period ends against an obstacle (the bisection stops ~1 mm short) …
    assert bumpy.contact.any() and (gap[bumpy.contact] < 5e-3).all()
    # … and one that never touched keeps clear of it
    touched_or_next = bumpy.contact | np.roll(bumpy.contact, 1)
    assert (gap[~touched_or_next] > 0).all()
    # keyframe k is flagged exactly when a period after keyframe k−1, up to k, touched
    idx = bumpy.keyframe_index
    for k in range(1, len(idx)):
        assert bumpy.collision[k] == bumpy.contact[idx[k - 1] + 1 : idx[k] + 1].any()
    assert not bumpy.collision[0]


def test_bump_legs_bring_the_robot_close_to_walls_and_back(world, bumpy):
    gaps = np.array([world.clearance(x, y) - RADIUS for x, y, _ in bumpy.keyframes])
    plain = explore(world, np.random.default_rng(3), 30.0, 0.2, RADIUS, ExploreConfig())
    plain_gaps = np.array([world.clearance(x, y) - RADIUS for x, y, _ in plain.keyframes])
    assert (gaps < 0.1).sum() >= 3 * max(1, (plain_gaps < 0.1).sum())
    # after each contact the robot reverses: the next keyframes move backwards in its own frame
    k = int(np.flatnonzero(bumpy.collision)[0])
    x0, y0, yaw0 = bumpy.keyframes[k - 1]
    x1, y1, _ = bumpy.keyframes[min(k + 1, len(bumpy.keyframes) - 1)]
    assert (x1 - x0) * np.cos(yaw0) + (y1 - y0) * np.sin(yaw0) < 0.2


def test_without_bumps_or_perturbations_exploration_is_unchanged(world):
    a = explore(world, np.random.default_rng(5), 12.0, 0.2, RADIUS, ExploreConfig())
    b = explore(world, np.random.default_rng(5), 12.0, 0.2, RADIUS, ExploreConfig(bump_distance_m=(0.5, 1.0)))
    np.testing.assert_array_equal(a.keyframes, b.keyframes)
    assert a.bump_legs == a.perturbed_legs == 0


def test_keyframe_contacts_by_hand():
    contact = np.array([False, False, True, False, False, False, True])
    assert fold_contact(contact, np.array([0, 2, 4, 6])).tolist() == [False, True, False, True]
    assert fold_contact(contact, np.array([0, 1, 5])).tolist() == [False, False, True]


def test_explore_config_checks_the_shares():
    with pytest.raises(ConfigError, match="bump_share"):
        ExploreConfig(bump_share=1.5)
    with pytest.raises(ConfigError, match="perturb_share"):
        ExploreConfig(bump_share=0.6, perturb_share=0.6)


def test_sliding_bump_legs_flag_every_keyframe_along_the_obstacle(world):
    cfg = ExploreConfig(bump_share=0.8, perturb_share=0.2, bump_slide_m=(0.6, 1.0))
    sliding = explore(world, np.random.default_rng(3), 30.0, 0.2, RADIUS, cfg)
    plain = explore(world, np.random.default_rng(3), 30.0, 0.2, RADIUS, ExploreConfig(bump_share=0.8, perturb_share=0.2))
    # the slide is contact all along: more flagged periods and keyframes than stopping at once
    assert sliding.contact.sum() > 2 * plain.contact.sum() and sliding.collision.sum() > plain.collision.sum()
    gap = np.array([world.clearance(x, y) - RADIUS for x, y, _ in sliding.path])
    assert (gap[sliding.contact] < 5e-3).all()  # a flagged period still ends against the obstacle
    idx = sliding.keyframe_index
    assert all(sliding.collision[k] == sliding.contact[idx[k - 1] + 1 : idx[k] + 1].any() for k in range(1, len(idx)))
    with pytest.raises(ConfigError, match="bump_slide_m"):
        ExploreConfig(bump_slide_m=(1.0, 0.5))
