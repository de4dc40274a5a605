"""`lwmnav data convert recon|rosbag` on small inputs written in the real formats.

RECON: an hdf5 file with RECON's keys (fixed-length JPEG byte strings in images/rgb_left).
Bags: ROS 1 and ROS 2 bags written with rosbags' own writers. One drive is recorded in both:
odometry at 20 Hz with a reversing stretch, compressed camera frames at 10 Hz with bands
that the 4:3 crop must remove, one undecodable JPEG, one undeserialisable odometry message.
Every output frame is checked against the recording it must come from.
"""

from __future__ import annotations

import inspect
import io

import numpy as np
import pytest
import torch
from PIL import Image

from lwmnav.actions import wrap_angle
from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.data.convert.common import forward_segments
from lwmnav.data.convert.recon import ReconConvertConfig, convert_recon
from lwmnav.data.convert.rosbag import RosbagConvertConfig, convert_rosbags
from lwmnav.data.dataset import NavDataset
from lwmnav.data.check import check_dataset
from lwmnav.data.trajectory import DataError, read_manifest, read_trajectory

h5py = pytest.importorskip("h5py")
pytest.importorskip("rosbags")
torch.set_num_threads(1)  # the CLI imports the training modules; keep their threads off a shared machine


def colour(j: int) -> tuple[int, int, int]:
    """A frame's colour: neighbouring frames differ by ≥ 30 in some channel, so an off-by-one shows."""
    return ((j * 37) % 190 + 40, (j * 91) % 190 + 40, (j * 53) % 190 + 40)


def jpeg(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=95)
    return buf.getvalue()


def banded_frame(j: int) -> np.ndarray:
    """96x48 (2:1): the 4:3 centre (x 16…79) in colour(j), black bands left and right."""
    img = np.zeros((48, 96, 3), dtype=np.uint8)
    img[:, 16:80] = colour(j)
    return img


def mean_colour(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64).reshape(-1, 3).mean(axis=0)


# ---------------------------------------------------------------------------------------
# RECON


def write_recon(path, n=20, corrupt=(7,), drop_key=None):
    x = 0.1 * np.arange(n)
    position = np.stack([x, np.full(n, 0.5), np.full(n, 0.02)], axis=1)  # [T, 3], z ignored
    yaw = np.linspace(-0.4, 0.6, n)
    frames = [jpeg(np.full((24, 32, 3), colour(i), dtype=np.uint8)) for i in range(n)]
    for i in corrupt:
        frames[i] = b"\xff\xd8\xff\xe0 not a jpeg at all"
    with h5py.File(path, "w") as f:
        if drop_key != "jackal/position":
            f["jackal/position"] = position
        f["jackal/yaw"] = yaw
        f["jackal/linear_velocity"] = np.full(n, 1.0)
        f["collision/any"] = np.zeros(n, dtype=bool)
        if drop_key != "images/rgb_left":
            # RECON stores each step as a fixed-length byte string (numpy S dtype).
            f["images/rgb_left"] = np.array(frames, dtype=f"S{max(map(len, frames))}")
    return position, yaw, frames


def test_recon_frame_by_frame(tmp_path):
    raw = tmp_path / "recon_release"
    raw.mkdir()
    position, yaw, frames = write_recon(raw / "jackal_2019-08-02_r00.hdf5")
    out = tmp_path / "recon"
    s = convert_recon(ReconConvertConfig(input=str(raw), out=str(out), progress=False))
    assert (s.files, s.converted, s.trajectories, s.frames, s.corrupt_frames, s.failed) == (1, 1, 1, 19, 1, {})
    traj = read_trajectory(out / "jackal_2019-08-02_r00")
    kept = [i for i in range(20) if i != 7]
    np.testing.assert_array_equal(traj.position, position[kept, :2])
    np.testing.assert_array_equal(traj.yaw, yaw[kept])
    for k, i in enumerate(kept):
        assert traj.image_path(k).read_bytes() == frames[i]  # RECON's JPEGs are copied, not re-encoded
    assert not traj.image_path(19).exists()
    m = read_manifest(out)
    assert (m.source, m.metric_waypoint_spacing, m.image_size, m.keyframe_spacing_m) == ("recon", 0.25, (32, 24), None)
    assert not check_dataset(out).errors

    # Keyframes every 0.25 m, frames resized: x = 0, .3, .6, then .9 (0.8 is 0.2 m after 0.6).
    out2 = tmp_path / "recon_kf"
    assert main(["data", "convert", "recon", "--input", str(raw), "--out", str(out2), "--keyframe-spacing", "0.25",
                 "--image-size", "16,12", "--progress", "false"]) == 0
    traj = read_trajectory(out2 / "jackal_2019-08-02_r00")
    expect = [0, 3, 6, 9, 12, 15, 18]
    np.testing.assert_allclose(traj.position[:, 0], 0.1 * np.array(expect))
    np.testing.assert_array_equal(traj.yaw, yaw[expect])
    for k, i in enumerate(expect):
        im = Image.open(traj.image_path(k))
        assert im.size == (16, 12)
        assert np.abs(mean_colour(traj.image_path(k)) - colour(i)).max() < 6
    m = read_manifest(out2)
    assert (m.metric_waypoint_spacing, m.keyframe_spacing_m, m.image_size) == (0.25, 0.25, (16, 12))
    assert main(["data", "check", str(out2)]) == 0


