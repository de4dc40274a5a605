"""GNM layout, manifest, resampling and `lwmnav data check`."""

import pickle

import numpy as np
import pytest
from PIL import Image

from lwmnav.cli import main
from lwmnav.data.dataset import NavDataset
from lwmnav.data.synthetic import render_frame, write_synthetic_dataset
from lwmnav.data.check import check_dataset
from lwmnav.data.trajectory import (
    DataError,
    DatasetManifest,
    keyframe_indices,
    read_manifest,
    read_trajectory,
    resample_dataset,
    write_manifest,
    write_trajectory,
)


def frames(n, size=(16, 12), seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, size=(size[1], size[0], 3), dtype=np.uint8) for _ in range(n)]


def test_round_trip_gnm_layout(tmp_path):
    position = np.cumsum(np.full((5, 2), 0.2), axis=0)
    yaw = np.linspace(-3.0, 3.0, 5)
    imgs = [render_frame(x, y, a, (16, 12)) for (x, y), a in zip(position, yaw)]
    write_trajectory(tmp_path / "t0", imgs, position, yaw)
    assert sorted(p.name for p in (tmp_path / "t0").iterdir()) == ["0.jpg", "1.jpg", "2.jpg", "3.jpg", "4.jpg", "traj_data.pkl"]
    with open(tmp_path / "t0" / "traj_data.pkl", "rb") as fh:
        raw = pickle.load(fh)
    assert set(raw) == {"position", "yaw"} and raw["position"].shape == (5, 2)
    traj = read_trajectory(tmp_path / "t0")
    np.testing.assert_allclose(traj.position, position)
    np.testing.assert_allclose(traj.yaw, yaw)
    back = np.asarray(Image.open(traj.image_path(2)))
    assert back.shape == (12, 16, 3)
    assert np.abs(back.astype(int) - imgs[2].astype(int)).mean() < 8
    m = DatasetManifest(name="d", source="test", metric_waypoint_spacing=0.2, image_size=(16, 12), camera={"fov_deg": 60})
    write_manifest(tmp_path, m)
    assert read_manifest(tmp_path) == m


def test_writer_is_atomic_and_keeps_old_data(tmp_path):
    position = np.zeros((3, 2))
    write_trajectory(tmp_path / "t", frames(3), position, np.zeros(3))
    with pytest.raises(DataError, match="2 images for 3 poses"):
        write_trajectory(tmp_path / "t", frames(2), position + 1, np.zeros(3))
    np.testing.assert_allclose(read_trajectory(tmp_path / "t").position, 0.0)  # old copy intact
    assert [p.name for p in tmp_path.iterdir()] == ["t"]  # no temp folder left behind


def test_nomad_layout_loads_without_manifest(tmp_path):
    """A dataset prepared for NoMaD: trajectory folders + data_splits/<name>/{train,test}/traj_names.txt."""
    data = tmp_path / "recon"
    names = [f"jackal_2019-08-02-16-23-30_0_r{i:02d}" for i in range(6)]
    for i, name in enumerate(names):
        pos = np.stack([np.arange(10) * 0.25, np.full(10, float(i))], axis=1)
        with (data / name).mkdir(parents=True) or open(data / name / "traj_data.pkl", "wb") as fh:
            pickle.dump({"position": pos, "yaw": np.zeros(10)}, fh)
        for k, img in enumerate(frames(10, size=(160, 120), seed=i)):
            Image.fromarray(img).save(data / name / f"{k}.jpg")
    split = data / "data_splits" / "recon"
    (split / "train").mkdir(parents=True)
    (split / "test").mkdir(parents=True)
    (split / "train" / "traj_names.txt").write_text("\n".join(names[:4]) + "\n")
    (split / "test" / "traj_names.txt").write_text("\n".join(names[4:]) + "\n")
    ds = NavDataset(data)
    assert ds.manifest.source == "gnm"
    assert ds.manifest.image_size == (160, 120)
    assert ds.manifest.metric_waypoint_spacing == pytest.approx(0.25)
    assert ds.splits.test == names[4:]
    assert sorted(ds.splits.train_a + ds.splits.train_b) == names[:4]
    assert len(ds.splits.train_a) == 2 and len(ds.splits.train_b) == 2
    assert check_dataset(data).errors == []


def _write_raw(d, position, yaw, n_images=None, pkl=None):
    d.mkdir(parents=True)
    if pkl is not None:
        (d / "traj_data.pkl").write_bytes(pkl)
    else:
        with open(d / "traj_data.pkl", "wb") as fh:
            pickle.dump({"position": position, "yaw": yaw}, fh)
    n = len(position) if n_images is None else n_images
    for k, img in enumerate(frames(n)):
        Image.fromarray(img).save(d / f"{k}.jpg")


