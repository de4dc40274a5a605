"""Closed-loop navigation benchmark: navigators, episodes, controller, metrics, outputs."""

from __future__ import annotations

import argparse
import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest
import torch
from PIL import Image

from lwmnav.actions import CandidateSet, to_robot_frame
from lwmnav.config import ConfigError, add_config_arguments, config_from_args, save_config, from_dict
from lwmnav.data.trajectory import DataError
from lwmnav.eval.benchmark import EvalNavConfig, NavConfig, eval_nav, nav_episodes, run_episode, run_eval_nav
from lwmnav.navigate.api import Navigator
from lwmnav.navigate.privileged import OracleNavigator, StillNavigator
from lwmnav.navigate.learned import PlannerNavigator, PolicyNavigator, prepare_image
from lwmnav.navigate.specs import build_navigator
from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.policy_api import PolicyOutput
from lwmnav.models.world_model import WorldModel, WorldModelConfig
from lwmnav.runs import RunDir
from lwmnav.sim import Area, Episode, Landmark, Rect, World, WorldConfig, held_out_world_seed
from lwmnav.train.trainer import MODEL_FILE, save_weights
from lwmnav.train.vocabulary import CANDIDATES_FILE
from lwmnav.eval.benchmark import CameraConfig, ControllerConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig

SMALL_WORLD = WorldConfig(min_rooms=3, max_rooms=4)


def small_cfg(tmp_path, **overrides) -> NavConfig:
    base = dict(episodes=6, worlds=2, world=SMALL_WORLD, image_size=32, min_m=2.0, max_m=6.0, length_edges_m=[3.0, 4.0],
                max_steps=60, maps=2, out=str(tmp_path / "nav"), progress=False)
    base.update(overrides)
    return from_dict(NavConfig, base)  # the flat names of before the sections still load


class ConstantNavigator(Navigator):
    """Always answers with the same waypoints (robot frame)."""

    def __init__(self, waypoints):
        self.waypoints = np.asarray(waypoints, dtype=np.float64)

    def reset(self, goal_image):
        pass

    def act(self, image):
        return self.waypoints


class FakePolicy:
    """A WaypointPolicy: two real waypoints ahead, then far-away padding that must be ignored."""

    image_size = 16

    def __init__(self):
        self.shapes = []

    def predict(self, obs, goal):
        self.shapes.append((tuple(obs.shape), tuple(goal.shape), float(obs.mean())))
        b = obs.shape[0]
        wp = torch.full((b, 4, 3), 100.0)
        wp[:, 0] = torch.tensor([0.3, 0.05, 0.1])
        wp[:, 1] = torch.tensor([0.6, 0.1, 0.2])
        return PolicyOutput(wp, torch.full((b,), 2, dtype=torch.int64))


def tiny_world_model() -> WorldModel:
    torch.manual_seed(0)
    enc = EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2)
    cfg = WorldModelConfig(encoder=enc, goal_prompting="early_fusion", width=32, horizon=6, predictor_layers=1,
                           discriminator_layers=1, heads=2, ffn=64, action_hidden=32)
    return WorldModel(cfg).eval()


def arc_candidates(count: int = 8, horizon: int = 6, spacing: float = 0.2) -> CandidateSet:
    """Constant-curvature arcs from hard left to hard right, ``spacing`` m per step."""
    seqs = np.zeros((count, horizon, 3))
    for i, kappa in enumerate(np.linspace(-1.5, 1.5, count)):
        s = spacing * np.arange(1, horizon + 1)
        theta = kappa * s
        if abs(kappa) < 1e-9:
            x, y = s, np.zeros_like(s)
        else:
            x, y = np.sin(theta) / kappa, (1 - np.cos(theta)) / kappa
        seqs[i] = np.stack([x, y, theta], axis=1)
    return CandidateSet(seqs)


def box_room() -> World:
    """A 10 m x 10 m room centred on the origin with one box at (3, 0)."""
    room = Area("room", Rect(-5.0, -5.0, 5.0, 5.0), 2.8, "brick_wall", "wood", "ceiling_tiles")
    box = Landmark("box", "red", 3.0, 0.0, 0.0, math.hypot(0.5, 0.5) / 2, (0.5, 1.0, 0.5), 0)
    return World(7, WorldConfig(), [room], [box])


