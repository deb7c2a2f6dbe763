"""The robot and camera interfaces, and their MuJoCo implementation for the Franka Panda.

Everything downstream of perception talks to a `Robot` and a `Camera` only,
so recorded real-robot trials can stand in for the simulator later. The
simulated Panda (`SimRobot`) moves its end-effector site (`robot/end_effector`,
between the fingers 5 cm above their tips; its z axis points out of the
hand, its y axis is the fingers' closing direction) by damped-least-squares
IK and interpolated joint targets sent to the position actuators, stepping
physics; the targets carry a gravity and joint-damping feed-forward so the
stiff-but-finite servos track within about a millimetre. A joint never moves
faster than its servo can drive it against its damping (`SERVO_HEADROOM`):
the Panda model's joints have a damping of 100 N m s/rad beside an 87 N m
torque limit, so a motion at 1.6 rad/s saturated them, the arm sagged 25 cm
below its planned path on long reaches and its wrist swept tall objects over.

Frames and units: world frame, metres, radians; yaw is the angle of the
closing (y) axis about world z, for a hand pointing straight down.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from toolkit.errors import RobotError
from toolkit.perception.observation import Observation
from toolkit.sim.panda import END_EFFECTOR_SITE, FINGER_JOINTS, JOINT_NAMES
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.world import ROBOT_LABEL, ROBOT_PARK_QPOS, ROBOT_PREFIX, World

log = logging.getLogger(__name__)

ARM_DOF = len(JOINT_NAMES)
# How far a joint-space motion's hand may sag below both its ends before a straight line replaces it.
MAX_DIP_M = 0.03
# Share of a joint's torque limit its damping may take at the joint's top speed (the rest holds gravity).
SERVO_HEADROOM = 0.8
MAX_OPENING_M = 0.08
# A comfortable configuration above the workspace, hand down: the IK's null-space goal.
READY_QPOS = (0.0, -0.2, 0.0, -2.26, 0.0, 0.47, -0.785)


@dataclass(frozen=True)
class JointState:
    """The robot's joints at one instant: arm joints then the two fingers (radians, metres)."""

    time_ns: int
    names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]


StepHook = Callable[[JointState], None]


@runtime_checkable
class Robot(Protocol):
    """What the pick-and-place skills need from an arm with a parallel gripper."""

    def joint_state(self) -> JointState: ...

    def joint_positions(self) -> np.ndarray:
        """(9,) arm joint angles (rad) then the two finger slides (m)."""
        ...

    def move_to(self, position_m: ArrayLike, yaw_rad: float, *, linear: bool = False) -> None:
        """Bring the hand, pointing down, to `position_m` with closing axis at `yaw_rad`."""
        ...

    def open_gripper(self, width_m: float = MAX_OPENING_M) -> None: ...

    def close_gripper(self) -> float:
        """Close until blocked; returns the final finger opening in metres."""
        ...

    def gripper_opening(self) -> float: ...

    def hand_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of the hand, world frame."""
        ...

    def hand_yaw(self) -> float: ...

    def park(self) -> None: ...


@runtime_checkable
class Camera(Protocol):
    """A calibrated RGB-D camera: what it gives is an `Observation`, never the simulator's truth."""

    def capture(self) -> Observation: ...


@dataclass(frozen=True)
class MotionConfig:
    """Limits of the simulated controller.

    speed_rad_s: top joint speed of interpolated motions (lower for joints
    whose servo cannot drive that speed against their damping,
    `SERVO_HEADROOM`); min_duration_s: shortest motion; settle_s: extra time
    allowed to converge after a motion's last target; tolerance_rad: joint
    error counted as arrived; linear_step_m and linear_speed_m_s: spacing of
    IK waypoints and top speed of straight-line moves; gripper_s: time to open or close; noslip_iterations:
    the least MuJoCo noslip-solver iterations the world is given (see
    `SimRobot`); sleep: let bodies at rest sleep (MuJoCo's island sleeping,
    see `SimRobot`); hook_every_steps: physics steps between StepHook calls.
    """

    speed_rad_s: float = 1.6
    min_duration_s: float = 0.25
    settle_s: float = 0.6
    tolerance_rad: float = 0.003
    linear_step_m: float = 0.01
    linear_speed_m_s: float = 0.15
    gripper_s: float = 0.5
    noslip_iterations: int = 10
    sleep: bool = True
    hook_every_steps: int = 20


