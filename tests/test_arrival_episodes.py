"""Arrival rules chosen on watched closed-loop rollouts (`calibrate arrival --on episodes`):
the replay of a rule on a rollout is exactly what the navigator does under it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lwmnav.arrival import ArrivalRule, WatchOnly, choose_rule, replay_rule, stop_steps
from lwmnav.cli import main
from lwmnav.config import ConfigError, from_dict
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.eval.benchmark import NavConfig, run_episode
from lwmnav.eval.calibrate import CalibrateArrivalConfig, watched_traces
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.navigate.specs import build_navigator

from test_navigate import arc_candidates, tiny_world_model
from test_policy import WM_TINY
from test_sim import box_room_world
from test_stop import straight_episode

pytestmark = pytest.mark.usefixtures("one_thread")

ROLLOUT_FLAGS = ["--rollouts.episodes.count", "4", "--rollouts.worlds", "2", "--rollouts.success.max-steps", "6",
                 "--rollouts.camera.image-size", "32", "--rollouts.world.min-rooms", "3", "--rollouts.world.max-rooms", "4",
                 "--rollouts.workers", "1", "--rollouts.progress", "false"]


def test_rules_stop_where_their_readings_say_and_the_rule_of_most_successes_is_chosen():
    signals = np.array([[3.0, 2.0, 0.5, 0.4, 0.3], [0.2, 3.0, 3.0, 3.0, 3.0], [2.0, 2.0, 2.0, 2.0, np.nan]])
    distances = np.array([[4.0, 3.0, 0.8, 0.5, 0.3], [3.0, 3.0, 3.0, 3.0, 3.0], [0.5, 0.5, 0.5, 0.5, np.nan]])
    np.testing.assert_array_equal(stop_steps(signals, np.array([0.5, 2.0]), 1), [[2, 1], [0, 0], [-1, 0]])
    np.testing.assert_array_equal(stop_steps(signals, np.array([0.5, 2.0]), 2), [[3, 2], [-1, -1], [-1, 1]])
    # one answer in a row: the first rollout's early 2.0 or the second's lone 0.2 always costs a success;
    # two in a row below [2, 3) stop the first at 0.8 m and the third at once, and never the second
    rule = choose_rule(signals, distances, "distance_head", consecutive=(1, 2))
    assert rule.consecutive == 2 and 2.0 <= rule.threshold < 3.0
    c = rule.calibration
    assert c["source"] == "episodes" and c["rollouts"] == 3 and c["sr"] == pytest.approx(2 / 3) and c["stop_precision"] == 1.0
    assert c["ceiling_sr"] == pytest.approx(2 / 3) and c["early_stop_rate"] == 0.0
    assert replay_rule(rule, signals, distances) == pytest.approx({"sr": 2 / 3, "stop_precision": 1.0, "stop_rate": 2 / 3,
                                                                   "early_stop_rate": 0.0})
    assert replay_rule(ArrivalRule("distance_head", 2.0), signals, distances)["sr"] == pytest.approx(1 / 3)


def test_a_watched_planner_never_stops_and_a_rule_stops_it_where_the_replay_says():
    model, candidates = tiny_world_model(), arc_candidates()
    world, episode = box_room_world(), straight_episode()
    cfg = from_dict(NavConfig, {"max_steps": 8, "image_size": 32, "jpeg_quality": 0, "progress": False})
    watched = run_episode(PlannerNavigator(model, candidates, arrival=WatchOnly("still_compatibility")), world, episode, cfg)
    assert not watched.stopped and watched.steps == 8 and len(watched.goal_distances) == 8
    assert all(np.isfinite(v) and v > 0 for v in watched.goal_distances)
    signals, distances = watched_traces([watched.to_json()])
    np.testing.assert_allclose(distances[0], np.hypot(*(np.array(watched.path)[:8, :2] - episode.goal[:2]).T))
    # a threshold at the fourth reading stops the planner at the first answer that reads at most that
    threshold = float(np.sort(signals[0])[3])
    predicted = int(stop_steps(signals, np.array([threshold]), 1)[0, 0])
    ruled = run_episode(PlannerNavigator(model, candidates, arrival=ArrivalRule("still_compatibility", threshold)), world, episode, cfg)
    assert ruled.stopped and ruled.steps == predicted + 1
    assert ruled.final_distance_m == pytest.approx(distances[0, predicted], abs=1e-6)
    assert ruled.goal_distances == watched.goal_distances[: predicted + 1] and ruled.path == watched.path[: predicted + 1]


@pytest.fixture(scope="module")
def wm_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("arrival")
    data = write_synthetic_dataset(root / "ds", num_trajectories=12, length=30, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    wm = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(wm),
                 "--train.max-steps", "2", *WM_TINY]) == 0
    return data, wm


def test_watch_is_an_option_of_the_navigators_with_an_arrival_signal(wm_run):
    _, wm = wm_run
    name, nav = build_navigator(f"reflex:planner:{wm}:arrival=watch")
    assert isinstance(nav.navigator.arrival, WatchOnly) and name == "reflex:planner:wm"
    for spec, why in ((f"policy:{wm}:arrival=watch", "arrival=watch is the one arrival option"),
                      (f"planner:{wm}:arrival=always", "arrival=watch is the one arrival option"),
                      (f"planner:{wm}:consecutive=2:arrival=watch", "never stops, so consecutive")):
        with pytest.raises(ConfigError, match=why):
            build_navigator(spec)


def test_calibrate_on_episodes_writes_the_rule_of_most_successes_and_reuses_its_rollouts(wm_run, capsys):
    data, wm = wm_run
    assert main(["calibrate", "arrival", "--run", str(wm), "--dataset", str(data), "--max-pairs", "64"]) == 0
    pairs_rule = json.loads((wm / "arrival.json").read_text())
    assert main(["calibrate", "arrival", "--run", str(wm), "--on", "episodes", *ROLLOUT_FLAGS]) == 0
    rule = json.loads((wm / "arrival.json").read_text())
    c = rule["calibration"]
    assert c["source"] == "episodes" and c["rollouts"] == 4 and c["navigator"] == f"reflex:planner:{wm}"
    assert c["rollouts_dir"] == str(wm / "arrival-rollouts") and c["worlds"] == [0, 1] and c["episode_seed"] == 1
    assert c["previous_rule"]["threshold"] == pytest.approx(pairs_rule["threshold"]) and c["previous_rule"]["source"] == "pairs"
    # the chosen rule replays to the SR it records, on the rollouts it wrote
    result = json.loads((wm / "arrival-rollouts" / "nav.json").read_text())
    signals, distances = watched_traces(result["records"])
    assert replay_rule(ArrivalRule(rule["signal"], rule["threshold"], rule["consecutive"]), signals, distances)["sr"] == c["sr"]
    assert 0.0 <= c["sr"] <= c["ceiling_sr"] and 0.0 <= c["previous_rule"]["sr"] <= c["ceiling_sr"]
    assert "watched rollouts in training worlds" in capsys.readouterr().out
    # the same config again reads the rollouts it wrote instead of driving them again
    mtime = (wm / "arrival-rollouts" / "nav.json").stat().st_mtime_ns
    assert main(["calibrate", "arrival", "--run", str(wm), "--on", "episodes", *ROLLOUT_FLAGS]) == 0
    assert (wm / "arrival-rollouts" / "nav.json").stat().st_mtime_ns == mtime
    assert json.loads((wm / "arrival.json").read_text())["threshold"] == rule["threshold"]


def test_closed_loop_calibration_never_uses_the_benchmarks_worlds(wm_run, capsys):
    _, wm = wm_run
    # a partial section keeps its own defaults: training worlds, the stop rule
    cfg = from_dict(CalibrateArrivalConfig, {"run": str(wm), "on": "episodes", "rollouts": {"worlds": 3}})
    assert not cfg.rollouts.held_out and cfg.rollouts.episodes.seed == 1 and cfg.rollouts.worlds == 3
    assert main(["calibrate", "arrival", "--run", str(wm), "--on", "episodes", "--rollouts.held-out", "true"]) == 2
    assert "held-out worlds are never used" in capsys.readouterr().err
    assert main(["calibrate", "arrival", "--run", str(wm), "--on", "bumps"]) == 2
    # one radius in episodes mode: the rollouts' success radius, which decides the successes a rule is chosen by
    narrow = from_dict(CalibrateArrivalConfig, {"run": str(wm), "on": "episodes", "rollouts": {"success": {"stop_radius_m": 0.5}}})
    assert narrow.radius_m == 0.5 and narrow.rollouts.success.rule == "stop"
    assert from_dict(CalibrateArrivalConfig, {"run": str(wm), "dataset": "d"}).radius_m == 1.0
    capsys.readouterr()
    assert main(["calibrate", "arrival", "--run", str(wm), "--on", "episodes", "--radius-m", "0.5"]) == 2
    assert "must equal `rollouts.success.stop_radius_m` (1 m)" in capsys.readouterr().err


def test_a_rule_records_the_world_models_mirror_averaging_and_the_planner_refuses_another(wm_run, tmp_path):
    import shutil

    import yaml

    from lwmnav.arrival import ArrivalError, read_rule
    from lwmnav.models.registry import load_scorer

    data, trained = wm_run
    wm = tmp_path / "wm"
    shutil.copytree(trained, wm, ignore=shutil.ignore_patterns("arrival*", "checkpoint*"))
    calibrate = ["calibrate", "arrival", "--run", str(wm), "--dataset", str(data), "--max-pairs", "64"]
    assert main(calibrate) == 0
    rule = json.loads((wm / "arrival.json").read_text())
    assert rule["calibration"]["mirror_average"] is False
    assert not build_navigator(f"planner:{wm}")[1].model.cfg.mirror_average
    # a rule written before the setting was recorded was calibrated without it
    del rule["calibration"]["mirror_average"]
    (wm / "arrival.json").write_text(json.dumps(rule))
    build_navigator(f"planner:{wm}")
    saved = yaml.safe_load((wm / "world_model.yaml").read_text())
    (wm / "world_model.yaml").write_text(yaml.safe_dump({**saved, "mirror_average": True}))
    with pytest.raises(ArrivalError, match="calibrated with mirror_average false, and the model now scores with mirror_average true"):
        build_navigator(f"planner:{wm}")
    with pytest.raises(ArrivalError, match="calibrated with mirror_average false"):  # as the export, labels, GRPO and topomap read it
        read_rule(wm, "still_compatibility", load_scorer(wm)[0])
    assert read_rule(wm, "still_compatibility") is not None  # without the model nothing is checked
    assert isinstance(build_navigator(f"planner:{wm}:arrival=watch")[1].arrival, WatchOnly)  # watching reads no rule
    assert main(calibrate) == 0
    assert json.loads((wm / "arrival.json").read_text())["calibration"]["mirror_average"] is True
    nav = build_navigator(f"planner:{wm}")[1]
    assert nav.model.cfg.mirror_average and nav.arrival.rule.threshold != rule["threshold"]
