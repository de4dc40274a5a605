"""The benchmark's image-goal rules (issue #34): STOP within 1 m, no sliding, strata and
straight/curved episodes, Habitat's SPL, and every navigator's arrival decision."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from lwmnav.arrival import ArrivalDecision, ArrivalError, ArrivalRule, calibrate, read_rule, write_rule
from lwmnav.config import from_dict
from lwmnav.eval.benchmark import NavConfig, is_straight, run_episode
from lwmnav.eval.nav_metrics import failure_kind, length_bins, length_table, nav_metrics, shape_metrics
from lwmnav.models.baselines import BCConfig, BCPolicy
from lwmnav.navigate.api import Answer, Blindfold, Navigator
from lwmnav.navigate.learned import PlannerNavigator, PolicyNavigator, prepare_image
from lwmnav.navigate.privileged import AheadNavigator
from lwmnav.navigate.search import TURN_REACH_M, GoalSearch
from lwmnav.sim.episodes import Episode
from lwmnav.train.grpo import GRPOConfig, GRPOObjective
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig

from test_baselines import CONTEXT
from test_navigate import arc_candidates, tiny_world_model
from test_policy import tiny_policy
from test_sim import box_room_world

GREY = np.full((16, 16, 3), 90, dtype=np.uint8)


def straight_episode(start=(-3.0, -3.0, 0.0), goal=(0.0, -3.0, 0.0)) -> Episode:
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    path = np.stack([start[:2], goal[:2]])
    return Episode(7, 0, start, goal, float(np.linalg.norm(goal[:2] - start[:2])), path, goal_image=GREY)


class StopWithin(Navigator):
    """Drives 0.3 m straight ahead every step and says STOP once within ``stop_m`` of the goal
    (privileged: it reads the pose); ``stop_m`` None never stops."""

    privileged = True

    def __init__(self, stop_m: float | None):
        self.stop_m = stop_m

    def bind(self, world, episode, pose):
        self.goal, self.pose = np.asarray(episode.goal[:2]), pose

    def reset(self, goal_image):
        pass

    def act(self, image):
        x, y, _ = self.pose()
        if self.stop_m is not None and math.hypot(self.goal[0] - x, self.goal[1] - y) <= self.stop_m:
            return Answer.halt()
        return Answer(np.array([[0.3, 0.0, 0.0]]))


def cfg(**kw) -> NavConfig:
    return from_dict(NavConfig, {"max_steps": 30, "image_size": 16, "jpeg_quality": 0, "progress": False, **kw})  # flat names still load


def test_stop_within_one_metre_succeeds_an_early_stop_fails_and_driving_through_times_out():
    world, episode = box_room_world(), straight_episode()
    right = run_episode(StopWithin(0.8), world, episode, cfg())
    early = run_episode(StopWithin(2.0), world, episode, cfg())
    through = run_episode(StopWithin(None), world, episode, cfg())
    assert right.success and right.stopped and 0.5 < right.final_distance_m <= 0.8 and right.success_rule == "stop"
    # Habitat's SPL on that success: shortest / max(shortest, path taken)
    assert right.spl == pytest.approx(3.0 / max(3.0, right.path_length_m)) and right.spl > 0.9
    assert not early.success and early.stopped and early.final_distance_m > 1.0 and early.spl == 0.0
    assert failure_kind(early) == "early_stop"
    # it passed over the goal (reach 0), never stopped, and timed out against the far wall
    assert not through.success and not through.stopped and through.steps == 30 and through.closest_m < 0.2
    assert failure_kind(through) in ("near_goal", "pinned")
    m = nav_metrics([right, early, through])
    assert m["sr"] == pytest.approx(1 / 3) and m["stop_rate"] == pytest.approx(2 / 3)
    assert m["stop_precision"] == 0.5 and m["early_stop_rate"] == pytest.approx(1 / 3)
    assert m["arrived_no_stop_rate"] == pytest.approx(1 / 3)
    # reach: within 0.5 m at any moment; the early stopper never got there
    assert m["reach_rate"] == pytest.approx(2 / 3) or right.closest_m > 0.5
    # Under the paper's rule the robot that drives through succeeds on the way, the early stopper still fails.
    reach = cfg(success_rule="reach")
    assert run_episode(StopWithin(None), world, episode, reach).success
    assert not run_episode(StopWithin(2.0), world, episode, reach).success


def test_without_sliding_the_motion_ends_at_the_contact_and_the_bumper_reports_it():
    class Diagonal(Navigator):
        def __init__(self):
            self.bumps = []

        def reset(self, goal_image):
            pass

        def act(self, image):
            return Answer(np.array([[1.0, 0.0, 0.0]]))

        def sense_contact(self, bumper):
            self.bumps.append(bumper)

    world = box_room_world()
    episode = straight_episode(start=(4.3, -3.0, math.pi / 4), goal=(0.0, 3.0, 0.0))
    stopping, sliding = Diagonal(), Diagonal()
    stopped = run_episode(stopping, world, episode, cfg(max_steps=1))
    slid = run_episode(sliding, world, episode, cfg(max_steps=1, slide_on_contact=True))
    assert stopped.collisions == 1 and slid.collisions == 1
    assert stopping.bumps[0] is not None  # the bumper is pressed where the motion ended
    # at the wall (x = 5 - radius) the motion ends; sliding carries it on along the wall
    assert stopped.path[-1][0] == pytest.approx(4.75, abs=0.01) and slid.path[-1][1] > stopped.path[-1][1] + 0.2


def test_strata_and_nrns_straight_or_curved_episodes():
    world = box_room_world()
    assert is_straight(world, straight_episode())
    turned = straight_episode(goal=(0.0, -3.0, math.radians(60)))  # the goal view faces 60° off the start heading
    assert not is_straight(world, turned)
    detour = straight_episode()
    detour.shortest_path_m = 3.0 * 1.3  # the shortest path bends round an obstacle
    assert not is_straight(world, detour)
    default = NavConfig()
    assert (default.episodes.min_m, default.episodes.max_m, default.success.rule, default.controller.slide_on_contact) == (1.5, 10.0, "stop", False)
    assert length_bins(default) == [(1.5, 3.0), (3.0, 5.0), (5.0, 10.0)]
    # the default budget lets a robot at the nominal 0.4 m per step drive 3x the hardest stratum
    assert default.success.max_steps * 0.4 >= 3 * default.episodes.max_m
    table = length_table({"a": [{"min_m": lo, "max_m": hi, "episodes": 2, "sr": sr} for (lo, hi), sr in
                                zip(length_bins(default), (1.0, 0.5, 0.0))],
                          "floor": [{"min_m": lo, "max_m": hi, "episodes": 2, "sr": 0.5} for lo, hi in length_bins(default)]}, "floor")
    assert "easy 1.5–3 m (2 ep.)" in table and "hard 5–10 m" in table and "| a | 100 (2.0× floor) | 50 (1.0× floor) | 0 (0.0× floor) |" in table
    right = run_episode(StopWithin(0.8), world, straight_episode(), cfg())
    curved = run_episode(StopWithin(2.0), world, turned, cfg())
    shapes = shape_metrics([right, curved])
    assert shapes["straight"] == {"episodes": 1, "sr": 1.0, "spl": right.spl} and shapes["curved"]["sr"] == 0.0


def test_arrival_rules_are_calibrated_to_the_target_precision():
    distance = np.array([0.2, 0.4, 0.6, 0.9, 1.5, 0.8, 2.0, 3.0, 0.7, 2.5])
    signal = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    rule = calibrate(signal, distance, "distance_head", radius_m=1.0, target_precision=0.8)
    # at 0.6 the STOPs are 5 of 6 within 1 m (83 %); at 0.7, 5 of 7 (71 %)
    assert rule.threshold == 0.6 and rule.calibration["precision"] == pytest.approx(5 / 6)
    assert rule.calibration["recall"] == pytest.approx(5 / 6) and rule.calibration["reached"]
    strict = calibrate(signal, distance, "distance_head", target_precision=0.999)
    assert strict.threshold == 0.4 and strict.calibration["precision"] == 1.0
    hopeless = calibrate(-signal, distance, "distance_head", target_precision=0.99)  # the signal rises towards the goal
    assert not hopeless.calibration["reached"] and hopeless.calibration["auroc"] < 0.5
    decision = ArrivalDecision(ArrivalRule("distance_head", 0.5, consecutive=2))
    assert [decision.update(v) for v in (0.4, 0.9, 0.3, 0.2)] == [False, False, False, True]
    with pytest.raises(ArrivalError, match="none of the"):
        calibrate(signal, distance + 10, "distance_head")


def test_arrival_files_round_trip_and_bad_ones_are_named(tmp_path):
    assert read_rule(tmp_path, "distance_head") is None
    rule = ArrivalRule("still_compatibility", 0.7, 2, {"pairs": 10})
    write_rule(tmp_path, rule)
    assert read_rule(tmp_path, "still_compatibility") == rule
    with pytest.raises(ArrivalError, match="this model's navigator reads 'distance_head'"):
        read_rule(tmp_path, "distance_head")
    (tmp_path / "arrival.json").write_text("{not json")
    with pytest.raises(ArrivalError, match=r"arrival.json: not a readable arrival rule"):
        read_rule(tmp_path, "still_compatibility")
    (tmp_path / "arrival.json").write_text(json.dumps({"signal": "vibes", "threshold": 1}))
    with pytest.raises(ArrivalError, match="`signal` must be one of"):
        read_rule(tmp_path, "still_compatibility")


def test_the_planner_stops_on_its_world_models_compatibility_of_standing_still():
    model, candidates = tiny_world_model(), arc_candidates()
    rng = np.random.default_rng(0)
    goal, view = (rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(2))
    plain = PlannerNavigator(model, candidates)
    plain.reset(goal)
    free = plain.act(view)
    never = PlannerNavigator(model, candidates, arrival=ArrivalRule("still_compatibility", 0.0))
    never.reset(goal)
    moving = never.act(view)
    # scoring standing still in the same pass leaves the plan as it was
    np.testing.assert_allclose(moving.waypoints, free.waypoints, atol=1e-6)
    torch.testing.assert_close(never.last_plan.scores, plain.last_plan.scores, atol=1e-5, rtol=1e-5)
    still = float(model.still_distance(prepare_image(view, 32)[None], prepare_image(goal, 32)[None])[0])
    assert not moving.stop and moving.goal_distance_m == pytest.approx(still, rel=1e-4)
    at_once = PlannerNavigator(model, candidates, arrival=ArrivalRule("still_compatibility", still + 1e-3))
    at_once.reset(goal)
    answer = at_once.act(view)
    assert answer.stop and answer.goal_distance_m == pytest.approx(still, rel=1e-4) and not answer.waypoints.any()
    assert plain.goal_distance(view) == pytest.approx(float(torch.exp(-plain.last_plan.scores.max())), rel=1e-5)


def test_bc_stops_on_its_distance_head_and_the_token_policy_on_its_stop_token():
    torch.manual_seed(0)
    bc = BCPolicy(BCConfig(context=CONTEXT, hidden=64)).eval()
    rng = np.random.default_rng(1)
    goal, view = (rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(2))
    predicted = float(bc.predict_distance(prepare_image(view, 32)[None], prepare_image(goal, 32)[None])[0])
    for threshold, stops in ((predicted + 0.01, True), (predicted - 0.01, False)):
        nav = PolicyNavigator(bc, arrival=ArrivalRule("distance_head", threshold))
        nav.reset(goal)
        answer = nav.act(view)
        assert answer.stop is stops and answer.goal_distance_m == pytest.approx(predicted, rel=1e-5)
    # The token policy's STOP is [END] first; without the STOP token it may not come first.
    for stop_token in (True, False):
        policy = tiny_policy()
        policy.cfg.stop_token = stop_token
        with torch.no_grad():
            policy.head.bias[policy.end] = 1e4  # [END] whenever it is allowed
        nav = PolicyNavigator(policy)
        nav.reset(goal)
        answer = nav.act(view)
        assert answer.stop is stop_token and (stop_token or len(answer.waypoints) == 1)
    with pytest.raises(ValueError, match="has none"):
        PolicyNavigator(tiny_policy(), arrival=ArrivalRule("distance_head", 1.0))


def test_the_blind_floor_stops_after_its_odometry_has_driven_the_distance():
    ahead = AheadNavigator(stop_m=1.0)
    ahead.reset(GREY)
    answers = []
    for x in (0.0, 0.4, 0.8, 1.2):
        ahead.sense_odometry((x, 0.0, 0.0))
        answers.append(ahead.act(GREY).stop)
    assert answers == [False, False, False, True]
    with pytest.raises(ValueError, match="stop_m"):
        AheadNavigator(stop_m=-1)


def test_the_no_vision_ablation_shows_a_fixed_image():
    class Seeing(Navigator):
        def reset(self, goal_image):
            self.goal = goal_image

        def act(self, image):
            self.seen = image
            return Answer(np.array([[0.1, 0.0, 0.0]]))

    inner = Seeing()
    nav = Blindfold(inner)
    nav.reset(GREY)
    nav.act(np.random.default_rng(0).integers(0, 256, (24, 40, 3), dtype=np.uint8))
    assert inner.seen.shape == (24, 40, 3) and (inner.seen == Blindfold.GREY).all() and inner.goal is GREY


class Readings(Navigator):
    """Reads the goal distance from a script, one per view scored; drives ahead when asked."""

    def __init__(self, readings):
        self.readings = list(readings)
        self.acts = 0

    def reset(self, goal_image):
        pass

    def goal_distance(self, image):
        return self.readings.pop(0)

    def act(self, image):
        self.acts += 1
        self.last_goal_distance = self.readings.pop(0)
        return Answer(np.array([[0.3, 0.0, 0.0]]))


def test_goal_search_looks_all_round_then_heads_for_the_nearest_reading():
    inner = Readings([5.0, 7.0, 1.0, 6.0] + [2.0] * 3)
    nav = GoalSearch(inner, fov_deg=90.0, patience=2, searches=2)
    nav.reset(GREY)
    headings = []
    for k in range(4):  # the odometry turns as commanded
        nav.sense_odometry((0.0, 0.0, k * math.pi / 2))
        answer = nav.act(GREY)
        headings.append(math.atan2(answer.waypoints[0, 1], answer.waypoints[0, 0]))
    assert np.allclose(headings[:3], math.pi / 2) and inner.acts == 0
    # the best view (1.0) was the third, at 180°; the robot faces 270°: turn 90° right
    assert headings[3] == pytest.approx(-math.pi / 2) and np.hypot(*answer.waypoints[0, :2]) == pytest.approx(TURN_REACH_M)
    nav.sense_odometry((0.0, 0.0, math.pi))
    assert nav.act(GREY).waypoints[0, 0] == 0.3 and inner.acts == 1  # the navigator drives again
    # its reading (2.0) does not beat the search's best (1.0): after `patience` answers it looks again
    nav.act(GREY)
    assert nav._scan == [] and nav.searches_done == 1
    with pytest.raises(ValueError, match="goal_distance"):
        GoalSearch(AheadNavigator())


def test_grpo_rewards_a_stop_where_the_world_model_places_the_goal_within_reach():
    model, candidates = tiny_world_model(), torch.as_tensor(arc_candidates().sequences).float()
    obs, goal = torch.rand(2, 3, 32, 32), torch.rand(2, 3, 32, 32)
    still = model.score(obs, goal, torch.zeros(1, model.cfg.horizon, 3))[:, 0].mean(-1)
    best = model.selection_scores(obs, goal, candidates).flatten(1).max(1).values
    near = GRPOObjective(tiny_policy(), model, tiny_policy(), GRPOConfig(stop_reward=0.5), 0, ArrivalRule("still_compatibility", 1e9), candidates)
    far = GRPOObjective(tiny_policy(), model, tiny_policy(), GRPOConfig(stop_reward=0.5), 0, ArrivalRule("still_compatibility", 0.0), candidates)
    # arrived: a STOP beats every motion the reward model could score; short of it, it costs
    torch.testing.assert_close(near.stop_rewards(obs, goal), best + 0.5)
    torch.testing.assert_close(far.stop_rewards(obs, goal), still - 0.5)
    with pytest.raises(ValueError, match="candidate set"):
        GRPOObjective(tiny_policy(), model, tiny_policy(), GRPOConfig(), 0, ArrivalRule("still_compatibility", 1.0))


def test_eval_nav_workers_share_out_the_worlds_and_give_the_same_records(tmp_path):
    from lwmnav.eval.benchmark import EvalNavConfig, eval_nav
    from test_navigate import SMALL_WORLD

    def run(workers):
        cfg = EvalNavConfig(navigators=["oracle", "floor=reflex:ahead:stop_m=median"], worlds=2, world=SMALL_WORLD, maps=0, progress=False, workers=workers, out=str(tmp_path / f"w{workers}"), episodes=EpisodeConfig(count=4), camera=CameraConfig(image_size=16), success=SuccessConfig(max_steps=40))
        return eval_nav(cfg)

    def untimed(result):
        return [{k: v for k, v in r.items() if not k.startswith("act_ms")} for r in result["records"]]

    one, two = run(1), run(2)
    assert untimed(one) == untimed(two) and one["metrics"]["oracle"]["sr"] == 1.0
    # the floor stops after the median episode's shortest path of odometry
    median = float(np.median([e["shortest_path_m"] for e in one["episodes"]]))
    assert all(r["stopped"] and r["path_length_m"] >= median - 1e-9 or r["steps"] == 40 for r in one["records"] if r["navigator"] == "floor")