def test_recon_missing_key_names_the_file_and_keys(tmp_path):
    write_recon(tmp_path / "a.hdf5", drop_key="images/rgb_left")
    with pytest.raises(DataError, match=r"a\.hdf5: missing RECON key\(s\) \['images/rgb_left'\].*jackal/yaw"):
        convert_recon(ReconConvertConfig(input=str(tmp_path / "a.hdf5"), out=str(tmp_path / "o"), progress=False))
    (tmp_path / "b.hdf5").write_bytes(b"not hdf5")
    write_recon(tmp_path / "c.hdf5", n=5, corrupt=())
    # One good file among bad ones: the good one converts, the bad ones are listed.
    s = convert_recon(ReconConvertConfig(input=str(tmp_path), out=str(tmp_path / "o2"), progress=False))
    assert s.converted == 1 and s.trajectories == 1 and sorted(s.failed) == ["a.hdf5", "b.hdf5"]
    assert "not a readable hdf5 file" in s.failed["b.hdf5"]


# ---------------------------------------------------------------------------------------
# Bags

T0 = 1_700_000_000 * 10**9  # ns
ODOM_DT = 50_000_000  # 20 Hz
IMAGE_DT = 100_000_000  # 10 Hz
IMAGE_LAG = 12_000_000  # each image 12 ms after an odometry tick: its nearest is tick 2j
N_ODOM, N_IMAGES = 120, 60
CORRUPT_IMAGE = 10
CORRUPT_ODOM = 33  # an odd tick, nearest to no sampled image


