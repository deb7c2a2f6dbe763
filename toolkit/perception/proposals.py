"""Class-agnostic object proposals from one RGB-D image (the role UOIS plays in the paper).

No simulator ground truth is used: the table plane is fitted by RANSAC on
back-projected points, pixels standing above it are grouped into instances
by connected components on the image grid, cut where the depth jumps
(occlusion boundaries), and each group becomes a box and a mask. The robot
is rejected as a group that touches the image border or is taller or wider
than any tabletop object.

Frames and units: points are in the camera frame (OpenCV: x right, y down,
z forward), metres; the plane is `n . p + d = 0` with `n` a unit normal
pointing to the camera's side (heights above the table are positive).
Boxes are pixel `xyxy` floats (pixel edges, x1/y1 exclusive) in the input
image; masks are (H, W) bool at the input resolution.

Speed: the plane is fitted on a 4x-strided point subset, clustering runs at
half resolution (`cluster_stride`), masks are upsampled and trimmed with the
full-resolution height test.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from toolkit.errors import PerceptionError
from toolkit.sim.cameras import Intrinsics


@dataclass(frozen=True)
class ProposalConfig:
    """Tuning of `propose`; distances in metres, pixel counts at full resolution."""

    plane_stride: int = 4
    cluster_stride: int = 2
    ransac_iterations: int = 80
    ransac_points: int = 3000
    plane_tolerance_m: float = 0.006
    # With world_from_camera, plane hypotheses must face up within this angle.
    max_tilt_deg: float = 25.0
    min_height_m: float = 0.006
    max_height_m: float = 0.6
    # Neighbours (at cluster_stride) whose depths differ by more than this plus a share of the
    # depth are cut apart: 3.8 cm at 0.9 m. A finer cut (full resolution, 1.5 cm + 1.5%)
    # separates more occluded objects from what stands in front of them, but splits more
    # objects that hide a part of themselves (a curved banana, a mug's handle):
    # bench/bench_proposals.py measures both side by side.
    depth_jump_m: float = 0.02
    depth_jump_rel: float = 0.02
    min_pixels: int = 90
    # Groups touching the image border (within border_px) are dropped, and so is any
    # group this tall or this wide: the robot, not an object (the tallest object is 0.26 m; a
    # rotated tray spans 0.47 m corner to corner in a camera-aligned box).
    border_px: int = 2
    robot_min_height_m: float = 0.35
    robot_min_extent_m: float = 0.6
    seed: int = 0

    def __post_init__(self) -> None:
        if self.plane_stride < 1 or self.cluster_stride < 1:
            raise PerceptionError("proposal strides must be >= 1")
        if not 0 < self.min_height_m < self.max_height_m:
            raise PerceptionError("need 0 < min_height_m < max_height_m")


@dataclass(frozen=True)
class Proposal:
    """One object candidate.

    box_xyxy: pixel edges in the input image; mask: (H, W) bool; score in
    [0, 1] grows with the number of supporting points (a size prior, not a
    calibrated probability); n_points: depth points (full-resolution pixels)
    in the mask.
    """

    box_xyxy: tuple[float, float, float, float]
    mask: np.ndarray
    score: float
    n_points: int


@dataclass(frozen=True)
class TablePlane:
    """`normal . p + offset = 0` in the camera frame; normal points towards the camera."""

    normal: np.ndarray
    offset: float
    inlier_fraction: float

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Signed height (metres) of camera-frame points (..., 3) above the plane."""
        return np.asarray(points @ self.normal + self.offset)


