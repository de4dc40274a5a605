"""Splits, half-B isolation, samples, evaluation lists and torch loaders."""

import numpy as np
import pytest
import torch

from lwmnav.actions import to_robot_frame
from lwmnav.cli import main
from lwmnav.data.dataset import (
    EvalSamplesConfig,
    NavDataset,
    PoseAccessError,
    WaypointIndex,
    goal_pose_in_robot_frame,
    make_eval_samples,
    make_splits,
    read_eval_samples,
    write_eval_samples,
)
from lwmnav.config import ConfigError
from lwmnav.data.loader import ImageConfig, load_image, load_tensor, loader_start_method
from lwmnav.data.samples import UnlabeledPairs, WorldModelSamples
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.data.trajectory import read_manifest
from lwmnav.train.trainer import EpochSampler


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("data") / "ds", num_trajectories=10, length=40, image_size=(48, 36))


def test_split_sizes_and_determinism():
    names = [f"t{i:03d}" for i in range(200)]
    s = make_splits(names, seed=3)
    assert len(s.test) == 10  # 5 %
    assert len(s.train_a) == 95 and len(s.train_b) == 95
    assert set(s.test) | set(s.train_a) | set(s.train_b) == set(names)
    assert not (set(s.test) & set(s.train_a)) and not (set(s.train_a) & set(s.train_b)) and not (set(s.test) & set(s.train_b))
    assert make_splits(list(reversed(names)), seed=3) == s  # order of discovery does not matter
    assert make_splits(names, seed=4).test != s.test
    small = make_splits(["a", "b", "c"], seed=0)
    assert len(small.test) == 1 and len(small.train_a) == 1 and len(small.train_b) == 1
    # NavDataset(test_fraction=…) passes it here: a user's value, a project error
    with pytest.raises(ConfigError, match=r"`test_fraction` must be in \[0, 1\). Got 1.0"):
        make_splits(names, test_fraction=1.0)


def test_half_b_exposes_no_poses(dataset_dir):
    ds = NavDataset(dataset_dir)
    with pytest.raises(PoseAccessError, match="unlabeled video"):
        ds.labeled("train_b")
    with pytest.raises(PoseAccessError):
        ds.labeled("train")
    video = ds.unlabeled("train_b")
    assert len(video) == len(ds.splits.train_b) > 0
    item = video[0]
    assert not hasattr(item, "position") and not hasattr(item, "yaw")
    assert item.image_path(0).is_file()
    with pytest.raises(IndexError):
        item.image_path(item.num_frames)
    pairs = UnlabeledPairs(video, ImageConfig(size=(32, 32)), gap_min=2, gap_max=10)
    batch = pairs[0]
    assert set(batch) == {"obs", "goal", "index"}  # no pose-derived field
    assert ds.poses_for_evaluation("train_b")[0].position.shape[1] == 2