def drive():
    """Odometry ticks: forward at 0.5 m/s, reversing for ticks 44…63, turning at 0.2 rad/s."""
    t = np.arange(N_ODOM) * ODOM_DT / 1e9
    yaw = 0.2 * t - 0.3
    v = np.where((np.arange(N_ODOM) >= 44) & (np.arange(N_ODOM) < 64), -0.5, 0.5)
    step = (v * ODOM_DT / 1e9)[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    pos = np.concatenate([[[2.0, -1.0]], np.cumsum(step, axis=0)[:-1] + [2.0, -1.0]])
    return pos, yaw


def write_bag(path, ros2: bool, image_topic="/camera/image/compressed", raw_image=False, image_stamp_shift=0):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    T = ts.types
    ser = ts.serialize_cdr if ros2 else ts.serialize_ros1
    if ros2:
        from rosbags.rosbag2 import Writer

        # rosbags ≥ 0.11 asks for the bag format version; 0.10 writes its only one.
        writer = Writer(path, version=9) if "version" in inspect.signature(Writer).parameters else Writer(path)
    else:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)

    def header(t):
        kw = {} if ros2 else {"seq": 0}
        stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="odom", **kw)

    pos, yaw = drive()
    img_type = "sensor_msgs/msg/Image" if raw_image else "sensor_msgs/msg/CompressedImage"
    events = [(T0 + k * ODOM_DT, "odom", k) for k in range(N_ODOM)]
    events += [(T0 + j * IMAGE_DT + IMAGE_LAG, "image", j) for j in range(N_IMAGES)]
    events += [(T0 + 7, "note", 0)]
    with writer:
        c_odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_img = writer.add_connection(image_topic, img_type, typestore=ts)
        c_note = writer.add_connection("/note", "std_msgs/msg/String", typestore=ts)
        for t, kind, i in sorted(events):
            if kind == "note":
                writer.write(c_note, t, ser(T["std_msgs/msg/String"](data="hello"), "std_msgs/msg/String"))
            elif kind == "odom":
                if i == CORRUPT_ODOM:
                    writer.write(c_odom, t, b"\x00\x01\x00\x00 truncated")
                    continue
                g = T
                pose = g["geometry_msgs/msg/Pose"](
                    position=g["geometry_msgs/msg/Point"](x=pos[i, 0], y=pos[i, 1], z=0.1),
                    orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw[i] / 2), w=np.cos(yaw[i] / 2)),
                )
                zero = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
                msg = g["nav_msgs/msg/Odometry"](
                    header=header(t),
                    child_frame_id="base_link",
                    pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                    twist=g["geometry_msgs/msg/TwistWithCovariance"](
                        twist=g["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
                    ),
                )
                writer.write(c_odom, t, ser(msg, "nav_msgs/msg/Odometry"))
            elif raw_image:
                # bgr8 with 8 bytes of row padding (step > width * 3), as some drivers publish.
                bgr = banded_frame(i)[..., ::-1]
                padded = np.zeros((48, 96 * 3 + 8), dtype=np.uint8)
                padded[:, : 96 * 3] = bgr.reshape(48, -1)
                msg = T["sensor_msgs/msg/Image"](header=header(t), height=48, width=96, encoding="bgr8",
                                                 is_bigendian=0, step=96 * 3 + 8, data=padded.reshape(-1))
                writer.write(c_img, t, ser(msg, img_type))
            else:
                data = b"\xff\xd8\xff\xe0 broken jpeg" if i == CORRUPT_IMAGE else jpeg(banded_frame(i))
                msg = T["sensor_msgs/msg/CompressedImage"](
                    header=header(t + image_stamp_shift), format="jpeg", data=np.frombuffer(data, np.uint8)
                )
                writer.write(c_img, t, ser(msg, img_type))
    return pos, yaw


# Sampled at 5 Hz, the first good image of each 0.2 s: images 0, 2, 4, 6, 8; image 10 is
# corrupt, so 11 takes its slot; then 12, 14, … Odometry tick of image j is 2j. Ticks 44…63
# reverse: frames at ticks 48…60 move backwards and are dropped, cutting the drive into two
# forward segments.
SEGMENT_0 = [0, 2, 4, 6, 8, 11, 12, 14, 16, 18, 20, 22]
BACKWARDS = [24, 26, 28, 30]
SEGMENT_1 = list(range(32, 60, 2))


def bag_config(tmp_path, src, out, **kw):
    # The first odometry topic is absent: the second one is used.
    # min_frames 2: the recorded drive's forward segments are shorter than the default keeps.
    args = dict(input=str(src), out=str(out), image_topic=["/camera/image/compressed"],
                odom_topic=["/jackal_velocity_controller/odom", "/odom"], sample_rate=5.0, image_size=(32, 24),
                min_frames=2, progress=False)
    args.update(kw)
    return RosbagConvertConfig(**args)


def check_drive_output(out, name, pos, yaw):
    for suffix, images in (("_0", SEGMENT_0), ("_1", SEGMENT_1)):
        traj = read_trajectory(out / f"{name}{suffix}")
        ticks = [2 * j for j in images]
        assert len(traj) == len(images)
        np.testing.assert_allclose(traj.position, pos[ticks], atol=1e-12)
        np.testing.assert_allclose(traj.yaw, wrap_angle(yaw[ticks]), atol=1e-9)  # from the quaternion
        for k, j in enumerate(images):
            im = np.asarray(Image.open(traj.image_path(k)).convert("RGB"), dtype=np.float64)
            assert im.shape == (24, 32, 3)
            # The black bands are cropped away: every pixel, edges included, has the frame's colour.
            assert np.abs(im - colour(j)).max() < 16, (name, suffix, k, j)
            assert np.abs(im.reshape(-1, 3).mean(0) - colour(j)).max() < 4
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(name)) == [f"{name}_0", f"{name}_1"]


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_bag_frame_by_frame(tmp_path, ros2):
    src = tmp_path / ("drive" if ros2 else "drive.bag")
    pos, yaw = write_bag(src, ros2)
    out = tmp_path / "out"
    s = convert_rosbags(bag_config(tmp_path, src, out))
    assert s.failed == {}
    assert (s.trajectories, s.frames, s.samples) == (2, len(SEGMENT_0) + len(SEGMENT_1), 30)
    assert (s.corrupt_frames, s.corrupt_poses, s.unpaired, s.not_forward, s.short_dropped) == (1, 1, 0, len(BACKWARDS), 0)
    check_drive_output(out, "drive", pos, yaw)
    m = read_manifest(out)
    assert m.source == "rosbag" and m.image_size == (32, 24)
    assert m.metric_waypoint_spacing == pytest.approx(0.1, abs=1e-3)  # measured: 0.5 m/s at 5 Hz
    report = check_dataset(out)
    assert not report.errors and report.trajectories == 2
    ds = NavDataset(out)
    assert sorted(ds.names) == ["drive_0", "drive_1"]

    # Resume: nothing is redone; other settings into the same folder are refused.
    before = (out / "drive_1" / "traj_data.pkl").stat().st_mtime_ns
    s2 = convert_rosbags(bag_config(tmp_path, src, out))
    assert (s2.converted, s2.already_done, s2.frames, s2.corrupt_frames) == (0, 1, s.frames, 1)
    assert (out / "drive_1" / "traj_data.pkl").stat().st_mtime_ns == before
    with pytest.raises(ConfigError, match="sample_rate: 5.0 then, 2.0 now"):
        convert_rosbags(bag_config(tmp_path, src, out, sample_rate=2.0))


