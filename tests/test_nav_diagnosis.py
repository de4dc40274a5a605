"""Diagnosis of closed-loop runs: goal in line of sight or occluded, and why episodes fail."""

import pytest

from lwmnav.eval.benchmark import EpisodeRecord
from lwmnav.eval.nav_metrics import failure_kind, failure_table, failure_taxonomy, sight_metrics, sight_table
from lwmnav.sim.episodes import EpisodeConfig
from lwmnav.eval.benchmark import SuccessConfig


def record(success=False, path=((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)), goal=(5.0, 0.0, 0.0), steps=10, collision_steps=0,
           ended_in_contact=False, goal_in_sight=True, spl=0.0):
    return EpisodeRecord(
        navigator="n", episode=0, world_seed=0, index=0, start=list(path[0]), goal=list(goal), shortest_path_m=5.0,
        start_distance_m=5.0, success=success, spl=spl, steps=steps, path_length_m=1.0, final_distance_m=4.0,
        collisions=0, collision_steps=collision_steps, ssim=0.0, act_ms_median=0.0, act_ms_p90=0.0,
        path=[list(p) for p in path], goal_in_sight=goal_in_sight, ended_in_contact=ended_in_contact,
    )


def test_a_hand_made_pinned_episode_counts_as_pinned():
    # it drove 1 m, then pushed against a wall for the remaining 9 steps
    pinned = record(steps=10, collision_steps=9, ended_in_contact=True)
    assert failure_kind(pinned) == "pinned"
    # pinned beats every other class: even near the goal, even with the goal out of view
    assert failure_kind(record(path=((0, 0, 0), (4.5, 0, 0)), collision_steps=6, goal_in_sight=False)) == "pinned"
    assert failure_kind(record(path=((0, 0, 0), (4.5, 0, 0)))) == "near_goal"
    assert failure_kind(record(goal_in_sight=False)) == "out_of_view"
    assert failure_kind(record()) == "wandered"
    assert failure_kind(record(success=True, ended_in_contact=True)) is None
    counts = failure_taxonomy([pinned, record(), record(success=True), record(goal_in_sight=False)])
    assert counts == {"failed": 3, "early_stop": 0, "pinned": 1, "near_goal": 0, "out_of_view": 1, "wandered": 1}
    table = failure_table({"planner": counts})
    assert "| planner | 3 | 0 | 1 | 0 | 1 | 1 |" in table


def test_sight_metrics_split_the_episodes_by_class():
    recs = [record(success=True, spl=0.8), record(success=False, collision_steps=5), record(success=True, goal_in_sight=False, spl=0.5),
            record(goal_in_sight=False), record(goal_in_sight=False)]
    m = sight_metrics(recs)
    assert m["in_sight"]["episodes"] == 2 and m["in_sight"]["sr"] == pytest.approx(0.5)
    assert m["in_sight"]["contact_step_fraction"] == pytest.approx(0.25)
    assert m["occluded"]["episodes"] == 3 and m["occluded"]["sr"] == pytest.approx(1 / 3)
    assert m["all"]["sr"] == pytest.approx(0.4) and m["all"]["spl"] == pytest.approx(1.3 / 5)
    # a class without episodes is absent, not zero
    only_seen = sight_metrics([record(success=True)])
    assert only_seen["occluded"] == {"episodes": 0, "sr": None, "spl": None, "contact_step_fraction": None}
    assert "| n | 100 / 0.00 / 0 | — |" in sight_table({"n": only_seen})


def two_rooms_with_a_box():
    from lwmnav.sim.layout import Area, Landmark, Portal, Rect, World, WorldConfig

    # two 4 x 4 m rooms side by side, a doorway y ∈ [1.5, 2.5] in the wall x = 4, a box at (2, 2)
    left = Area("room", Rect(0, 0, 4, 4), 2.5, "brick_wall", "floor_tiles_bw", "ceiling_tiles", (Portal("east", 1.5, 2.5, 2.0),))
    right = Area("room", Rect(4, 0, 8, 4), 2.5, "brick_wall", "floor_tiles_bw", "ceiling_tiles", (Portal("west", 1.5, 2.5, 2.0),))
    box = Landmark("box", "red", 2.0, 2.0, 0.0, 0.3, (0.4, 0.5, 0.4), 0)
    return World(0, WorldConfig(), [left, right], [box])