def box_room_episode(start, goal) -> Episode:
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    straight = np.stack([start[:2], goal[:2]])
    return Episode(7, 0, start, goal, float(np.linalg.norm(goal[:2] - start[:2])), straight)


# ---------------------------------------------------------------------------------------
# The benchmark end to end


def test_benchmark_oracle_succeeds_still_fails_and_outputs_are_written(tmp_path):
    cfg = small_cfg(tmp_path)
    policy = FakePolicy()
    navigators = {
        "oracle": OracleNavigator(),
        "still": StillNavigator(),
        "forward": ConstantNavigator([[1.0, 0.0, 0.0]]),
        "policy": PolicyNavigator(policy),
    }
    with redirect_stdout(io.StringIO()) as printed:
        result = run_eval_nav(cfg, navigators)
    m = result["metrics"]
    records = {name: [r for r in result["records"] if r["navigator"] == name] for name in navigators}

    # The benchmark is solvable: the oracle reaches every goal, efficiently and without contact,
    # and says STOP there (the default rule: STOP within 1 m).
    assert cfg.success.rule == "stop" and not cfg.controller.slide_on_contact
    assert m["oracle"]["episodes"] == 6 and m["oracle"]["sr"] == 1.0 and m["oracle"]["spl"] > 0.5
    assert m["oracle"]["stop_rate"] == 1.0 and m["oracle"]["stop_precision"] == 1.0 and m["oracle"]["reach_rate"] == 1.0
    assert m["oracle"]["early_stop_rate"] == 0.0 and m["oracle"]["arrived_no_stop_rate"] == 0.0
    # navigators without an arrival decision never stop: no STOP precision, no success
    assert all(m[n]["stop_rate"] == 0.0 and m[n]["stop_precision"] is None and m[n]["sr"] == 0.0 for n in ("still", "forward", "policy"))
    for r in records["oracle"]:
        assert r["success"] and r["stopped"] and r["final_distance_m"] <= cfg.success.reach_radius_m
        assert 0.5 < r["spl"] <= 1.0
        assert r["spl"] == pytest.approx(r["shortest_path_m"] / max(r["shortest_path_m"], r["path_length_m"]))
        assert r["collisions"] == 0 and r["steps"] < cfg.success.max_steps
    # Standing still never succeeds: SPL 0, and the robot ends where it started.
    assert m["still"]["sr"] == 0.0 and m["still"]["spl"] == 0.0
    for r in records["still"]:
        assert not r["success"] and r["spl"] == 0.0 and r["steps"] == cfg.success.max_steps
        assert r["path_length_m"] == 0.0 and r["collisions"] == 0
        assert r["final_distance_m"] == pytest.approx(r["start_distance_m"], abs=1e-9)
        assert r["start_distance_m"] > cfg.success.reach_radius_m
    assert m["still"]["final_distance_m"] == pytest.approx(m["still"]["start_distance_m"])
    assert m["still"]["closest_distance_m"] == pytest.approx(m["still"]["start_distance_m"])
    assert m["still"]["contact_step_fraction"] == 0.0 and m["oracle"]["contact_step_fraction"] == 0.0
    assert m["oracle"]["closest_distance_m"] <= cfg.success.reach_radius_m
    # the oracle's answers keep clear of obstacles; driving straight ahead runs into them
    assert m["oracle"]["blocked_plan_fraction"] < 0.05 and m["still"]["blocked_plan_fraction"] == 0.0
    assert all(r["plans_checked"] == r["steps"] for r in records["still"])
    # Driving straight ahead ends against a wall or a landmark: contacts are counted.
    assert m["forward"]["collisions_per_episode"] >= 1
    assert all(r["collisions"] >= 1 and r["collision_steps"] >= 1 for r in records["forward"] if not r["success"])
    pinned = [r["collision_steps"] / r["steps"] for r in records["forward"]]
    assert m["forward"]["contact_step_fraction"] == pytest.approx(np.mean(pinned)) and m["forward"]["contact_step_fraction"] > 0.5
    # The policy saw 16 px images (its own size), one view and one goal per call.
    assert policy.shapes and all(s[:2] == ((1, 3, 16, 16), (1, 3, 16, 16)) for s in policy.shapes)
    assert sum(r["steps"] for r in records["policy"]) == len(policy.shapes)
    # Every navigator ran the same episodes.
    for name in navigators:
        assert [(r["world_seed"], r["index"], r["start"]) for r in records[name]] == \
               [(r["world_seed"], r["index"], r["start"]) for r in records["oracle"]]
    assert all(r["world_seed"] >= held_out_world_seed(0) for r in result["records"])

    # Outputs: nav.json (valid JSON, the same as returned), nav.md, top-down PNGs.
    out = tmp_path / "nav"
    saved = json.loads((out / "nav.json").read_text())
    assert saved["metrics"] == json.loads(json.dumps(m))
    assert saved["config"]["episodes"]["count"] == 6 and len(saved["records"]) == 4 * 6 and len(saved["episodes"]) == 6
    assert all(len(r["path"]) == r["steps"] + 1 - r["stopped"] for r in saved["records"])  # the STOP answer drives nothing
    md = (out / "nav.md").read_text()
    assert "| navigator | SR (%) | SPL |" in md and "| oracle | 100.0 |" in md and "| still | 0.0 | 0.000 |" in md
    assert "| oracle | 100.0 |" in printed.getvalue()
    # SR by shortest-path length: bins 2–3, 3–4, 4–6 m (the episodes are 2–6 m), counts add up
    bins = saved["sr_by_length"]["oracle"]
    assert [(b["min_m"], b["max_m"]) for b in bins] == [(2.0, 3.0), (3.0, 4.0), (4.0, 6.0)]
    assert sum(b["episodes"] for b in bins) == 6
    assert all(b["sr"] == 1.0 for b in bins if b["episodes"])
    assert all(b["sr"] == 0.0 for b in saved["sr_by_length"]["still"] if b["episodes"])
    assert "SR (%) by shortest-path stratum" in md and "| easy 2–3 m (" in md
    assert saved["maps"] == ["maps/episode_000.png", "maps/episode_001.png"]
    for rel in saved["maps"]:
        assert f"]({rel})" in md
        with Image.open(out / rel) as im:
            assert im.format == "PNG" and im.size[0] > 300
            assert len(np.unique(np.asarray(im.convert("RGB")).reshape(-1, 3), axis=0)) > 20
    assert not list(out.rglob(".*.tmp"))
    for key in ("ssim", "step_ms_median", "step_ms_p90"):
        assert all(np.isfinite(v[key]) for v in m.values())
    assert -1.0 <= m["oracle"]["ssim"] <= 1.0 and m["oracle"]["step_ms_p90"] >= m["oracle"]["step_ms_median"] > 0


