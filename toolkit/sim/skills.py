"""Scripted pick and place from perceived boxes, depth and a segmentation.

The skills see what perception sees: a pixel box `xyxy` in one view, that
view's `Observation` (metric depth and camera) and a per-pixel integer label
image, always given by the caller: proposal masks from RGB-D in a trial
(`toolkit.perception.labels`), the simulator's instance mask only in the
ground-truth benchmark, which passes it on purpose. Inside the box the
label covering the most pixels is the target (0 = background and 255 = robot
are ignored), as the paper filters whole-scene grasps to the target's
segment. A wrong box therefore gives a wrong pick: object ids never enter.

Grasps are top-down: the hand goes to the xy centre of the target's points
(of its top face when one view sees that whole, else of its body with the
hidden far side allowed for), its fingertips up to 8 cm below the points'
top, its fingers closing across the points' minor horizontal axis (PCA). Placing puts the held object's bottom
just above the destination's support surface (its top, or the interior floor
of a receptacle wide enough to lower into) at the centre of its points, then
opens. Units: metres and radians in the world frame (z up, table top z = 0).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from toolkit.boxes import iou_xyxy
from toolkit.errors import RobotError
from toolkit.perception.observation import Observation
from toolkit.sim.cameras import backproject
from toolkit.sim.robot import MAX_OPENING_M, Robot
from toolkit.sim.world import ROBOT_LABEL, TABLE_TOP_Z

log = logging.getLogger(__name__)

# The end-effector site sits this far above the fingertips (Panda hand geometry).
SITE_ABOVE_FINGERTIPS_M = 0.05
# Finger pads' thickness on each side of the opening.
FINGER_THICKNESS_M = 0.012
# The hand (palm) around the site, in the site frame: its underside's height above the site, half its
# length along the closing axis and half its width across (Panda hand collision box, with a margin).
HAND_ABOVE_SITE_M = 0.03
HAND_HALF_LENGTH_M = 0.11
HAND_HALF_WIDTH_M = 0.045
# Gap kept between the hand's underside and a neighbour's top; least height of object between the pads.
HAND_CLEARANCE_M = 0.01
MIN_GRIP_OVERLAP_M = 0.025
# Steps (rad) of the closing-axis turns tried when the narrow-axis grasp's hand would sit on a neighbour.
GRASP_TURN_STEP_RAD = math.pi / 6
# Points this close to an object's top form its "cap", whose extent gives the grasp centre.
TOP_BAND_M = 0.012
IGNORED_LABELS = (0, ROBOT_LABEL)


@dataclass(frozen=True)
class SkillConfig:
    """Geometry of the scripted skills (metres).

    grasp_depth_m: how far below the object's top the fingertips go (at most;
    never closer to the support than support_clearance_m); approach_m: height
    of the pre-grasp/pre-place pose above the target; carry_z_m: the
    lowest height (hand site) to travel at, raised so that a held object's
    bottom clears the highest point seen in the view; opening_margin_m:
    extra opening beyond the object's width; place_clearance_m: gap between
    the held object's bottom and the destination surface at release;
    support_z_m: the table's height (what a picked object stands on);
    min_points: fewer target points than this is "no object in the box";
    min_grip_m: a finger opening below this after closing means nothing was caught.
    """

    grasp_depth_m: float = 0.08
    support_clearance_m: float = 0.005
    approach_m: float = 0.12
    carry_z_m: float = 0.35
    opening_margin_m: float = 0.035
    place_clearance_m: float = 0.015
    support_z_m: float = TABLE_TOP_Z
    min_points: int = 20
    min_grip_m: float = 0.004


@dataclass(frozen=True)
class TargetPoints:
    """The world points (N, 3) of the dominant label inside a box."""

    label: int
    points_m: np.ndarray
    pixel_count: int


@dataclass(frozen=True)
class Extent:
    """A horizontal extent from points: centre xy, principal axes, widths, heights."""

    center_xy: tuple[float, float]
    major_axis_rad: float
    major_m: float
    minor_m: float
    top_z_m: float
    bottom_z_m: float


@dataclass(frozen=True)
class Grasp:
    """A top-down grasp: hand (site) position, closing-axis yaw, finger opening; with the object's
    extent it was computed from and how far the object's bottom hangs below the site."""

    position_m: tuple[float, float, float]
    yaw_rad: float
    opening_m: float
    extent: Extent
    hang_m: float
    label: int = 0
    travel_z_m: float = 0.35