def test_line_of_sight_is_blocked_by_walls_and_landmarks():
    world = two_rooms_with_a_box()
    assert world.line_of_sight((1.0, 1.0), (3.0, 1.0))  # clear, inside one room
    assert not world.line_of_sight((1.0, 2.0), (3.0, 2.0))  # through the box
    assert world.line_of_sight((1.0, 2.6), (3.0, 2.6))  # past it, 0.3 m clear of its 0.3 m footprint
    assert not world.line_of_sight((3.0, 0.5), (5.0, 0.5))  # through the wall between the rooms
    assert world.line_of_sight((3.0, 2.0), (5.0, 2.0))  # through the doorway
    assert world.line_of_sight((3.0, 3.0), (3.0, 3.0))  # a point sees itself


def test_benchmark_records_carry_the_sight_class(tmp_path):
    from lwmnav.eval.benchmark import NavConfig, nav_episodes, run_episode
    from lwmnav.navigate.privileged import OracleNavigator

    cfg = NavConfig(worlds=2, held_out=True, out=str(tmp_path), episodes=EpisodeConfig(count=4), success=SuccessConfig(max_steps=30))
    kinds = []
    for world, episode in nav_episodes(cfg):
        rec = run_episode(OracleNavigator(), world, episode, cfg)
        assert rec.goal_in_sight == world.line_of_sight(episode.start, episode.goal)
        assert rec.ended_in_contact is False and rec.success
        kinds.append(failure_kind(rec))
    assert kinds == [None] * 4


def test_rows_of_one_benchmark_pair_episode_by_episode():
    """The results studies compare rows of saved nav.json files episode by episode: successes in
    episode order whatever the records' order, and the paired bootstrap interval around the mean."""
    import numpy as np

    from lwmnav.eval.nav_metrics import paired_interval, paired_text, row_successes

    result = {"metrics": {"a": {"sr": 0.5}, "b": {"sr": 0.25}},
              "records": [{"navigator": "a", "episode": 1, "success": False}, {"navigator": "b", "episode": 0, "success": True},
                          {"navigator": "a", "episode": 0, "success": True}, {"navigator": "b", "episode": 1, "success": False}]}
    metrics, a = row_successes(result, "a")
    assert metrics == {"sr": 0.5} and a.tolist() == [1.0, 0.0]
    with pytest.raises(KeyError, match=r"no row 'c' in this result; its rows: \['a', 'b'\]"):
        row_successes(result, "c")
    assert paired_interval(np.zeros(50)) == (0.0, 0.0, 0.0)
    gain = np.r_[np.ones(30), np.zeros(150), -np.ones(20)]  # 30 episodes won, 20 lost of 200: +5 points
    mean, lo, hi = paired_interval(gain)
    assert mean == pytest.approx(5.0) and lo < 5.0 < hi and hi - lo == pytest.approx(2 * 1.96 * 100 * gain.std() / np.sqrt(200), rel=0.15)
    assert paired_interval(gain) == (mean, lo, hi)  # seeded: the same interval every time
    assert paired_text(gain) == f"{mean:+.1f} ({lo:+.1f} to {hi:+.1f})" and paired_text(np.zeros(50)) == "+0.0 (+0.0 to +0.0)"


def test_a_run_folder_reads_as_its_nav_json_or_the_packed_copy(tmp_path):
    import gzip
    import json

    from lwmnav.eval.benchmark import nav_json_file, read_nav_json

    run = tmp_path / "nav"
    run.mkdir()
    assert nav_json_file(run) is None
    with pytest.raises(FileNotFoundError, match=r"nav: no nav.json or nav.json.gz in this folder"):
        read_nav_json(run)
    (run / "nav.json.gz").write_bytes(gzip.compress(json.dumps({"metrics": {"packed": 1}}).encode()))
    assert nav_json_file(run) == run / "nav.json.gz" and read_nav_json(run)["metrics"] == {"packed": 1}
    # a run folder's own nav.json wins over a packed copy beside it
    (run / "nav.json").write_text(json.dumps({"metrics": {"plain": 1}}))
    assert nav_json_file(run) == run / "nav.json" and read_nav_json(run)["metrics"] == {"plain": 1}
    assert read_nav_json(run / "nav.json.gz")["metrics"] == {"packed": 1}
