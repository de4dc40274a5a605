"""Closed-loop pose pairs (`lwmnav data closed-loop`, the encoder's `--data.closed-loop`): the
states a navigator visited in training worlds, each the view it read there, with its goal image
and the goal's true pose in its frame."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lwmnav.actions import to_robot_frame
from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.data.closed_loop import ClosedLoopPairs
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import ImageConfig, load_image
from lwmnav.data.samples import PosePairs
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.data.trajectory import DataError
from lwmnav.eval.benchmark import camera_image
from lwmnav.eval.closed_loop_pairs import rollouts_config
from lwmnav.sim.layout import generate_world
from lwmnav.sim.render import Renderer
from lwmnav.train.encoder import EncoderDataConfig

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = ["--episodes.count", "4", "--worlds", "2", "--success.max-steps", "5", "--camera.image-size", "32",
         "--world.min-rooms", "3", "--world.max-rooms", "4", "--workers", "1", "--progress", "false", "--maps", "0"]


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    """Rollouts of the vision-free straight-ahead navigator in two training worlds."""
    out = tmp_path_factory.mktemp("closed-loop") / "nav"
    assert main(["eval", "nav", "--navigators", "ahead=ahead", "--held-out", "false", "--out", str(out), *SMALL]) == 0
    return out / "nav.json"


def test_pairs_are_the_views_the_navigator_read_with_their_goals_true_poses(rollouts, tmp_path, capsys):
    out = tmp_path / "pairs"
    assert main(["data", "closed-loop", "--nav", str(rollouts), "--out", str(out), "--max-goal-m", "50", "--progress", "false"]) == 0
    assert "closed-loop pairs from 4 rollouts of 'ahead' in training worlds" in capsys.readouterr().out
    result = json.loads(rollouts.read_text())
    records = result["records"]
    pairs = ClosedLoopPairs(out)
    assert len(pairs) == sum(len(r["path"]) for r in records)  # every state within 50 m
    cfg = rollouts_config(result, str(rollouts))
    image = ImageConfig(size=(32, 32))
    for p in (pairs.pairs[0], pairs.pairs[-1]):
        record = next(r for r in records if r["episode"] == p["episode"])
        state, goal = np.asarray(record["path"][p["step"]]), np.asarray(record["goal"])
        want = to_robot_frame(state[:2], float(state[2]), goal[None, :2], goal[None, 2:3])[0]
        np.testing.assert_allclose(p["pose"], want, atol=1e-5)
        # the view at the state is the benchmark's camera image there, byte for byte
        renderer = Renderer(generate_world(p["world_seed"], cfg.world), 32, cfg.camera.camera)
        np.testing.assert_array_equal(load_image(out / p["image"], image), camera_image(renderer.render(state), cfg.camera.jpeg_quality))
        np.testing.assert_array_equal(load_image(out / p["goal"], image), camera_image(renderer.render(goal), cfg.camera.jpeg_quality))
    # a nearer limit keeps only the states that near their goal, every second one with --every 2
    distances = [float(np.hypot(*(np.asarray(r["path"][k][:2]) - np.asarray(r["goal"][:2]))))
                 for r in records for k in range(0, len(r["path"]), 2)]
    limit = float(np.median(distances))
    near = tmp_path / "near"
    assert main(["data", "closed-loop", "--nav", str(rollouts), "--out", str(near), "--max-goal-m", f"{limit:.6f}", "--every", "2",
                 "--progress", "false"]) == 0
    kept = ClosedLoopPairs(near)
    assert len(kept) == sum(d <= float(f"{limit:.6f}") for d in distances) < len(pairs)
    assert all(p["distance_m"] <= limit + 1e-4 and p["step"] % 2 == 0 for p in kept.pairs)
    assert main(["data", "closed-loop", "--nav", str(rollouts), "--out", str(tmp_path / "none"), "--max-goal-m", "0.001"]) == 2
    assert "came within max_goal_m 0.001 m of its goal" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_rollouts_in_the_benchmarks_worlds_are_refused_and_bad_folders_named(rollouts, tmp_path, capsys):
    held = json.loads(rollouts.read_text())
    held["config"]["held_out"] = True
    path = tmp_path / "held.json"
    path.write_text(json.dumps(held))
    assert main(["data", "closed-loop", "--nav", str(path), "--out", str(tmp_path / "x")]) == 2
    assert "held-out worlds; closed-loop pairs come from training worlds only" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["data", "closed-loop", "--nav", str(rollouts), "--out", str(tmp_path / "x"), "--navigator", "oracle"]) == 2
    assert "`navigator` must name one of its rows ['ahead']" in capsys.readouterr().err
    with pytest.raises(DataError, match="pairs.json: missing"):
        ClosedLoopPairs(tmp_path)
    (tmp_path / "pairs.json").write_text(json.dumps({"kind": "lwmnav closed-loop pairs", "pairs": [{"image": "a.jpg", "goal": "b.jpg",
                                                                                                       "pose": [1, 0, 0]}]}))
    with pytest.raises(DataError, match="pair 0's image 'a.jpg' is missing"):
        ClosedLoopPairs(tmp_path)


def test_pose_pairs_draw_their_share_from_the_closed_loop_pairs(rollouts, tmp_path):
    out = tmp_path / "pairs"
    assert main(["data", "closed-loop", "--nav", str(rollouts), "--out", str(out), "--max-goal-m", "50", "--progress", "false"]) == 0
    closed = ClosedLoopPairs(out)
    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=6, length=20, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(root)]) == 0
    half_a, image = NavDataset(str(root)).labeled("train_a"), ImageConfig(size=(32, 32))
    plain = PosePairs(half_a, image, 1, 6, 1, seed=0)
    unused = PosePairs(half_a, image, 1, 6, 1, seed=0, closed_loop=closed, closed_loop_share=0.0)
    every = PosePairs(half_a, image, 1, 6, 1, seed=0, closed_loop=closed, closed_loop_share=1.0)
    poses = {tuple(np.round(p, 4)) for p in closed.poses[:, :2]}
    for i in range(6):
        a, b = plain[i], unused[i]
        assert torch.equal(a["image"], b["image"]) and torch.equal(a["pose"], b["pose"])  # a share of 0 changes nothing
        x, y = every[i]["pose"][:2].double().numpy()
        assert (round(x, 4), round(y, 4)) in poses
    half = PosePairs(half_a, image, 1, 6, 1, seed=0, closed_loop=closed, closed_loop_share=0.5)
    drawn = sum((round(float(half[i]["pose"][0]), 4), round(float(half[i]["pose"][1]), 4)) in poses for i in range(len(half)))
    assert 0 < drawn < len(half)
    with pytest.raises(ConfigError, match="`data.closed_loop` .* and `data.closed_loop_share` .* go together"):
        EncoderDataConfig(dataset="x", closed_loop=str(out))
    with pytest.raises(ConfigError, match="need a closed-loop pairs folder"):
        PosePairs(half_a, image, 1, 6, 1, seed=0, closed_loop_share=0.5)
    # the encoder trains on them
    run = tmp_path / "enc"
    assert main(["train", "encoder", "--data.dataset", str(root), "--encoder.image-size", "32", "--encoder.width", "32",
                 "--encoder.depth", "1", "--encoder.heads", "2", "--encoder.in-chans", "6", "--data.splits", "train_a",
                 "--pretrain.objective", "relative_pose", "--data.gap-max", "4", "--data.closed-loop", str(out),
                 "--data.closed-loop-share", "0.5", "--train.out", str(run), "--train.batch-size", "8", "--train.workers", "0",
                 "--train.max-steps", "3"]) == 0
    assert (run / "encoder.safetensors").is_file()