@dataclass(frozen=True)
class Placement:
    """Where to release: the hand position at release and the destination's extent."""

    position_m: tuple[float, float, float]
    surface_z_m: float
    extent: Extent
    inside: bool
    label: int = 0


def target_points(box_xyxy: tuple[float, float, float, float], frame: Observation,
                  labels: np.ndarray, *, min_points: int = 20) -> TargetPoints:
    """Back-projected points of the label that dominates `box_xyxy` (pixels) in `labels` (H, W).

    Raises RobotError when the box holds no labelled pixel with a depth reading.
    """
    if labels.shape != frame.depth_m.shape:
        raise RobotError(f"label image {labels.shape} does not match the depth image {frame.depth_m.shape}")
    h, w = labels.shape
    x0, y0, x1, y1 = box_xyxy
    c0, r0 = max(0, math.floor(x0)), max(0, math.floor(y0))
    c1, r1 = min(w, math.ceil(x1)), min(h, math.ceil(y1))
    if c1 <= c0 or r1 <= r0:
        raise RobotError(f"box {_fmt_box(box_xyxy)} lies outside the {w}x{h} image of view {frame.view!r}")
    crop = labels[r0:r1, c0:c1].astype(np.int64)
    valid = (frame.depth_m[r0:r1, c0:c1] > 0) & ~np.isin(crop, IGNORED_LABELS)
    if not valid.any():
        raise RobotError(f"box {_fmt_box(box_xyxy)} in view {frame.view!r} contains no object pixels")
    label = _box_label(labels, crop[valid], box_xyxy, min_points=min_points)
    keep = valid & (crop == label)
    # Back-project the box only: the full image is 300k points.
    depth = np.where(keep, frame.depth_m[r0:r1, c0:c1], 0.0)
    k = frame.intrinsics
    cropped = replace(k, width=c1 - c0, height=r1 - r0, cx=k.cx - c0, cy=k.cy - r0)
    pts = backproject(depth, cropped, frame.world_from_camera)[keep]
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < min_points:
        raise RobotError(f"box {_fmt_box(box_xyxy)} in view {frame.view!r} holds only {len(pts)} object "
                         f"pixels (label {label}), fewer than {min_points}")
    return TargetPoints(label=label, points_m=pts, pixel_count=int(keep.sum()))


def _box_label(seg: np.ndarray, labels_in_box: np.ndarray, box_xyxy: tuple[float, float, float, float],
               *, min_points: int) -> int:
    """The label a box (pixels xyxy) was drawn around: of the labels with at least `min_points` pixels
    inside it, the one whose whole-image pixel bounds overlap the box best (IoU), ties to the most pixels.

    A box is tight on its object's visible pixels, so the object it was drawn
    for fills it edge to edge; a nearer object that occludes most of it covers
    more of the box but spills out of it. With no label that large, the most
    frequent one.
    """
    values, counts = np.unique(labels_in_box, return_counts=True)
    best, best_key = int(values[np.argmax(counts)]), (-1.0, 0)
    for value, count in zip(values.tolist(), counts.tolist(), strict=True):
        if count < min_points:
            continue
        rows, cols = np.nonzero(seg == value)
        bounds = (float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1))
        key = (round(iou_xyxy(bounds, box_xyxy), 2), count)
        if key > best_key:
            best, best_key = int(value), key
    return best


def _fmt_box(box: tuple[float, float, float, float]) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in box) + ")"


