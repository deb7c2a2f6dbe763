"""What a camera gives: one RGB-D image with its calibration and time, and nothing of the simulator.

`Observation` is the only image type that trials, skills and models see. The
simulator's answers for the same view (instance masks, true boxes, ids) are a
separate `toolkit.sim.render.ViewTruth`, which only the judge reads (the
success check, scoring, the ground-truth topic of a recording). A recording
from a real robot fills an `Observation` the same way (RealSense RGB-D,
its intrinsics and the camera's pose), so nothing downstream depends on
MuJoCo being there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from toolkit.sim.cameras import Intrinsics


@dataclass(frozen=True)
class Observation:
    """One camera image.

    rgb (H, W, 3) uint8; depth_m (H, W) float32 metres along the optical axis,
    0 = no reading; intrinsics: pinhole, pixel centres at +0.5;
    world_from_camera 4x4 in the OpenCV convention (x right, y down, z
    forward); time_ns: capture time, nanoseconds since the epoch (0 when
    unknown, e.g. a dataset image).
    """

    view: str
    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: Intrinsics
    world_from_camera: np.ndarray
    time_ns: int = 0


# Depth cameras (RealSense z16) and our recordings give whole millimetres.
DEPTH_UNIT_M = 0.001  # a millimetre
_MAX_MM = np.iinfo(np.uint16).max


def depth_to_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres of metric depth (0 stays 0 = no reading; NaN, infinite, negative or
    beyond 65.535 m -> 0).

    Computed in the input's float precision (float32 for an Observation), rounded half to even.
    Two passes write arrays (the division, the cast) and the rest works in place; the masking of
    readings out of range runs only when the minimum or maximum says there is one (NaN propagates
    through both), which a rendered or camera depth rarely has.
    """
    depth = np.asarray(depth_m)
    mm = np.divide(depth, DEPTH_UNIT_M, dtype=np.result_type(depth.dtype, np.float32))
    np.rint(mm, out=mm)
    if mm.size and not (mm.min() >= 0 and mm.max() <= _MAX_MM):
        mm[~((mm >= 0) & (mm <= _MAX_MM))] = 0  # the comparisons are False for NaN
    return mm.astype(np.uint16)


def depth_from_millimetres(depth_mm: np.ndarray) -> np.ndarray:
    """(H, W) float32 metres of uint16 millimetres; `depth_from_millimetres(depth_to_millimetres(d))`
    is what a millimetre depth camera would have given, and is a fixed point of the pair."""
    metres = np.asarray(depth_mm).astype(np.float32)  # a new array, divided in place
    metres /= np.float32(1000.0)
    return metres


def quantised(observation: Observation) -> Observation:
    """The observation with its depth at whole millimetres, as a depth camera gives it and as a
    recording stores it, so that a replay sees exactly what the models saw."""
    depth = depth_from_millimetres(depth_to_millimetres(observation.depth_m))
    return dataclasses.replace(observation, depth_m=depth)