def test_episodes_are_identical_for_a_seed_and_differ_for_another(tmp_path):
    def key(cfg):
        return [(world.seed, ep.index, ep.start.tolist(), ep.goal.tolist(), ep.shortest_path_m)
                for world, ep in nav_episodes(cfg, render_goals=False)]

    cfg = small_cfg(tmp_path)
    first = key(cfg)
    assert first == key(small_cfg(tmp_path))
    assert key(small_cfg(tmp_path, seed=1)) != first
    # Round-robin over held-out worlds, and a shorter run is a prefix of a longer one.
    assert [k[:2] for k in first] == [(held_out_world_seed(k % 2), k // 2) for k in range(6)]
    assert key(small_cfg(tmp_path, episodes=4)) == first[:4]
    assert all(2.0 <= k[4] <= 6.0 for k in first)
    # Goal images are rendered at the goal pose, byte for byte the same.
    a, b = nav_episodes(small_cfg(tmp_path, episodes=2)), nav_episodes(small_cfg(tmp_path, episodes=2))
    assert all(x[1].goal_image.shape == (32, 32, 3) and x[1].goal_image.tobytes() == y[1].goal_image.tobytes() for x, y in zip(a, b))
    # Training worlds on request.
    assert {w.seed for w, _ in nav_episodes(small_cfg(tmp_path, held_out=False), render_goals=False)} == {0, 1}


def test_route_subgoals_lie_along_the_path_facing_along_it():
    from lwmnav.sim import route_subgoals

    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.4]])  # 3.4 m: along x, then along y
    sub = route_subgoals(path, 1.0)
    # at 1 and 2 m; 3 m is within half a spacing of the end (3.4 − 0.5 = 2.9), so the goal follows
    np.testing.assert_allclose(sub, [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], atol=1e-12)
    sub = route_subgoals(path, 0.5)
    assert len(sub) == 6  # 0.5 … 2.5 m and 3.0 m (3.4 − 0.25 = 3.15)
    np.testing.assert_allclose(sub[-1], [2.0, 1.0, math.pi / 2], atol=1e-12)  # round the corner: facing +y
    np.testing.assert_allclose(sub[3, :2], [2.0, 0.0], atol=1e-12)
    assert sub[3, 2] == pytest.approx(0.0)  # looks back 0.2 m: still along x at the corner
    assert route_subgoals(path, 0.0).shape == (0, 3) and route_subgoals(path, 5.0).shape == (0, 3)