def extent_of(points_m: np.ndarray, *, axis_rad: float | None = None, low_pct: float = 2.0,
              high_pct: float = 98.0) -> Extent:
    """Principal horizontal axes of points (N, 3) (or the given major axis) and their robust extents.

    The centre is the middle of the extents, not the mean: one view sees
    mostly the near side of an object, which would pull a mean toward the camera.
    """
    xy = points_m[:, :2]
    mean = xy.mean(axis=0)
    if axis_rad is None:
        cov = np.cov((xy - mean).T) if len(xy) > 2 else np.eye(2)
        evals, evecs = np.linalg.eigh(cov)
        major = evecs[:, int(np.argmax(evals))]
    else:
        major = np.array([math.cos(axis_rad), math.sin(axis_rad)])
    minor = np.array([-major[1], major[0]])
    a = (xy - mean) @ major
    b = (xy - mean) @ minor
    a0, a1 = np.percentile(a, [low_pct, high_pct])
    b0, b1 = np.percentile(b, [low_pct, high_pct])
    center = mean + major * (a0 + a1) / 2 + minor * (b0 + b1) / 2
    z0, z1 = np.percentile(points_m[:, 2], [low_pct, high_pct])
    return Extent(center_xy=(float(center[0]), float(center[1])),
                  major_axis_rad=math.atan2(major[1], major[0]),
                  major_m=float(a1 - a0), minor_m=float(b1 - b0), top_z_m=float(z1), bottom_z_m=float(z0))


def plan_grasp(points_m: np.ndarray, config: SkillConfig, *, view_dir_xy: np.ndarray | None = None,
               obstacles_m: np.ndarray | None = None) -> Grasp:
    """A top-down grasp of the object whose points (N, 3) are given (world frame).

    Fingertip height: `grasp_depth_m` below the top (the palm just clears
    it), but not below `support_clearance_m` above the support. The closing axis is the minor
    principal axis of the points the fingers will enclose; the centre comes
    from the points near the top (a can's lid, a box's top face, a bottle's
    cap), which one view sees whole, unlike the sides.
    """
    top = float(np.percentile(points_m[:, 2], 99.0))
    # The pads are vertical: reaching low catches an object's widest part (a sphere's equator, a
    # bottle's shoulder) wherever it is, as long as the palm stays above the top.
    tip_z = max(top - config.grasp_depth_m, config.support_z_m + config.support_clearance_m)
    band = points_m[points_m[:, 2] >= tip_z - 0.005]
    if len(band) < config.min_points:
        band = points_m
    # The narrowest direction, searched rather than taken from PCA, which is arbitrary for squares.
    axes = extent_of(band, axis_rad=narrowest_direction(band) + math.pi / 2)
    cap = points_m[points_m[:, 2] >= top - TOP_BAND_M]
    center = np.asarray(axes.center_xy)
    if len(cap) >= config.min_points:
        cap_ext = extent_of(cap, axis_rad=axes.major_axis_rad)
        # A top face about as large as the object (can lid, box top, cup rim) locates it best.
        if cap_ext.major_m > 0.9 * axes.major_m and cap_ext.minor_m > 0.9 * axes.minor_m:
            center = np.asarray(cap_ext.center_xy)
        else:
            # A small top (a pump, a nozzle, a head) may sit off-centre: locate the body below it.
            body = band[band[:, 2] < top - TOP_BAND_M]
            if len(body) >= config.min_points:
                center = np.asarray(extent_of(body, axis_rad=axes.major_axis_rad).center_xy)
                if view_dir_xy is not None:
                    center = _far_side_corrected(body, center, view_dir_xy)
    yaw = axes.major_axis_rad + math.pi / 2
    width = _width_across(band, center, yaw)
    if width > MAX_OPENING_M:
        raise RobotError(f"the object is {width * 100:.1f} cm across its narrow side: wider than the "
                         f"gripper's {MAX_OPENING_M * 100:.0f} cm opening")
    site_z = tip_z + SITE_ABOVE_FINGERTIPS_M
    if obstacles_m is not None and len(obstacles_m):
        yaw, width, site_z = _clear_of_neighbours(band, center, yaw, width, site_z, top, obstacles_m)
    opening = min(MAX_OPENING_M, width + config.opening_margin_m)
    full = extent_of(points_m)
    ext = Extent((float(center[0]), float(center[1])), axes.major_axis_rad, full.major_m, full.minor_m, top,
                 config.support_z_m)
    return Grasp(position_m=(float(center[0]), float(center[1]), site_z), yaw_rad=yaw, opening_m=opening,
                 extent=ext, hang_m=site_z - config.support_z_m)


