"""One simulated pick-and-place episode, from perceived boxes to an outcome record.

The robot starts parked, unparks, picks what the source box shows, places it
where the destination box shows, parks again, and physics settles; then
`success.check_success` judges the ground-truth pair. A pick that fails in
a way the robot can tell (no object in the box, the fingers close on
nothing, the object slips out while lifting, no arm pose for the grasp)
is retried: the arm retreats out of view, the
scene is perceived again (`reperceive`) and the pick starts over, up to
`EpisodeConfig.pick_attempts` times in all. The episode sees only a
`Perceived`: an observation, a label image and pixel `xyxy` boxes in it;
the world is stepped and judged, never looked at. `run_scene_episode` and
`ground_truth_boxes` are the ground-truth stand-in for perception used by the
pick-and-place benchmark, and say so.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from toolkit.errors import RobotError
from toolkit.perception.observation import Observation
from toolkit.sim.cameras import VIEW_NAMES
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.robot import MotionConfig, SimRobot, StepHook
from toolkit.sim.scene import SceneSpec, rebuild
from toolkit.sim.skills import SkillConfig, pick, place, retreat
from toolkit.sim.success import SuccessConfig, check_success, settle_object
from toolkit.sim.world import World, all_contacts

log = logging.getLogger(__name__)

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class EpisodeConfig:
    """Skills, controller and success settings of an episode; max_sim_s bounds its simulated time
    (90 s: two grasps, a look in between and the place take up to about 60 s at the servo-capped
    joint speeds, `robot.SERVO_HEADROOM`; 60 s cut off episodes whose place had succeeded)."""

    skills: SkillConfig = field(default_factory=SkillConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)
    max_sim_s: float = 90.0
    park_after: bool = True
    pick_attempts: int = 2


@dataclass(frozen=True)
class Perceived:
    """What perception gives an episode: an observation, its label image (see `skills.pick`) and
    the src/dst boxes in it."""

    observation: Observation
    labels: np.ndarray
    src_box_xyxy: Box
    dst_box_xyxy: Box


# Looks at the scene again after a failed grasp (the arm is parked, out of view).
Reperceive = Callable[[], Perceived]


@dataclass(frozen=True)
class PickPlaceOutcome:
    """What happened in one episode.

    stage: the last stage reached ("pick", "place", "done"); picked_label /
    placed_label: the segmentation labels the skills chose in their boxes;
    held_index: the instance in the closed hand after the pick (ground
    truth, None if none); sim_s: simulated seconds; wall_s / cpu_s: the
    episode's wall-clock and process CPU time; view: the camera the boxes came from;
    pick_attempts: grasps tried.
    """

    success: bool
    reason: str
    stage: str
    src_index: int
    dst_index: int
    picked_label: int | None
    placed_label: int | None
    held_index: int | None
    sim_s: float
    wall_s: float
    cpu_s: float
    src_position_m: tuple[float, float, float] | None = None
    error: str = ""
    view: str = ""
    pick_attempts: int = 1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_pick_place(world: World, perceived: Perceived, *, src_index: int, dst_index: int,
                   config: EpisodeConfig | None = None, hook: StepHook | None = None,
                   reperceive: Reperceive | None = None) -> PickPlaceOutcome:
    """Run one episode in `world` (mutated: physics steps). src/dst_index are the ground-truth
    instances, used only by the success check. Robot errors end the episode as a failure;
    a failed grasp is retried after `reperceive` (if given) while attempts remain."""
    cfg = config or EpisodeConfig()
    wall0, cpu0, sim0 = time.perf_counter(), time.process_time(), world.data.time
    robot = SimRobot(world, motion=cfg.motion, hook=hook)
    stage, picked, placed, held, attempts = "pick", None, None, None, 0
    seen = perceived

    def outcome(success: bool, reason: str, error: str = "",
                position: tuple[float, float, float] | None = None) -> PickPlaceOutcome:
        return PickPlaceOutcome(success=success, reason=reason, stage=stage, src_index=src_index,
                                dst_index=dst_index, picked_label=picked, placed_label=placed,
                                held_index=held, sim_s=world.data.time - sim0,
                                wall_s=time.perf_counter() - wall0, cpu_s=time.process_time() - cpu0,
                                src_position_m=position, error=error, view=seen.observation.view,
                                pick_attempts=attempts)

    try:
        robot.unpark()
        while True:
            attempts += 1
            try:
                grasp = pick(robot, seen.src_box_xyxy, seen.observation, seen.labels, config=cfg.skills)
                break
            except RobotError as exc:
                if reperceive is None or attempts >= cfg.pick_attempts:
                    raise
                log.info("grasp %d failed (%s); looking again", attempts, exc)
                retreat(robot, cfg.skills)
                seen = reperceive()
                robot.unpark()
        picked, held = grasp.label, held_instance(world, robot)
        _check_time(world, sim0, cfg.max_sim_s, "the pick")
        stage = "place"
        placement = place(robot, seen.dst_box_xyxy, seen.observation, grasp, seen.labels, config=cfg.skills)
        placed = placement.label
        if cfg.park_after:
            robot.park()
        _check_time(world, sim0, cfg.max_sim_s, "the place")
    except RobotError as exc:
        log.info("episode failed at %s: %s", stage, exc)
        settle_object(world, src_index, cfg.success)
        return outcome(False, f"robot error during {stage}", error=str(exc))
    stage = "done"
    settle_object(world, src_index, cfg.success)
    verdict = check_success(world, src_index, dst_index, cfg.success)
    return outcome(verdict.success, verdict.reason, position=verdict.src_position_m)


def _check_time(world: World, sim0: float, max_sim_s: float, what: str) -> None:
    if world.data.time - sim0 > max_sim_s:
        raise RobotError(f"the episode exceeded its {max_sim_s:.0f} s time limit after {what}")


def held_instance(world: World, robot: SimRobot) -> int | None:
    """The object instance the robot's hand touches most (by contact count), if any."""
    robot_geoms = set(robot.robot_geoms().tolist())
    by_body = {inst.body_id: inst.index for inst in world.instances}
    counts: dict[int, int] = {}
    model = world.model
    for c in all_contacts(world):
        g1, g2 = int(c.geom1), int(c.geom2)
        for mine, other in ((g1, g2), (g2, g1)):
            body = int(model.geom_bodyid[other])
            if mine in robot_geoms and body in by_body:
                counts[by_body[body]] = counts.get(by_body[body], 0) + 1
    return max(counts, key=lambda k: counts[k]) if counts else None