class RecordingOracle(OracleNavigator):
    """The oracle, remembering every image ``reset`` was given."""

    def reset(self, goal_image):
        super().reset(goal_image)
        self.goals.append(goal_image.copy())

    def bind(self, world, episode, pose):
        super().bind(world, episode, pose)
        self.goals = []
        self.episode = episode


def test_route_mode_hands_over_subgoal_images_one_at_a_time(tmp_path):
    cfg = small_cfg(tmp_path, episodes=4, subgoal_spacing_m=1.0, maps=0)
    episodes = nav_episodes(cfg)
    assert all(len(ep.subgoals) >= 1 and len(ep.subgoal_images) == len(ep.subgoals) for _, ep in episodes)
    # every subgoal lies on the shortest path, 1 m apart along it, with its own rendered view
    for _, ep in episodes:
        d = np.linalg.norm(ep.shortest_path[:, None, :] - ep.subgoals[None, :, :2], axis=2).min(axis=0)
        assert (d < 0.15).all()
        assert len({im.tobytes() for im in ep.subgoal_images}) == len(ep.subgoals)
    # the same episodes as without subgoals
    plain = nav_episodes(small_cfg(tmp_path, episodes=4, maps=0), render_goals=False)
    assert [ep.goal.tolist() for _, ep in plain] == [ep.goal.tolist() for _, ep in episodes]

    oracle, still = RecordingOracle(), StillNavigator()
    with redirect_stdout(io.StringIO()):
        result = run_eval_nav(cfg, {"oracle": oracle, "still": still})
    records = {name: [r for r in result["records"] if r["navigator"] == name] for name in ("oracle", "still")}
    # The oracle drives the route: every subgoal is reached and handed over, the goal image last.
    assert result["metrics"]["oracle"]["sr"] == 1.0 and result["metrics"]["oracle"]["route_progress"] == 1.0
    assert all(r["subgoals"] == r["subgoals_reached"] >= 1 for r in records["oracle"])
    last = episodes[-1][1]
    assert len(oracle.goals) == len(last.subgoals) + 1
    assert oracle.goals[0].shape == (32, 32, 3) and oracle.goals[-1].shape == (32, 32, 3)
    assert all(np.abs(a.astype(int) - b.astype(int)).mean() > 1 for a, b in zip(oracle.goals, oracle.goals[1:]))
    # Standing still reaches nothing.
    assert result["metrics"]["still"]["route_progress"] == 0.0
    assert all(r["subgoals_reached"] == 0 and r["subgoals"] >= 1 for r in records["still"])
    md = (tmp_path / "nav" / "nav.md").read_text()
    assert "route progress (%)" in md and "route mode: subgoal images every 1 m" in md
    assert all(len(e["subgoals"]) >= 1 for e in result["episodes"])
    # `report nav` recomputes the metrics of a saved nav.json (one older than a metric) from its records
    from lwmnav.cli import main

    saved = tmp_path / "nav" / "nav.json"
    older = json.loads(saved.read_text())
    for m in older["metrics"].values():
        del m["closest_distance_m"], m["route_progress"]
    del older["sr_by_length"]
    saved.write_text(json.dumps(older))
    (tmp_path / "nav" / "nav.md").write_text("stale")
    with redirect_stdout(io.StringIO()):
        assert main(["report", "nav", str(saved)]) == 0
    assert json.loads(saved.read_text())["metrics"] == json.loads(json.dumps(result["metrics"]))
    assert json.loads(saved.read_text())["sr_by_length"] == json.loads(json.dumps(result["sr_by_length"]))
    assert (tmp_path / "nav" / "nav.md").read_text() == md
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(DataError, match="bad.json: not a readable nav.json"):
        from lwmnav.rescore import rescore_nav

        rescore_nav(tmp_path / "bad.json")
    errors = io.StringIO()
    with redirect_stderr(errors):  # a project error: one line, no traceback
        assert main(["report", "nav", str(tmp_path / "bad.json")]) == 2
    assert "bad.json: not a readable nav.json" in errors.getvalue() and "Traceback" not in errors.getvalue()
    with pytest.raises(ConfigError, match="`navigators` must hold at least one navigator"):
        run_eval_nav(small_cfg(tmp_path, episodes=1, maps=0), {})
    # Without subgoals the route progress is the success rate and the table has no such column.
    with redirect_stdout(io.StringIO()):
        plain_result = run_eval_nav(small_cfg(tmp_path, episodes=2, maps=0), {"still": StillNavigator()})
    assert plain_result["metrics"]["still"]["route_progress"] == plain_result["metrics"]["still"]["sr"] == 0.0
    assert "route progress" not in (tmp_path / "nav" / "nav.md").read_text()
    with pytest.raises(ConfigError, match="subgoal_spacing_m"):
        small_cfg(tmp_path, subgoal_spacing_m=-1.0)
    with pytest.raises(ConfigError, match="subgoal_radius_m"):
        small_cfg(tmp_path, subgoal_radius_m=0.0)
    with pytest.raises(ConfigError, match="length_edges_m"):
        small_cfg(tmp_path, length_edges_m=[4.0, 3.0])


