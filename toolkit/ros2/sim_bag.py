"""ROS 2 bags written from rendered sim scenes, made to look like a RealSense recording: `write_sim_bag`.

The tests and the import benchmark need bags whose every property is known,
and no ROS: each trial's scene is rendered once (the world is still while
the camera films it), then streamed as a real camera would give it: colour
as `bgr8` at one rate, depth as `16UC1` millimetres (or `32FC1` metres) at
another, their clocks a few milliseconds apart and jittered; depth with
noise that grows with distance squared, dropped pixels, holes and missing
readings along depth edges, as structured-light and stereo cameras have;
camera info with every image; the camera's mount on `/tf_static`; joint
states at 50 Hz that move in the second half of a trial; the instruction on
`/instruction` (std_msgs/String). Topics follow the realsense2_camera
driver's names. The bag is MCAP or SQLite 3 (`storage`), both rosbag2
folders with `metadata.yaml`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.recording.schema import quat_xyzw_from_rotation
from toolkit.sim.scene import SceneSpec

NS_PER_S = 1_000_000_000
WORLD_FRAME = "base_link"
COLOR_FRAME = "camera_color_optical_frame"
DEPTH_FRAME = "camera_depth_optical_frame"
COLOR_TOPIC = "/camera/camera/color/image_raw"
COLOR_INFO_TOPIC = "/camera/camera/color/camera_info"
ALIGNED_DEPTH_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"
ALIGNED_DEPTH_INFO_TOPIC = "/camera/camera/aligned_depth_to_color/camera_info"
DEPTH_TOPIC = "/camera/camera/depth/image_rect_raw"
DEPTH_INFO_TOPIC = "/camera/camera/depth/camera_info"
JOINTS_TOPIC = "/joint_states"
INSTRUCTION_TOPIC = "/instruction"
# The recorder receives an image this long after its capture (USB transfer and the driver).
RECEIVE_LATENCY_NS = 8_000_000


@dataclass(frozen=True)
class CameraLook:
    """How the fake RealSense streams. `depth_size` None: depth aligned to colour (the driver's
    aligned_depth_to_color topic, same intrinsics); (w, h): a separate depth camera at the same pose
    with its own intrinsics, registered by the importer (`depth_tf` says whether /tf_static links the two
    optical frames)."""

    width: int = 640
    height: int = 480
    color_hz: float = 30.0
    depth_hz: float = 15.0
    depth_offset_ms: float = 6.0
    jitter_ms: float = 1.5
    color_encoding: str = "bgr8"
    depth_encoding: str = "16UC1"
    depth_size: tuple[int, int] | None = None
    depth_tf: bool = True
    camera_info: bool = True
    hole_fraction: float = 0.01


@dataclass(frozen=True)
class SimBagTrial:
    """One trial of the bag: a settled scene, the instruction said `instruction_delay_s` into it."""

    scene: SceneSpec
    instruction: str
    duration_s: float = 1.5
    instruction_delay_s: float = 0.3


@dataclass(frozen=True)
class SimBagInfo:
    """What was written: the bag folder, each instruction's time (ns), frame counts, and per trial the
    depth the camera saw at colour resolution before noise (metres; for checks only)."""

    path: Path
    instruction_ns: tuple[int, ...]
    color_frames: int
    depth_frames: int
    clean_depth_m: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class _Rendered:
    rgb: np.ndarray
    depth_m: np.ndarray  # at the depth camera's size
    clean_depth_m: np.ndarray  # at colour size
    color_k: Any
    depth_k: Any
    world_from_camera: np.ndarray


def write_sim_bag(
    path: Path,
    trials: Sequence[SimBagTrial],
    *,
    camera: CameraLook = CameraLook(),
    storage: str = "mcap",
    view: str = "front",
    seed: int = 0,
    start_ns: int = 1_760_000_000 * NS_PER_S,
    instruction_topic: bool = True,
) -> SimBagInfo:
    """Render `trials` and write them as one rosbag2 folder at `path` (which must not exist)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from toolkit.ros2.bag import typestore_for

    ts = typestore_for("humble")
    rng = np.random.default_rng(seed)
    rendered = [_render(t.scene, view, camera) for t in trials]
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    messages: list[tuple[int, str, str, Any]] = []
    instruction_ns, t0 = [], start_ns
    for trial, scene in zip(trials, rendered, strict=True):
        end = t0 + round(trial.duration_s * NS_PER_S)
        said = t0 + round(trial.instruction_delay_s * NS_PER_S)
        instruction_ns.append(said)
        messages += _camera_messages(ts, scene, camera, t0, end, rng)
        messages += _joint_messages(ts, t0, end)
        if instruction_topic:
            messages.append(
                (
                    said,
                    INSTRUCTION_TOPIC,
                    "std_msgs/msg/String",
                    ts.types["std_msgs/msg/String"](data=trial.instruction),
                )
            )
        t0 = end
    messages.append((start_ns, "/tf_static", "tf2_msgs/msg/TFMessage", _static_tf(ts, rendered[0], camera)))
    messages.sort(key=lambda m: m[0])
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections: dict[str, Any] = {}
        for time_ns, topic, msgtype, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(connections[topic], time_ns, ts.serialize_cdr(msg, msgtype))
    counts = {t: sum(1 for m in messages if m[1] == t) for t in {m[1] for m in messages}}
    depth_topic = DEPTH_TOPIC if camera.depth_size else ALIGNED_DEPTH_TOPIC
    return SimBagInfo(
        path,
        tuple(instruction_ns),
        counts.get(COLOR_TOPIC, 0),
        counts.get(depth_topic, 0),
        tuple(r.clean_depth_m for r in rendered),
    )