def test_bags_in_a_folder_with_a_process_pool_and_resume(tmp_path):
    """A ROS 1 bag and a ROS 2 bag side by side, two worker processes; a removed trajectory is redone."""
    raw = tmp_path / "raw"
    (raw / "day1").mkdir(parents=True)
    pos, yaw = write_bag(raw / "day1" / "a.bag", ros2=False)
    write_bag(raw / "b", ros2=True)
    out = tmp_path / "out"
    s = convert_rosbags(bag_config(tmp_path, raw, out, workers=2))
    assert (s.files, s.converted, s.trajectories, s.corrupt_frames, s.failed) == (2, 2, 4, 2, {})
    check_drive_output(out, "day1_a", pos, yaw)
    check_drive_output(out, "b", pos, yaw)
    import shutil

    shutil.rmtree(out / "b_1")
    s2 = convert_rosbags(bag_config(tmp_path, raw, out, workers=2))
    assert (s2.converted, s2.already_done, s2.trajectories) == (1, 1, 4)
    check_drive_output(out, "b", pos, yaw)
    assert not check_dataset(out).errors


def test_raw_image_bgr8_with_row_padding_and_keyframes(tmp_path):
    src = tmp_path / "raw2"
    pos, yaw = write_bag(src, ros2=True, image_topic="/cam/image", raw_image=True)
    out = tmp_path / "out"
    s = convert_rosbags(bag_config(tmp_path, src, out, image_topic=["/cam/image"], keyframe_spacing=0.25))
    assert s.corrupt_frames == 0 and s.corrupt_poses == 1
    for name in ("raw2_0", "raw2_1"):
        traj = read_trajectory(out / name)
        steps = np.linalg.norm(np.diff(traj.position, axis=0), axis=1)
        assert (steps >= 0.25 - 1e-6).all() and (steps < 0.35).all()  # 0.1 m samples, a keyframe every ≥ 0.25 m
        ticks = [int(np.argmin(np.linalg.norm(pos - p, axis=1))) for p in traj.position]
        np.testing.assert_allclose(traj.position, pos[ticks], atol=1e-12)
        for k, t in enumerate(ticks):
            assert np.abs(mean_colour(traj.image_path(k)) - colour(t // 2)).max() < 4  # RGB, not BGR
    m = read_manifest(out)
    assert (m.metric_waypoint_spacing, m.keyframe_spacing_m) == (0.25, 0.25)


def test_header_stamps_and_uncropped_frames(tmp_path):
    """Camera stamps 40 ms before the bag time: pairing by header pairs image j with tick 2j-1."""
    src = tmp_path / "late"
    pos, yaw = write_bag(src, ros2=True, image_stamp_shift=-40_000_000)
    out = tmp_path / "out"
    cfg = bag_config(tmp_path, src, out, stamp="header", cut_backwards=False, image_size=None, crop_aspect=0.0)
    s = convert_rosbags(cfg)
    images = SEGMENT_0 + BACKWARDS + SEGMENT_1
    assert (s.trajectories, s.frames, s.not_forward) == (1, len(images), 0)
    traj = read_trajectory(out / "late_0")
    ticks = [max(2 * j - 1, 0) for j in images]
    np.testing.assert_allclose(traj.position, pos[ticks], atol=1e-12)
    np.testing.assert_allclose(traj.yaw, yaw[ticks], atol=1e-9)
    im = np.asarray(Image.open(traj.image_path(5)).convert("RGB"), dtype=np.float64)
    assert im.shape == (48, 96, 3) and im[:, :12].max() < 20  # not cropped: the black band is there
    assert np.abs(im[:, 24:72].reshape(-1, 3).mean(0) - colour(11)).max() < 4
    assert read_manifest(out).image_size == (96, 48)


def test_missing_topic_lists_the_bag_topics(tmp_path, capsys):
    src = tmp_path / "d.bag"
    write_bag(src, ros2=False)
    rc = main(["data", "convert", "rosbag", "--input", str(src), "--out", str(tmp_path / "o"),
               "--image-topic", "/image_raw/compressed", "--odom-topic", "/odom", "--progress", "false"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "d.bag: none of the image topic(s) ['/image_raw/compressed'] has messages" in err
    assert "/camera/image/compressed (sensor_msgs/msg/CompressedImage, 60 msgs)" in err
    assert "/note (std_msgs/msg/String" in err
    rc = main(["data", "convert", "rosbag", "--input", str(src), "--out", str(tmp_path / "o"),
               "--image-topic", "/note", "--odom-topic", "/odom", "--progress", "false"])
    assert rc == 2 and "image topic /note carries std_msgs/msg/String" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="image_topic"):
        RosbagConvertConfig(input="x", out="y", odom_topic=["/odom"])


def test_presets_load_and_flags_override(tmp_path):
    from lwmnav.cli import build_parser
    from lwmnav.config import config_from_args

    args = build_parser().parse_args(["data", "convert", "rosbag", "--config", "configs/rosbag/scand.yaml",
                                      "--input", "x", "--out", "y", "--workers", "4"])
    cfg = config_from_args(RosbagConvertConfig, args)
    assert cfg.image_topic == ["/image_raw/compressed", "/camera/rgb/image_raw/compressed"]
    assert cfg.odom_topic == ["/odom", "/jackal_velocity_controller/odom"]
    assert (cfg.preset, cfg.crop_aspect, cfg.image_size, cfg.workers) == ("scand", 4 / 3, (160, 120), 4)
    args = build_parser().parse_args(["data", "convert", "rosbag", "--config", "configs/rosbag/tartandrive.yaml",
                                      "--input", "x", "--out", "y"])
    cfg = config_from_args(RosbagConvertConfig, args)
    assert cfg.image_topic == ["/multisense/left/image_rect_color"] and cfg.odom_topic == ["/odometry/filtered_odom"]
    assert cfg.yaw_offset == pytest.approx(np.pi / 2)
    args = build_parser().parse_args(["data", "convert", "rosbag", "--config", "configs/rosbag/sacson.yaml",
                                      "--input", "x", "--out", "y"])
    cfg = config_from_args(RosbagConvertConfig, args)
    assert cfg.image_topic == ["/fisheye_image/compressed"] and cfg.odom_topic == ["/odometry"]


def test_raw_image_encodings():
    from types import SimpleNamespace

    from lwmnav.data.convert.rosbag import image_from_message

    rgb = np.zeros((2, 3, 3), dtype=np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 100, 50

    def msg(enc, arr):
        h, w = arr.shape[:2]
        return SimpleNamespace(encoding=enc, height=h, width=w, step=arr[0].size, data=arr.reshape(-1))

    rgba = np.concatenate([rgb, np.full((2, 3, 1), 7, np.uint8)], axis=2)
    cases = (("rgb8", rgb), ("bgr8", rgb[..., ::-1]), ("rgba8", rgba), ("bgra8", rgba[..., [2, 1, 0, 3]]), ("8UC3", rgb[..., ::-1]))
    for enc, arr in cases:
        out = image_from_message(msg(enc, np.ascontiguousarray(arr)), "sensor_msgs/msg/Image", None)
        assert (np.asarray(out) == rgb).all(), enc
    grey = np.asarray(image_from_message(msg("mono8", np.full((2, 3, 1), 90, np.uint8)), "sensor_msgs/msg/Image", None))
    assert grey.shape == (2, 3, 3) and (grey == 90).all()
    with pytest.raises(DataError, match="'bayer_rggb8' is not supported"):
        image_from_message(msg("bayer_rggb8", rgb[..., :1].copy()), "sensor_msgs/msg/Image", None)
    short = msg("rgb8", rgb)
    short.data = short.data[:-1]
    from lwmnav.data.convert.common import CorruptFrame

    with pytest.raises(CorruptFrame):
        image_from_message(short, "sensor_msgs/msg/Image", None)


def test_forward_segments_like_filter_backwards():
    # Forward along yaw 0, then back, then standing still, then forward again.
    x = np.array([0.0, 0.1, 0.2, 0.15, 0.1, 0.1, 0.2, 0.3])
    pos = np.stack([x, np.zeros_like(x)], axis=1)
    assert forward_segments(pos, np.zeros(len(x)), 1e-5) == [(0, 3), (5, 8)]
    # Sideways motion is not forward motion.
    assert forward_segments(np.array([[0, 0], [0, 0.1], [0, 0.2]], float), np.zeros(3), 1e-5) == []
    assert forward_segments(np.zeros((1, 2)), np.zeros(1), 1e-5) == []