# ---------------------------------------------------------------------------------------
# Controller and collisions


def test_driving_at_a_wall_counts_one_contact_and_stops_at_the_wall(tmp_path):
    world = box_room()
    cfg = small_cfg(tmp_path, max_steps=10, jpeg_quality=0)
    episode = box_room_episode((0.0, 2.0, 0.0), (-3.0, -3.0, 0.0))
    record = run_episode(ConstantNavigator([[1.0, 0.0, 0.0]]), world, episode, cfg, name="forward")
    assert record.steps == 10 and not record.success
    x, y, _ = record.path[-1]
    assert 5.0 - 0.25 - 0.01 <= x <= 5.0 - 0.25 and y == pytest.approx(2.0, abs=1e-3)
    assert record.path_length_m == pytest.approx(4.75, abs=0.01)
    # One contact (it keeps pushing against the same wall), and every step after it ends there.
    assert record.collisions == 1
    first_contact = next(k for k, p in enumerate(record.path) if p[0] > 4.7)
    assert record.collision_steps == 10 - first_contact + 1
    assert record.final_distance_m == pytest.approx(math.hypot(x + 3.0, y + 3.0), abs=1e-3)

    # Bumping, driving away and bumping again: two contacts. (This test navigator is
    # privileged: it reads the pose through bind().)
    class Bumper(Navigator):
        def bind(self, world, episode, pose):
            self.pose, self.target = pose, (6.0, 2.0)

        def reset(self, goal_image):
            pass

        def act(self, image):
            x, y, yaw = self.pose()
            if x > 4.7:
                self.target = (3.0, 2.0)
            elif x < 3.2:
                self.target = (6.0, 2.0)
            return to_robot_frame(np.array([x, y]), yaw, np.array([self.target]))

    record = run_episode(Bumper(), world, box_room_episode((3.5, 2.0, 0.0), (-3.0, -3.0, 0.0)), cfg)
    assert record.collisions == 2 and record.collision_steps == 2
    assert max(p[0] for p in record.path) <= 4.75 + 1e-9


def test_plan_blocked_checks_the_first_metre_against_walls_and_landmarks():
    from lwmnav.eval.benchmark import plan_blocked

    world = box_room()  # a 0.5 m box at (3, 0), walls at ±5 m
    # from (1.5, 0) facing +x the box's footprint (a 0.354 m circle) starts 1.146 m ahead: a 0.25 m
    # robot touches it after 0.896 m
    assert plan_blocked(world, (1.5, 0.0, 0.0), np.array([[2.0, 0.0, 0.0]]), 0.25)
    assert not plan_blocked(world, (1.5, 0.0, 0.0), np.array([[2.0, 0.0, 0.0]]), 0.25, check_m=0.85)
    # heading away from it, or passing it with room to spare, is clear
    assert not plan_blocked(world, (1.5, 0.0, 0.0), np.array([[-2.0, 0.0, 0.0]]), 0.25)
    assert not plan_blocked(world, (1.5, 1.0, 0.0), np.array([[3.0, 0.0, 0.0]]), 0.25)
    # a wall: from (4.0, 0) facing +x the wall at x = 5 is 1 m ahead
    assert plan_blocked(world, (4.0, 0.0, 0.0), np.array([[0.5, 0.0, 0.0], [2.0, 0.0, 0.0]]), 0.25)
    assert not plan_blocked(world, (0.0, 0.0, 0.0), np.zeros((1, 3)), 0.25)  # standing still


