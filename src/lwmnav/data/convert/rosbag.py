"""ROS 1 and ROS 2 bags → the GNM layout (`lwmnav data convert rosbag`).

Read with the pure-Python ``rosbags`` library, so no ROS installation is needed. Per bag, as
NoMaD's ``process_bags.py``: images (``sensor_msgs/Image`` or ``CompressedImage``) are taken
at ``sample_rate`` (the first good one in each 1/rate interval), each paired with the
``nav_msgs/Odometry`` message nearest in time (position = pose x, y; yaw from the pose
quaternion, plus ``yaw_offset``); the stream is cut into forward-moving segments (NoMaD's
``filter_backwards``), frames are centre-cropped to 4:3 and resized, and each segment becomes
a trajectory ``<bag>_<k>``. Unlike NoMaD, sampling is anchored on the images (NoMaD takes the
latest image and odometry whenever 1/rate has passed on either topic), and undecodable
messages are skipped and counted instead of stopping the run.

With ``collision_topic`` (a bumper or contact topic: ``std_msgs/Bool``, or any message with
a boolean or 0/1 ``data`` or ``state`` field, such as kobuki's ``BumperEvent``), each
written keyframe's ``collision`` flag is the OR of that topic's messages since the previous
kept frame (for a trajectory's first keyframe: since the previous sampled frame). Contact
messages are timed by their header stamp when ``stamp`` is header and they have one, else
by bag time.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from PIL import Image

from lwmnav.actions import wrap_angle
from lwmnav.config import ConfigError, field
from lwmnav.data.convert.common import (
    ConvertSummary,
    CorruptFrame,
    FileResult,
    Job,
    check_common,
    decode_image,
    encode_jpeg,
    finish_trajectories,
    make_jobs,
    forward_segments,
    quat_to_yaw,
    resolve_workers,
    run_conversion,
    settings_of,
    spacing_for_manifest,
)
from lwmnav.images import crop_and_resize
from lwmnav.data.dataset import MIN_TRAINING_KEYFRAMES
from lwmnav.data.trajectory import DataError, DatasetManifest

IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
ODOM_TYPES = ("nav_msgs/msg/Odometry",)

# sensor_msgs/Image encodings → (channels, channel order). 8UC3/8UC4 follow OpenCV's BGR
# order, as cv_bridge does.
RAW_ENCODINGS = {
    "rgb8": (3, "rgb"),
    "bgr8": (3, "bgr"),
    "rgba8": (4, "rgb"),
    "bgra8": (4, "bgr"),
    "mono8": (1, "mono"),
    "8uc1": (1, "mono"),
    "8uc3": (3, "bgr"),
    "8uc4": (4, "bgr"),
}


@dataclass
class RosbagConvertConfig:
    """`lwmnav data convert rosbag`: ROS 1 / ROS 2 bags → a dataset in the GNM layout."""

    input: str = field(
        "", help="a ROS 1 .bag, a ROS 2 bag folder (with metadata.yaml), or a folder searched recursively for both"
    )
    out: str = field("", help="output dataset folder (resumable: bags already converted are skipped)")
    preset: str = field("", help="dataset name recorded as the manifest's source (set by configs/rosbag/*.yaml)")
    image_topic: list[str] = field(
        default_factory=list, help="image topic(s), sensor_msgs/Image or CompressedImage; the first one a bag has is used"
    )
    odom_topic: list[str] = field(
        default_factory=list, help="nav_msgs/Odometry topic(s); the first one a bag has is used"
    )
    sample_rate: float = field(4.0, help="images kept per second (NoMaD: 4 Hz; 0: every image)")
    stamp: Literal["bag", "header"] = field(
        "bag", help="time used for sampling and pairing: bag record time or message header stamp"
    )
    max_odom_gap_s: float = field(0.1, help="an image is dropped when the nearest odometry message is further away in time")
    yaw_offset: float = field(0.0, help="radians added to the odometry yaw (TartanDrive: pi/2, as NoMaD)")
    cut_backwards: bool = field(True, help="cut the stream into forward-moving segments (NoMaD's filter_backwards)")
    min_forward_m: float = field(1e-5, help="a step moving less than this along the heading ends a segment")
    crop_aspect: float = field(4.0 / 3.0, help="centre-crop frames to this width/height (0: no crop)")
    image_size: tuple[int, int] | None = field(
        (160, 120), help="[width, height] of the written frames (null: the cropped size)"
    )
    keyframe_spacing: float = field(
        0.0, help="resample each segment to a keyframe every this many metres (0: keep every sample)"
    )
    metric_waypoint_spacing: float = field(
        0.0, help="spacing recorded in the manifest when not resampling (0: the measured median step)"
    )
    min_frames: int = field(
        MIN_TRAINING_KEYFRAMES,
        help=f"drop segments with fewer keyframes than this (default {MIN_TRAINING_KEYFRAMES}: one full waypoint sequence at "
        f"the shortest preset horizon, {MIN_TRAINING_KEYFRAMES - 1}; 2 keeps every forward segment)",
    )
    collision_topic: str = field(
        "", help="bumper/contact topic (std_msgs/Bool, or a message with a boolean `data` or `state` field) "
        "recorded as each keyframe's collision flag ('': none)"
    )
    jpeg_quality: int = field(95, help="JPEG quality of the written frames")
    ros2_typestore: str = field(
        "ros2_humble", help="message definitions for ROS 2 bags that carry none (recorded before Iron)"
    )
    workers: int = field(1, help="bags converted in parallel (processes; 0: one per CPU core)")
    progress: bool = field(True, help="show a progress bar")

    def __post_init__(self) -> None:
        check_common(self)
        for name in ("image_topic", "odom_topic"):
            if not getattr(self, name):
                raise ConfigError(
                    f"`{name}` must name at least one topic (or use a preset: --config configs/rosbag/scand.yaml)"
                )
        if self.sample_rate < 0:
            raise ConfigError(f"`sample_rate` must be ≥ 0 Hz (0: every image). Got {self.sample_rate}")
        if self.max_odom_gap_s <= 0:
            raise ConfigError(f"`max_odom_gap_s` must be > 0 seconds. Got {self.max_odom_gap_s}")
        from rosbags.typesys import Stores

        names = [s.value for s in Stores if s.value.startswith("ros2")]
        if self.ros2_typestore not in names:
            raise ConfigError(f"`ros2_typestore` must be one of {names}. Got {self.ros2_typestore!r}")


def find_bags(root: Path) -> list[Path]:
    """ROS 1 ``.bag`` files and ROS 2 bag folders (``metadata.yaml``) at or under ``root``, sorted."""
    root = Path(root)
    if root.is_file():
        if root.suffix != ".bag":
            raise DataError(f"{root}: not a ROS 1 .bag file (a ROS 2 bag is the folder with metadata.yaml)")
        return [root]
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such bag or folder")
    if (root / "metadata.yaml").is_file():
        return [root]
    bags = []
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        for d in list(dirnames):
            if (here / d / "metadata.yaml").is_file():
                bags.append(here / d)
                dirnames.remove(d)  # a ROS 2 bag's files are not bags of their own
        bags += [here / f for f in filenames if f.endswith(".bag")]
    if not bags:
        raise DataError(f"{root}: no ROS 1 .bag files or ROS 2 bag folders (with metadata.yaml) found")
    return sorted(bags)


def _pick_topic(topics: dict[str, Any], candidates: list[str], allowed: tuple[str, ...], what: str, path: Path) -> str:
    for name in candidates:
        info = topics.get(name)
        if info is None or not info.msgcount:
            continue
        if info.msgtype not in allowed:
            raise DataError(f"{path}: {what} topic {name} carries {info.msgtype}; expected {' or '.join(allowed)}")
        return name
    have = ", ".join(f"{n} ({i.msgtype}, {i.msgcount} msgs)" for n, i in sorted(topics.items())) or "no topics"
    raise DataError(f"{path}: none of the {what} topic(s) {candidates} has messages; the bag has: {have}")


def _header_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def image_from_message(msg: Any, msgtype: str, target: tuple[int, int] | None) -> Image.Image:
    """RGB PIL image of a sensor_msgs/CompressedImage or Image; :class:`CorruptFrame` for bad data."""
    if msgtype.endswith("CompressedImage"):
        # image_transport compresses from BGR so that the JPEG/PNG decodes to true colours,
        # whatever its `format` string says.
        return decode_image(msg.data, target)[0]
    enc = str(msg.encoding).lower()
    if enc not in RAW_ENCODINGS:
        raise DataError(
            f"sensor_msgs/Image encoding {msg.encoding!r} is not supported; supported: {sorted(RAW_ENCODINGS)}"
        )
    channels, order = RAW_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * channels or data.size < h * step:
        raise CorruptFrame(f"{enc} image {w}x{h} (step {step}) with {data.size} bytes of data")
    arr = data[: h * step].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    if order == "mono":
        return Image.fromarray(np.ascontiguousarray(arr[..., 0]), "L").convert("RGB")
    arr = arr[..., :3]
    if order == "bgr":
        arr = arr[..., ::-1]
    return Image.fromarray(np.ascontiguousarray(arr), "RGB")


def _open_reader(path: Path, ros2_typestore: str):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ros1 = path.is_file()
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores(ros2_typestore))
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several error types for damaged bags
        kind = "ROS 1" if ros1 else "ROS 2"
        raise DataError(f"{path}: cannot be read as a {kind} bag ({type(exc).__name__}: {exc})") from None
    return reader


def contact_value(msg: Any, msgtype: str, topic: str) -> bool:
    """Whether a bumper/contact message says "in contact": its ``data`` or ``state`` field, nonzero."""
    for name in ("data", "state"):
        value = getattr(msg, name, None)
        if isinstance(value, (bool, int, np.bool_, np.integer)):
            return bool(value)
    raise DataError(
        f"collision topic {topic} carries {msgtype}, which has no boolean `data` or `state` field; "
        f"use a std_msgs/Bool topic or a bumper event with a `state` field"
    )


def read_bag(
    path: Path, s: dict[str, Any], result: FileResult
) -> tuple[list[bytes], np.ndarray, np.ndarray, np.ndarray | None]:
    """Sampled frames (JPEG bytes) paired with odometry: (frames, position [N, 2], yaw [N], collision [N] or None)."""
    size = tuple(s["image_size"]) if s["image_size"] else None
    crop = float(s["crop_aspect"])
    header_time = s["stamp"] == "header"
    period = int(round(1e9 / s["sample_rate"])) if s["sample_rate"] > 0 else 0
    reader = _open_reader(path, s["ros2_typestore"])
    try:
        topics = reader.topics
        image_topic = _pick_topic(topics, s["image_topic"], IMAGE_TYPES, "image", path)
        odom_topic = _pick_topic(topics, s["odom_topic"], ODOM_TYPES, "odometry", path)
        contact_topic = s.get("collision_topic") or None
        if contact_topic is not None and contact_topic not in topics:
            have = ", ".join(f"{n} ({i.msgtype})" for n, i in sorted(topics.items()))
            raise DataError(f"{path}: collision topic {contact_topic} is not in the bag; the bag has: {have}")
        connections = [c for c in reader.connections if c.topic in (image_topic, odom_topic, contact_topic)]
        contact_t: list[int] = []
        contact: list[bool] = []
        frames: list[bytes] = []
        frame_t: list[int] = []
        odom_t: list[int] = []
        odom: list[tuple[float, float, float]] = []
        # The first good image of each 1/rate interval is kept: exactly `rate` images a second
        # on average whatever the camera rate, and a corrupt image leaves its slot to the next.
        t_first: int | None = None
        used: set[int] = set()
        for conn, t, raw in reader.messages(connections=connections):
            if conn.topic == contact_topic:
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception:  # noqa: BLE001 - an undecodable contact message says nothing
                    continue
                value = contact_value(msg, conn.msgtype, contact_topic)
                contact_t.append(_header_ns(msg) if header_time and hasattr(msg, "header") else t)
                contact.append(value)
                continue
            if conn.topic == odom_topic:
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                    p, q = msg.pose.pose.position, msg.pose.pose.orientation
                    values = np.array([p.x, p.y, q.x, q.y, q.z, q.w], dtype=np.float64)
                    stamp = _header_ns(msg) if header_time else t
                except Exception:  # noqa: BLE001 - any undecodable message is skipped and counted
                    result.corrupt_poses += 1
                    continue
                if not np.isfinite(values).all() or np.linalg.norm(values[2:]) < 1e-9:
                    result.corrupt_poses += 1
                    continue
                odom_t.append(stamp)
                odom.append((values[0], values[1], quat_to_yaw(*values[2:])))
                continue
            if not header_time and t_first is not None and period and (t - t_first) // period in used:
                continue  # not sampled: skipped before the (costly) deserialisation
            try:
                msg = reader.deserialize(raw, conn.msgtype)
                stamp = _header_ns(msg) if header_time else t
            except Exception:  # noqa: BLE001
                result.corrupt_frames += 1
                continue
            if t_first is None:
                t_first = stamp
            slot = (stamp - t_first) // period if period else len(used)
            if slot in used:
                continue
            try:
                im = image_from_message(msg, conn.msgtype, size)
            except CorruptFrame:
                result.corrupt_frames += 1
                continue
            except DataError as exc:  # an unsupported encoding: every frame of the topic would fail
                raise DataError(f"{path}: {image_topic}: {exc}") from None
            frames.append(encode_jpeg(crop_and_resize(im, size, crop or None), int(s["jpeg_quality"])))
            frame_t.append(stamp)
            used.add(slot)
    finally:
        reader.close()
    frame_t_all = np.sort(np.asarray(frame_t, dtype=np.int64), kind="stable")
    frames, position, yaw, kept_t = _pair(
        frames, np.asarray(frame_t, dtype=np.int64), np.asarray(odom_t, dtype=np.int64), odom, s, result
    )
    if contact_topic is None:
        return frames, position, yaw, None
    return frames, position, yaw, contact_since_previous(kept_t, frame_t_all, np.asarray(contact_t, dtype=np.int64),
                                                          np.asarray(contact, dtype=bool))


def contact_since_previous(kept_t: np.ndarray, sampled_t: np.ndarray, contact_t: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Per kept frame: any contact message in (previous kept frame, this frame].

    The first kept frame looks back to the sampled frame before it (or the bag's start), so
    a contact while images were unpaired is not lost and one long before is not counted.
    """
    flags = np.zeros(len(kept_t), dtype=bool)
    if not len(kept_t) or not len(contact_t):
        return flags
    order = np.argsort(contact_t, kind="stable")
    contact_t, hits = contact_t[order], np.concatenate([[0], np.cumsum(contact[order])])
    before_first = sampled_t[sampled_t < kept_t[0]]
    starts = np.concatenate([[before_first[-1] if len(before_first) else np.iinfo(np.int64).min], kept_t[:-1]])
    lo = np.searchsorted(contact_t, starts, side="right")
    hi = np.searchsorted(contact_t, kept_t, side="right")
    flags[:] = hits[hi] > hits[lo]
    return flags


