"""The four predefined camera poses and their intrinsics/extrinsics.

As in the paper, cameras look at the table from the front, back, left and
right. Extrinsics are given as `world_from_camera` 4x4 in the OpenCV camera
convention (x right, y down, z forward), which is what RGB-D consumers
(OpenCV, Rerun's default pinhole, ROS) expect; MuJoCo's own camera frame
(x right, y up, looking along -z) is converted here and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

VIEW_NAMES = ("front", "back", "left", "right")
DEFAULT_WIDTH, DEFAULT_HEIGHT = 640, 480
DEFAULT_FOVY_DEG = 45.0

# MuJoCo camera axes (x right, y up, -z forward) to OpenCV (x right, y down, z forward).
_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraPose:
    """A fixed camera looking at `target_m` from `pos_m` (world frame, metres)."""

    name: str
    pos_m: tuple[float, float, float]
    target_m: tuple[float, float, float]
    fovy_deg: float = DEFAULT_FOVY_DEG

    def world_from_mjcam_rotation(self) -> np.ndarray:
        """3x3 rotation whose columns are MuJoCo's camera axes in the world frame."""
        pos, target = np.asarray(self.pos_m), np.asarray(self.target_m)
        back = pos - target
        back /= np.linalg.norm(back)
        right = np.cross([0.0, 0.0, 1.0], back)
        right /= np.linalg.norm(right)
        up = np.cross(back, right)
        return np.stack([right, up, back], axis=1)

    def mj_quat(self) -> tuple[float, float, float, float]:
        """Orientation as a MuJoCo (w, x, y, z) quaternion."""
        import mujoco

        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.world_from_mjcam_rotation().ravel())
        w, x, y, z = (float(v) for v in quat)
        return (w, x, y, z)


def default_camera_poses(*, distance_m: float = 0.64, height_m: float = 0.6) -> tuple[CameraPose, ...]:
    """Front (+x), back (-x, over the robot's base), left (+y) and right (-y) views.

    The back camera sits higher so that it looks over the parked robot.
    """
    target = (0.0, 0.0, 0.02)
    return (
        CameraPose("front", (distance_m, 0.0, height_m), target),
        CameraPose("back", (-distance_m, 0.0, height_m + 0.25), target),
        CameraPose("left", (0.0, distance_m, height_m), target),
        CameraPose("right", (0.0, -distance_m, height_m), target),
    )


def novel_camera_poses() -> tuple[CameraPose, ...]:
    """Four views from where none of the default cameras look (diagonals, lower and higher): what a
    memorised object looks like from a view that was not memorised."""
    target = (0.0, 0.0, 0.02)
    return (
        CameraPose("front_left_low", (0.5, 0.5, 0.32), target),
        CameraPose("front_right_high", (0.36, -0.36, 0.92), target),
        CameraPose("back_left_high", (-0.3, 0.42, 0.95), target),
        CameraPose("right_low", (0.05, -0.72, 0.3), target),
    )


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; pixel (u, v) centres sit at integer + 0.5."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy_deg: float) -> Intrinsics:
        f = (height / 2) / math.tan(math.radians(fovy_deg) / 2)
        return cls(width=width, height=height, fx=f, fy=f, cx=width / 2, cy=height / 2)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    def to_dict(self) -> dict[str, float | int]:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
        }


def world_from_camera(pose_pos_m: np.ndarray, world_from_mjcam: np.ndarray) -> np.ndarray:
    """4x4 world_from_camera in the OpenCV convention from a MuJoCo camera's pose."""
    out = np.eye(4)
    out[:3, :3] = world_from_mjcam @ _MJ_TO_CV
    out[:3, 3] = pose_pos_m
    return out


def backproject(depth_m: np.ndarray, intrinsics: Intrinsics, world_from_cam: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) for every pixel of a metric depth image (0 = no reading -> NaN)."""
    h, w = depth_m.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = np.where(depth_m > 0, depth_m, np.nan)
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    cam = np.stack([x, y, z], axis=-1)
    return cam @ world_from_cam[:3, :3].T + world_from_cam[:3, 3]