def test_only_the_first_waypoints_are_executed_in_the_robot_frame(tmp_path):
    world = box_room()
    cfg = small_cfg(tmp_path, max_steps=1, execute_waypoints=2)
    episode = box_room_episode((-2.0, -2.0, math.pi / 2), (-2.0, 4.0, 0.0))
    nav = ConstantNavigator([[0.4, 0.0, 0.0], [0.8, 0.0, 0.0], [5.0, 0.0, 0.0]])
    record = run_episode(nav, world, episode, cfg)
    x, y, yaw = record.path[-1]
    # Facing +y: "forward 0.8 m" is +y in the world; it stops within the tolerance of waypoint 2.
    assert x == pytest.approx(-2.0, abs=1e-6) and 0.8 - cfg.controller.waypoint_tolerance_m - 0.01 <= y + 2.0 <= 0.8
    assert record.collisions == 0 and record.steps == 1
    # A waypoint to the left and behind: the robot turns (counter-clockwise) and gets there.
    cfg = small_cfg(tmp_path, max_steps=1, execute_waypoints=1, max_step_time_s=5.0)
    record = run_episode(ConstantNavigator([[-0.5, 1.0, 0.0]]), world, box_room_episode((0.0, -3.0, 0.0), (-4.0, 4.0, 0.0)), cfg)
    x, y, yaw = record.path[1]
    assert math.hypot(x + 0.5, y + 2.0) <= cfg.controller.waypoint_tolerance_m + 1e-9 and 1.0 < yaw < math.pi


# ---------------------------------------------------------------------------------------
# Navigators


def test_planner_navigator_plans_with_the_candidates_every_step(tmp_path):
    model = tiny_world_model()
    candidates = arc_candidates()
    nav = PlannerNavigator(model, candidates)
    rng = np.random.default_rng(0)
    nav.reset(rng.integers(0, 256, (48, 48, 3), dtype=np.uint8))  # resized to the model's 32 px
    waypoints = nav.act(rng.integers(0, 256, (48, 48, 3), dtype=np.uint8)).waypoints
    plan = nav.last_plan
    assert plan.scores.shape == (8, 6)
    np.testing.assert_allclose(waypoints, candidates.sequences[plan.index, : plan.step + 1], atol=1e-6)

    cfg = small_cfg(tmp_path, episodes=1, max_steps=3, image_size=48)
    world, episode = nav_episodes(cfg)[0]
    record = run_episode(nav, world, episode, cfg, name="planner")
    assert 1 <= record.steps <= 3 and len(record.path) == record.steps + 1
    assert record.path_length_m > 0  # every candidate drives forward
    assert record.act_ms_median > 0

    # The same planner from a run folder (what `planner:RUN_DIR` loads), named or not.
    run = tmp_path / "wm-run"
    save_config(model.cfg, RunDir(run).model_config_file("world_model"))
    save_weights(model, run / MODEL_FILE)
    candidates.save(run / CANDIDATES_FILE)
    name, loaded = build_navigator(f"planner:{run}")
    assert name == "planner:wm-run" and isinstance(loaded, PlannerNavigator)
    goal = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    view = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    nav.reset(goal)
    loaded.reset(goal)
    np.testing.assert_allclose(loaded.act(view).waypoints, nav.act(view).waypoints, atol=1e-6)
    assert build_navigator(f" lwm = planner:{run}")[0] == "lwm"