def _pair(
    frames: list[bytes], frame_t: np.ndarray, odom_t: np.ndarray, odom: list, s: dict[str, Any], result: FileResult
) -> tuple[list[bytes], np.ndarray, np.ndarray, np.ndarray]:
    """Each frame with the odometry sample nearest in time; frames without one within ``max_odom_gap_s`` dropped.

    Returns (frames, position [N, 2], yaw [N], frame times [N]) in time order."""
    if not len(odom_t):
        result.unpaired += len(frames)
        return [], np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64)
    order = np.argsort(odom_t, kind="stable")  # header stamps need not arrive in order
    odom_t = odom_t[order]
    pose = np.asarray(odom, dtype=np.float64)[order]
    fo = np.argsort(frame_t, kind="stable")
    frames = [frames[i] for i in fo]
    frame_t = frame_t[fo]
    hi = np.clip(np.searchsorted(odom_t, frame_t), 0, len(odom_t) - 1)
    lo = np.clip(hi - 1, 0, len(odom_t) - 1)
    nearest = np.where(np.abs(frame_t - odom_t[lo]) <= np.abs(odom_t[hi] - frame_t), lo, hi)
    ok = np.abs(frame_t - odom_t[nearest]) <= int(round(s["max_odom_gap_s"] * 1e9))
    result.unpaired += int((~ok).sum())
    pose = pose[nearest[ok]]
    yaw = wrap_angle(pose[:, 2] + float(s["yaw_offset"]))
    return [f for f, k in zip(frames, ok) if k], pose[:, :2], np.asarray(yaw, dtype=np.float64).reshape(-1), frame_t[ok]


