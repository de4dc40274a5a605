"""The embedded simulator: worlds, robot, rendering, exploration datasets, episodes, CLI."""

from __future__ import annotations

import io
import math
import pickle
import shutil
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lwmnav.cli import main as cli_main
from lwmnav.config import ConfigError, from_dict, load_yaml
from lwmnav.data.check import check_dataset
from lwmnav.data.trajectory import encode_jpeg, keyframe_indices, list_trajectory_dirs, read_manifest, read_traj_data
from lwmnav.sim import (
    HELD_OUT_SEED_START,
    Area,
    Camera,
    EpisodeConfig,
    ExploreConfig,
    GenerateConfig,
    Landmark,
    TopdownMapConfig,
    Rect,
    Renderer,
    Robot,
    World,
    WorldConfig,
    draw_map,
    explore,
    generate_dataset,
    generate_world,
    held_out_world_seed,
    is_held_out_seed,
    sample_episodes,
    train_world_seed,
)
from lwmnav.sim.generate import trajectory_rng
from lwmnav.sim.layout import MESH_LANDMARKS

TINY_PRESET = Path(__file__).resolve().parents[1] / "configs" / "sim" / "tiny.yaml"
SMALL_WORLD = WorldConfig(min_rooms=3, max_rooms=4)


def tiny_config(out: Path, **overrides) -> GenerateConfig:
    data = load_yaml(TINY_PRESET)
    data.update(out=str(out), **overrides)
    return from_dict(GenerateConfig, data)


