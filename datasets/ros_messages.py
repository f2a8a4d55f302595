"""From deserialized ``sensor_msgs`` messages to hybridnav's records and configs.

ROS 1 and ROS 2 spell some fields differently (``K`` / ``k`` in
``CameraInfo``); rosbags keeps each bag's own spelling, so fields are looked
up under both.  Nothing here reads files: ``rosbag.py`` streams, this module
converts, so that the conversions are testable on hand-made messages.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.images import decode_image_bytes
from hybridnav.datasets.sensors import CameraConfig, LaserConfig, parse_model

MULTI_ECHO = "sensor_msgs/msg/MultiEchoLaserScan"
COMPRESSED = "sensor_msgs/msg/CompressedImage"

ENCODINGS: dict[str, tuple[type[np.generic], int]] = {
    "mono8": (np.uint8, 1),
    "8UC1": (np.uint8, 1),
    "mono16": (np.uint16, 1),
    "16UC1": (np.uint16, 1),
    "bgr8": (np.uint8, 3),
    "8UC3": (np.uint8, 3),
    "rgb8": (np.uint8, 3),
    "bgra8": (np.uint8, 4),
    "rgba8": (np.uint8, 4),
}
"""Supported ``sensor_msgs/Image`` encodings: element type and channels."""

_TO_BGR = {"rgb8": cv2.COLOR_RGB2BGR, "bgra8": cv2.COLOR_BGRA2BGR, "rgba8": cv2.COLOR_RGBA2BGR}

DISTORTION_MODELS = {
    "plumb_bob": "radtan",
    "rational_polynomial": "radtan",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
}
"""ROS ``CameraInfo.distortion_model`` -> ``CameraConfig.distortion_model``."""


def field(msg: Any, *names: str) -> Any:
    """The first of ``names`` that ``msg`` has (ROS 2 lower case, then ROS 1 upper case)."""
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise AttributeError(f"message has none of {', '.join(names)}")


def stamp_ns(msg: Any) -> int:
    """``header.stamp`` as integer nanoseconds."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def scan_arrays(msg: Any, msgtype: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Ranges (float32) and intensities (or ``None``) of a scan; a multi-echo scan's first echo.

    A beam without any echo is NaN.
    """
    if msgtype == MULTI_ECHO:
        ranges = np.array(
            [e.echoes[0] if len(e.echoes) else np.nan for e in msg.ranges], dtype=np.float32
        )
        intens = [e.echoes[0] if len(e.echoes) else np.nan for e in msg.intensities]
        intensities = np.array(intens, dtype=np.float32) if intens else None
    else:
        ranges = np.asarray(msg.ranges, dtype=np.float32).copy()
        intensities = np.asarray(msg.intensities, dtype=np.float32).copy()
    if intensities is not None and intensities.shape != ranges.shape:
        intensities = None
    return ranges, intensities


def laser_config(
    msg: Any, msgtype: str, rate_hz: float, T_BS: np.ndarray | None, bag: Path, record: str
) -> LaserConfig:
    """A ``LaserConfig`` from a scan message (the first of its topic)."""
    ranges, _ = scan_arrays(msg, msgtype)
    data = {
        "angle_min": float(msg.angle_min),
        "angle_increment": float(msg.angle_increment),
        "num_beams": int(ranges.shape[0]),
        "range_min": float(msg.range_min),
        "range_max": float(msg.range_max),
        "time_increment": max(0.0, float(msg.time_increment)),
        "rate_hz": rate_hz,
        "T_BS": T_BS,
    }
    try:
        return parse_model(LaserConfig, data, bag)
    except DatasetError as exc:
        raise DatasetError(bag, f"{exc.problem} ({exc.record})", record) from exc


def camera_config(
    info: Any, rate_hz: float, T_BS: np.ndarray, bag: Path, record: str
) -> CameraConfig:
    """A ``CameraConfig`` from a ``CameraInfo`` message.

    Raises:
        DatasetError: an uncalibrated camera (zero focal length) or a distortion model
            that OpenCV's pinhole models cannot express.
    """
    K = np.asarray(field(info, "k", "K"), dtype=float).reshape(3, 3)
    D = [float(v) for v in field(info, "d", "D")]
    ros_model = str(info.distortion_model)
    if not any(D):
        model, D = "none", []
    elif ros_model in DISTORTION_MODELS:
        model = DISTORTION_MODELS[ros_model]
        if model == "radtan" and len(D) > 5 and not any(D[5:]):
            D = D[:5]
    else:
        raise DatasetError(bag, f"unsupported distortion model {ros_model!r}", record)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DatasetError(bag, "CameraInfo has no focal length (uncalibrated camera)", record)
    data = {
        "resolution": (int(info.width), int(info.height)),
        "intrinsics": (K[0, 0], K[1, 1], K[0, 2], K[1, 2]),
        "distortion_model": model,
        "distortion_coefficients": D,
        "rate_hz": rate_hz,
        "T_BS": T_BS,
    }
    try:
        return parse_model(CameraConfig, data, bag)
    except DatasetError as exc:
        raise DatasetError(bag, f"CameraInfo: {exc.problem} ({exc.record})", record) from exc


def image_problem(msg: Any, msgtype: str) -> str | None:
    """Why an image message cannot be decoded, checked without decoding it."""
    if msgtype == COMPRESSED:
        fmt = str(msg.format).lower()
        if "compresseddepth" in fmt:
            return f"unsupported CompressedImage format {msg.format!r}"
        return None if len(msg.data) else "empty CompressedImage"
    encoding = str(msg.encoding)
    if encoding not in ENCODINGS:
        return f"unsupported image encoding {encoding!r} (supported: {', '.join(ENCODINGS)})"
    dtype, channels = ENCODINGS[encoding]
    row_bytes = int(msg.width) * channels * np.dtype(dtype).itemsize
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        return f"image size {msg.width}x{msg.height}"
    if int(msg.step) < row_bytes:
        return f"step {msg.step} smaller than a row of {row_bytes} bytes"
    if len(msg.data) < int(msg.step) * int(msg.height):
        return f"{len(msg.data)} data bytes, {msg.step}x{msg.height} expected (truncated image)"
    return None


def image_from_msg(msg: Any, msgtype: str, bag: Path, record: str) -> np.ndarray:
    """Pixels of an ``Image`` or ``CompressedImage`` as grey or BGR (uint8 or uint16)."""
    problem = image_problem(msg, msgtype)
    if problem is not None:
        raise DatasetError(bag, problem, record)
    if msgtype == COMPRESSED:
        return decode_image_bytes(np.asarray(msg.data, dtype=np.uint8), bag, record)
    encoding = str(msg.encoding)
    dtype, channels = ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    item = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    rows = np.asarray(msg.data, dtype=np.uint8)[: step * h].reshape(h, step)
    rows = np.ascontiguousarray(rows[:, : w * channels * item.itemsize])
    image = rows.view(item).reshape(h, w, channels).astype(dtype)
    if encoding in _TO_BGR:
        image = cv2.cvtColor(image, _TO_BGR[encoding])
    return image[:, :, 0] if channels == 1 else image


def imu_vectors(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """Angular velocity (rad/s) and linear acceleration (m/s²) of an ``Imu`` message."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return np.array([w.x, w.y, w.z], dtype=float), np.array([a.x, a.y, a.z], dtype=float)