def convert_bag(job: Job) -> FileResult:
    s = job.settings
    result = FileResult(source=job.source)
    frames, position, yaw, collision = read_bag(Path(job.path), s, result)
    result.samples = len(frames)
    if s["cut_backwards"]:
        segments = forward_segments(position, yaw, float(s["min_forward_m"]))
        result.not_forward = len(frames) - sum(b - a for a, b in segments)
    else:
        segments = [(0, len(frames))] if frames else []
    finish_trajectories(
        Path(job.out), job.name, frames, position, yaw, segments,
        float(s["keyframe_spacing"]), int(s["min_frames"]), result, numbered=True, collision=collision,
    )
    return result


def convert_rosbags(cfg: RosbagConvertConfig) -> ConvertSummary:
    root = Path(cfg.input)
    out = Path(cfg.out)
    bags = find_bags(root)
    # Without a collision topic the settings are those of conversions made before the option
    # existed, so their resume markers still match.
    settings = settings_of(cfg, exclude=("input", "out", "workers", "progress") + (() if cfg.collision_topic else ("collision_topic",)))
    jobs = make_jobs(bags, root, out, settings)

    def manifest(results: list[FileResult]) -> DatasetManifest:
        size = list(cfg.image_size) if cfg.image_size else next(r.image_size for r in results if r.image_size)
        return DatasetManifest(
            name=out.name,
            source=cfg.preset or "rosbag",
            metric_waypoint_spacing=spacing_for_manifest(cfg, results, out),
            image_size=tuple(size),
            keyframe_spacing_m=cfg.keyframe_spacing or None,
            extra={"converter": "lwmnav data convert rosbag", "settings": settings},
        )

    return run_conversion(convert_bag, jobs, out, resolve_workers(cfg.workers), cfg.progress, manifest, "bags",
                          converter="lwmnav data convert rosbag")