def test_baseline_world_models_plan_as_navigators(tmp_path):
    from lwmnav.models.baselines.dino_wm import DinoWM, DinoWMConfig
    from lwmnav.train.wm_baselines import save_model_config

    torch.manual_seed(0)
    model = DinoWM(DinoWMConfig(encoder=EncoderConfig(image_size=32, width=32, depth=1, heads=2, frozen=True),
                                width=32, depth=1, heads=2, ffn=64, horizon=6, action_dim=4)).eval()
    run = tmp_path / "dino-run"
    run.mkdir()
    save_model_config("dino_wm", model, run)
    save_weights(model, run / MODEL_FILE)
    candidates = arc_candidates()
    candidates.save(run / CANDIDATES_FILE)
    name, nav = build_navigator(f"DINO-WM=planner:{run}")
    assert name == "DINO-WM" and isinstance(nav, PlannerNavigator) and isinstance(nav.model, DinoWM)
    rng = np.random.default_rng(1)
    nav.reset(rng.integers(0, 256, (48, 48, 3), dtype=np.uint8))
    view = rng.integers(0, 256, (48, 48, 3), dtype=np.uint8)
    waypoints = nav.act(view).waypoints
    plan = nav.last_plan
    np.testing.assert_allclose(waypoints, candidates.sequences[plan.index, : plan.step + 1], atol=1e-6)
    obs = prepare_image(view, 32, None)
    assert torch.equal(plan.scores, model.score(obs, nav._goal, nav.candidates))


def test_policy_navigator_uses_only_the_real_waypoints():
    policy = FakePolicy()
    nav = PolicyNavigator(policy)
    nav.reset(np.zeros((32, 32, 3), dtype=np.uint8))
    waypoints = nav.act(np.full((24, 40, 3), 255, dtype=np.uint8)).waypoints
    np.testing.assert_allclose(waypoints, [[0.3, 0.05, 0.1], [0.6, 0.1, 0.2]], atol=1e-6)
    (obs_shape, goal_shape, obs_mean), = policy.shapes
    assert obs_shape == goal_shape == (1, 3, 16, 16)
    assert obs_mean > 1.5  # white, ImageNet-normalised
    with pytest.raises(TypeError, match="predict"):
        PolicyNavigator(object())


def test_navigator_contract_errors():
    image = np.zeros((32, 32, 3), dtype=np.uint8)
    with pytest.raises(RuntimeError, match="bind"):
        OracleNavigator().act(image).waypoints
    with pytest.raises(ValueError, match="uint8"):
        StillNavigator().act(image.astype(np.float32)).waypoints
    with pytest.raises(RuntimeError, match="reset"):
        PolicyNavigator(FakePolicy()).act(image).waypoints
    assert OracleNavigator.privileged and not StillNavigator.privileged and not PlannerNavigator.privileged
    world = box_room()
    cfg = NavConfig(out="-", progress=False, success=SuccessConfig(max_steps=2), camera=CameraConfig(image_size=32))
    with pytest.raises(ValueError, match=r"expected finite \[K, 3\]"):
        run_episode(ConstantNavigator([[1.0, 0.0]]), world, box_room_episode((0, 0, 0), (-3, -3, 0)), cfg)
    with pytest.raises(ValueError, match="expected finite"):
        run_episode(ConstantNavigator([[np.nan, 0.0, 0.0]]), world, box_room_episode((0, 0, 0), (-3, -3, 0)), cfg)
    np.testing.assert_array_equal(StillNavigator().act(image).waypoints, np.zeros((1, 3)))


# ---------------------------------------------------------------------------------------
# Specs and configs