BAD_CASES = {
    "missing_pkl": (None, "traj_data.pkl: missing"),
    "unpicklable": ("garbage", "cannot be unpickled"),
    "wrong_keys": ("keys", "missing key 'yaw'"),
    "shape_mismatch": ("shape", "'position' has 4 rows but 'yaw' has 3"),
    "nan_pose": ("nan", "'position' has a non-finite value (NaN/inf) at keyframe 2"),
    "inf_yaw": ("inf", "'yaw' has a non-finite value (NaN/inf) at keyframe 1"),
    "jump": ("jump", "'position' jumps 50.20 m between keyframes 1 and 2"),
    "empty": ("empty", "empty trajectory"),
    "missing_image": ("noimg", "3.jpg: missing image (traj_data.pkl has 4 keyframes)"),
    "corrupt_image": ("corrupt", "2.jpg: unreadable image"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_check_reports_each_problem_precisely(tmp_path, case, capsys):
    kind, expected = BAD_CASES[case]
    root = tmp_path / "ds"
    good = np.stack([np.arange(4) * 0.2, np.zeros(4)], axis=1)
    _write_raw(root / "good", good, np.zeros(4))
    bad = root / "bad"
    if kind is None:
        _write_raw(bad, good, np.zeros(4))
        (bad / "traj_data.pkl").unlink()
    elif kind == "garbage":
        _write_raw(bad, good, np.zeros(4), pkl=b"not a pickle")
    elif kind == "keys":
        _write_raw(bad, good, np.zeros(4), pkl=pickle.dumps({"position": good}))
    elif kind == "shape":
        _write_raw(bad, good, np.zeros(3))
    elif kind == "nan":
        p = good.copy(); p[2, 1] = np.nan
        _write_raw(bad, p, np.zeros(4))
    elif kind == "inf":
        y = np.zeros(4); y[1] = np.inf
        _write_raw(bad, good, y)
    elif kind == "jump":
        p = good.copy(); p[2:, 0] += 50.0
        _write_raw(bad, p, np.zeros(4))
    elif kind == "empty":
        _write_raw(bad, np.zeros((0, 2)), np.zeros(0))
    elif kind == "noimg":
        _write_raw(bad, good, np.zeros(4), n_images=3)
    elif kind == "corrupt":
        _write_raw(bad, good, np.zeros(4))
        (bad / "2.jpg").write_bytes(b"\xff\xd8 truncated")
    report = check_dataset(root)
    messages = [str(p) for p in report.errors]
    assert any(expected in m and "/bad" in m for m in messages), messages
    assert not any("/good" in m for m in messages)
    assert main(["data", "check", str(root)]) == 1
    out = capsys.readouterr().out
    assert expected in out and "trajectories" in out


def test_check_passes_and_summarises_a_good_dataset(tmp_path, capsys):
    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=3, length=20)
    assert main(["data", "check", str(root)]) == 0
    out = capsys.readouterr().out
    assert "trajectories 3" in out
    assert "median 0.200 m" in out
    assert "0 error(s)" in out


def test_bad_manifest_is_named(tmp_path):
    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=2, length=5)
    (root / "lwmnav_dataset.yaml").write_text("name: x\nsource: y\nmetric_waypoint_spacing: -1\nimage_size: [64, 64]\n")
    with pytest.raises(DataError, match=r"lwmnav_dataset.yaml: `metric_waypoint_spacing` must be a positive"):
        read_manifest(root)
    (root / "lwmnav_dataset.yaml").write_text("name: x\nsource: y\nimage_size: [64, 64]\n")
    with pytest.raises(DataError, match="missing field `metric_waypoint_spacing`"):
        read_manifest(root)


def test_keyframe_resampling_spacing(tmp_path):
    # 5 cm raw steps along a curve, with a stop (repeated samples) in the middle
    s = np.concatenate([np.arange(0, 6, 0.05), np.full(20, 6.0), np.arange(6, 12, 0.05)])
    raw = np.stack([np.cos(s / 4) * 4, np.sin(s / 4) * 4], axis=1)
    keep = keyframe_indices(raw, 0.2)
    steps = np.linalg.norm(np.diff(raw[keep], axis=0), axis=1)
    # chord of a 0.2 m arc on a 4 m radius, up to one raw step of overshoot
    assert steps.min() >= 0.199 and steps.max() <= 0.25 + 1e-9
    # definition: each keyframe is the first raw sample after >= 0.2 m of travel since the last
    travel = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(raw, axis=0), axis=1))])
    for a, b in zip(keep[:-1], keep[1:]):
        assert travel[b] - travel[a] >= 0.2 - 1e-9
        assert travel[b - 1] - travel[a] < 0.2 - 1e-9
    assert travel[-1] - travel[keep[-1]] < 0.2
    line = np.stack([np.arange(0, 4.001, 0.05), np.zeros(81)], axis=1)
    np.testing.assert_allclose(np.diff(line[keyframe_indices(line, 0.2)][:, 0]), 0.2, atol=1e-9)
    # the stop adds no keyframes
    assert len(keyframe_indices(np.zeros((50, 2)), 0.2)) == 1

    src = tmp_path / "raw"
    write_trajectory(src / "a", frames(len(raw)), raw, np.zeros(len(raw)))
    stats = resample_dataset(src, tmp_path / "out", 0.2, progress=False)
    assert stats["keyframes_after"] == len(keep)
    out = read_trajectory(tmp_path / "out" / "a")
    np.testing.assert_allclose(out.position, raw[keep])
    assert (tmp_path / "out" / "a" / f"{len(keep) - 1}.jpg").read_bytes() == (src / "a" / f"{keep[-1]}.jpg").read_bytes()
    assert read_manifest(tmp_path / "out").keyframe_spacing_m == 0.2
    assert resample_dataset(src, tmp_path / "out", 0.2, progress=False)["skipped"] == 1