@dataclass(frozen=True)
class IkConfig:
    """Damped least squares: damping, iteration cap, and the tolerances that count as solved."""

    damping: float = 0.05
    max_iters: int = 300
    position_tol_m: float = 0.0005
    rotation_tol_rad: float = 0.01
    max_step_rad: float = 0.25
    nullspace_gain: float = 0.05


def top_down_rotation(yaw_rad: float) -> np.ndarray:
    """3x3 world-from-hand rotation: z straight down, closing axis (y) at `yaw_rad`."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    y = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class SimRobot:
    """The Panda of a `World`, driven by stepping its physics; implements `Robot`.

    `hook` is called every `motion.hook_every_steps` physics steps while the
    robot moves (a recorder samples joint states, a video writer renders).
    Creating one raises the world model's `opt.noslip_iterations` to at least
    `motion.noslip_iterations` and, with `motion.sleep`, turns on MuJoCo's island
    sleeping (the world's physics changes from then on).
    """

    def __init__(self, world: World, *, motion: MotionConfig | None = None, ik: IkConfig | None = None,
                 hook: StepHook | None = None) -> None:
        if not world.with_robot:
            raise RobotError("this world was built without a robot")
        self.world = world
        self.motion = motion or MotionConfig()
        self.ik_config = ik or IkConfig()
        self.hook = hook
        model = world.model
        self._names = (*JOINT_NAMES, *FINGER_JOINTS)
        joints = [model.joint(ROBOT_PREFIX + n) for n in self._names]
        self._qadr = np.array([j.qposadr[0] for j in joints])
        self._dadr = np.array([j.dofadr[0] for j in joints])
        self._range = np.array([model.jnt_range[j.id] for j in joints[:ARM_DOF]])
        self._act = np.array([self._actuator_of(j.id) for j in joints])
        self._kp = model.actuator_gainprm[self._act[:ARM_DOF], 0].copy()
        self._damping = model.dof_damping[self._dadr[:ARM_DOF]].copy()
        self._speed_cap = self._joint_speed_caps()
        self._site = model.site(ROBOT_PREFIX + END_EFFECTOR_SITE).id
        if self.motion.sleep:
            # Most of an episode's physics is objects standing still while the arm moves elsewhere;
            # asleep, they cost nothing until something touches them (about 3x less CPU per episode).
            # Contacts between sleeping bodies are then not computed: judge with `all_contacts`.
            # Set before the IK's scratch data is made: with scratch data made while sleeping was off,
            # the IK found no solution for any target.
            model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        self._scratch = mujoco.MjData(model)
        self._steps = 0
        self._finger_target = float(world.data.ctrl[self._act[ARM_DOF]])
        # MuJoCo's soft contacts let a gripped object creep down the finger pads under its own weight
        # (a teacup held across 6 cm slides out within 7 cm of lift); the noslip pass removes that creep.
        model.opt.noslip_iterations = max(int(model.opt.noslip_iterations), self.motion.noslip_iterations)
        self._q_target = world.data.qpos[self._qadr[:ARM_DOF]].copy()

    def _joint_speed_caps(self) -> np.ndarray:
        """(7,) top speed per arm joint (rad/s): `speed_rad_s`, or less where the damping torque at that
        speed would take more than `SERVO_HEADROOM` of the actuator's torque limit."""
        model = self.world.model
        limits = np.abs(model.actuator_forcerange[self._act[:ARM_DOF]]).max(axis=1)
        limited = model.actuator_forcelimited[self._act[:ARM_DOF]].astype(bool) & (limits > 0)
        caps = np.full(ARM_DOF, self.motion.speed_rad_s)
        damped = limited & (self._damping > 0)
        caps[damped] = np.minimum(caps[damped], SERVO_HEADROOM * limits[damped] / self._damping[damped])
        return caps

    def _actuator_of(self, joint_id: int) -> int:
        model = self.world.model
        for a in range(model.nu):
            if model.actuator_trnid[a, 0] == joint_id:
                return a
        raise RobotError(f"joint {model.joint(joint_id).name} has no actuator")

    # --- state -------------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        """(9,) arm joint angles (rad) then finger slides (m)."""
        return self.world.data.qpos[self._qadr].copy()

    def joint_state(self) -> JointState:
        data = self.world.data
        return JointState(time_ns=round(data.time * 1e9), names=self._names,
                          positions=tuple(float(v) for v in data.qpos[self._qadr]),
                          velocities=tuple(float(v) for v in data.qvel[self._dadr]))

    def hand_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of the end-effector site, world frame."""
        data = self.world.data
        return data.site_xpos[self._site].copy(), data.site_xmat[self._site].reshape(3, 3).copy()

    def hand_yaw(self) -> float:
        _, rot = self.hand_pose()
        return math.atan2(rot[1, 1], rot[0, 1])

    def gripper_opening(self) -> float:
        return float(self.world.data.qpos[self._qadr[ARM_DOF:]].sum())

    def robot_geoms(self) -> np.ndarray:
        """Geom ids of the robot (for contact checks)."""
        labels = self.world.body_label_table()
        return np.nonzero(labels[self.world.model.geom_bodyid] == ROBOT_LABEL)[0]

    # --- IK ----------------------------------------------------------------------------------
    def solve_ik(self, position_m: ArrayLike, rotation: np.ndarray,
                 q_start: np.ndarray | None = None) -> np.ndarray:
        """Arm joint angles (7,) putting the site at `position_m` with `rotation` (3x3, world).

        Damped least squares on the site Jacobian (position + orientation), a
        small pull toward READY_QPOS in the null space, joints clamped to
        their limits. Raises RobotError when it does not converge.
        """
        cfg = self.ik_config
        model, d = self.world.model, self._scratch
        d.qpos[:] = self.world.data.qpos
        q = (self.world.data.qpos[self._qadr[:ARM_DOF]] if q_start is None else q_start).copy()
        target = np.asarray(position_m, dtype=np.float64)
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        cols = self._dadr[:ARM_DOF]
        ready = np.asarray(READY_QPOS)
        err_p, err_r = np.inf, np.inf
        for _ in range(cfg.max_iters):
            d.qpos[self._qadr[:ARM_DOF]] = q
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            pos = d.site_xpos[self._site]
            rot = d.site_xmat[self._site].reshape(3, 3)
            e_pos = target - pos
            e_rot = 0.5 * sum(np.cross(rot[:, i], rotation[:, i]) for i in range(3))
            err_p, err_r = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
            if err_p < cfg.position_tol_m and err_r < cfg.rotation_tol_rad:
                return q
            mujoco.mj_jacSite(model, d, jacp, jacr, self._site)
            jac = np.vstack([jacp[:, cols], jacr[:, cols]])
            err = np.concatenate([e_pos, e_rot])
            jjt = jac @ jac.T + cfg.damping**2 * np.eye(6)
            dq = jac.T @ np.linalg.solve(jjt, err)
            null = np.eye(ARM_DOF) - np.linalg.pinv(jac) @ jac
            dq += null @ (cfg.nullspace_gain * (ready - q))
            step = float(np.max(np.abs(dq)))
            if step > cfg.max_step_rad:
                dq *= cfg.max_step_rad / step
            q = np.clip(q + dq, self._range[:, 0], self._range[:, 1])
        x, y, z = target
        raise RobotError(
            f"IK found no joint solution for the hand at ({x:.3f}, {y:.3f}, {z:.3f}) m (residual "
            f"{err_p * 1000:.1f} mm, {math.degrees(err_r):.1f} deg after {cfg.max_iters} iterations)"
        )

    def solve_top_down(self, position_m: ArrayLike, yaw_rad: float,
                       q_start: np.ndarray | None = None) -> np.ndarray:
        """IK for a hand pointing down; tries both yaws that give the same grasp (yaw and yaw + pi),
        the one nearer the hand's current yaw first, to keep the wrist away from its limits."""
        current = self.hand_yaw()
        yaws = sorted((yaw_rad, yaw_rad + math.pi), key=lambda a: abs(wrap_angle(a - current)))
        error: RobotError | None = None
        # From far away (the parked pose) DLS can stall: start again from READY_QPOS.
        for start in (q_start, np.asarray(READY_QPOS)):
            for yaw in yaws:
                try:
                    return self.solve_ik(position_m, top_down_rotation(yaw), start)
                except RobotError as exc:
                    error = exc
        assert error is not None
        raise error

    # --- motion ------------------------------------------------------------------------------
    def move_to(self, position_m: ArrayLike, yaw_rad: float, *, linear: bool = False) -> None:
        """Move the hand (pointing down) to `position_m`, closing axis at `yaw_rad`.

        `linear` follows a straight line in space (IK waypoints every
        `linear_step_m`, at most `linear_speed_m_s`); otherwise the motion is
        interpolated in joint space.

        A joint-space motion whose hand would dip more than `MAX_DIP_M` below
        both its start and its goal (an elbow swinging through, far from the
        base) is replaced by the straight line, which never sweeps low
        through the neighbours of a far target; when that line has no IK
        solution either, RobotError (a caller can try a lower height).
        """
        target = np.asarray(position_m, dtype=np.float64)
        if not linear:
            q_goal = self.solve_top_down(target, yaw_rad)
            start, _ = self.hand_pose()
            if self._lowest_site_z(q_goal) >= min(start[2], target[2]) - MAX_DIP_M:
                self.move_joints(q_goal)
                return
            log.debug("joint path to (%.3f, %.3f, %.3f) dips low: moving in a straight line", *target)
            try:
                self._move_linear(target, yaw_rad, turn=True)
            except RobotError as exc:
                x, y, z = target
                raise RobotError(f"no safe path to ({x:.3f}, {y:.3f}, {z:.3f}) m: the joint-space one sweeps "
                                 f"the hand low and the straight one has no IK solution ({exc})") from exc
            return
        self._move_linear(target, yaw_rad, turn=False)

    def _move_linear(self, target: np.ndarray, yaw_rad: float, *, turn: bool) -> None:
        """Straight line to `target`; with `turn` the yaw turns gradually along it (else it is set
        at the first waypoint)."""
        start, _ = self.hand_pose()
        length = float(np.linalg.norm(target - start))
        n = max(1, math.ceil(length / self.motion.linear_step_m))
        q = self.world.data.qpos[self._qadr[:ARM_DOF]].copy()
        yaw0 = self.hand_yaw()
        yaw1 = self._nearest_equivalent_yaw(yaw_rad)
        path = [q]
        for k in range(1, n + 1):
            yaw = yaw0 + wrap_angle(yaw1 - yaw0) * k / n if turn else yaw1
            q = self.solve_ik(start + (target - start) * k / n, top_down_rotation(yaw), q)
            path.append(q)
        self.follow(np.asarray(path), min_duration_s=1.5 * length / self.motion.linear_speed_m_s)

    def _lowest_site_z(self, q_goal: np.ndarray, samples: int = 12) -> float:
        """The lowest height (m) of the end-effector site along the joint-space line to `q_goal` (7,)."""
        model, d = self.world.model, self._scratch
        d.qpos[:] = self.world.data.qpos
        q0 = self.world.data.qpos[self._qadr[:ARM_DOF]].copy()
        lowest = math.inf
        for s in np.linspace(0.0, 1.0, samples + 1)[1:]:
            d.qpos[self._qadr[:ARM_DOF]] = q0 + (q_goal - q0) * s
            mujoco.mj_kinematics(model, d)
            lowest = min(lowest, float(d.site_xpos[self._site][2]))
        return lowest

    def _nearest_equivalent_yaw(self, yaw_rad: float) -> float:
        current = self.hand_yaw()
        return min((yaw_rad, yaw_rad + math.pi), key=lambda a: abs(wrap_angle(a - current)))

    def move_joints(self, q_target: ArrayLike, *, settle: bool = True) -> None:
        """Interpolate the arm's targets to `q_target` (7,) smoothly, stepping physics."""
        start = self.world.data.qpos[self._qadr[:ARM_DOF]].copy()
        self.follow(np.stack([start, np.asarray(q_target, dtype=np.float64)]), settle=settle)

    def follow(self, path: np.ndarray, *, min_duration_s: float = 0.0, settle: bool = True) -> None:
        """Track a joint path (K, 7), piecewise linear, with one smooth start-stop time scaling.

        Its duration keeps every joint under `speed_rad_s`; with `settle`, physics
        then runs until the joints are within `tolerance_rad` (or `settle_s` passed).
        """
        path = np.clip(path, self._range[:, 0], self._range[:, 1])
        segments = len(path) - 1
        travel = np.abs(np.diff(path, axis=0)).sum(axis=0) if segments else np.zeros(ARM_DOF)
        # Smoothstep peaks at 1.5x the mean speed; the slowest joint for its travel sets the pace.
        slowest = float(np.max(1.5 * travel / self._speed_cap))
        duration = max(self.motion.min_duration_s, min_duration_s, slowest)
        dt = self.world.model.opt.timestep
        steps = max(1, round(duration / dt))
        for k in range(1, steps + 1):
            s = k / steps
            u = s * s * (3 - 2 * s) * segments
            i = min(int(u), segments - 1)
            frac = u - i
            du_dt = 6 * s * (1 - s) / (steps * dt) * segments
            delta = path[i + 1] - path[i]
            self._step(path[i] + delta * frac, delta * du_dt)
        if settle:
            goal = path[-1]
            data = self.world.data
            for _ in range(round(self.motion.settle_s / dt)):
                if float(np.max(np.abs(data.qpos[self._qadr[:ARM_DOF]] - goal))) < self.motion.tolerance_rad:
                    break
                self._step(goal)

    def park(self) -> None:
        """Back to the parked pose (turned away from the table), raising the arm first."""
        q_now = self.world.data.qpos[self._qadr[:ARM_DOF]].copy()
        park = np.asarray(ROBOT_PARK_QPOS[:ARM_DOF])
        raised = np.asarray(READY_QPOS, dtype=np.float64)
        raised[0] = q_now[0]
        self.move_joints(raised, settle=False)
        raised[0] = park[0]
        self.move_joints(raised, settle=False)
        self.move_joints(park)

    def unpark(self) -> None:
        """From wherever the arm is to READY_QPOS above the workspace, raising it before turning."""
        q_now = self.world.data.qpos[self._qadr[:ARM_DOF]].copy()
        raised = np.asarray(READY_QPOS, dtype=np.float64)
        raised[0] = q_now[0]
        self.move_joints(raised, settle=False)
        self.move_joints(np.asarray(READY_QPOS))

    def open_gripper(self, width_m: float = MAX_OPENING_M) -> None:
        self._finger_target = float(np.clip(width_m, 0.0, MAX_OPENING_M)) / 2
        self._hold(round(self.motion.gripper_s / self.world.model.opt.timestep))

    def close_gripper(self) -> float:
        self._finger_target = 0.0
        self._hold(round(self.motion.gripper_s / self.world.model.opt.timestep))
        return self.gripper_opening()

    def wait(self, duration_s: float) -> None:
        """Hold the current targets for `duration_s` of simulated time."""
        self._hold(round(duration_s / self.world.model.opt.timestep))

    def _hold(self, steps: int) -> None:
        for _ in range(steps):
            self._step(self._q_target)

    def _feedforward(self, qdot_arm: np.ndarray | None) -> np.ndarray:
        # Position servos sag under gravity and lag behind the joints' damping: offset the
        # targets by (bias torque + damping x planned velocity) / stiffness.
        torque = self.world.data.qfrc_bias[self._dadr[:ARM_DOF]].copy()
        if qdot_arm is not None:
            torque += self._damping * qdot_arm
        return torque / self._kp

    def _step(self, q_arm: np.ndarray, qdot_arm: np.ndarray | None = None) -> None:
        data = self.world.data
        self._q_target = q_arm
        data.ctrl[self._act[:ARM_DOF]] = q_arm + self._feedforward(qdot_arm)
        data.ctrl[self._act[ARM_DOF:]] = self._finger_target
        mujoco.mj_step(self.world.model, data)
        self._steps += 1
        if self.hook is not None and self._steps % self.motion.hook_every_steps == 0:
            self.hook(self.joint_state())


class SimCamera:
    """One named view of a world, rendered on demand; implements `Camera`.

    `capture` gives the observation only; `capture_with_truth` also gives the
    simulator's masks and boxes, for the judge.
    """

    def __init__(self, renderer: SceneRenderer, view: str) -> None:
        self.renderer, self.view = renderer, view

    def capture(self) -> Observation:
        return self.renderer.render_view(self.view).observation

    def capture_with_truth(self) -> ViewFrame:
        return self.renderer.render_view(self.view)