def test_navigator_specs_and_their_errors(tmp_path):
    assert build_navigator("oracle")[0] == "oracle" and isinstance(build_navigator("oracle")[1], OracleNavigator)
    assert build_navigator("STILL")[0] == "still"
    assert build_navigator("baseline=still")[0] == "baseline"
    with pytest.raises(ConfigError, match=r"unknown navigator kind 'foo'.*Valid forms: oracle, still, ahead\[:stop_m=D\], planner:RUN_DIR\[:contact_weight=λ\]\[:consecutive=N\]\[:arrival=watch\], policy:RUN_DIR, bc:RUN_DIR\[:consecutive=N\]\[:arrival=watch\], nomad:RUN_DIR"):
        build_navigator("foo")
    with pytest.raises(ConfigError, match="`planner` needs a run folder"):
        build_navigator("planner")
    with pytest.raises(ConfigError, match="`oracle` takes no run folder"):
        build_navigator("oracle:runs/x")
    with pytest.raises(ConfigError, match="name before '=' is empty"):
        build_navigator("=oracle")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        build_navigator(f"bc:{tmp_path / 'missing'}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="not a world-model run folder"):
        build_navigator(f"planner:{tmp_path / 'empty'}")
    with pytest.raises((ValueError, FileNotFoundError)):  # no policy in an empty folder
        build_navigator(f"nomad:{tmp_path / 'empty'}")
    with pytest.raises(ConfigError, match="distinct names"):
        eval_nav(EvalNavConfig(navigators=["still", "still"], out=str(tmp_path / "x")))


def test_configs_validate_and_parse_from_flags():
    with pytest.raises(ConfigError, match=r"`max_steps` must be ≥ 1\. Got 0"):
        NavConfig(success=SuccessConfig(max_steps=0))
    with pytest.raises(ConfigError, match="`goal_heading` must be one of"):
        NavConfig(episodes=EpisodeConfig(goal_heading="sideways"))
    with pytest.raises(ConfigError, match="`jpeg_quality`"):
        NavConfig(camera=CameraConfig(jpeg_quality=101))
    with pytest.raises(ConfigError, match="`max_step_time_s` must be ≥ `dt_s`"):
        NavConfig(controller=ControllerConfig(dt_s=0.2, max_step_time_s=0.1))
    with pytest.raises(ConfigError, match="`navigators` must list"):
        EvalNavConfig(navigators=[])
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, EvalNavConfig)
    args = parser.parse_args(["--navigators", "oracle,lwm=planner:runs/demo/wm", "--episodes.count", "3",
                              "--success.reach-radius-m", "0.4", "--world.min-rooms", "3", "--controller.slide-on-contact"])
    cfg = config_from_args(EvalNavConfig, args)
    assert cfg.navigators == ["oracle", "lwm=planner:runs/demo/wm"]
    assert cfg.episodes.count == 3 and cfg.success.reach_radius_m == 0.4 and cfg.world.min_rooms == 3 and cfg.held_out
    assert cfg.controller.slide_on_contact


def test_flat_nav_flags_and_configs_of_before_the_sections_still_load(tmp_path, capsys):
    """Each old flat field of `eval nav` lands at its section's field; an explicit new flag wins."""
    from lwmnav.eval.benchmark import RENAMED_NAV_FIELDS

    parser = argparse.ArgumentParser()
    add_config_arguments(parser, EvalNavConfig)
    assert "--max-steps" not in parser.format_help() and "--success.max-steps" in parser.format_help()
    old = config_from_args(EvalNavConfig, parser.parse_args(
        ["--episodes", "3", "--max-steps", "7", "--success-radius-m", "0.4", "--camera-height-m", "0.3", "--slide-on-contact",
         "--subgoal-spacing-m", "2", "--success-rule", "reach", "--seed", "5"]))
    assert "--max-steps is now --success.max-steps" in capsys.readouterr().err
    assert (old.episodes.count, old.episodes.seed, old.success.max_steps, old.success.reach_radius_m, old.success.rule) == (3, 5, 7, 0.4, "reach")
    assert old.camera.height_m == 0.3 and old.controller.slide_on_contact and old.route.subgoal_spacing_m == 2.0
    both = config_from_args(EvalNavConfig, parser.parse_args(["--max-steps", "7", "--success.max-steps", "9"]))
    assert both.success.max_steps == 9
    # a nav.json or preset written before the sections: every old name maps to a field that exists
    flat = {name: getattr(from_dict(NavConfig, {}), RENAMED_NAV_FIELDS[name].split(".")[0]) for name in RENAMED_NAV_FIELDS}
    saved = {name: getattr(section, RENAMED_NAV_FIELDS[name].split(".")[1]) for name, section in flat.items()}
    assert from_dict(NavConfig, saved) == NavConfig()
    preset = tmp_path / "old.yaml"
    preset.write_text("episodes: 4\nmax_steps: 11\nmin_m: 2.0\nworlds: 2\n")
    cfg = config_from_args(EvalNavConfig, parser.parse_args(["--config", str(preset), "--episodes.count", "6"]))
    assert (cfg.episodes.count, cfg.success.max_steps, cfg.episodes.min_m, cfg.worlds) == (6, 11, 2.0, 2)
    with pytest.raises(ConfigError, match="unknown config field"):
        from_dict(NavConfig, {"max_stepz": 3})
