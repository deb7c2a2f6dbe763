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