def test_splits_written_and_reloaded(dataset_dir, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(dataset_dir, copy)
    assert main(["data", "split", "--dataset", str(copy), "--seed", "7"]) == 0
    assert "half A" in capsys.readouterr().out
    manifest = read_manifest(copy)
    assert manifest.split_seed == 7 and set(manifest.splits) == {"train_a", "train_b", "test"}
    again = NavDataset(copy, split_seed=123)  # written lists win over a new seed
    assert again.splits == NavDataset(dataset_dir, split_seed=7).splits
    assert main(["data", "check", str(copy)]) == 0


def test_waypoints_match_hand_transform(dataset_dir):
    ds = NavDataset(dataset_dir)
    trajs = ds.labeled("train_a")
    index = WaypointIndex(trajs, horizon=20)
    i = 5
    ti, t = index.entries[i]
    traj = trajs[int(ti)]
    wp, mask = index.waypoints(i)
    j = 3
    expected = to_robot_frame(traj.position[t], traj.yaw[t], traj.position[t + j + 1][None], traj.yaw[t + j + 1][None])[0]
    np.testing.assert_allclose(wp[j], expected, atol=1e-12)
    np.testing.assert_allclose(goal_pose_in_robot_frame(traj, int(t), int(t) + j + 1), expected, atol=1e-12)
    rng = np.random.default_rng(0)
    cf, cf_mask = index.counterfactuals(rng, int(ti), 12)
    assert cf.shape == (12, 20, 3) and cf_mask.shape == (12, 20)
    # every counterfactual is a real sequence of another trajectory
    for seq in cf:
        matches = [k for k in range(len(index)) if index.entries[k, 0] != ti and np.allclose(index.waypoints(k)[0], seq)]
        assert matches


def test_eval_samples_fixed_and_round_trip(dataset_dir, tmp_path, capsys):
    ds = NavDataset(dataset_dir)
    trajs = ds.labeled("train_a")  # test split is tiny for 10 trajectories
    a = make_eval_samples(trajs, horizon=30, stride=4, gap_min=3, gap_max=15, seed=1)
    b = make_eval_samples(trajs, horizon=30, stride=4, gap_min=3, gap_max=15, seed=1)
    assert a == b and make_eval_samples(trajs, 30, 4, 3, 15, seed=2) != a
    # eval wm draws its list from the user's gaps and the run's horizon: gaps beyond it are a project error
    with pytest.raises(ConfigError, match=r"`gap_min`/`gap_max` must satisfy 1 ≤ gap_min ≤ gap_max ≤ horizon \(30\). Got 3, 40"):
        make_eval_samples(trajs, horizon=30, stride=4, gap_min=3, gap_max=40, seed=1)
    for s in a:
        assert 3 <= s.gap <= 15 and s.goal < len(trajs.by_name(s.traj))
        assert len(s.distractors) == 4 and all(d[0] != s.traj for d in s.distractors)
        assert s.shuffled_goal != a.index(s)
    assert sorted(s.shuffled_goal for s in a) == list(range(len(a)))
    write_eval_samples(tmp_path / "s.json", a, {"seed": 1})
    back, meta = read_eval_samples(tmp_path / "s.json")
    assert back == a and meta == {"seed": 1}
    (tmp_path / "bad.json").write_text('{"samples": [{"traj": "x"}]}')
    with pytest.raises(ValueError, match="bad.json: not a valid sample list"):
        read_eval_samples(tmp_path / "bad.json")
    out = tmp_path / "cli.json"
    assert main(["data", "samples", "--dataset", str(dataset_dir), "--split", "train_a", "--horizon", "30",
                 "--stride", "4", "--gap-min", "3", "--gap-max", "15", "--seed", "1", "--out", str(out)]) == 0
    assert read_eval_samples(out)[0] == a
    with pytest.raises(ConfigError, match="gap_min ≤ gap_max ≤ horizon"):
        EvalSamplesConfig(dataset="x", gap_min=10, gap_max=5)


def test_image_crop_and_resize(tmp_path):
    from PIL import Image

    img = np.zeros((120, 200, 3), dtype=np.uint8)
    img[:, :20] = 255  # white bars at both sides that a 4:3 centre crop removes
    img[:, -20:] = 255
    Image.fromarray(img).save(tmp_path / "a.png")
    out = load_image(tmp_path / "a.png", ImageConfig(size=(40, 30), crop_aspect=4 / 3))
    assert out.shape == (30, 40, 3) and out.max() == 0
    assert load_image(tmp_path / "a.png", ImageConfig(size=(40, 30))).max() == 255
    (tmp_path / "bad.jpg").write_bytes(b"nope")
    with pytest.raises(ValueError, match="bad.jpg: unreadable image"):
        load_image(tmp_path / "bad.jpg", ImageConfig())


def test_frame_cache_serves_decoded_frames_within_its_budget(tmp_path):
    import os

    from PIL import Image

    from lwmnav.data.loader import FrameCache, decode_frame, to_tensor

    rng = np.random.default_rng(0)
    for name in "abc":
        Image.fromarray(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)).save(tmp_path / f"{name}.png")
    cfg = ImageConfig(size=(8, 8))
    cache = FrameCache(max_bytes=2 * 8 * 8 * 3)  # room for two frames
    first = [cache.get(tmp_path / f"{n}.png", cfg) for n in "abc"]
    again = [cache.get(tmp_path / f"{n}.png", cfg) for n in "abc"]
    assert (cache.misses, cache.hits, cache.bytes) == (4, 2, 2 * 192)  # c did not fit: decoded both times
    assert again[0] is first[0] and again[2] is not first[2]
    for n, frame in zip("abc", again):
        np.testing.assert_array_equal(frame, decode_frame(tmp_path / f"{n}.png", cfg))
    with pytest.raises(ValueError, match="read-only"):
        again[0][0, 0, 0] = 1  # a cached frame cannot be changed under other readers
    to_tensor(again[0], cfg).add_(1.0)  # tensors made from it are copies
    np.testing.assert_array_equal(cache.get(tmp_path / "a.png", cfg), decode_frame(tmp_path / "a.png", cfg))
    # another size is another entry; a rewritten file is decoded afresh
    assert cache.get(tmp_path / "a.png", ImageConfig(size=(4, 4))).shape == (4, 4, 3)
    Image.fromarray(np.zeros((16, 16, 3), dtype=np.uint8)).save(tmp_path / "a.png")
    os.utime(tmp_path / "a.png", ns=(1, 1))
    assert cache.get(tmp_path / "a.png", cfg).max() == 0
    off = FrameCache(max_bytes=0)
    off.get(tmp_path / "b.png", cfg)
    assert (off.hits, off.misses, off.bytes) == (0, 0, 0)
    with pytest.raises(ValueError, match="missing.png: unreadable image"):
        cache.get(tmp_path / "missing.png", cfg)