def _render(scene: SceneSpec, view: str, camera: CameraLook) -> _Rendered:
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild

    world = rebuild(scene, default_catalog())
    with SceneRenderer(world, width=camera.width, height=camera.height, amodal=False) as renderer:
        frame = renderer.render_view(view)
    depth, depth_k = frame.depth_m, frame.intrinsics
    if camera.depth_size is not None:
        width, height = camera.depth_size
        with SceneRenderer(world, width=width, height=height, amodal=False) as renderer:
            small = renderer.render_view(view)
        depth, depth_k = small.depth_m, small.intrinsics
    return _Rendered(frame.rgb, depth, frame.depth_m, frame.intrinsics, depth_k, frame.world_from_camera)


def _times(
    start: int, end: int, hz: float, offset_ns: int, jitter_ns: float, rng: np.random.Generator
) -> Iterator[int]:
    period = NS_PER_S / hz
    k = 0
    while (t := start + offset_ns + round(k * period)) < end:
        yield t + round(rng.normal(0.0, jitter_ns))
        k += 1


def _camera_messages(
    ts: Any, scene: _Rendered, camera: CameraLook, start: int, end: int, rng: np.random.Generator
) -> list[tuple[int, str, str, Any]]:
    out: list[tuple[int, str, str, Any]] = []
    jitter = camera.jitter_ms * 1e6
    separate = camera.depth_size is not None
    depth_topic = DEPTH_TOPIC if separate else ALIGNED_DEPTH_TOPIC
    depth_info_topic = DEPTH_INFO_TOPIC if separate else ALIGNED_DEPTH_INFO_TOPIC
    depth_frame = DEPTH_FRAME if separate else COLOR_FRAME
    for t in _times(start, end, camera.color_hz, 0, jitter, rng):
        noisy = np.clip(
            scene.rgb.astype(np.int16) + rng.normal(0, 2.0, scene.rgb.shape).astype(np.int16), 0, 255
        )
        pixels = noisy.astype(np.uint8)
        if camera.color_encoding == "bgr8":
            pixels = np.ascontiguousarray(pixels[:, :, ::-1])
        out.append(
            (
                t + RECEIVE_LATENCY_NS,
                COLOR_TOPIC,
                "sensor_msgs/msg/Image",
                _image(ts, t, COLOR_FRAME, pixels, camera.color_encoding),
            )
        )
        if camera.camera_info:
            out.append(
                (
                    t + RECEIVE_LATENCY_NS,
                    COLOR_INFO_TOPIC,
                    "sensor_msgs/msg/CameraInfo",
                    _info(ts, t, COLOR_FRAME, scene.color_k),
                )
            )
    for t in _times(start, end, camera.depth_hz, round(camera.depth_offset_ms * 1e6), jitter, rng):
        depth = _realsense_depth(scene.depth_m, rng, camera.hole_fraction)
        if camera.depth_encoding == "16UC1":
            pixels = np.rint(depth * 1000.0).astype(np.uint16)
        else:
            pixels = np.where(depth > 0, depth, np.nan).astype(np.float32)
        out.append(
            (
                t + RECEIVE_LATENCY_NS,
                depth_topic,
                "sensor_msgs/msg/Image",
                _image(ts, t, depth_frame, pixels, camera.depth_encoding),
            )
        )
        if camera.camera_info:
            out.append(
                (
                    t + RECEIVE_LATENCY_NS,
                    depth_info_topic,
                    "sensor_msgs/msg/CameraInfo",
                    _info(ts, t, depth_frame, scene.depth_k),
                )
            )
    return out


