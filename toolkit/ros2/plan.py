"""Everything about a bag that can be checked before a byte is written: `plan_bag` -> `BagPlan`.

It opens the bag, checks that every topic the mapping names is there with
the right message type, reads the small topics (camera info, tf, joint
states, instructions), checks the first colour and depth images (encoding,
size), and settles how depth meets colour (the same pinhole, or registered
through tf, or a refusal) and where the camera is (tf or a fixed pose).
Anything wrong is a BagError naming the bag, the topic and the fix.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import BagError
from toolkit.ros2.bag import Bag, BagTopic, bag_sha256, bag_size_bytes, stamp_ns
from toolkit.ros2.images import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMAGE,
    CameraModel,
    camera_model,
    decode_color,
    decode_depth,
)
from toolkit.ros2.mapping import Mapping
from toolkit.ros2.split import TimedInstruction, TrialWindow, read_sidecar, split_trials
from toolkit.ros2.transforms import TransformBuffer
from toolkit.sim.robot import JointState

JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)


@dataclass(frozen=True)
class BagPlan:
    """A checked bag: its identity, the camera models, the small topics' content and the trials.

    `color_from_depth` is None when depth is already registered to colour (the same pinhole).
    """

    path: Path
    sha256: str
    storage: str
    size_bytes: int
    topics: dict[str, BagTopic]
    color: CameraModel
    depth: CameraModel | None
    color_from_depth: np.ndarray | None
    tf: TransformBuffer
    joints: tuple[JointState, ...]
    trials: tuple[TrialWindow, ...]
    mapping: Mapping

    def world_from_camera(self, time_ns: int) -> np.ndarray:
        """The colour camera's pose in the world (4x4, OpenCV axes) at `time_ns`."""
        cam = self.mapping.camera
        if cam.world_from_camera:
            return np.asarray(cam.world_from_camera, dtype=np.float64).reshape(4, 4)
        pose = self.tf.lookup(cam.world_frame, self.color.frame_id, time_ns)
        if pose is None:
            raise BagError(
                f"{self.path}: tf does not connect {cam.world_frame!r} to the colour frame "
                f"{self.color.frame_id!r} (frames in tf: {', '.join(sorted(self.tf.parents)) or 'none'}); "
                "record /tf_static, or set [camera] world_frame or world_from_camera in the mapping"
            )
        return pose


def plan_bag(path: Path, mapping: Mapping) -> BagPlan:
    """Check one bag against the mapping and read its small topics (module docstring)."""
    from toolkit.ros2.bag import open_bag

    with open_bag(path, ros_distro=mapping.bag.ros_distro) as bag:
        topics = bag.topics()
        _check_topics(bag, topics, mapping)
        small = _read_small_topics(bag, topics, mapping)
        color = _camera(small, mapping.camera.color_info, path)
        depth = _camera(small, mapping.camera.depth_info, path) if mapping.camera.depth_info else None
        instructions = _instructions(small, mapping, bag)
        trials = split_trials(
            instructions,
            mapping.trials,
            bag_start_ns=bag.start_time_ns,
            bag_end_ns=bag.end_time_ns,
            where=str(path),
        )
        tf = TransformBuffer()
        tf.add_all(small.get(mapping.robot.tf_static, []), static=True)
        tf.add_all(small.get(mapping.robot.tf, []), static=False)
        plan = BagPlan(
            path=path,
            sha256=bag_sha256(path),
            storage=bag.storage,
            size_bytes=bag_size_bytes(path),
            topics=topics,
            color=color,
            depth=depth,
            color_from_depth=_registration(color, depth, tf, path, mapping),
            tf=tf,
            joints=tuple(_joint_states(small.get(mapping.robot.joints, []))),
            trials=tuple(trials),
            mapping=mapping,
        )
        _check_first_images(bag, topics, plan)
    for trial in plan.trials:
        plan.world_from_camera(trial.start_ns)  # a pose for every trial, or a BagError now
    return plan


def _mapped_topics(mapping: Mapping) -> dict[str, tuple[str, tuple[str, ...]]]:
    """key in the mapping -> (topic, the message types it may carry), for every topic it names."""
    cam, robot = mapping.camera, mapping.robot
    named = {
        "[camera] color": (cam.color, IMAGE_TYPES),
        "[camera] depth": (cam.depth, IMAGE_TYPES),
        "[camera] color_info": (cam.color_info, (CAMERA_INFO,)),
        "[camera] depth_info": (cam.depth_info, (CAMERA_INFO,)),
        "[robot] joints": (robot.joints, (JOINT_STATE,)),
        "[instruction] topic": (mapping.instruction.topic, (STRING,)),
    }
    return {key: value for key, value in named.items() if value[0]}


def _check_topics(bag: Bag, topics: dict[str, BagTopic], mapping: Mapping) -> None:
    listing = ", ".join(f"{t.topic} ({t.msgtype})" for t in sorted(topics.values(), key=lambda t: t.topic))
    for key, (topic, types) in _mapped_topics(mapping).items():
        found = topics.get(topic)
        what = "camera info" if types == (CAMERA_INFO,) else "topic"
        if found is None:
            raise BagError(
                f"{bag.path}: the mapping's {key} names {topic}, which the bag does not have "
                f"(no {what} there); the bag's topics: {listing or 'none'}"
            )
        if found.msgtype not in types:
            raise BagError(
                f"{bag.path}: {topic} ({key}) carries {found.msgtype}, expected {' or '.join(types)}"
            )
        if found.count == 0:
            raise BagError(f"{bag.path}: {topic} ({key}) has no messages (no {what} recorded)")
    for key, topic in (("[robot] tf", mapping.robot.tf), ("[robot] tf_static", mapping.robot.tf_static)):
        found = topics.get(topic)
        if found is not None and found.msgtype != TF_MESSAGE:
            raise BagError(f"{bag.path}: {topic} ({key}) carries {found.msgtype}, expected {TF_MESSAGE}")


