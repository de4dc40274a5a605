"""Between ROS messages' plain fields and numpy (no ROS import, so it is tested without ROS).

Camera images arrive as ``sensor_msgs/Image`` (``encoding``, ``height``, ``width``, ``step``,
``data``) or ``sensor_msgs/CompressedImage`` (``format``, ``data``); the navigators take uint8
RGB [H, W, 3] (:func:`lwmnav.images.check_image`). Anything else is an :class:`ImageRejected`
whose message says what was wrong, for the node to log before holding still.

Waypoints leave as NoMaD's deployment publishes them on ``/waypoint``
(``std_msgs/Float32MultiArray``): one waypoint ``[x, y, cos yaw, sin yaw]`` in metres in the
robot frame of the camera image, x forward, y left; and as ``nav_msgs/Path`` poses for RViz.
"""

from __future__ import annotations

import io
import math
from typing import NamedTuple

import numpy as np

#: raw encodings taken, with their bytes per pixel
ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
#: what a CompressedImage may hold (PIL's names of the formats)
COMPRESSED_FORMATS = ("JPEG", "PNG")
#: the waypoint NoMaD's controller reads: x, y, cos yaw, sin yaw
WAYPOINT_FIELDS = 4


class ImageRejected(ValueError):
    """An image message the navigator cannot take; the message says why."""


def image_from_fields(encoding: str, height: int, width: int, step: int, data: bytes, is_bigendian: int = 0) -> np.ndarray:
    """uint8 RGB [height, width, 3] from a ``sensor_msgs/Image``'s fields (a copy: ``data`` may be reused).

    ``step`` is the row length in bytes (at least width × bytes per pixel; a driver may pad
    rows) and ``data`` must hold ``step × height`` bytes. 8-bit encodings have no byte order,
    so ``is_bigendian`` is accepted as it comes.
    """
    name = str(encoding).lower()
    if name not in ENCODINGS:
        raise ImageRejected(f"encoding {encoding!r} is not supported; supported: {', '.join(ENCODINGS)} "
                            "(or a sensor_msgs/CompressedImage in JPEG or PNG)")
    channels = ENCODINGS[name]
    height, width, step = int(height), int(width), int(step)
    if height < 1 or width < 1:
        raise ImageRejected(f"{encoding} image of {width}x{height} pixels: both sides must be ≥ 1")
    if step < width * channels:
        raise ImageRejected(f"{encoding} image {width}x{height}: step {step} bytes is shorter than a row "
                            f"({width} px x {channels} bytes = {width * channels})")
    if len(data) != step * height:
        raise ImageRejected(f"{encoding} image {width}x{height}, step {step}: data holds {len(data)} bytes, "
                            f"step x height = {step * height}")
    rows = np.frombuffer(data, dtype=np.uint8).reshape(height, step)
    pixels = rows[:, : width * channels].reshape(height, width, channels)
    if name == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if name in ("bgr8", "bgra8"):
        return np.ascontiguousarray(pixels[:, :, 2::-1])
    return np.ascontiguousarray(pixels[:, :, :3])


def image_from_compressed(fmt: str, data: bytes) -> np.ndarray:
    """uint8 RGB [H, W, 3] from a ``sensor_msgs/CompressedImage``: JPEG or PNG, whatever
    ``format`` says (drivers write "jpeg", "rgb8; jpeg compressed bgr8", …): the bytes decide."""
    from PIL import Image, UnidentifiedImageError

    if not data:
        raise ImageRejected(f"compressed image (format {fmt!r}) has no data")
    try:
        with Image.open(io.BytesIO(bytes(data))) as im:
            if im.format not in COMPRESSED_FORMATS:
                raise ImageRejected(f"compressed image is {im.format}; supported: JPEG, PNG")
            rgb = np.array(im.convert("RGB"), dtype=np.uint8)
    except ImageRejected:
        raise
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:  # PIL's errors for truncated or foreign bytes
        raise ImageRejected(f"compressed image (format {fmt!r}, {len(data)} bytes) could not be decoded: {exc}") from None
    return rgb


class ImageFields(NamedTuple):
    """A ``sensor_msgs/Image``'s fields for an RGB array (the simulator bridge publishes these)."""

    encoding: str
    height: int
    width: int
    step: int
    data: bytes


def fields_from_image(image: np.ndarray) -> ImageFields:
    """The rgb8 ``sensor_msgs/Image`` fields of uint8 RGB [H, W, 3]."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected uint8 [H, W, 3]; got {list(image.shape)}")
    h, w, _ = image.shape
    return ImageFields("rgb8", h, w, 3 * w, image.tobytes())


def waypoint_message(waypoints: np.ndarray, index: int) -> list[float]:
    """NoMaD's ``/waypoint`` data for one answer: waypoint ``index`` (the last one when the
    answer is shorter) as ``[x, y, cos yaw, sin yaw]``."""
    waypoints = np.asarray(waypoints, dtype=np.float64)
    x, y, yaw = waypoints[min(int(index), len(waypoints) - 1)]
    return [float(x), float(y), math.cos(yaw), math.sin(yaw)]


def waypoint_from_message(data) -> tuple[float, float, float | None]:
    """(x, y, yaw) from ``/waypoint`` data: NoMaD's 2 values (x, y; no heading) or 4 (x, y,
    cos yaw, sin yaw). Anything else, or a non-finite value, is a ValueError."""
    values = [float(v) for v in data]
    if len(values) not in (2, WAYPOINT_FIELDS) or not all(math.isfinite(v) for v in values):
        raise ValueError(f"a /waypoint holds 2 or 4 finite numbers (x, y[, cos yaw, sin yaw]); got {values}")
    if len(values) == 2:
        return values[0], values[1], None
    return values[0], values[1], math.atan2(values[3], values[2])


def path_poses(waypoints: np.ndarray) -> list[tuple[float, float, float, float]]:
    """``nav_msgs/Path`` poses of the waypoints [K, 3]: (x, y, qz, qw), the yaw as a quaternion about z."""
    return [(float(x), float(y), math.sin(yaw / 2), math.cos(yaw / 2)) for x, y, yaw in np.asarray(waypoints, dtype=np.float64)]


__all__ = ["COMPRESSED_FORMATS", "ENCODINGS", "ImageFields", "ImageRejected", "fields_from_image", "image_from_compressed",
           "image_from_fields", "path_poses", "waypoint_from_message", "waypoint_message"]
