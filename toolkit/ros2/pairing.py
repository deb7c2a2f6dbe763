"""RGB and depth paired by nearest capture time, within a tolerance, and the error of the pairing.

A RealSense streams colour and depth with their own clocks and rates (30 and
15 Hz, say); an RGB-D observation is a colour image and the depth image
nearest to it in `header.stamp`, if that is within the tolerance (default
20 ms). `PairingReport` sums up how far apart the pairs of a bag are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def nearest(sorted_ns: np.ndarray, time_ns: int) -> int | None:
    """Index of the time in `sorted_ns` (ascending int64) nearest to `time_ns` (the earlier on a tie)."""
    if sorted_ns.size == 0:
        return None
    i = int(np.searchsorted(sorted_ns, time_ns))
    if i == 0:
        return 0
    if i == sorted_ns.size:
        return i - 1
    return i - 1 if time_ns - sorted_ns[i - 1] <= sorted_ns[i] - time_ns else i


def pair_offsets_ns(color_ns: np.ndarray, depth_ns: np.ndarray) -> np.ndarray:
    """For every colour time, the signed offset (depth - colour, ns) of the nearest depth time."""
    depth = np.sort(np.asarray(depth_ns, dtype=np.int64))
    if depth.size == 0:
        return np.zeros(0, dtype=np.int64)
    color = np.asarray(color_ns, dtype=np.int64)
    i = np.clip(np.searchsorted(depth, color), 1, depth.size - 1) if depth.size > 1 else np.zeros_like(color)
    before = depth[np.maximum(i - 1, 0)]
    after = depth[i]
    pick = np.where(np.abs(color - before) <= np.abs(after - color), before, after)
    return pick - color


@dataclass(frozen=True)
class PairingReport:
    """How far apart colour and their nearest depth images are: every colour frame (`frames`), the share
    beyond the tolerance, the median / 95th percentile / largest |offset| in ms; and the observations'
    own pairs (`observation_ms`, one per trial)."""

    tolerance_ms: float
    frames: int
    unpaired: int
    median_ms: float
    p95_ms: float
    max_ms: float
    observation_ms: tuple[float, ...]

    @classmethod
    def of(
        cls, color_ns: np.ndarray, depth_ns: np.ndarray, *, tolerance_ns: int, observation_ns: Sequence[int]
    ) -> PairingReport:
        offsets = np.abs(pair_offsets_ns(color_ns, depth_ns)) / 1e6
        stats = (
            (float(np.median(offsets)), float(np.percentile(offsets, 95)), float(offsets.max()))
            if offsets.size
            else (float("nan"),) * 3
        )
        return cls(
            tolerance_ms=tolerance_ns / 1e6,
            frames=int(offsets.size),
            unpaired=int((offsets > tolerance_ns / 1e6).sum()),
            median_ms=stats[0],
            p95_ms=stats[1],
            max_ms=stats[2],
            observation_ms=tuple(abs(t) / 1e6 for t in observation_ns),
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "tolerance_ms": self.tolerance_ms,
            "color_frames": self.frames,
            "beyond_tolerance": self.unpaired,
            "median_ms": round(self.median_ms, 3),
            "p95_ms": round(self.p95_ms, 3),
            "max_ms": round(self.max_ms, 3),
            "observation_ms": [round(v, 3) for v in self.observation_ms],
        }

    def line(self) -> str:
        obs = max(self.observation_ms, default=float("nan"))
        return (
            f"RGB-D pairing (tolerance {self.tolerance_ms:g} ms): {self.frames} colour frames, median "
            f"{self.median_ms:.1f} ms, 95% {self.p95_ms:.1f} ms, max {self.max_ms:.1f} ms, "
            f"{self.unpaired} beyond tolerance; observations: max {obs:.1f} ms"
        )