def _width_across(points_m: np.ndarray, center: np.ndarray, yaw: float) -> float:
    """Robust (1-99 percentile) width (m) of points (N, 3) along the closing axis at `yaw`."""
    across = (points_m[:, :2] - center) @ np.array([math.cos(yaw), math.sin(yaw)])
    lo, hi = np.percentile(across, [1.0, 99.0])
    return float(hi - lo)


def _under_hand_z(obstacles_m: np.ndarray, center: np.ndarray, yaw: float) -> float:
    """Top (m) of the obstacle points (M, 3) under the hand's footprint at `center`, `yaw`; -inf if none."""
    rel = obstacles_m[:, :2] - center
    along = rel @ np.array([math.cos(yaw), math.sin(yaw)])
    side = rel @ np.array([-math.sin(yaw), math.cos(yaw)])
    under = (np.abs(along) <= HAND_HALF_LENGTH_M) & (np.abs(side) <= HAND_HALF_WIDTH_M)
    return float(np.percentile(obstacles_m[under, 2], 99.0)) if np.count_nonzero(under) >= 5 else -math.inf


def _clear_of_neighbours(band: np.ndarray, center: np.ndarray, yaw: float, width: float, site_z: float,
                         top: float, obstacles_m: np.ndarray) -> tuple[float, float, float]:
    """(yaw, width, site z) of a grasp whose hand passes above or beside the neighbours' points.

    The narrow-axis grasp is kept when its hand clears the neighbours. Otherwise the hand is turned
    (every 30 degrees, wherever the object still fits the opening) to where the neighbours under it
    are lowest: every centimetre the hand must rise is a centimetre less of the object between the
    pads, and a round object held only above its widest part slides out on the lift.
    """
    needed = _under_hand_z(obstacles_m, center, yaw) + HAND_CLEARANCE_M - HAND_ABOVE_SITE_M
    if needed > site_z:
        options = [(yaw, width)]
        for k in range(1, round(math.pi / GRASP_TURN_STEP_RAD)):
            turned = yaw + k * GRASP_TURN_STEP_RAD
            turned_width = _width_across(band, center, turned)
            if turned_width + FINGER_THICKNESS_M <= MAX_OPENING_M:
                options.append((turned, turned_width))
        # A neighbour 1 cm lower under the hand is not worth turning the grasp off the narrow axis.
        scored = [(_under_hand_z(obstacles_m, center, y) + (0.0 if i == 0 else 0.01), i, y, w)
                  for i, (y, w) in enumerate(options)]
        under_z, chosen, yaw, width = min(scored, key=lambda t: (t[0], t[1]))
        needed = under_z - (0.0 if chosen == 0 else 0.01) + HAND_CLEARANCE_M - HAND_ABOVE_SITE_M
    highest = top - MIN_GRIP_OVERLAP_M + SITE_ABOVE_FINGERTIPS_M
    if needed > site_z:
        log.info("grasp raised %.3f m to clear a neighbour under the hand", min(needed, highest) - site_z)
        site_z = max(site_z, min(needed, highest))
    return yaw, width, site_z


def narrowest_direction(points_m: np.ndarray, *, step_rad: float = math.pi / 36) -> float:
    """The horizontal direction (rad, modulo pi) across which points (N, 3) are narrowest
    (robust 2-98 percentile widths, searched every `step_rad`)."""
    angles = np.arange(0.0, math.pi, step_rad)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    proj = points_m[:, :2] @ dirs.T
    lo, hi = np.percentile(proj, [2.0, 98.0], axis=0)
    return float(angles[int(np.argmin(hi - lo))])


