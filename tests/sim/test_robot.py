"""The simulated Panda: IK, motion with gravity offsets, joint-state hooks, grasp planning from boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.errors import RobotError
from toolkit.sim.catalog import default_catalog
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.robot import Camera, JointState, Robot, SimCamera, SimRobot, top_down_rotation
from toolkit.sim.scene import EVAL_OBJECT_RANGE, rebuild, sample_scene
from toolkit.sim.skills import SkillConfig, plan_grasp, target_points
from toolkit.sim.world import World, build_world


@pytest.fixture(scope="module")
def empty_world() -> World:
    return build_world([], default_catalog())


@pytest.fixture(scope="module")
def scene() -> tuple[World, ViewFrame]:
    catalog = default_catalog()
    world = rebuild(sample_scene(11, catalog, object_range=EVAL_OBJECT_RANGE), catalog)
    with SceneRenderer(world, amodal=False) as renderer:
        camera = SimCamera(renderer, "front")
        assert isinstance(camera, Camera)
        assert not hasattr(camera.capture(), "instance_mask")  # a camera gives no simulator truth
        frame = camera.capture_with_truth()
    return world, frame


def test_ik_reaches_a_top_down_pose_within_joint_limits(empty_world: World) -> None:
    robot = SimRobot(empty_world)
    assert isinstance(robot, Robot)
    target, yaw = (0.1, -0.15, 0.12), 0.7
    q = robot.solve_top_down(target, yaw)
    lo, hi = robot._range[:, 0], robot._range[:, 1]
    assert np.all(q >= lo) and np.all(q <= hi)
    scratch = robot._scratch
    assert np.linalg.norm(scratch.site_xpos[robot._site] - target) < 0.003
    z_axis = scratch.site_xmat[robot._site].reshape(3, 3)[:, 2]
    assert z_axis[2] < -0.999


def test_ik_failure_names_the_target(empty_world: World) -> None:
    robot = SimRobot(empty_world)
    with pytest.raises(RobotError, match=r"IK found no joint solution .*\(1\.500, 0\.000, 0\.100\)"):
        robot.solve_ik((1.5, 0.0, 0.1), top_down_rotation(0.0))


def test_motion_tracks_the_target_and_calls_the_hook() -> None:
    world = build_world([], default_catalog())
    states: list[JointState] = []
    robot = SimRobot(world, hook=states.append)
    robot.unpark()
    robot.move_to((0.05, 0.1, 0.15), 0.4)
    pos, rot = robot.hand_pose()
    assert np.linalg.norm(pos - [0.05, 0.1, 0.15]) < 0.006  # gravity offsets keep the servos from sagging
    assert abs(math.sin(robot.hand_yaw() - 0.4)) < 0.03
    assert rot[2, 2] < -0.99
    assert len(states) > 20
    times = [s.time_ns for s in states]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert len(states[-1].positions) == 9 == len(robot.joint_positions())
    robot.open_gripper(0.06)
    assert robot.gripper_opening() == pytest.approx(0.06, abs=0.004)


def test_box_without_object_pixels_raises(scene: tuple[World, ViewFrame]) -> None:
    _, frame = scene
    occupied = frame.instance_mask > 0
    ys, xs = np.nonzero(~occupied[300:, :])
    # A small box on bare table in the lower image.
    for y, x in zip(ys[::97] + 300, xs[::97], strict=True):
        if not occupied[max(0, y - 3): y + 3, max(0, x - 3): x + 3].any():
            box = (float(x - 3), float(y - 3), float(x + 3), float(y + 3))
            break
    else:
        pytest.fail("no empty patch found")
    with pytest.raises(RobotError, match="contains no object pixels"):
        target_points(box, frame.observation, frame.instance_mask)
    with pytest.raises(RobotError, match="outside"):
        target_points((700.0, 10.0, 720.0, 30.0), frame.observation, frame.instance_mask)


def test_grasp_is_centred_on_the_boxed_object(scene: tuple[World, ViewFrame]) -> None:
    world, frame = scene
    for box in frame.boxes:
        inst = world.instances[box.index]
        if not default_catalog()[inst.catalog_id].graspable or box.visible_fraction < 0.9:
            continue
        target = target_points(box.box_xyxy, frame.observation, frame.instance_mask)
        assert target.label == inst.label
        grasp = plan_grasp(target.points_m, SkillConfig())
        true_xy = world.data.xpos[inst.body_id][:2]
        assert np.linalg.norm(np.asarray(grasp.position_m[:2]) - true_xy) < 0.02, inst.catalog_id
        assert 0.0 < grasp.opening_m <= 0.08
        assert grasp.position_m[2] > 0.05  # the site stays above the table by the finger length


def test_proposal_labels_may_replace_the_instance_mask(scene: tuple[World, ViewFrame]) -> None:
    _, frame = scene
    box = frame.boxes[0]
    relabelled = np.where(frame.instance_mask == box.index + 1, 1000, 0).astype(np.int32)
    target = target_points(box.box_xyxy, frame.observation, relabelled)
    assert target.label == 1000
    assert target.pixel_count == box.visible_px


def test_resting_objects_sleep_and_their_contacts_are_still_judged() -> None:
    import mujoco

    from toolkit.sim.robot import MotionConfig
    from toolkit.sim.world import all_contacts

    catalog = default_catalog()
    spec = sample_scene(11, catalog, object_range=EVAL_OBJECT_RANGE)
    counts = {}
    for sleep in (True, False):
        world = rebuild(spec, catalog)
        robot = SimRobot(world, motion=MotionConfig(sleep=sleep))
        assert bool(world.model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP) is sleep
        robot.wait(1.0)  # the parked arm and the settled objects stand still
        counts[sleep] = (world.data.ncon, len(all_contacts(world)))
        # Reading every contact leaves sleeping switched on.
        assert bool(world.model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP) is sleep
    asleep_ncon, asleep_all = counts[True]
    awake_ncon, awake_all = counts[False]
    assert asleep_ncon < asleep_all  # a step computes no contacts of sleeping bodies...
    assert asleep_all == awake_all == awake_ncon > 0  # ...but all_contacts finds every one