def test_frame_cache_budget_from_environment(monkeypatch):
    from lwmnav.data.loader import cache_budget_bytes

    monkeypatch.setenv("LWMNAV_FRAME_CACHE_MB", "1.5")
    assert cache_budget_bytes() == int(1.5 * 2**20)
    monkeypatch.setenv("LWMNAV_FRAME_CACHE_MB", "lots")
    with pytest.raises(ValueError, match="LWMNAV_FRAME_CACHE_MB must be a number of megabytes"):
        cache_budget_bytes()


def test_world_model_samples_and_loader_determinism(dataset_dir):
    ds = NavDataset(dataset_dir)
    samples = WorldModelSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), horizon=20, counterfactuals=5, goals_per_obs=3, seed=0)
    item = samples[0]
    assert item["obs"].shape == (3, 32, 32) and item["goal"].shape == (3, 3, 32, 32)
    assert item["waypoints"].shape == (6, 20, 3) and item["mask"].shape == (6, 20)
    valid = int(item["mask"][0].sum())
    assert ((item["goal_step"] >= 1) & (item["goal_step"] <= valid)).all()
    # the goal image is the frame at t + g of the observation's trajectory
    ti, t = samples.index.entries[0]
    traj = samples.index.trajectories[int(ti)]
    g = int(item["goal_step"][0])

    expected = load_tensor(traj.image_path(int(t) + g), samples.image)
    torch.testing.assert_close(item["goal"][0], expected)

    def batches(workers):
        # as the trainer loads: (epoch, index) keys from its sampler, any number of workers
        loader = torch.utils.data.DataLoader(samples, batch_size=4, sampler=EpochSampler(len(samples), 11, 0, 1), num_workers=workers,
                                             multiprocessing_context=loader_start_method() if workers else None)
        return [b["waypoints"] for _, b in zip(range(3), loader)]

    serial, parallel = batches(0), batches(2)
    for x, y in zip(serial, parallel):
        torch.testing.assert_close(x, y)
    samples.set_epoch(1)
    assert not torch.equal(samples[0]["goal_step"], item["goal_step"]) or not torch.equal(samples[0]["waypoints"], item["waypoints"])