def _far_side_corrected(points_m: np.ndarray, center: np.ndarray, view_dir_xy: np.ndarray) -> np.ndarray:
    """Push a centre seen from one side away from the camera: the far half of a round object is
    hidden, so assume it is as deep (along the view) as it is wide (across it)."""
    f = np.asarray(view_dir_xy, dtype=np.float64)
    f = f / max(float(np.linalg.norm(f)), 1e-9)
    lateral = np.array([-f[1], f[0]])
    d = points_m[:, :2] @ f
    l0, l1 = np.percentile(points_m[:, :2] @ lateral, [2.0, 98.0])
    near = float(np.percentile(d, 2.0))
    c_d = float(center @ f)
    shift = max(0.0, near + (l1 - l0) / 2 - c_d)
    return center + f * shift


def plan_place(points_m: np.ndarray, grasp: Grasp, config: SkillConfig) -> Placement:
    """Release pose over the destination whose points (N, 3) are given, for an object held by `grasp`.

    The support surface is the destination's top (its rim), or, when the
    points' middle lies clearly below the rim (a bowl, box or cup) and the
    opening is wide enough for the held object and the fingers, the floor
    seen there.
    """
    ext = extent_of(points_m)
    center = np.asarray(ext.center_xy)
    rim = float(np.percentile(points_m[:, 2], 99.0))
    xy = points_m[:, :2] - center
    # The middle of the footprint (a third of each extent), in the destination's principal frame.
    c, s = math.cos(ext.major_axis_rad), math.sin(ext.major_axis_rad)
    a, b = xy @ np.array([c, s]), xy @ np.array([-s, c])
    middle = (np.abs(a) < ext.major_m / 6) & (np.abs(b) < ext.minor_m / 6)
    surface, inside = rim, False
    if np.count_nonzero(middle) >= 5:
        floor = float(np.median(points_m[middle, 2]))
        held_width = max(grasp.extent.major_m, grasp.opening_m + 2 * FINGER_THICKNESS_M)
        interior = ext.minor_m - 0.02
        if floor < rim - 0.02 and interior > held_width + 0.01:
            surface, inside = floor, True
    site_z = surface + config.place_clearance_m + grasp.hang_m
    if not inside:
        site_z = max(site_z, rim + config.place_clearance_m + grasp.hang_m)
    return Placement(position_m=(float(center[0]), float(center[1]), site_z), surface_z_m=surface,
                     extent=ext, inside=inside)


def pick(robot: Robot, box_xyxy: tuple[float, float, float, float], frame: Observation,
         labels: np.ndarray, *, config: SkillConfig | None = None) -> Grasp:
    """Grasp the object that dominates `box_xyxy` in `frame` and lift it; returns the grasp used.

    Raises RobotError if the box holds no object, IK fails, the fingers
    close on nothing, or they have closed to nothing by the end of the lift
    (the object slipped out).
    """
    cfg = config or SkillConfig()
    target = target_points(box_xyxy, frame, labels, min_points=cfg.min_points)
    grasp = plan_grasp(target.points_m, cfg, view_dir_xy=frame.world_from_camera[:2, 2],
                       obstacles_m=other_points(frame, target.label, labels))
    # Carry the object with its bottom above everything seen on the table.
    travel_z = max(cfg.carry_z_m, scene_top_z(frame, labels) + grasp.hang_m + cfg.place_clearance_m)
    grasp = replace(grasp, label=target.label, travel_z_m=travel_z)
    x, y, z = grasp.position_m
    log.info("grasp label %d at (%.3f, %.3f, %.3f) yaw %.2f opening %.3f", target.label, x, y, z,
             grasp.yaw_rad, grasp.opening_m)
    above = max(z + cfg.approach_m, grasp.extent.top_z_m + SITE_ABOVE_FINGERTIPS_M + 0.05)
    robot.open_gripper(grasp.opening_m)
    travel = _travel_to(robot, x, y, cfg.carry_z_m, above, grasp.yaw_rad)
    lift = max(travel, grasp.travel_z_m)
    robot.move_to((x, y, above), grasp.yaw_rad, linear=True)
    robot.move_to((x, y, z), grasp.yaw_rad, linear=True)
    opening = robot.close_gripper()
    if opening < cfg.min_grip_m:
        raise RobotError(f"the gripper closed on nothing at ({x:.3f}, {y:.3f}, {z:.3f}) m")
    try:
        robot.move_to((x, y, lift), robot.hand_yaw(), linear=True)
    except RobotError:
        robot.move_to((x, y, travel), robot.hand_yaw(), linear=True)
    if robot.gripper_opening() < cfg.min_grip_m:
        raise RobotError(f"the object slipped out of the gripper while lifting from ({x:.3f}, {y:.3f}) m")
    return grasp