def propose(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    *,
    world_from_camera: np.ndarray | None = None,
    config: ProposalConfig = ProposalConfig(),
) -> list[Proposal]:
    """Object proposals of one RGB-D image, largest first.

    rgb (H, W, 3) uint8 (checked for shape only: the current cut uses depth);
    depth_m (H, W) metres along the camera axis, 0 = no reading.
    `world_from_camera` (4x4, OpenCV camera convention) is optional: when
    given, it only constrains the plane to face up in the world; the plane's
    height is still estimated.
    """
    _check_inputs(rgb, depth_m, intrinsics)
    rays = _pixel_rays(intrinsics, depth_m.shape)
    plane = fit_table_plane(depth_m, rays, world_from_camera=world_from_camera, config=config)
    height_full = _height_map(plane, depth_m, rays)
    above_full = (height_full > config.min_height_m) & (height_full < config.max_height_m)
    s = config.cluster_stride
    depth_small = np.ascontiguousarray(depth_m[s // 2 :: s, s // 2 :: s])
    groups = above_full[s // 2 :: s, s // 2 :: s] & ~_far_side_of_jumps(depth_small, config)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(groups.astype(np.uint8), connectivity=4)
    out: list[Proposal] = []
    for k in range(1, count):
        x, y, w, h, area = (int(v) for v in stats[k])
        if area * s * s < config.min_pixels:
            continue
        group = np.zeros(labels.shape, dtype=bool)
        group[y : y + h, x : x + w] = labels[y : y + h, x : x + w] == k
        bounds = (y, y + h, x, x + w)
        proposal = _proposal_of(group, bounds, above_full, height_full, depth_m, rays, s, config)
        if proposal is not None:
            out.append(proposal)
    return sorted(out, key=lambda p: -p.n_points)


def propose_boxes(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    *,
    world_from_camera: np.ndarray | None = None,
    config: ProposalConfig = ProposalConfig(),
) -> np.ndarray:
    """Boxes of `propose` as an (N, 4) float32 array of pixel xyxy."""
    proposals = propose(rgb, depth_m, intrinsics, world_from_camera=world_from_camera, config=config)
    if not proposals:
        return np.zeros((0, 4), dtype=np.float32)
    return np.asarray([p.box_xyxy for p in proposals], dtype=np.float32)


def fit_table_plane(
    depth_m: np.ndarray,
    rays: np.ndarray,
    *,
    world_from_camera: np.ndarray | None = None,
    config: ProposalConfig = ProposalConfig(),
) -> TablePlane:
    """RANSAC plane of the dominant support surface, refined by least squares.

    rays (H, W, 3): per-pixel camera-frame directions with z = 1, so that
    point = depth * ray. Raises PerceptionError when no plane is supported.
    """
    st = config.plane_stride
    z = depth_m[st // 2 :: st, st // 2 :: st]
    valid = z > 0
    points = (z[valid][:, None] * rays[st // 2 :: st, st // 2 :: st][valid]).astype(np.float64)
    if len(points) < 50:
        raise PerceptionError(f"only {len(points)} depth readings: cannot fit a table plane")
    rng = np.random.default_rng(config.seed)
    sample = points[rng.choice(len(points), size=min(config.ransac_points, len(points)), replace=False)]
    up_cam = None if world_from_camera is None else np.asarray(world_from_camera)[:3, :3].T @ [0.0, 0.0, 1.0]
    normal, offset = _ransac(sample, rng, up_cam, config)
    for tolerance in (2 * config.plane_tolerance_m, config.plane_tolerance_m):
        inliers = points[np.abs(points @ normal + offset) < tolerance]
        if len(inliers) < 3:
            break
        normal, offset = _least_squares_plane(inliers, normal)
    fraction = float(np.mean(np.abs(points @ normal + offset) < config.plane_tolerance_m))
    return TablePlane(normal=normal, offset=float(offset), inlier_fraction=fraction)


def _check_inputs(rgb: np.ndarray, depth_m: np.ndarray, intrinsics: Intrinsics) -> None:
    if depth_m.ndim != 2:
        raise PerceptionError(f"depth must be (H, W), got shape {depth_m.shape}")
    if rgb.shape[:2] != depth_m.shape:
        raise PerceptionError(f"rgb {rgb.shape[:2]} and depth {depth_m.shape} differ in size")
    if (intrinsics.height, intrinsics.width) != depth_m.shape:
        raise PerceptionError(f"intrinsics are {intrinsics.width}x{intrinsics.height}, "
                           f"the depth image is {depth_m.shape[1]}x{depth_m.shape[0]}")


def _pixel_rays(intrinsics: Intrinsics, shape: tuple[int, ...]) -> np.ndarray:
    h, w = shape
    u = (np.arange(w, dtype=np.float32) + 0.5 - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h, dtype=np.float32) + 0.5 - intrinsics.cy) / intrinsics.fy
    rays = np.ones((h, w, 3), dtype=np.float32)
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    return rays


def _ransac(sample: np.ndarray, rng: np.random.Generator, up_cam: np.ndarray | None,
            config: ProposalConfig) -> tuple[np.ndarray, float]:
    n = len(sample)
    picks = rng.integers(0, n, size=(config.ransac_iterations, 3))
    a, b, c = sample[picks[:, 0]], sample[picks[:, 1]], sample[picks[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals = normals[ok] / norms[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, a[ok])
    # Face the camera (at the origin): the camera is on the positive side.
    flip = offsets < 0
    normals[flip], offsets[flip] = -normals[flip], -offsets[flip]
    if up_cam is not None:
        keep = normals @ up_cam > np.cos(np.radians(config.max_tilt_deg))
        normals, offsets = normals[keep], offsets[keep]
    if len(normals) == 0:
        raise PerceptionError("RANSAC found no plane that faces up: is the table in view?")
    counts = (np.abs(sample @ normals.T + offsets) < config.plane_tolerance_m).sum(axis=0)
    best = int(np.argmax(counts))
    return normals[best], float(offsets[best])


def _least_squares_plane(points: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, float]:
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[-1]
    if normal @ reference < 0:
        normal = -normal
    return normal, float(-normal @ centroid)


def _height_map(plane: TablePlane, depth_m: np.ndarray, rays: np.ndarray) -> np.ndarray:
    # height = depth * (n . ray) + d; missing depth gets -1 (below the table).
    gain = (rays @ plane.normal.astype(np.float32)).astype(np.float32)
    height = depth_m * gain + np.float32(plane.offset)
    return np.where(depth_m > 0, height, np.float32(-1.0))


def _far_side_of_jumps(depth: np.ndarray, config: ProposalConfig) -> np.ndarray:
    """Pixels just behind an occluding edge: cutting them separates overlapping objects."""
    cut = np.zeros(depth.shape, dtype=bool)
    limit = config.depth_jump_m + config.depth_jump_rel * depth
    for axis in (0, 1):
        a = depth[:-1, :] if axis == 0 else depth[:, :-1]
        b = depth[1:, :] if axis == 0 else depth[:, 1:]
        lim = limit[:-1, :] if axis == 0 else limit[:, :-1]
        jump = np.abs(a - b) > lim
        a_far, b_far = jump & (a > b), jump & (b > a)
        if axis == 0:
            cut[:-1, :] |= a_far
            cut[1:, :] |= b_far
        else:
            cut[:, :-1] |= a_far
            cut[:, 1:] |= b_far
    return cut


def _proposal_of(
    small: np.ndarray,
    bounds: tuple[int, int, int, int],
    above_full: np.ndarray,
    height_full: np.ndarray,
    depth_m: np.ndarray,
    rays: np.ndarray,
    stride: int,
    config: ProposalConfig,
) -> Proposal | None:
    h, w = above_full.shape
    gy0, gy1, gx0, gx1 = bounds  # the group's rows and columns at cluster resolution
    # Region of the group at full resolution, one cluster pixel of slack.
    y0, y1 = max(0, (gy0 - 1) * stride), min(h, (gy1 + 1) * stride)
    x0, x1 = max(0, (gx0 - 1) * stride), min(w, (gx1 + 1) * stride)
    sub = small[max(0, gy0 - 1) : gy1 + 1, max(0, gx0 - 1) : gx1 + 1]
    up = np.repeat(np.repeat(sub, stride, axis=0), stride, axis=1).astype(np.uint8)
    up = cv2.dilate(up, np.ones((3, 3), np.uint8))[: y1 - y0, : x1 - x0].astype(bool)
    region = up & above_full[y0:y1, x0:x1]
    n_points = int(region.sum())
    if n_points < config.min_pixels:
        return None
    rys, rxs = np.nonzero(region)
    box = (float(x0 + rxs.min()), float(y0 + rys.min()), float(x0 + rxs.max() + 1), float(y0 + rys.max() + 1))
    if _is_robot(box, region, height_full[y0:y1, x0:x1], depth_m[y0:y1, x0:x1], rays[y0:y1, x0:x1],
                 (h, w), config):
        return None
    mask = np.zeros((h, w), dtype=bool)
    mask[y0:y1, x0:x1] = region
    score = float(1.0 - np.exp(-n_points / 400.0))
    return Proposal(box_xyxy=box, mask=mask, score=round(score, 4), n_points=n_points)


def _is_robot(box: tuple[float, float, float, float], region: np.ndarray, height: np.ndarray,
              depth: np.ndarray, rays: np.ndarray, shape: tuple[int, int], config: ProposalConfig) -> bool:
    h, w, margin = shape[0], shape[1], config.border_px
    if box[0] <= margin or box[1] <= margin or box[2] >= w - margin or box[3] >= h - margin:
        # The cameras frame the whole workspace: what the border cuts is the robot or off-table clutter.
        return True
    # Percentiles, not max / min: the mask's one-pixel margin can take in a few pixels of
    # the arm above an object, which alone would make the object look as tall as the robot.
    tallest = float(np.percentile(height[region], 99))
    points = depth[region][:, None] * rays[region]
    low, high = np.percentile(points, [1, 99], axis=0)
    extent = float(np.linalg.norm(high - low))
    return tallest > config.robot_min_height_m or extent > config.robot_min_extent_m