def dataset_bytes(folder: Path) -> dict[str, bytes]:
    """Every trajectory file of a dataset (images and poses), by relative path."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for d in list_trajectory_dirs(folder)
        for p in sorted(d.iterdir())
    }


@pytest.fixture(scope="module")
def sim_tiny_dataset(tmp_path_factory) -> Path:
    """The tiny preset generated once through the CLI (one in-process worker)."""
    out = tmp_path_factory.mktemp("sim") / "tiny"
    with redirect_stdout(io.StringIO()):
        assert cli_main(["sim", "generate", "--config", str(TINY_PRESET), "--out", str(out)]) == 0
    return out


def box_room_world(seed: int = 7) -> World:
    """A hand-made 10 m x 10 m room centred on the origin with one red box at (3, 0)."""
    config = WorldConfig()
    room = Area("room", Rect(-5.0, -5.0, 5.0, 5.0), 2.8, "brick_wall", "wood", "ceiling_tiles")
    box = Landmark("box", "red", 3.0, 0.0, 0.0, math.hypot(0.5, 0.5) / 2, (0.5, 1.0, 0.5), 0)
    return World(seed, config, [room], [box])


def red_mask(image: np.ndarray) -> np.ndarray:
    rgb = image.astype(np.int32)
    return (rgb[..., 0] > 120) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)


# ---------------------------------------------------------------------------------------
# Worlds and seeds


def test_same_seed_gives_identical_world_and_images():
    a, b = generate_world(11, SMALL_WORLD), generate_world(11, SMALL_WORLD)
    assert a.areas == b.areas and a.landmarks == b.landmarks
    np.testing.assert_array_equal(a.walls, b.walls)
    grid = a.nav_grid(0.25)
    pose = (*grid.center(*grid.random_free_cell(np.random.default_rng(0))), 0.7)
    first = Renderer(a, 48).render(pose)
    # Render another world in between: the shared MiniWorld scene must be rebuilt correctly.
    Renderer(generate_world(12, SMALL_WORLD), 48).render(pose)
    second = Renderer(b, 48).render(pose)
    assert first.dtype == np.uint8 and first.shape == (48, 48, 3)
    assert first.tobytes() == second.tobytes()


def test_worlds_have_several_rooms_with_distinct_textures_and_landmarks():
    world = generate_world(3)
    rooms = world.rooms
    assert WorldConfig().min_rooms <= len(rooms) <= WorldConfig().max_rooms
    assert any(a.kind == "corridor" for a in world.areas)
    walls = [r.wall_texture for r in rooms]
    assert len(set(walls)) == min(len(rooms), 12)
    assert {lm.kind for lm in world.landmarks} == {"box", "mesh", "picture"}
    assert 20 <= max(world.bounds.width, world.bounds.height) <= 45
    # Every room is reachable from every other one for the default robot.
    grid = world.nav_grid(0.25)
    for room in rooms:
        cell = grid.nearest_free_cell(*room.rect.center, max_m=3.0)
        assert cell is not None and grid.component[cell] == grid.largest_component


def test_training_and_held_out_seed_ranges_are_disjoint_and_give_different_worlds():
    assert train_world_seed(0) == 0 and train_world_seed(999_999) == 999_999
    assert held_out_world_seed(0) == HELD_OUT_SEED_START == 1_000_000
    with pytest.raises(ValueError):
        train_world_seed(1_000_000)
    assert not is_held_out_seed(999_999) and is_held_out_seed(1_000_000)
    train = GenerateConfig(worlds=5).world_seeds()
    held = GenerateConfig(worlds=5, held_out=True).world_seeds()
    assert max(train) < HELD_OUT_SEED_START <= min(held) and not set(train) & set(held)

    a, b = generate_world(train[0], SMALL_WORLD), generate_world(held[0], SMALL_WORLD)
    assert [x.rect for x in a.areas] != [x.rect for x in b.areas]
    pose_a = (*a.rooms[0].rect.center, 0.0)
    pose_b = (*b.rooms[0].rect.center, 0.0)
    image_a, image_b = Renderer(a, 48).render(pose_a), Renderer(b, 48).render(pose_b)
    assert np.abs(image_a.astype(int) - image_b.astype(int)).mean() > 5


def test_collision_geometry_matches_miniworld_walls():
    world = generate_world(5, SMALL_WORLD)

    def canonical(segments: np.ndarray) -> list[tuple[float, ...]]:
        return sorted(tuple(np.round(np.sort(s, axis=0).ravel(), 6)) for s in segments)

    assert canonical(Renderer(world).miniworld_wall_segments()) == canonical(world.walls)


def test_mesh_footprints_match_miniworld():
    from lwmnav.sim.headless import load_miniworld

    Renderer(box_room_world()).render((0.0, 0.0, 0.0))  # MiniWorld meshes need the GL context
    load_miniworld()
    from miniworld.entity import MeshEnt

    for name, (height, radius) in MESH_LANDMARKS.items():
        actual = float(MeshEnt(name, height, static=True).radius)
        assert actual <= radius <= actual + 0.002, name


# ---------------------------------------------------------------------------------------
# Robot and frame convention


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.3, math.pi])
def test_forward_motion_follows_yaw(yaw):
    robot = Robot(box_room_world(), (-1.0, -1.0, yaw), radius=0.25)
    result = robot.step(v=0.5, omega=0.0, dt=2.0)
    assert not result.collided and result.distance_m == pytest.approx(1.0)
    assert robot.x == pytest.approx(-1.0 + math.cos(yaw)) and robot.y == pytest.approx(-1.0 + math.sin(yaw))


def test_turning_is_counter_clockwise_and_arcs_are_exact():
    robot = Robot(box_room_world(), (0.0, -2.0, 0.0), radius=0.25)
    robot.step(v=0.0, omega=0.5, dt=1.0)
    assert robot.yaw == pytest.approx(0.5) and (robot.x, robot.y) == (0.0, -2.0)
    # A quarter circle of radius 1 turning left from yaw 0 ends at (+1, +1) relative.
    robot = Robot(box_room_world(), (-2.0, -2.0, 0.0), radius=0.25)
    robot.step(v=math.pi / 2, omega=math.pi / 2, dt=1.0)
    assert (robot.x, robot.y, robot.yaw) == pytest.approx((-1.0, -1.0, math.pi / 2), abs=1e-9)


def test_image_left_is_robot_left_and_yaw_turns_the_view_left():
    renderer = Renderer(box_room_world(), 64, Camera(height_m=0.5, fov_deg=90.0))

    def box_column(pose) -> float:
        mask = red_mask(renderer.render(pose))
        assert mask.sum() > 10, f"red box not visible from {pose}"
        return float(np.nonzero(mask)[1].mean())

    ahead = box_column((0.0, 0.0, 0.0))
    assert abs(ahead - 31.5) < 3  # straight ahead: centred
    # From (0, -1.5) facing +x the box (3, 0) is at +y in the robot frame: 26.6° to the left.
    left = box_column((0.0, -1.5, 0.0))
    assert left < 31.5 - 8
    turned_left = box_column((0.0, 0.0, 0.4))  # turning left puts the box to the right
    assert turned_left > 31.5 + 8
    turned_right = box_column((0.0, 0.0, -0.4))
    assert turned_right < 31.5 - 8


def test_moving_forward_approaches_what_is_ahead():
    world = box_room_world()
    renderer = Renderer(world, 64)
    robot = Robot(world, (0.0, 0.0, 0.0), radius=0.25)
    before = red_mask(renderer.render(robot.pose)).sum()
    robot.step(v=1.0, omega=0.0, dt=1.5)
    assert (robot.x, robot.y) == pytest.approx((1.5, 0.0))
    after = red_mask(renderer.render(robot.pose)).sum()
    assert after > 2 * before


def test_driving_into_a_wall_or_a_box_stops_outside_it():
    world = box_room_world()
    robot = Robot(world, (0.0, 2.0, 0.0), radius=0.25)
    result = robot.step(v=1.0, omega=0.0, dt=10.0)
    assert result.collided
    assert 5.0 - 0.25 - 0.002 <= robot.x <= 5.0 - 0.25  # stopped against the east wall, not in it
    assert robot.y == pytest.approx(2.0) and world.disc_free(robot.x, robot.y, 0.25)
    robot.step(v=0.0, omega=math.pi / 2, dt=2.0)  # turning in place still works
    assert robot.yaw == pytest.approx(-math.pi, abs=1e-9) or robot.yaw == pytest.approx(math.pi, abs=1e-9)
    assert not robot.step(v=1.0, omega=0.0, dt=1.0).collided  # and it can drive away

    box = world.landmarks[0]
    robot = Robot(world, (0.0, 0.0, 0.0), radius=0.25)
    assert robot.step(v=1.0, omega=0.0, dt=5.0).collided
    assert box.x - box.radius - 0.25 - 0.002 <= robot.x <= box.x - box.radius - 0.25


def test_a_sliding_robot_moves_along_the_wall_it_hits():
    world = box_room_world()
    start = (4.0, -2.0, math.radians(30))
    stopped, sliding = Robot(world, start, radius=0.25), Robot(world, start, radius=0.25, slide=True)
    assert stopped.step(v=0.5, omega=0.0, dt=6.0).collided
    result = sliding.step(v=0.5, omega=0.0, dt=6.0)
    assert result.collided
    # the stopped robot stays where it touched; the sliding one went on north along the east wall
    assert stopped.y < -1.5 and sliding.y > stopped.y + 1.0
    assert 4.75 - 0.002 <= sliding.x <= 4.75 and world.disc_free(sliding.x, sliding.y, 0.25)
    assert result.distance_m > 1.5  # the slid part counts as travel (the stopped robot: 0.87 m)
    head_on = Robot(world, (4.0, 2.0, 0.0), radius=0.25, slide=True)
    head_on.step(v=0.5, omega=0.0, dt=6.0)
    assert head_on.y == pytest.approx(2.0) and head_on.x <= 4.75  # nothing to slide along


def test_robot_never_leaves_the_floor_plan():
    world = box_room_world()
    robot = Robot(world, (4.0, 4.0, math.pi / 4), radius=0.25)
    sliding = Robot(world, (4.0, 4.0, math.pi / 4), radius=0.25, slide=True)
    for _ in range(50):
        robot.step(v=1.0, omega=0.3, dt=0.5)
        sliding.step(v=1.0, omega=0.3, dt=0.5)
        for r in (robot, sliding):
            assert world.on_floor(r.x, r.y) and world.clearance(r.x, r.y) >= 0.25 - 1e-9
    with pytest.raises(ValueError):
        Robot(world, (5.1, 0.0, 0.0))  # outside the room


# ---------------------------------------------------------------------------------------
# Exploration datasets


def test_keyframes_every_0_2_m_of_travel():
    """Travel between keyframes is in [0.2, 0.2 + v_max·dt] = [0.2, 0.22] m: one pose is
    simulated per control period and a keyframe is the first pose after ≥ 0.2 m of travel.
    The straight-line spacing equals the travel to within 1 % (arcs are no tighter than
    0.5 m radius: chord ≥ 2·0.5·sin(0.2) = 0.1987 m) except across a stop to turn in place
    or a back-off after a collision, which shorten the chord; those must stay rare.
    """
    cfg = ExploreConfig()
    upper = 0.2 + cfg.speed_mps[1] * cfg.dt_s + 1e-9
    chords, arcs = [], []
    for seed in (0, 1):
        world = generate_world(seed, SMALL_WORLD)
        run = explore(world, trajectory_rng(0, seed, 0), 25.0, 0.2, 0.25, cfg)
        assert run.complete and len(run.keyframes) == 126
        np.testing.assert_array_equal(run.keyframe_index, keyframe_indices(run.path[:, :2], 0.2))
        steps = np.linalg.norm(np.diff(run.path[:, :2], axis=0), axis=1)
        travel = np.add.reduceat(steps, run.keyframe_index[:-1])
        chord = np.linalg.norm(np.diff(run.keyframes[:, :2], axis=0), axis=1)
        assert travel.min() >= 0.2 and travel.max() <= upper
        assert (chord <= travel + 1e-9).all()
        for k in np.flatnonzero(chord < 0.198):
            segment = slice(run.keyframe_index[k], run.keyframe_index[k + 1] + 1)
            moved = np.linalg.norm(np.diff(run.path[segment, :2], axis=0), axis=1)
            turned = np.abs(np.diff(np.unwrap(run.path[segment, 2])))
            assert ((moved < 1e-12) & (turned > 0)).any(), f"short chord {chord[k]:.3f} m without a turn in place"
        chords.append(chord)
        arcs.append(travel)
    chords = np.concatenate(chords)
    assert np.mean(chords >= 0.198) >= 0.95
    assert np.median(chords) == pytest.approx(0.21, abs=0.01)


def test_noisy_exploration_collides_but_stays_in_free_space():
    world = generate_world(2, SMALL_WORLD)
    cfg = ExploreConfig(steer_noise=4.0, noise_time_s=2.0, comfort_m=0.0, plan_margin_m=0.0)
    run = explore(world, trajectory_rng(0, 2, 1), 30.0, 0.2, 0.25, cfg)
    assert run.collisions > 0 and run.complete
    for x, y, _ in run.path:
        assert world.clearance(x, y) >= 0.25 - 1e-9


def test_dataset_passes_check_and_has_a_sim_manifest(sim_tiny_dataset):
    report = check_dataset(sim_tiny_dataset)
    assert not report.errors, [str(p) for p in report.problems]
    assert report.trajectories == 4 and report.keyframes == 4 * 16
    assert 0.2 <= report.spacing["median"] <= 0.22
    manifest = read_manifest(sim_tiny_dataset)
    assert manifest.source == "sim" and manifest.image_size == (32, 32)
    assert manifest.metric_waypoint_spacing == manifest.keyframe_spacing_m == 0.2
    assert manifest.camera["height_m"] == 0.5 and manifest.camera["fov_deg"] == 90.0
    assert manifest.extra["world_seeds"] == {"w0000": 0, "w0001": 1}
    assert [d.name for d in list_trajectory_dirs(sim_tiny_dataset)] == ["w0000_t0000", "w0000_t0001", "w0001_t0000", "w0001_t0001"]
    with Image.open(sim_tiny_dataset / "w0000_t0000" / "0.jpg") as im:
        assert im.size == (32, 32) and im.mode == "RGB"


def test_generated_poses_are_inside_the_floor_plan_and_clear_of_walls(sim_tiny_dataset):
    cfg = tiny_config(sim_tiny_dataset)
    for traj_dir in list_trajectory_dirs(sim_tiny_dataset):
        seed = read_manifest(sim_tiny_dataset).extra["world_seeds"][traj_dir.name[:5]]
        world = generate_world(seed, cfg.world)
        position, _ = read_traj_data(traj_dir)
        px, py = position[:, 0:1], position[:, 1:2]
        rects = np.array([[a.rect.min_x, a.rect.min_y, a.rect.max_x, a.rect.max_y] for a in world.areas])
        inside = (rects[:, 0] <= px) & (px <= rects[:, 2]) & (rects[:, 1] <= py) & (py <= rects[:, 3])
        assert inside.any(axis=1).all(), "a pose is outside every room and corridor"
        a, b = world.walls[:, 0], world.walls[:, 1]
        ab = b - a
        t = np.clip(((position[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
        nearest = a + t[..., None] * ab
        wall_distance = np.linalg.norm(position[:, None, :] - nearest, axis=-1).min(axis=1)
        assert wall_distance.min() >= cfg.robot_radius_m - 1e-9
        for lm in world.landmarks:
            if lm.radius > 0:
                gap = np.hypot(position[:, 0] - lm.x, position[:, 1] - lm.y) - lm.radius
                assert gap.min() >= cfg.robot_radius_m - 1e-9


def test_rendering_a_keyframe_pose_reproduces_its_image(sim_tiny_dataset):
    cfg = tiny_config(sim_tiny_dataset)
    traj_dir = sim_tiny_dataset / "w0001_t0001"
    world = generate_world(1, cfg.world)
    renderer = Renderer(world, cfg.image_size, cfg.camera)
    position, yaw = read_traj_data(traj_dir)
    for index in (0, 7, len(yaw) - 1):
        saved_bytes = (traj_dir / f"{index}.jpg").read_bytes()
        fresh = renderer.render((position[index, 0], position[index, 1], yaw[index]))
        saved = np.asarray(Image.open(io.BytesIO(saved_bytes)).convert("RGB")).astype(int)
        assert np.abs(saved - fresh.astype(int)).mean() < 3.0  # JPEG q95 error only
        assert encode_jpeg(fresh, cfg.jpeg_quality) == saved_bytes
    elsewhere = renderer.render((position[0, 0], position[0, 1], yaw[0] + 1.5))
    saved = np.asarray(Image.open(traj_dir / "0.jpg").convert("RGB")).astype(int)
    assert np.abs(saved - elsewhere.astype(int)).mean() > 10


def test_two_workers_write_the_same_bytes(sim_tiny_dataset, tmp_path):
    with redirect_stdout(io.StringIO()):
        summary = generate_dataset(tiny_config(tmp_path / "parallel", workers=2))
    assert summary["trajectories"] == 4 and summary["keyframes"] == 64
    assert dataset_bytes(tmp_path / "parallel") == dataset_bytes(sim_tiny_dataset)


def test_resume_regenerates_only_missing_trajectories(sim_tiny_dataset, tmp_path):
    copy = tmp_path / "resumed"
    shutil.copytree(sim_tiny_dataset, copy)
    expected = dataset_bytes(copy)
    shutil.rmtree(copy / "w0001_t0000")
    kept = {d.name: (d / "traj_data.pkl").stat().st_mtime_ns for d in list_trajectory_dirs(copy)}
    out = io.StringIO()
    with redirect_stdout(out):
        assert cli_main(["sim", "generate", "--config", str(TINY_PRESET), "--out", str(copy)]) == 0
    assert "wrote 1 trajectories" in out.getvalue() and "skipped 3" in out.getvalue()
    assert {name: (copy / name / "traj_data.pkl").stat().st_mtime_ns for name in kept} == kept
    assert dataset_bytes(copy) == expected
    assert not check_dataset(copy).errors


def test_only_writes_the_full_datasets_own_trajectories(sim_tiny_dataset, tmp_path):
    """`only` (lwmnav demo --pretrained regenerates the demo's test split so): the trajectories
    named, byte for byte those of the full dataset, and no other."""
    summary = generate_dataset(tiny_config(tmp_path / "only", only=["w0001_t0000"]))
    assert summary["trajectories"] == 1
    full = dataset_bytes(sim_tiny_dataset)
    assert dataset_bytes(tmp_path / "only") == {k: v for k, v in full.items() if k.startswith("w0001_t0000/")}


def test_resume_refuses_a_folder_generated_differently(sim_tiny_dataset, tmp_path):
    copy = tmp_path / "other"
    shutil.copytree(sim_tiny_dataset, copy)
    with pytest.raises(ConfigError, match=r"different config \(length_m: 3\.0 -> 5\.0\)"):
        generate_dataset(tiny_config(copy, length_m=5.0))


def test_traj_data_is_plain_gnm(sim_tiny_dataset):
    with (sim_tiny_dataset / "w0000_t0000" / "traj_data.pkl").open("rb") as fh:
        data = pickle.load(fh)
    # GNM's two keys, plus the optional contact flags of design.md §9 that GNM readers ignore
    assert set(data) == {"position", "yaw", "collision"}
    assert data["position"].shape == (16, 2) and data["yaw"].shape == (16,)
    assert data["collision"].shape == (16,) and data["collision"].dtype == bool
    assert data["position"].dtype == np.float64 and np.all(np.abs(data["yaw"]) <= math.pi)


# ---------------------------------------------------------------------------------------
# Configs and CLI


def test_bad_configs_raise_specific_errors():
    with pytest.raises(ConfigError, match=r"^`worlds` must be ≥ 1\. Got 0$"):
        GenerateConfig(worlds=0)
    with pytest.raises(ConfigError, match=r"`trajectories` must be ≥ 1\. Got -2"):
        GenerateConfig(trajectories=-2)
    with pytest.raises(ConfigError, match=r"`image_size` must be"):
        GenerateConfig(image_size=(64, 4))
    with pytest.raises(ConfigError, match=r"`max_rooms` must be ≥ `min_rooms` \(5\)\. Got 4"):
        WorldConfig(min_rooms=5, max_rooms=4)
    with pytest.raises(ConfigError, match=r"`speed_mps` must be"):
        ExploreConfig(speed_mps=(0.8, 0.4))
    with pytest.raises(ConfigError, match=r"`min_m` and `max_m`"):
        EpisodeConfig(min_m=5.0, max_m=2.0)
    with pytest.raises(ConfigError, match=r"`out` must be a dataset folder path"):
        generate_dataset(GenerateConfig())
    assert GenerateConfig(image_size=96).image_size == (96, 96)


def test_cli_reports_bad_config_and_parses_image_size(capsys, tmp_path):
    assert cli_main(["sim", "generate", "--worlds", "0", "--out", str(tmp_path / "x")]) == 2
    assert "`worlds` must be ≥ 1. Got 0" in capsys.readouterr().err
    from lwmnav.cli import build_parser
    from lwmnav.config import config_from_args

    args = build_parser().parse_args(["sim", "generate", "--image-size", "96,64", "--world.max-rooms", "6"])
    cfg = config_from_args(GenerateConfig, args)
    assert cfg.image_size == (96, 64) and cfg.world.max_rooms == 6
    args = build_parser().parse_args(["sim", "generate", "--image-size", "64"])
    assert config_from_args(GenerateConfig, args).image_size == (64, 64)


def test_presets_load():
    for preset in ("default.yaml", "tiny.yaml"):
        cfg = from_dict(GenerateConfig, load_yaml(TINY_PRESET.parent / preset))
        assert cfg.image_size == ((64, 64) if preset == "default.yaml" else (32, 32))


# ---------------------------------------------------------------------------------------
# Episodes and maps


def test_departure_heading_faces_the_route_and_keeps_the_cells():
    world = generate_world(4, SMALL_WORLD)
    random_heading = sample_episodes(world, EpisodeConfig(count=8, min_m=2.0, max_m=6.0, seed=1, start_heading="random"))
    departure = sample_episodes(world, EpisodeConfig(count=8, min_m=2.0, max_m=6.0, seed=1, start_heading="departure"))
    for a, b in zip(random_heading, departure):
        np.testing.assert_array_equal(a.start[:2], b.start[:2])
        np.testing.assert_array_equal(a.goal, b.goal)
        path = b.shortest_path
        travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        ahead = path[np.flatnonzero(travelled >= 1.0)[0]]  # paths are ≥ 2 m long
        assert b.start[2] == pytest.approx(math.atan2(ahead[1] - path[0, 1], ahead[0] - path[0, 0]))
    # random headings point anywhere; departure ones along the route, so mostly towards the goal
    def bearing(e):
        d = e.goal[:2] - e.start[:2]
        return abs(math.remainder(math.atan2(d[1], d[0]) - e.start[2], 2 * math.pi))
    assert np.mean([bearing(e) for e in departure]) < np.mean([bearing(e) for e in random_heading])
    with pytest.raises(ConfigError, match="start_heading"):
        EpisodeConfig(start_heading="north")


def test_episodes_are_reachable_within_range_and_deterministic():
    world = generate_world(4, SMALL_WORLD)
    cfg = EpisodeConfig(count=6, min_m=4.0, max_m=9.0, seed=3)
    renderer = Renderer(world, 32)
    episodes = sample_episodes(world, cfg, renderer)
    grid = world.nav_grid(cfg.robot_radius_m, cfg.margin_m)
    for episode in episodes:
        start, goal = grid.cell_of(*episode.start[:2]), grid.cell_of(*episode.goal[:2])
        assert grid.free[start] and grid.free[goal] and grid.component[start] == grid.component[goal]
        assert cfg.min_m <= episode.shortest_path_m <= cfg.max_m
        path = episode.shortest_path
        steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert steps.max() <= grid.cell * math.sqrt(2) + 1e-9  # neighbouring cells only
        assert steps.sum() == pytest.approx(episode.shortest_path_m)
        assert all(grid.free[grid.cell_of(x, y)] for x, y in path)
        np.testing.assert_allclose(path[0], episode.start[:2])
        np.testing.assert_allclose(path[-1], episode.goal[:2])
        # Shortest: no path on the grid is shorter than the one found.
        assert grid.distance_field(start)[goal] == pytest.approx(episode.shortest_path_m)
        assert episode.shortest_path_m >= math.dist(episode.start[:2], episode.goal[:2]) - 1e-9
        assert episode.goal_image.tobytes() == renderer.render(episode.goal).tobytes()
    again = sample_episodes(world, cfg)
    assert [e.goal.tolist() for e in again] == [e.goal.tolist() for e in episodes]
    other = sample_episodes(world, EpisodeConfig(count=6, min_m=4.0, max_m=9.0, seed=4))
    assert [e.goal.tolist() for e in other] != [e.goal.tolist() for e in episodes]
    with pytest.raises(ValueError, match="no start/goal pair"):
        sample_episodes(world, EpisodeConfig(count=1, min_m=200.0, max_m=300.0, max_tries=3))


def test_map_of_a_dataset_world_is_written(sim_tiny_dataset, tmp_path):
    out = tmp_path / "maps" / "w0000.png"
    with redirect_stdout(io.StringIO()):
        assert cli_main(["sim", "map", "--dataset", str(sim_tiny_dataset), "--world", "w0000", "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 500
        pixels = np.asarray(im.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 20  # rooms, walls, paths drawn
    path = draw_map(TopdownMapConfig(seed=1_000_003, out=str(tmp_path / "held.png"), show_nav_grid=True))
    assert path.is_file() and not list(path.parent.glob(".*.tmp"))
    with pytest.raises(ConfigError, match="`world` must be one of"):
        draw_map(TopdownMapConfig(dataset=str(sim_tiny_dataset), world="w0042", out=str(tmp_path / "x.png")))


def test_a_process_can_render_then_train(tmp_path):
    """Mesa's llvmpipe and triton's LLVM (imported by torch's optimisers) segfault when
    triton loads second; lwmnav.sim orders the imports so both work in one process."""
    import subprocess
    import sys

    script = tmp_path / "render_then_train.py"
    script.write_text(
        "from lwmnav.sim.layout import generate_world\n"
        "from lwmnav.sim.render import Renderer\n"
        "import torch\n"
        "w = generate_world(1)\n"
        "Renderer(w, (32, 32)).render((1.0, 1.0, 0.0))\n"
        "torch.optim.AdamW(torch.nn.Linear(2, 2).parameters())\n"
        "print('trained after rendering')\n"
    )
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "trained after rendering" in proc.stdout