def best_view(frames: Sequence[ViewFrame], src_index: int, dst_index: int) -> ViewFrame:
    """The frame in which the worse-seen of src and dst is seen best.

    Score of a view: min over src and dst of visible_px x visible_fraction
    (pixels of the object in view, times the share of it not hidden by others;
    0 when the object is not in view). The smaller of the two decides because
    both boxes must give the skills enough unoccluded points; ties go to the
    earlier frame. Raises RobotError when no frame shows both.
    """
    def score(frame: ViewFrame) -> float:
        seen = []
        for index in (src_index, dst_index):
            box = frame.box_of(index)
            seen.append(0.0 if box is None else box.visible_px * box.visible_fraction)
        return min(seen)

    if not frames:
        raise RobotError("no camera frame to choose a view from")
    scores = [score(f) for f in frames]
    best = int(np.argmax(scores))
    if scores[best] <= 0:
        raise RobotError(f"no view shows both the src object {src_index} and the dst object {dst_index}")
    log.info("view %s (score %.0f px) of %s", frames[best].view, scores[best],
             ", ".join(f"{f.view} {s:.0f}" for f, s in zip(frames, scores, strict=True)))
    return frames[best]


def run_scene_episode(spec: SceneSpec, catalog: Catalog, *, src_index: int, dst_index: int,
                      view: str | None = None, config: EpisodeConfig | None = None,
                      hook_factory: Callable[[World, str], StepHook] | None = None,
                      ) -> tuple[World, PickPlaceOutcome]:
    """Rebuild `spec`, render the view, take the ground-truth boxes of src/dst from it (standing in for
    perception) and run the episode. `view` None renders all four cameras and uses `best_view`'s
    choice; a view name forces that one. Raises RobotError if src or dst is not visible in it.

    `hook_factory(world, view)`, if given, returns the StepHook for the episode (e.g. a video writer's
    of the view used).
    """
    world = rebuild(spec, catalog)
    if view is None:
        with SceneRenderer(world, amodal=True) as renderer:
            frame = best_view(renderer.render_views(VIEW_NAMES), src_index, dst_index)
    else:
        with SceneRenderer(world, amodal=False) as renderer:
            frame = renderer.render_view(view)
    seen = ground_truth_boxes(frame, spec, src_index, dst_index)

    def look_again() -> Perceived:
        with SceneRenderer(world, amodal=False) as renderer:
            return ground_truth_boxes(renderer.render_view(frame.view), spec, src_index, dst_index)

    hook = hook_factory(world, frame.view) if hook_factory is not None else None
    return world, run_pick_place(world, seen, src_index=src_index, dst_index=dst_index, config=config,
                                 hook=hook, reperceive=look_again)


def ground_truth_boxes(frame: ViewFrame, spec: SceneSpec, src_index: int, dst_index: int) -> Perceived:
    """The src and dst boxes seen in `frame`, from the sim's masks, with the sim's instance mask as
    the label image: the oracle that stands in for perception in the ground-truth benchmark.
    RobotError if either is not seen."""
    boxes = {}
    for role, index in (("src", src_index), ("dst", dst_index)):
        box = frame.box_of(index)
        if box is None:
            raise RobotError(f"the {role} object {index} ({spec.objects[index].catalog_id}) is not visible "
                             f"in the {frame.view!r} view")
        boxes[role] = box.box_xyxy
    return Perceived(frame.observation, frame.truth.instance_mask, boxes["src"], boxes["dst"])
