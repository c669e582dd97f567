"""ROS image messages as the robot drivers read them: ``sensor_msgs/Image`` to an array
(:func:`decode_image`), ``sensor_msgs/CameraInfo`` to intrinsics (:func:`intrinsics_from_info`) and a
message's header stamp (:func:`stamp_of`).  The one decoder for recorded images (``import-bag``) and the ROS
drivers' live ones."""

from __future__ import annotations

import numpy as np

from ...errors import ConfigError
from ...types import CameraIntrinsics

#: The colour and depth image encodings the robot drivers read (lower case).
COLOUR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("16uc1", "mono16", "32fc1")
#: every encoding :func:`decode_image` reads
IMAGE_ENCODINGS = COLOUR_ENCODINGS + DEPTH_ENCODINGS


def image_encoding(msg, topic: str, allowed: tuple[str, ...]) -> str:
    """The image's encoding, lower case; :class:`ConfigError` naming ``topic`` when it is not ``allowed``."""
    enc = str(msg.encoding).lower()
    if enc not in allowed:
        want = {COLOUR_ENCODINGS: "rgb8 or bgr8", DEPTH_ENCODINGS: "16UC1 (mm) or 32FC1 (m)"}.get(
            allowed, "rgb8, bgr8, 16UC1, 32FC1")
        raise ConfigError(f"{topic}: unsupported image encoding {msg.encoding!r} (expected {want})")
    return enc


def decode_image(msg, topic: str, allowed: tuple[str, ...]) -> np.ndarray:
    """A ``sensor_msgs/Image`` (as :mod:`rosbags` reads it) as an array, as the robot drivers decode one:
    ``rgb8``/``bgr8`` -> H×W×3 uint8 RGB; ``16UC1``/``mono16`` (mm) and ``32FC1`` (m) -> H×W float32 metres,
    0 for no return.  An encoding not in ``allowed`` is a :class:`ConfigError` naming ``topic``."""
    enc = image_encoding(msg, topic, allowed)
    dtype, ch = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "16uc1": (np.uint16, 1), "mono16": (np.uint16, 1),
                 "32fc1": (np.float32, 1)}[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = msg.data  # bytes from rospy, a uint8 array from rosbags
    data = (np.frombuffer(raw, np.uint8) if isinstance(raw, (bytes, bytearray, memoryview))
            else np.asarray(raw, np.uint8))
    item = np.dtype(dtype).itemsize
    if step < w * ch * item or data.size < h * step:
        raise ConfigError(f"{topic}: malformed image ({w}x{h}, step {step}, {data.size} bytes)")
    rows = data[: h * step].reshape(h, step)[:, : w * ch * item]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    img = np.ascontiguousarray(rows).view(dt).reshape((h, w, ch) if ch > 1 else (h, w))
    if enc == "bgr8":
        return np.ascontiguousarray(img[..., ::-1])
    if ch == 3:
        return np.ascontiguousarray(img)
    if enc in ("16uc1", "mono16"):
        return img.astype(np.float32) / np.float32(1000.0)
    depth = img.astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    return depth


def intrinsics_from_info(info) -> CameraIntrinsics:
    """Pinhole intrinsics from a ``sensor_msgs/CameraInfo`` (``K`` in ROS 1, ``k`` in ROS 2)."""
    k = np.asarray(info.k if hasattr(info, "k") else info.K, float)
    return CameraIntrinsics(width=int(info.width), height=int(info.height), fx=float(k[0]), fy=float(k[4]),
                            cx=float(k[2]), cy=float(k[5]))


def stamp_of(msg) -> float:
    """A message's ``header.stamp`` in seconds."""
    s = msg.header.stamp
    return float(s.sec) + 1e-9 * float(s.nanosec)
