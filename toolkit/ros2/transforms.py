"""A small tf buffer: `tf2_msgs/TFMessage` transforms, looked up as 4x4 matrices between frames.

Each transform is the child's pose in its parent (`parent_from_child`), as
tf2 defines it. Static transforms hold at every time; a dynamic one is taken
as the latest at or before the asked time (or the first, before it begins):
no interpolation, since the camera's mount is static in the recordings this
serves and a hand's pose is logged for people to look at.
"""

from __future__ import annotations

import bisect
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.recording.schema import rotation_from_quat_xyzw
from toolkit.ros2.bag import stamp_ns

_MAX_DEPTH = 64


@dataclass
class TransformBuffer:
    """child frame -> its parent and its poses in time."""

    parents: dict[str, str] = field(default_factory=dict)
    static: dict[str, np.ndarray] = field(default_factory=dict)
    times: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    poses: dict[str, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))

    def add(self, msg: Any, *, static: bool) -> None:
        """Every transform of a TFMessage (dynamic ones are kept sorted by time per child)."""
        for tf in msg.transforms:
            child, parent = _frame(tf.child_frame_id), _frame(tf.header.frame_id)
            self.parents[child] = parent
            matrix = _matrix(tf.transform)
            if static:
                self.static[child] = matrix
                continue
            t = stamp_ns(tf.header)
            times = self.times[child]
            index = bisect.bisect_right(times, t)
            times.insert(index, t)
            self.poses[child].insert(index, matrix)

    def add_all(self, messages: Iterable[Any], *, static: bool) -> None:
        for msg in messages:
            self.add(msg, static=static)

    def lookup(self, target: str, source: str, time_ns: int) -> np.ndarray | None:
        """`target_from_source` (4x4) at `time_ns`, or None when tf does not connect the two frames."""
        target, source = _frame(target), _frame(source)
        up_source = self._to_root(source, time_ns)
        up_target = self._to_root(target, time_ns)
        if up_source is None or up_target is None or up_source[0] != up_target[0]:
            return None
        root_from_source, root_from_target = up_source[1], up_target[1]
        return np.linalg.inv(root_from_target) @ root_from_source

    def _to_root(self, frame: str, time_ns: int) -> tuple[str, np.ndarray] | None:
        out = np.eye(4)
        for _ in range(_MAX_DEPTH):
            parent = self.parents.get(frame)
            if parent is None:
                return frame, out
            pose = self._pose(frame, time_ns)
            if pose is None:
                return None
            out = pose @ out
            frame = parent
        return None  # a loop in the tree

    def _pose(self, child: str, time_ns: int) -> np.ndarray | None:
        if child in self.static:
            return self.static[child]
        times = self.times.get(child)
        if not times:
            return None
        index = max(0, bisect.bisect_right(times, time_ns) - 1)
        return self.poses[child][index]


def _frame(name: str) -> str:
    return str(name).lstrip("/")  # tf2 frame ids carry no leading slash; old bags sometimes do


def _matrix(transform: Any) -> np.ndarray:
    t, q = transform.translation, transform.rotation
    out = np.eye(4)
    out[:3, :3] = rotation_from_quat_xyzw(np.array([q.x, q.y, q.z, q.w], dtype=np.float64))
    out[:3, 3] = [t.x, t.y, t.z]
    return out