def _read_small_topics(bag: Bag, topics: dict[str, BagTopic], mapping: Mapping) -> dict[str, list[Any]]:
    """The small topics' messages by topic; a String keeps its receive time beside it."""
    robot = mapping.robot
    wanted = [
        t
        for t in (
            mapping.camera.color_info,
            mapping.camera.depth_info,
            robot.joints,
            robot.tf,
            robot.tf_static,
            mapping.instruction.topic,
        )
        if t and t in topics
    ]
    out: dict[str, list[Any]] = {t: [] for t in wanted}
    for m in bag.messages(wanted):
        out[m.topic].append((m.log_time_ns, m.msg) if m.topic == mapping.instruction.topic else m.msg)
    return out


def _camera(small: dict[str, list[Any]], topic: str, path: Path) -> CameraModel:
    models = [camera_model(msg, topic=topic) for msg in small.get(topic, [])[:1]]
    if not models:
        raise BagError(f"{path}: no camera info on {topic}")
    return models[0]


def _instructions(small: dict[str, list[Any]], mapping: Mapping, bag: Bag) -> list[TimedInstruction]:
    if mapping.instruction.topic:
        found = [
            TimedInstruction(t, str(msg.data).strip())
            for t, msg in small.get(mapping.instruction.topic, [])
            if str(msg.data).strip()
        ]
    else:
        sidecar = mapping.sidecar_path()
        assert sidecar is not None  # the mapping requires a topic or a sidecar
        found = read_sidecar(sidecar)
    return [i for i in found if bag.start_time_ns <= i.time_ns <= bag.end_time_ns]


def _registration(
    color: CameraModel, depth: CameraModel | None, tf: TransformBuffer, path: Path, mapping: Mapping
) -> np.ndarray | None:
    cam = mapping.camera
    for model, which in ((color, "colour"), (depth, "depth")):
        if model is not None and model.distorted and cam.distortion == "refuse":
            raise BagError(
                f"{path}: the {which} camera info says the images are distorted ({model.distortion_model} "
                f"{list(model.distortion)}); the toolkit's observations are pinhole images: rectify them "
                '(image_proc) or set [camera] distortion = "ignore" in the mapping'
            )
    if depth is None or depth.same_pinhole(color):
        return None
    color_from_depth = tf.lookup(color.frame_id, depth.frame_id, 0)
    if color_from_depth is None:
        d, c = depth.intrinsics, color.intrinsics
        raise BagError(
            f"{path}: depth ({depth.frame_id!r}, {d.width}x{d.height}, fx {d.fx:.1f}) and colour "
            f"({color.frame_id!r}, {c.width}x{c.height}, fx {c.fx:.1f}) are different cameras, and tf "
            "does not say where one is from the other, so depth cannot be registered to colour: record "
            "/tf_static, or the driver's aligned depth (RealSense: align_depth.enable:=true)"
        )
    return color_from_depth


def _joint_states(messages: list[Any]) -> list[JointState]:
    """JointStates at their stamps; velocities by finite differences where the bag has none."""
    out: list[JointState] = []
    previous: JointState | None = None
    for msg in messages:
        names = tuple(str(n) for n in msg.name)
        positions = tuple(float(p) for p in msg.position)
        velocities = tuple(float(v) for v in msg.velocity)
        t = stamp_ns(msg.header)
        if len(velocities) != len(positions):
            dt = None if previous is None or previous.names != names else (t - previous.time_ns) / 1e9
            velocities = tuple(
                0.0 if not dt or dt <= 0 else (p - q) / dt
                for p, q in zip(positions, previous.positions if previous else positions, strict=True)
            )
        if len(names) != len(positions):
            continue  # a state without a name per position cannot be told apart
        state = JointState(t, names, positions, velocities)
        out.append(state)
        previous = state
    return sorted(out, key=lambda s: s.time_ns)


def _check_first_images(bag: Bag, topics: dict[str, BagTopic], plan: BagPlan) -> None:
    """Decode the first colour and depth image: a bad encoding or size stops the import here."""
    cam = plan.mapping.camera
    color_msg = _first(bag, cam.color)
    rgb = decode_color(color_msg, topics[cam.color].msgtype, topic=cam.color)
    c = plan.color.intrinsics
    if rgb.shape[:2] != (c.height, c.width):
        raise BagError(
            f"{plan.path}: {cam.color} images are {rgb.shape[1]}x{rgb.shape[0]}, its camera info "
            f"{cam.color_info} says {c.width}x{c.height}"
        )
    depth_msg = _first(bag, cam.depth)
    depth = decode_depth(depth_msg, topics[cam.depth].msgtype, topic=cam.depth, depth_unit_m=cam.depth_unit_m)
    expected = plan.depth.intrinsics if plan.depth is not None else c
    if depth.shape != (expected.height, expected.width):
        fix = (
            f"its camera info {cam.depth_info} says {expected.width}x{expected.height}"
            if plan.depth is not None
            else f"the colour camera is {c.width}x{c.height}: name the depth camera info as [camera] "
            "depth_info so that depth can be registered"
        )
        raise BagError(f"{plan.path}: {cam.depth} images are {depth.shape[1]}x{depth.shape[0]}; {fix}")


def _first(bag: Bag, topic: str) -> Any:
    messages = bag.messages([topic])
    try:
        return next(messages).msg
    finally:
        messages.close()