def test_mirrored_samples_are_exact_mirrors_with_unchanged_labels(dataset_dir):
    from lwmnav.models.world_model import goal_distances
    from lwmnav.data.samples import PosePairs

    ds = NavDataset(dataset_dir)
    kw = dict(horizon=12, counterfactuals=4, goals_per_obs=2, seed=3)
    plain = WorldModelSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), **kw)
    always = WorldModelSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), mirror=1.0, **kw)
    half = WorldModelSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), mirror=0.5, **kw)
    mirrored = 0
    for i in range(0, len(plain), 7):
        a, b, c = plain[i], always[i], half[i]
        assert torch.equal(a["goal_step"], b["goal_step"]) and torch.equal(a["mask"], b["mask"])
        torch.testing.assert_close(b["obs"], a["obs"].flip(-1))
        torch.testing.assert_close(b["goal"], a["goal"].flip(-1))
        torch.testing.assert_close(b["waypoints"][..., 0], a["waypoints"][..., 0])
        torch.testing.assert_close(b["waypoints"][..., 1:], -a["waypoints"][..., 1:])
        # the labels (distance of every step of every sequence to the goal pose) do not change
        for item in (a, b):
            goal = item["waypoints"][0, item["goal_step"] - 1]  # [G, 3]
            item["d"] = goal_distances(item["waypoints"][None].expand(2, -1, -1, -1), goal[:, :2], 0.5, goal[:, 2])
        torch.testing.assert_close(a["d"], b["d"])
        # mirror 0.5 draws after every other draw: each item is the plain one or its mirror
        flipped = torch.equal(c["waypoints"], b["waypoints"])
        assert flipped or torch.equal(c["waypoints"], a["waypoints"])
        mirrored += flipped
    count = len(range(0, len(plain), 7))
    assert 0 < mirrored < count

    pairs = PosePairs(ds.labeled("train_a"), ImageConfig(size=(32, 32)), 1, 6, 1, seed=0)
    pairs_m = PosePairs(ds.labeled("train_a"), ImageConfig(size=(32, 32)), 1, 6, 1, seed=0, mirror=1.0)
    p, q = pairs[5], pairs_m[5]
    torch.testing.assert_close(q["image"], p["image"].flip(-1))
    torch.testing.assert_close(q["view"], p["view"].flip(-1))
    torch.testing.assert_close(q["pose"], p["pose"] * torch.tensor([1.0, -1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="probability"):
        WorldModelSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), mirror=1.5)
    from lwmnav.train.wm import WMDataConfig

    with pytest.raises(ConfigError, match="data.mirror"):
        WMDataConfig(mirror=-0.1)


def test_mirrored_action_samples(dataset_dir):
    from lwmnav.data.samples import ActionSamples

    ds = NavDataset(dataset_dir)
    plain = ActionSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), gap_min=1, gap_max=8, horizon=6, seed=1)
    always = ActionSamples(ds.labeled("train_a"), ImageConfig(size=(32, 32)), gap_min=1, gap_max=8, horizon=6, seed=1, mirror=1.0)
    for i in (0, 9, 20):
        a, b = plain[i], always[i]
        assert int(a["gap"]) == int(b["gap"]) and torch.equal(a["mask"], b["mask"])
        torch.testing.assert_close(b["obs"], a["obs"].flip(-1))
        torch.testing.assert_close(b["waypoints"], a["waypoints"] * torch.tensor([1.0, -1.0, -1.0]))
        torch.testing.assert_close(b["increments"], a["increments"] * torch.tensor([1.0, -1.0]))


def test_reversed_pose_pairs_swap_the_frames_and_invert_the_pose(dataset_dir):
    """data.reverse: the pair read backwards, the goal's pose the inverse of the forward pair's
    (composing the two gives the identity); reverse 0 leaves the pairs as they were."""
    from lwmnav.data.samples import PosePairs

    half_a = NavDataset(dataset_dir).labeled("train_a")
    image = ImageConfig(size=(32, 32))
    plain = PosePairs(half_a, image, 1, 6, 1, seed=0)
    again = PosePairs(half_a, image, 1, 6, 1, seed=0, reverse=0.0)
    backwards = PosePairs(half_a, image, 1, 6, 1, seed=0, reverse=1.0)
    half = PosePairs(half_a, image, 1, 6, 1, seed=0, reverse=0.5)
    flipped = 0
    for k in range(0, len(plain), 5):
        a, b = plain[k], backwards[k]
        assert all(torch.equal(a[key], again[k][key]) for key in a)
        torch.testing.assert_close(b["image"], a["view"])
        torch.testing.assert_close(b["view"], a["image"])
        # forward (x, y, θ) then backward: back where it started
        x, y, c, s = (float(v) for v in a["pose"])
        bx, by, bc, bs = (float(v) for v in b["pose"])
        theta = np.arctan2(s, c)
        assert abs(np.arctan2(bs, bc) + theta) < 1e-4 or abs(abs(np.arctan2(bs, bc) + theta) - 2 * np.pi) < 1e-4
        assert abs(x + bx * np.cos(theta) - by * np.sin(theta)) < 1e-4 and abs(y + bx * np.sin(theta) + by * np.cos(theta)) < 1e-4
        if x > 0.3:  # a forward pair's goal ahead is behind the later frame
            assert bx < 0
        flipped += torch.equal(half[k]["image"], a["view"]) and not torch.equal(a["view"], a["image"])
    assert 0 < flipped < len(range(0, len(plain), 5))
    with pytest.raises(ConfigError, match="reversed pairs"):
        PosePairs(half_a, image, 1, 6, 1, seed=0, reverse=1.5)