def retreat(robot: Robot, config: SkillConfig | None = None) -> None:
    """After a failed grasp: open, rise straight up by the approach distance, park (out of every view)."""
    cfg = config or SkillConfig()
    robot.open_gripper()
    position, _ = robot.hand_pose()
    try:
        robot.move_to((position[0], position[1], position[2] + cfg.approach_m), robot.hand_yaw(), linear=True)
    except RobotError:
        log.debug("no straight rise from (%.3f, %.3f, %.3f); parking from here", *position)
    robot.park()


def other_points(frame: Observation, label: int, labels: np.ndarray) -> np.ndarray:
    """World points (M, 3) of every labelled pixel of the view but `label`'s (robot excluded)."""
    keep = (frame.depth_m > 0) & ~np.isin(labels, IGNORED_LABELS) & (labels != label)
    if not keep.any():
        return np.zeros((0, 3))
    pts = backproject(np.where(keep, frame.depth_m, 0.0), frame.intrinsics, frame.world_from_camera)[keep]
    return pts[np.isfinite(pts).all(axis=1)]


def scene_top_z(frame: Observation, labels: np.ndarray) -> float:
    """The highest labelled point of the view (metres, world z), robot excluded; the support if none."""
    keep = (frame.depth_m > 0) & ~np.isin(labels, IGNORED_LABELS)
    if not keep.any():
        return TABLE_TOP_Z
    pts = backproject(np.where(keep, frame.depth_m, 0.0), frame.intrinsics, frame.world_from_camera)[keep]
    return float(np.percentile(pts[:, 2], 99.9))


def _travel_to(robot: Robot, x: float, y: float, high_z: float, low_z: float, yaw: float) -> float:
    """Move above (x, y) at the highest reachable of high_z ... low_z; returns the height used.

    Far from the base the arm cannot point straight down from high up, so the
    travel height comes down in 5 cm steps until IK finds a solution.
    """
    heights = [float(h) for h in np.arange(high_z, low_z, -0.05)] + [low_z] if high_z > low_z else [low_z]
    for z in heights[:-1]:
        try:
            robot.move_to((x, y, z), yaw)
            return z
        except RobotError:
            log.debug("no top-down pose at travel height %.2f m over (%.3f, %.3f)", z, x, y)
    robot.move_to((x, y, heights[-1]), yaw)
    return heights[-1]


def place(robot: Robot, box_xyxy: tuple[float, float, float, float], frame: Observation, grasp: Grasp,
          labels: np.ndarray, *, config: SkillConfig | None = None) -> Placement:
    """Put the object held by `grasp` at the centre of the destination that dominates `box_xyxy`.

    Moves above the destination, descends to the release height, opens and
    retreats upward. Raises RobotError if the box holds no object or IK fails.
    """
    cfg = config or SkillConfig()
    target = target_points(box_xyxy, frame, labels, min_points=cfg.min_points)
    placement = replace(plan_place(target.points_m, grasp, cfg), label=target.label)
    x, y, z = placement.position_m
    log.info("place on label %d at (%.3f, %.3f, %.3f), surface %.3f%s", target.label, x, y, z,
             placement.surface_z_m, " (inside)" if placement.inside else "")
    yaw = robot.hand_yaw()
    high = max(grasp.travel_z_m, z + cfg.approach_m)
    travel = _travel_to(robot, x, y, high, z + cfg.approach_m, yaw)
    robot.move_to((x, y, z), yaw, linear=True)
    robot.open_gripper()
    robot.move_to((x, y, travel), robot.hand_yaw(), linear=True)
    return placement