def _realsense_depth(depth_m: np.ndarray, rng: np.random.Generator, hole_fraction: float) -> np.ndarray:
    """Depth as a stereo camera gives it: noise ~ z^2, dropped pixels, holes, no reading at depth edges."""
    out = depth_m + rng.normal(0.0, 1.0, depth_m.shape) * (0.001 + 0.002 * depth_m**2)
    out[depth_m <= 0] = 0.0
    out[rng.random(depth_m.shape) < hole_fraction] = 0.0
    h, w = depth_m.shape
    for _ in range(3):
        cy, cx = rng.integers(0, h), rng.integers(0, w)
        ry, rx = rng.integers(3, max(4, h // 40)), rng.integers(3, max(4, w // 40))
        yy, xx = np.ogrid[:h, :w]
        out[((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1.0] = 0.0
    edges = np.zeros_like(depth_m, dtype=bool)
    edges[:, 1:] |= np.abs(np.diff(depth_m, axis=1)) > 0.03
    edges[1:, :] |= np.abs(np.diff(depth_m, axis=0)) > 0.03
    out[edges & (rng.random(depth_m.shape) < 0.6)] = 0.0
    return np.clip(out, 0.0, 65.0).astype(np.float32)


def _header(ts: Any, time_ns: int, frame: str) -> Any:
    sec, nsec = divmod(time_ns, NS_PER_S)
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    return ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _image(ts: Any, time_ns: int, frame: str, pixels: np.ndarray, encoding: str) -> Any:
    h, w = pixels.shape[:2]
    data = np.frombuffer(np.ascontiguousarray(pixels).tobytes(), dtype=np.uint8)
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, time_ns, frame),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=data.size // h,
        data=data,
    )


def _info(ts: Any, time_ns: int, frame: str, k: Any) -> Any:
    # ROS puts pixel centres at integer coordinates, the toolkit at +0.5.
    cx, cy = k.cx - 0.5, k.cy - 0.5
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return ts.types["sensor_msgs/msg/CameraInfo"](
        header=_header(ts, time_ns, frame),
        height=k.height,
        width=k.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array([k.fx, 0, cx, 0, k.fy, cy, 0, 0, 1], dtype=np.float64),
        r=np.eye(3).ravel(),
        p=np.array([k.fx, 0, cx, 0, 0, k.fy, cy, 0, 0, 0, 1, 0], dtype=np.float64),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def _transform(ts: Any, parent: str, child: str, parent_from_child: np.ndarray, time_ns: int) -> Any:
    q = quat_xyzw_from_rotation(parent_from_child[:3, :3])
    t = parent_from_child[:3, 3]
    return ts.types["geometry_msgs/msg/TransformStamped"](
        header=_header(ts, time_ns, parent),
        child_frame_id=child,
        transform=ts.types["geometry_msgs/msg/Transform"](
            translation=ts.types["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
            rotation=ts.types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def _static_tf(ts: Any, scene: _Rendered, camera: CameraLook) -> Any:
    transforms = [_transform(ts, WORLD_FRAME, COLOR_FRAME, scene.world_from_camera, 0)]
    if camera.depth_size is not None and camera.depth_tf:
        transforms.append(_transform(ts, COLOR_FRAME, DEPTH_FRAME, np.eye(4), 0))
    return ts.types["tf2_msgs/msg/TFMessage"](transforms=transforms)


def _joint_messages(ts: Any, start: int, end: int) -> list[tuple[int, str, str, Any]]:
    from toolkit.sim.panda import JOINT_NAMES

    out = []
    middle = (start + end) // 2
    for t in range(start, end, NS_PER_S // 50):
        phase = max(0.0, (t - middle) / NS_PER_S)
        positions = np.array([0.0, -0.8, 0.0, -2.4, 0.0, 1.6, 0.8]) + 0.3 * phase
        msg = ts.types["sensor_msgs/msg/JointState"](
            header=_header(ts, t, ""),
            name=list(JOINT_NAMES),
            position=positions,
            velocity=np.full(7, 0.3 if phase > 0 else 0.0),
            effort=np.zeros(0),
        )
        out.append((t + 1_000_000, JOINTS_TOPIC, "sensor_msgs/msg/JointState", msg))
    return out
