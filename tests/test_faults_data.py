"""Fault injection on the data side (issue #22 items 1, 6, 8–13, 18; issue #21's collision flag).

Every test builds a tiny dataset or file of its own, breaks it the way a user's data can be
broken, and asserts what the user is told and that nothing unsafe or wrong happened.
"""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from lwmnav.cli import main
from lwmnav.data.check import check_dataset
from lwmnav.data.trajectory import DataError, read_trajectory, write_trajectory


def frames(n, size=(16, 12), seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, size=(size[1], size[0], 3), dtype=np.uint8) for _ in range(n)]


def straight(n, spacing=0.2):
    position = np.stack([spacing * np.arange(n), np.zeros(n)], axis=1)
    return position, np.zeros(n)


# ---------------------------------------------------------------------------------------
# Item 1: a crafted traj_data.pkl must not run code


class Payload:
    """Unpickling this calls os.system, which creates the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def write_malicious(traj_dir, marker):
    position, yaw = straight(3)
    write_trajectory(traj_dir, frames(3), position, yaw)
    with open(traj_dir / "traj_data.pkl", "wb") as fh:
        pickle.dump({"position": position, "yaw": yaw, "note": Payload(marker)}, fh)


def test_malicious_pickle_is_refused_and_its_payload_does_not_run(tmp_path, capsys):
    marker = tmp_path / "pwned"
    write_malicious(tmp_path / "ds" / "t0", marker)
    position, yaw = straight(4)
    write_trajectory(tmp_path / "ds" / "t1", frames(4), position, yaw)
    with pytest.raises(DataError, match=r"t0/traj_data\.pkl: refused to unpickle the global `(posix|os|nt)\.system`"):
        read_trajectory(tmp_path / "ds" / "t0")
    assert not marker.exists()

    assert main(["data", "check", str(tmp_path / "ds")]) == 1
    out = capsys.readouterr().out
    assert "[error]" in out and "t0/traj_data.pkl" in out and "refused to unpickle the global" in out
    assert not marker.exists()


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_numpy_pickles_of_every_protocol_still_load(tmp_path, protocol):
    position = np.cumsum(np.full((4, 2), 0.25), axis=0)
    traj_dir = tmp_path / "t"
    write_trajectory(traj_dir, frames(4), position, np.zeros(4))
    # GNM converters store yaw as arrays or lists of numpy scalars, sometimes [T, 3] positions.
    data = {"position": np.concatenate([position, np.ones((4, 1))], axis=1), "yaw": [np.float64(v) for v in (0.1, 0.2, 0.3, 0.4)]}
    (traj_dir / "traj_data.pkl").write_bytes(pickle.dumps(data, protocol=protocol))
    traj = read_trajectory(traj_dir)
    np.testing.assert_array_equal(traj.position, position)
    np.testing.assert_array_equal(traj.yaw, [0.1, 0.2, 0.3, 0.4])


def test_numpy_1x_module_paths_load(tmp_path):
    """numpy 1.x writes numpy.core.multiarray where 2.x writes numpy._core.multiarray."""
    import warnings

    position, yaw = straight(3)
    traj_dir = tmp_path / "t"
    write_trajectory(traj_dir, frames(3), position, yaw)
    raw = pickle.dumps({"position": position, "yaw": np.float64(0.5) + yaw}, protocol=2)
    if b"numpy._core.multiarray" in raw:
        raw = raw.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    assert b"numpy.core.multiarray" in raw
    (traj_dir / "traj_data.pkl").write_bytes(raw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy 2 warns when numpy.core is touched: it must not be
        traj = read_trajectory(traj_dir)
    np.testing.assert_array_equal(traj.yaw, [0.5, 0.5, 0.5])


def test_every_torch_load_is_weights_only():
    import ast
    from pathlib import Path

    import lwmnav

    calls = []
    for path in Path(lwmnav.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "load":
                base = node.func.value
                if isinstance(base, ast.Name) and base.id in ("torch", "pickle"):
                    kw = {k.arg: k.value for k in node.keywords}
                    calls.append((path.name, base.id, getattr(kw.get("weights_only"), "value", None)))
    assert calls, "expected torch.load calls in lwmnav"
    assert all(mod == "torch" and weights_only is True for _, mod, weights_only in calls), calls


# ---------------------------------------------------------------------------------------
# Issue #21: the optional `collision` flag per keyframe


def test_collision_round_trip_and_files_without_it_load_unchanged(tmp_path):
    position, yaw = straight(5)
    write_trajectory(tmp_path / "plain", frames(5), position, yaw)
    with open(tmp_path / "plain" / "traj_data.pkl", "rb") as fh:
        assert set(pickle.load(fh)) == {"position", "yaw"}  # no key unless given: GNM readers see their format
    assert read_trajectory(tmp_path / "plain").collision is None

    flags = np.array([0, 0, 1, 1, 0])
    write_trajectory(tmp_path / "bump", frames(5), position, yaw, collision=flags)
    traj = read_trajectory(tmp_path / "bump")
    assert traj.collision.dtype == bool and traj.collision.tolist() == [False, False, True, True, False]
    report = check_dataset(tmp_path)
    assert not report.errors and (report.collision_trajectories, report.contact_keyframes) == (1, 2)
    assert "collision    field in 1 of 2 trajectories, 2 contact keyframe(s)" in report.summary()


@pytest.mark.parametrize(
    "value, message",
    [
        (np.zeros(4, dtype=bool), r"'collision' must have shape \[T\] = \[5\].*got \[4\]"),
        (np.array([0, 1, 2, 0, 0]), r"'collision' must hold booleans or 0/1 values; keyframe 2 has"),
        (np.array(["a"] * 5), r"'collision' must hold booleans or 0/1 values, got dtype <U1"),
    ],
)
def test_bad_collision_field_names_the_file_and_field(tmp_path, value, message):
    position, yaw = straight(5)
    write_trajectory(tmp_path / "t", frames(5), position, yaw)
    with open(tmp_path / "t" / "traj_data.pkl", "wb") as fh:
        pickle.dump({"position": position, "yaw": yaw, "collision": value}, fh)
    with pytest.raises(DataError, match=r"t/traj_data\.pkl: " + message):
        read_trajectory(tmp_path / "t")
    report = check_dataset(tmp_path)
    assert any("traj_data.pkl" in p.path and "'collision'" in p.message for p in report.errors)


def test_resample_keeps_contact_between_kept_keyframes(tmp_path):
    from lwmnav.data.trajectory import resample_dataset

    position, yaw = straight(9, spacing=0.1)  # keyframes every 0.2 m: raw 0, 2, 4, 6, 8
    contact = np.zeros(9, dtype=bool)
    contact[[3, 7]] = True  # between kept keyframes: carried by the next one (4 and 8)
    write_trajectory(tmp_path / "src" / "t", frames(9), position, yaw, collision=contact)
    write_trajectory(tmp_path / "src" / "u", frames(9), position, yaw)
    resample_dataset(tmp_path / "src", tmp_path / "dst", 0.2, progress=False)
    assert read_trajectory(tmp_path / "dst" / "t").collision.tolist() == [False, False, True, False, True]
    assert read_trajectory(tmp_path / "dst" / "u").collision is None


def write_recon_file(path, n, collision: dict[str, np.ndarray], corrupt=()):
    import io

    import h5py
    from PIL import Image

    def jpeg(i):
        buf = io.BytesIO()
        Image.fromarray(np.full((12, 16, 3), 20 * i % 250, dtype=np.uint8)).save(buf, format="JPEG")
        return buf.getvalue()

    imgs = [b"\xff\xd8 broken" if i in corrupt else jpeg(i) for i in range(n)]
    with h5py.File(path, "w") as f:
        f["jackal/position"] = np.stack([0.1 * np.arange(n), np.zeros(n), np.zeros(n)], axis=1)
        f["jackal/yaw"] = np.zeros(n)
        f["images/rgb_left"] = np.array(imgs, dtype=f"S{max(map(len, imgs))}")
        for key, flags in collision.items():
            f[key] = flags


def test_recon_converter_carries_collision_fields(tmp_path):
    pytest.importorskip("h5py")
    from lwmnav.data.convert.recon import ReconConvertConfig, convert_recon

    raw = tmp_path / "raw"
    raw.mkdir()
    n = 10
    any_ = np.zeros(n, dtype=bool)
    any_[[2, 5]] = True  # step 5's frame is corrupt: its contact moves to step 6
    write_recon_file(raw / "a.hdf5", n, {"collision/any": any_, "collision/stuck": np.ones(n, dtype=bool)}, corrupt=(5,))
    physical, stuck = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    physical[1], stuck[8] = True, True
    write_recon_file(raw / "b.hdf5", n, {"collision/physical": physical, "collision/stuck": stuck})
    write_recon_file(raw / "c.hdf5", n, {})
    out = tmp_path / "out"
    s = convert_recon(ReconConvertConfig(input=str(raw), out=str(out), progress=False))
    assert s.failed == {} and s.contact_frames == 4 and "collision field written: 4 contact keyframe(s)" in s.text()
    a = read_trajectory(out / "a").collision
    assert a.tolist() == [i in (2, 6) for i in range(n) if i != 5]  # `any` wins over the parts
    assert np.flatnonzero(read_trajectory(out / "b").collision).tolist() == [1, 8]  # OR of the parts present
    assert read_trajectory(out / "c").collision is None
    report = check_dataset(out)
    assert (report.collision_trajectories, report.contact_keyframes) == (2, 4)

    write_recon_file(raw / "a.hdf5", n, {"collision/any": np.arange(n)})
    with pytest.raises(DataError, match=r"a\.hdf5: `collision/any`: 'collision' must hold booleans or 0/1 values"):
        convert_recon(ReconConvertConfig(input=str(raw / "a.hdf5"), out=str(tmp_path / "out2"), progress=False))


BAG_T0 = 1_700_000_000 * 10**9
FRAME_DT = 100_000_000  # 10 Hz frames and odometry


def write_contact_bag(path, n_frames, contacts_ns, state_type="std_msgs/msg/Bool", reverse=()):
    """A ROS 1 bag: odometry and frames at 10 Hz driving straight at 1 m/s (backwards at the
    frames in ``reverse``), and one contact message at each time of ``contacts_ns``
    (True) plus a False message after each (a release)."""
    import io

    from PIL import Image
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types

    def header(t):
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="odom")

    x = np.cumsum([0.0] + [(-0.1 if k in reverse else 0.1) for k in range(1, n_frames)])
    with Writer(path) as w:
        c_odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_img = w.add_connection("/cam/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
        c_bump = w.add_connection("/bumper", state_type, typestore=ts)
        events = [(BAG_T0 + k * FRAME_DT, "odom", k) for k in range(n_frames)]
        events += [(BAG_T0 + k * FRAME_DT + 1_000_000, "img", k) for k in range(n_frames)]
        events += [(BAG_T0 + c, "bump", 1) for c in contacts_ns] + [(BAG_T0 + c + 20_000_000, "bump", 0) for c in contacts_ns]
        for t, kind, k in sorted(events):
            if kind == "odom":
                pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x[k], y=0.0, z=0.0),
                                                   orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
                zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
                msg = T["nav_msgs/msg/Odometry"](
                    header=header(t), child_frame_id="base",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                                                                     covariance=np.zeros(36)))
                w.write(c_odom, t, ts.serialize_ros1(msg, "nav_msgs/msg/Odometry"))
            elif kind == "img":
                buf = io.BytesIO()
                Image.fromarray(np.full((12, 16, 3), 10 * k % 250, dtype=np.uint8)).save(buf, format="JPEG")
                msg = T["sensor_msgs/msg/CompressedImage"](header=header(t), format="jpeg", data=np.frombuffer(buf.getvalue(), np.uint8))
                w.write(c_img, t, ts.serialize_ros1(msg, "sensor_msgs/msg/CompressedImage"))
            elif state_type == "std_msgs/msg/Bool":
                w.write(c_bump, t, ts.serialize_ros1(T["std_msgs/msg/Bool"](data=bool(k)), state_type))
            else:
                w.write(c_bump, t, ts.serialize_ros1(T[state_type](header=header(t), data="hit" if k else ""), state_type))


def rosbag_config(src, out, **kw):
    from lwmnav.data.convert.rosbag import RosbagConvertConfig

    args = dict(input=str(src), out=str(out), image_topic=["/cam/compressed"], odom_topic=["/odom"], sample_rate=0.0,
                crop_aspect=0.0, image_size=None, min_frames=2, progress=False, collision_topic="/bumper")
    args.update(kw)
    return RosbagConvertConfig(**args)


def test_rosbag_collision_topic_flags_each_kept_frame(tmp_path):
    pytest.importorskip("rosbags")
    from lwmnav.data.convert.rosbag import convert_rosbags

    # Contacts 50 ms after frame 3 (→ frame 4) and 30 ms before frame 7 (→ frame 7).
    write_contact_bag(tmp_path / "run.bag", 12, [3 * FRAME_DT + 50_000_000, 7 * FRAME_DT - 30_000_000])
    out = tmp_path / "out"
    s = convert_rosbags(rosbag_config(tmp_path / "run.bag", out))
    assert s.failed == {} and s.contact_frames == 2
    assert np.flatnonzero(read_trajectory(out / "run_0").collision).tolist() == [4, 7]
    # Keyframes every 0.2 m keep frames 0, 2, 4, …: the contact at frame 7 moves to frame 8.
    out_kf = tmp_path / "out_kf"
    convert_rosbags(rosbag_config(tmp_path / "run.bag", out_kf, keyframe_spacing=0.2))
    assert read_trajectory(out_kf / "run_0").collision.tolist() == [False, False, True, False, True, False]
    # Without the topic: no field, as before.
    convert_rosbags(rosbag_config(tmp_path / "run.bag", tmp_path / "plain", collision_topic=""))
    assert read_trajectory(tmp_path / "plain" / "run_0").collision is None


def test_rosbag_collision_topic_errors_name_topic_and_type(tmp_path):
    pytest.importorskip("rosbags")
    from lwmnav.data.convert.rosbag import convert_rosbags

    write_contact_bag(tmp_path / "run.bag", 6, [FRAME_DT])
    with pytest.raises(DataError, match=r"run\.bag: collision topic /contact is not in the bag; the bag has: .*/bumper \(std_msgs/msg/Bool\)"):
        convert_rosbags(rosbag_config(tmp_path / "run.bag", tmp_path / "o1", collision_topic="/contact"))
    with pytest.raises(DataError, match=r"collision topic /cam/compressed carries sensor_msgs/msg/CompressedImage, which has no boolean"):
        convert_rosbags(rosbag_config(tmp_path / "run.bag", tmp_path / "o2", collision_topic="/cam/compressed"))


# ---------------------------------------------------------------------------------------
# Items 6 and 11: ACC without distractors; sample lists keyed by split and horizon


@pytest.fixture
def small_dataset(tmp_path):
    """Five straight-ish synthetic trajectories of 24 keyframes, test = one trajectory."""
    from lwmnav.data.dataset import NavDataset, Splits
    from lwmnav.data.synthetic import write_synthetic_dataset

    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=5, length=24, image_size=(16, 16), seed=3)
    ds = NavDataset(root)
    ds.splits = Splits(train_a=["traj_000", "traj_001"], train_b=["traj_003", "traj_004"], test=["traj_002"])
    ds.write_splits()
    return root


class ForwardScorer:
    """Scores a candidate step by how far forward it goes: deterministic, no images used."""

    def score(self, obs, goal, candidates):
        import torch

        c = candidates if candidates.dim() == 4 else candidates.expand(obs.shape[0], *candidates.shape)
        return c[..., 0].clone().to(torch.float32)


def score_samples(root, samples, split="test"):
    from lwmnav.actions import CandidateSet
    from lwmnav.data.dataset import NavDataset
    from lwmnav.data.loader import ImageConfig
    from lwmnav.eval.wm_metrics import evaluate_world_model

    horizon = 6
    x = np.linspace(0.2, 1.2, horizon)
    cand = CandidateSet(np.stack([np.stack([s * x, np.zeros(horizon), np.zeros(horizon)], axis=1) for s in (0.5, 1.0, 1.5)]))
    return evaluate_world_model(ForwardScorer(), cand, NavDataset(root), samples, ImageConfig(size=(16, 16)), split,
                                batch_size=4, progress=False)


def test_acc_is_absent_when_the_test_split_has_no_distractors(small_dataset, capsys):
    from lwmnav.data.dataset import NavDataset, make_eval_samples
    from lwmnav.eval.wm_metrics import markdown_table

    samples = make_eval_samples(NavDataset(small_dataset).poses_for_evaluation("test"), 6, 4, 2, 6, seed=0)
    assert samples and all(s.distractors == [] for s in samples)  # a single test trajectory: nothing to tell apart
    m = score_samples(small_dataset, samples)
    assert m["acc3"] is None and m["acc5"] is None and m["acc3_samples"] == m["acc5_samples"] == 0
    out = capsys.readouterr().out
    assert f"{len(samples)} of {len(samples)} sample(s) have fewer than 2 distractors and are left out of ACC3, so ACC3 is not reported" in out
    assert all(row["acc3"] is None for row in m["by_goal_bearing"])
    table = markdown_table(m, "run")
    assert "ACC3 — (chance 33.3 %), ACC5 — (chance 20 %)" in table
    assert np.isfinite(m["pe"]) and m["samples"] == len(samples)


def test_acc_counts_only_samples_with_their_full_candidate_set(small_dataset, capsys):
    from lwmnav.data.dataset import EvalSample

    samples = [
        EvalSample("traj_000", 0, 4, [("traj_001", 0), ("traj_001", 3), ("traj_001", 5), ("traj_001", 7)], 1),
        EvalSample("traj_000", 4, 8, [("traj_001", 2), ("traj_001", 9)], 2),  # ACC3 only
        EvalSample("traj_001", 0, 5, [], 0),  # neither
    ]
    m = score_samples(small_dataset, samples, split="train_a")
    assert (m["acc3_samples"], m["acc5_samples"]) == (2, 1)
    assert m["acc3"] in (0.0, 0.5, 1.0) and m["acc5"] in (0.0, 1.0)
    out = capsys.readouterr().out
    assert "1 of 3 sample(s) have fewer than 2 distractors and are left out of ACC3 (" in out
    assert "2 of 3 sample(s) have fewer than 4 distractors and are left out of ACC5 (" in out


def test_empty_bins_and_an_empty_sample_list(small_dataset, tmp_path):
    from lwmnav.data.dataset import read_eval_samples
    from lwmnav.eval.breakdowns import by_goal_bearing

    rows = by_goal_bearing(np.array([[1.0, 0.0, 0.0]]), {"pe": [0.3], "acc3": [float("nan")]})
    assert rows[0]["samples"] == 1 and rows[0]["pe"] == 0.3 and rows[0]["acc3"] is None
    assert all(r["samples"] == 0 and r["pe"] is None for r in rows[1:])
    (tmp_path / "empty.json").write_text('{"meta": {}, "samples": []}')
    with pytest.raises(DataError, match=r"empty\.json: the sample list has no samples"):
        read_eval_samples(tmp_path / "empty.json")


def test_sample_lists_are_keyed_by_split_and_horizon(small_dataset, capsys):
    from lwmnav.data.dataset import NavDataset, read_eval_samples
    from lwmnav.eval.wm_metrics import EvalWMConfig, standard_samples

    root = small_dataset
    ds = NavDataset(root)
    assert main(["data", "samples", "--dataset", str(root), "--horizon", "6", "--gap-min", "2", "--gap-max", "6", "--stride", "4"]) == 0
    assert (root / "eval_samples_test_h6.json").is_file() and not (root / "eval_samples.json").exists()
    written, meta = read_eval_samples(root / "eval_samples_test_h6.json")
    assert meta["split"] == "test" and meta["horizon"] == 6
    # eval reads the list `data samples` wrote ...
    cfg = EvalWMConfig(checkpoint="run", dataset=str(root), gap_min=2)
    samples, path = standard_samples(cfg, ds, 6)
    assert path == root / "eval_samples_test_h6.json" and samples == written
    # ... another split gets a list of its own, drawn from its trajectories ...
    samples_b, path_b = standard_samples(EvalWMConfig(checkpoint="run", dataset=str(root), split="train_b", gap_min=2), ds, 6)
    assert path_b == root / "eval_samples_train_b_h6.json"
    assert {s.traj for s in samples_b} == {"traj_003", "traj_004"}
    # ... a list of another split given by hand is refused by name, not a KeyError ...
    with pytest.raises(DataError, match=r"eval_samples_test_h6\.json: the sample list was drawn from split 'test' and cannot score split 'train_b'"):
        standard_samples(EvalWMConfig(checkpoint="run", dataset=str(root), split="train_b", samples=str(path)), ds, 6)
    # ... and the test list under its older name is still read.
    (root / "eval_samples_test_h6.json").rename(root / "eval_samples_h6.json")
    samples_old, path_old = standard_samples(cfg, ds, 6)
    assert path_old == root / "eval_samples_h6.json" and samples_old == written


# ---------------------------------------------------------------------------------------
# Items 8, 9, 10: data check reports every problem; small splits; the k-means error


def write_manifest_for(root, spacing=0.2, size=(16, 12)):
    from lwmnav.data.trajectory import DatasetManifest, write_manifest

    write_manifest(root, DatasetManifest(name=root.name, source="test", metric_waypoint_spacing=spacing, image_size=size))


def problems_of(report, severity=None):
    return [str(p) for p in report.problems if severity is None or p.severity == severity]


def test_a_pose_error_does_not_hide_image_problems(tmp_path):
    root = tmp_path / "ds"
    position, yaw = straight(5)
    write_trajectory(root / "good", frames(5), position, yaw)
    write_trajectory(root / "bad", frames(5), position, yaw)
    (root / "bad" / "traj_data.pkl").write_bytes(b"not a pickle")
    (root / "bad" / "2.jpg").unlink()
    (root / "bad" / "3.jpg").write_bytes(b"\xff\xd8 truncated")
    errors = problems_of(check_dataset(root), "error")
    assert any("bad/traj_data.pkl: cannot be unpickled" in e for e in errors)
    assert any("bad/2.jpg: missing image (images 0 … 4 are numbered)" in e for e in errors)
    assert any("bad/3.jpg: unreadable image" in e for e in errors)
    assert not any("/good" in e for e in errors)


def test_image_modes_and_sizes_are_reported(tmp_path):
    from PIL import Image

    root = tmp_path / "ds"
    position, yaw = straight(4)
    for name in ("rgb", "gray", "cmyk", "rgba", "mixed", "big"):
        write_trajectory(root / name, frames(4), position, yaw)
    Image.fromarray(frames(1)[0]).convert("L").save(root / "gray" / "1.jpg", format="JPEG")
    Image.fromarray(frames(1)[0]).convert("CMYK").save(root / "cmyk" / "0.jpg", format="JPEG")
    Image.fromarray(frames(1)[0]).convert("RGBA").save(root / "rgba" / "2.jpg", format="PNG")  # a PNG named .jpg
    Image.fromarray(frames(1, size=(20, 12))[0]).save(root / "mixed" / "3.jpg", format="JPEG")
    for k, img in enumerate(frames(4, size=(32, 24))):
        Image.fromarray(img).save(root / "big" / f"{k}.jpg", format="JPEG")
    write_manifest_for(root)
    report = check_dataset(root)
    assert not report.errors
    warnings = problems_of(report, "warning")
    assert any("gray/1.jpg: 1 of 4 frame(s) of gray are not RGB (grayscale" in w for w in warnings)
    assert any("cmyk/0.jpg: 1 of 4 frame(s) of cmyk are not RGB (CMYK" in w for w in warnings)
    assert any("rgba/2.jpg: 1 of 4 frame(s) of rgba are not RGB (RGBA: the alpha channel is dropped" in w for w in warnings)
    assert any("mixed: frames have 2 sizes: 16x12 (3), 20x12 (1)" in w for w in warnings)
    assert any("lwmnav_dataset.yaml: 1 trajectory(ies) have frames of 32x24 but `image_size` is 16x12, e.g. ['big']" in w
               for w in warnings)
    assert not any("/rgb/" in w or w.endswith("/rgb") for w in warnings)


def test_sizes_differing_across_trajectories_without_a_manifest(tmp_path):
    root = tmp_path / "ds"
    position, yaw = straight(4)
    write_trajectory(root / "a", frames(4), position, yaw)
    write_trajectory(root / "b", frames(4), position, yaw)
    write_trajectory(root / "c", frames(4, size=(24, 12)), position, yaw)
    warnings = problems_of(check_dataset(root), "warning")
    assert any("frames have several sizes across trajectories: 16x12 (2 trajectories, e.g. a), 24x12 (1 trajectories, e.g. c)" in w
               for w in warnings)


def test_keyframe_spacing_far_from_the_manifest_is_reported(tmp_path):
    root = tmp_path / "ds"
    position, yaw = straight(6, spacing=1.0)
    write_trajectory(root / "a", frames(6), position, yaw)
    write_trajectory(root / "b", frames(6), position + [0, 1], yaw)
    write_manifest_for(root, spacing=0.2)
    warnings = problems_of(check_dataset(root), "warning")
    assert any("lwmnav_dataset.yaml: the median keyframe step is 1.000 m but `metric_waypoint_spacing` is 0.2 m" in w
               and "lwmnav data resample --keyframe-spacing 0.2" in w for w in warnings)
    write_manifest_for(root, spacing=1.0)
    assert not any("median keyframe step" in w for w in problems_of(check_dataset(root)))


def test_too_small_to_train_is_reported_with_the_minimum(tmp_path, capsys):
    from lwmnav.data.synthetic import write_synthetic_dataset

    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=3, length=20, image_size=(16, 16))
    report = check_dataset(root)
    assert not report.errors
    warnings = problems_of(report, "warning")
    assert any("half A (train_a) has 1 trajectory(ies); training needs ≥ 2" in w for w in warnings)
    assert any("half A has too few keyframes for the k-means candidates (4 with a 16-keyframe future, 0 with a 63-keyframe "
               "future; each horizon H needs ≥ 64" in w for w in warnings)
    assert any("the test split has 1 trajectory: ACC3/ACC5" in w for w in warnings)
    assert report.training["full_horizon_keyframes"] == {16: 4, 63: 0} and report.training["train_a"] == 1
    assert "training     test 1, half A 1, half B 1 trajectories; half A: 4 with a full 16-keyframe future" in report.summary()
    # A dataset large enough has none of these warnings.
    big = write_synthetic_dataset(tmp_path / "big", num_trajectories=8, length=100, image_size=(16, 16))
    from lwmnav.cli import main as cli

    assert cli(["data", "split", "--dataset", str(big), "--test-fraction", "0.25"]) == 0
    assert "warning" not in capsys.readouterr().out
    assert not any("training needs" in w or "k-means" in w or "test split" in w for w in problems_of(check_dataset(big)))


def test_data_split_warns_when_a_split_is_too_small(tmp_path, capsys):
    from lwmnav.data.synthetic import write_synthetic_dataset

    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=3, length=20, image_size=(16, 16))
    assert main(["data", "split", "--dataset", str(root)]) == 0
    out = capsys.readouterr().out
    assert "test 1, half A 1, half B 1 trajectories" in out
    assert "warning: half A (train_a) has 1 trajectory(ies); training needs ≥ 2" in out
    assert "warning: the test split has 1 trajectory" in out and "it needs ≥ 2 test trajectories" in out
    other = write_synthetic_dataset(tmp_path / "ds0", num_trajectories=3, length=20, image_size=(16, 16))
    assert main(["data", "split", "--dataset", str(other), "--test-fraction", "0"]) == 0
    assert "warning: the test split is empty" in capsys.readouterr().out


def test_a_folder_of_frames_without_poses_is_refused_by_training_as_check_reports_it(tmp_path):
    from lwmnav.data.dataset import NavDataset

    root = tmp_path / "ds"
    position, yaw = straight(5)
    for name in ("a", "b", "c"):
        write_trajectory(root / name, frames(5), position, yaw)
    (root / "b" / "traj_data.pkl").unlink()
    (root / "notes").mkdir()  # no frames, no poses: not a trajectory, ignored by both
    (root / "notes" / "readme.txt").write_text("hello")
    assert any("b/traj_data.pkl: missing" in e for e in problems_of(check_dataset(root), "error"))
    with pytest.raises(DataError, match=r"ds/b/traj_data\.pkl: missing, though the folder holds frames; every trajectory folder "
                                        r"needs its traj_data\.pkl: restore it, or move the folder out of"):
        NavDataset(root)
    (root / "b" / "0.jpg").rename(tmp_path / "moved.jpg")
    for k in range(1, 5):
        (root / "b" / f"{k}.jpg").unlink()
    assert NavDataset(root).names == ["a", "c"]


def test_kmeans_error_names_what_is_counted_and_the_fix():
    from lwmnav.actions import CandidateSet

    with pytest.raises(DataError) as exc:
        CandidateSet.fit(np.zeros((54, 16, 3)))
    msg = str(exc.value)
    assert "k-means with 64 centres needs at least 64 samples (waypoint sequences of 16 steps: one per half-A keyframe with 16 " \
           "keyframes after it in its trajectory); got 54" in msg
    assert "more or longer trajectories" in msg and "shorter horizon (--model.horizon)" in msg and "fewer candidates" in msg


# ---------------------------------------------------------------------------------------
# Items 12 and 13: converting into a foreign folder; the rosbag converter's short segments


def test_convert_refuses_a_folder_holding_another_dataset(tmp_path):
    pytest.importorskip("h5py")
    from lwmnav.config import ConfigError
    from lwmnav.data.convert.recon import ReconConvertConfig, convert_recon
    from lwmnav.data.convert.rosbag import convert_rosbags
    from lwmnav.data.synthetic import write_synthetic_dataset
    from lwmnav.data.trajectory import read_manifest

    raw = tmp_path / "raw"
    raw.mkdir()
    write_recon_file(raw / "a.hdf5", 6, {})

    def recon(out, **kw):
        return convert_recon(ReconConvertConfig(input=str(raw), out=str(out), progress=False, **kw))

    other = write_synthetic_dataset(tmp_path / "other", num_trajectories=2, length=5, image_size=(16, 16))
    before = (other / "lwmnav_dataset.yaml").read_text()
    with pytest.raises(DataError, match=r"other: holds 3 file\(s\) or folder\(s\) that are not an earlier run of this conversion, "
                                        r"e\.g\. \['lwmnav_dataset\.yaml', 'traj_000', 'traj_001'\]; convert into a new or empty --out"):
        recon(other)
    assert (other / "lwmnav_dataset.yaml").read_text() == before and not (other / "a").exists()

    (tmp_path / "empty").mkdir()
    assert recon(tmp_path / "empty").trajectories == 1  # an empty folder is fine
    again = recon(tmp_path / "empty")  # so is an earlier run of the same conversion: it resumes
    assert (again.already_done, again.converted) == (1, 0)
    with pytest.raises(ConfigError, match=r"converted with other settings \(jpeg_quality: 95 then, 80 now\)"):
        recon(tmp_path / "empty", jpeg_quality=80)
    # A conversion made before the record existed is recognised by its manifest.
    (tmp_path / "empty" / ".lwmnav_conversion.json").unlink()
    assert recon(tmp_path / "empty").already_done == 1
    assert read_manifest(tmp_path / "empty").source == "recon"

    # Another converter's output is refused by name.
    pytest.importorskip("rosbags")
    write_contact_bag(tmp_path / "run.bag", 20, [])
    with pytest.raises(DataError, match=r"empty: holds a dataset converted by `lwmnav data convert recon`, not `lwmnav data convert rosbag`"):
        convert_rosbags(rosbag_config(tmp_path / "run.bag", tmp_path / "empty", collision_topic=""))


def test_a_failed_first_conversion_does_not_claim_the_folder_for_its_settings(tmp_path):
    pytest.importorskip("rosbags")
    from lwmnav.data.convert.rosbag import convert_rosbags

    write_contact_bag(tmp_path / "run.bag", 20, [])
    out = tmp_path / "out"
    with pytest.raises(DataError, match="none of the image topic"):
        convert_rosbags(rosbag_config(tmp_path / "run.bag", out, image_topic=["/wrong"], collision_topic=""))
    s = convert_rosbags(rosbag_config(tmp_path / "run.bag", out, collision_topic=""))  # corrected settings, same folder
    assert s.trajectories == 1


def test_rosbag_default_min_frames_drops_segments_training_cannot_use_and_reports_them(tmp_path):
    pytest.importorskip("rosbags")
    from lwmnav.data.convert.rosbag import RosbagConvertConfig, convert_rosbags
    from lwmnav.data.dataset import MIN_TRAINING_KEYFRAMES, PRESET_HORIZONS

    assert RosbagConvertConfig.__dataclass_fields__["min_frames"].default == MIN_TRAINING_KEYFRAMES == min(PRESET_HORIZONS) + 1 == 17
    # Reversing at frames 10 and 11 cuts the drive into frames 0…9 (10) and 11…29 (19).
    write_contact_bag(tmp_path / "run.bag", 30, [], reverse=(10, 11))
    cfg = rosbag_config(tmp_path / "run.bag", tmp_path / "out", collision_topic="")
    cfg.min_frames = RosbagConvertConfig.__dataclass_fields__["min_frames"].default
    s = convert_rosbags(cfg)
    assert (s.trajectories, s.frames, s.short_segments, s.short_dropped) == (1, 19, 1, 10)
    assert "dropped 1 sample(s) not moving forward, 10 in 1 segment(s) shorter than min_frames" in s.text()  # frame 10
    assert len(read_trajectory(tmp_path / "out" / "run_0")) == 19


# ---------------------------------------------------------------------------------------
# Item 18: outputs get the mode the umask gives, not mkstemp's 0600 / mkdtemp's 0700


@pytest.fixture
def umask_022():
    before = os.umask(0o022)
    yield
    os.umask(before)


def mode(path):
    return os.stat(path).st_mode & 0o777


def test_atomic_outputs_and_dataset_folders_get_the_umask_mode(tmp_path, umask_022):
    from lwmnav.actions import CandidateSet
    from lwmnav.data.synthetic import write_synthetic_dataset
    from lwmnav.io import atomic_path, atomic_write_json, atomic_write_text, current_umask

    assert current_umask() == 0o022
    atomic_write_text(tmp_path / "report.html", "<html></html>")
    atomic_write_json(tmp_path / "out" / "eval.json", {"pe": 1.0})
    CandidateSet(np.zeros((2, 3, 3))).save(tmp_path / "candidates.safetensors")
    with atomic_path(tmp_path / "figure.png") as tmp:
        tmp.write_bytes(b"png")  # what a figure writer does with the path it is given
    for name in ("report.html", "out/eval.json", "candidates.safetensors", "figure.png"):
        assert mode(tmp_path / name) == 0o644, name
    root = write_synthetic_dataset(tmp_path / "ds", num_trajectories=2, length=4, image_size=(8, 8))
    assert mode(root) == 0o755 and mode(root / "traj_000") == 0o755
    assert mode(root / "traj_000" / "traj_data.pkl") == 0o644 and mode(root / "traj_000" / "0.jpg") == 0o644
    assert mode(root / "lwmnav_dataset.yaml") == 0o644

    os.umask(0o077)  # a private umask is honoured too
    atomic_write_text(tmp_path / "private.txt", "x")
    write_trajectory(tmp_path / "ds" / "private_traj", frames(2), *straight(2))
    assert mode(tmp_path / "private.txt") == 0o600 and mode(tmp_path / "ds" / "private_traj") == 0o700


def test_checkpoint_folders_get_the_umask_mode(tmp_path, umask_022):
    from lwmnav.train.trainer import write_checkpoint

    write_checkpoint(tmp_path / "run", lambda folder: (folder / "state.json").write_text("{}"))
    ckpt = [p for p in (tmp_path / "run").iterdir() if not p.name.startswith(".")]
    assert len(ckpt) == 1 and mode(ckpt[0]) == 0o755 and mode(ckpt[0] / "state.json") == 0o644


def test_user_fixable_file_errors_are_lwmnav_errors(tmp_path, capsys):
    from lwmnav.actions import ActionTokenizer, CandidateSet
    from lwmnav.errors import LwmnavError

    (tmp_path / "c.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(LwmnavError, match=r"c\.safetensors: not a readable safetensors file"):
        CandidateSet.load(tmp_path / "c.safetensors")
    CandidateSet(np.zeros((2, 3, 3))).save(tmp_path / "c.safetensors")
    with pytest.raises(LwmnavError, match=r"c\.safetensors: holds a 'candidate_set', expected a 'action_tokenizer'"):
        ActionTokenizer.load(tmp_path / "c.safetensors")
    position, yaw = straight(4)
    write_trajectory(tmp_path / "ds" / "t", frames(4), position, yaw)
    assert main(["data", "resample", str(tmp_path / "ds"), str(tmp_path / "out"), "--keyframe-spacing", "0"]) == 2
    assert "`--keyframe-spacing` must be > 0 metres" in capsys.readouterr().err


def test_contact_value_reads_data_or_state_fields():
    from types import SimpleNamespace

    from lwmnav.data.convert.rosbag import contact_value

    assert contact_value(SimpleNamespace(data=True), "std_msgs/msg/Bool", "/b") is True
    assert contact_value(SimpleNamespace(bumper=1, state=1), "kobuki_msgs/msg/BumperEvent", "/b") is True  # PRESSED
    assert contact_value(SimpleNamespace(bumper=1, state=0), "kobuki_msgs/msg/BumperEvent", "/b") is False  # RELEASED
    with pytest.raises(DataError, match=r"collision topic /b carries geometry_msgs/msg/Point, which has no boolean `data` or `state`"):
        contact_value(SimpleNamespace(x=1.0), "geometry_msgs/msg/Point", "/b")
