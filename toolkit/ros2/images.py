"""ROS 2 camera messages as the toolkit's arrays: colour, depth, camera info.

Colour: `sensor_msgs/Image` rgb8, bgr8, rgba8, bgra8, or a `CompressedImage`
(jpeg, png) -> (H, W, 3) uint8 RGB. Depth: `Image` 16UC1 (counts of the
mapping's `depth_unit_m`, 0 = no reading; mono16 is read the same way) or
32FC1 (metres; NaN, inf and <= 0 = no reading), or a `CompressedImage` of
image_transport's compressedDepth (16UC1 PNG) -> (H, W) float32 metres.
Camera info: `CameraModel` with the toolkit's `Intrinsics` (pixel centres
at +0.5: ROS puts them at integers, so cx, cy are K's plus 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import BagError
from toolkit.sim.cameras import Intrinsics

COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
# image_transport's compressedDepth puts a 12-byte header (format, then two floats) before the PNG.
_COMPRESSED_DEPTH_HEADER = 12
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}


@dataclass(frozen=True)
class CameraModel:
    """A camera's calibration from `sensor_msgs/CameraInfo`: pinhole intrinsics (pixel centres at +0.5),
    the distortion model and coefficients, and the optical frame the images are in."""

    intrinsics: Intrinsics
    distortion_model: str
    distortion: tuple[float, ...]
    frame_id: str

    @property
    def distorted(self) -> bool:
        return any(abs(d) > 1e-9 for d in self.distortion)

    def same_pinhole(self, other: CameraModel, *, tol_px: float = 1e-3) -> bool:
        a, b = self.intrinsics, other.intrinsics
        return (a.width, a.height) == (b.width, b.height) and all(
            abs(x - y) <= tol_px for x, y in ((a.fx, b.fx), (a.fy, b.fy), (a.cx, b.cx), (a.cy, b.cy))
        )


def camera_model(msg: Any, *, topic: str) -> CameraModel:
    k = [float(v) for v in msg.k]
    if len(k) != 9 or k[0] <= 0 or k[4] <= 0 or msg.width <= 0 or msg.height <= 0:
        raise BagError(f"{topic}: camera info without a calibration (K = {k}, {msg.width}x{msg.height})")
    intr = Intrinsics(
        width=int(msg.width), height=int(msg.height), fx=k[0], fy=k[4], cx=k[2] + 0.5, cy=k[5] + 0.5
    )
    return CameraModel(
        intr, str(msg.distortion_model), tuple(float(d) for d in msg.d), str(msg.header.frame_id)
    )


def decode_color(msg: Any, msgtype: str, *, topic: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a colour Image or CompressedImage."""
    import cv2

    if msgtype == COMPRESSED_IMAGE:
        bgr = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise BagError(f"{topic}: cannot decode a CompressedImage of format {msg.format!r}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    encoding = str(msg.encoding)
    if encoding not in _CHANNELS:
        raise BagError(
            f"{topic}: unknown colour encoding {encoding!r} (supported: {', '.join(COLOR_ENCODINGS)}, "
            "or a CompressedImage)"
        )
    pixels = _rows(msg, np.dtype(np.uint8), _CHANNELS[encoding], topic=topic)
    if encoding.startswith("bgr"):
        pixels = pixels[:, :, 2::-1]
    return np.ascontiguousarray(pixels[:, :, :3])


def decode_depth(msg: Any, msgtype: str, *, topic: str, depth_unit_m: float) -> np.ndarray:
    """(H, W) float32 metres of a depth Image or compressedDepth CompressedImage (0 = no reading)."""
    if msgtype == COMPRESSED_IMAGE:
        return _compressed_depth(msg, topic=topic, depth_unit_m=depth_unit_m)
    encoding = str(msg.encoding)
    if encoding in ("16UC1", "mono16"):
        order = ">" if msg.is_bigendian else "<"
        counts = _rows(msg, np.dtype(f"{order}u2"), 1, topic=topic)[:, :, 0]
        return _counts_to_m(counts, depth_unit_m)
    if encoding == "32FC1":
        order = ">" if msg.is_bigendian else "<"
        metres = _rows(msg, np.dtype(f"{order}f4"), 1, topic=topic)[:, :, 0].astype(np.float32)
        metres[~(np.isfinite(metres) & (metres > 0))] = 0.0
        return metres
    raise BagError(
        f"{topic}: unknown depth encoding {encoding!r} (supported: {', '.join(DEPTH_ENCODINGS)}, "
        "or a compressedDepth CompressedImage)"
    )


def _counts_to_m(counts: np.ndarray, depth_unit_m: float) -> np.ndarray:
    metres = counts.astype(np.float32)
    metres *= np.float32(depth_unit_m)
    return metres


def _compressed_depth(msg: Any, *, topic: str, depth_unit_m: float) -> np.ndarray:
    import cv2

    fmt = str(msg.format)
    if "compressedDepth" not in fmt or "16UC1" not in fmt:
        raise BagError(
            f"{topic}: unknown depth CompressedImage format {fmt!r} (supported: compressedDepth of 16UC1)"
        )
    data = np.asarray(msg.data, dtype=np.uint8)[_COMPRESSED_DEPTH_HEADER:]
    counts = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if counts is None or counts.dtype != np.uint16 or counts.ndim != 2:
        raise BagError(f"{topic}: cannot decode a compressedDepth image ({fmt!r})")
    return _counts_to_m(counts, depth_unit_m)


def _rows(msg: Any, dtype: np.dtype[Any], channels: int, *, topic: str) -> np.ndarray:
    """(H, W, channels) view of an Image's rows (its step may pad them)."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < row or data.size < step * h:
        raise BagError(
            f"{topic}: Image data too short for {w}x{h} {msg.encoding} (step {step}, {data.size} bytes)"
        )
    rows = data[: step * h].reshape(h, step)[:, :row]
    return np.ascontiguousarray(rows).view(dtype).reshape(h, w, channels)
