"""The MuJoCo tabletop world: floor, table, lights, four cameras, a Panda and objects.

Layout (world frame, metres): the table top is the plane z = 0, the robot's
base stands on it at `ROBOT_BASE_M` facing +x, and objects are placed inside
`WORKSPACE_XY_M` in front of it. Object instance k (0-based) is the body
`obj<k>`; segmentation labels objects 1..N, the robot `ROBOT_LABEL`, and
everything else 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from toolkit.sim.cameras import DEFAULT_HEIGHT, DEFAULT_WIDTH, CameraPose, default_camera_poses
from toolkit.sim.catalog import Catalog
from toolkit.sim.objects import Footprint, add_object, texture_slots
from toolkit.sim.panda import PANDA_BASE_BODY, load_panda_spec

TABLE_TOP_Z = 0.0
TABLE_HALF_EXTENTS_M = (0.65, 0.6, 0.02)
TABLE_CENTER_XY_M = (-0.15, 0.0)
ROBOT_BASE_M = (-0.58, 0.0, TABLE_TOP_Z)
ROBOT_PREFIX = "robot/"
# Where objects may stand: reachable top-down by the Panda, seen by every camera.
WORKSPACE_XY_M = ((-0.2, 0.2), (-0.26, 0.26))
ROBOT_LABEL = 255
# Turned away from the table and folded low behind its base: out of every camera's view.
ROBOT_PARK_QPOS = (2.85, 1.0, 0.0, -2.0, 0.0, 2.0, 0.785, 0.04, 0.04)


@dataclass(frozen=True)
class PlacedObject:
    """A catalog object to put in the world at a pose (position of its footprint's bottom)."""

    catalog_id: str
    pos_m: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Instance:
    """An object as built in a compiled model."""

    index: int
    catalog_id: str
    body_id: int
    footprint: Footprint

    @property
    def label(self) -> int:
        """Its value in segmentation masks."""
        return self.index + 1


@dataclass
class World:
    """A compiled world and its live state; `data` changes as physics steps."""

    model: mujoco.MjModel
    data: mujoco.MjData
    instances: tuple[Instance, ...]
    cameras: tuple[CameraPose, ...]
    with_robot: bool

    def body_label_table(self) -> np.ndarray:
        """Segmentation label per body id (objects 1..N, robot ROBOT_LABEL, else 0)."""
        labels = np.zeros(self.model.nbody, dtype=np.uint8)
        for inst in self.instances:
            labels[inst.body_id] = inst.label
        if self.with_robot:
            for b in range(self.model.nbody):
                if self.model.body(b).name.startswith(ROBOT_PREFIX):
                    labels[b] = ROBOT_LABEL
        return labels

    def object_pose(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion wxyz) of instance `index` now."""
        body = self.instances[index].body_id
        return self.data.xpos[body].copy(), self.data.xquat[body].copy()


def all_contacts(world: World) -> Any:
    """`data.contact` of the current state with every contact in it, sleeping bodies' included.

    With island sleeping on (`MotionConfig.sleep`) MuJoCo skips collisions between bodies that
    sleep, so the contacts of objects at rest are missing after a step. A forward pass with
    sleeping off computes them all; it integrates nothing, so positions and velocities stay.
    """
    model, data = world.model, world.data
    flags = int(model.opt.enableflags)
    sleep = int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    if flags & sleep:
        model.opt.enableflags = flags & ~sleep
        mujoco.mj_forward(model, data)
        model.opt.enableflags = flags
    return data.contact[: data.ncon]


def build_world(
    objects: Sequence[PlacedObject],
    catalog: Catalog,
    *,
    with_robot: bool = True,
    cameras: Sequence[CameraPose] | None = None,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
) -> World:
    """Compile a world with `objects` at their given poses (not yet settled)."""
    spec = mujoco.MjSpec()
    spec.modelname = "nametk_tabletop"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.noslip_iterations = 3
    spec.nuser_actuator = 5  # the Panda's actuators carry 5 user values
    _set_visual(spec, width, height)
    _add_stage(spec)
    poses = tuple(cameras) if cameras is not None else default_camera_poses()
    for pose in poses:
        cam = spec.worldbody.add_camera()
        cam.name = pose.name
        cam.pos = list(pose.pos_m)
        cam.quat = list(pose.mj_quat())
        cam.fovy = pose.fovy_deg
    if with_robot:
        frame = spec.worldbody.add_frame()
        frame.pos = list(ROBOT_BASE_M)
        frame.attach_body(load_panda_spec().body(PANDA_BASE_BODY), ROBOT_PREFIX, "")
    footprints = []
    for k, placed in enumerate(objects):
        footprints.append(
            add_object(
                spec,
                catalog[placed.catalog_id],
                catalog,
                body_name=f"obj{k}",
                pos=placed.pos_m,
                quat=placed.quat,
            )
        )
    model = spec.compile()
    data = mujoco.MjData(model)
    instances = tuple(
        Instance(index=k, catalog_id=p.catalog_id, body_id=model.body(f"obj{k}").id, footprint=fp)
        for k, (p, fp) in enumerate(zip(objects, footprints, strict=True))
    )
    world = World(model=model, data=data, instances=instances, cameras=poses, with_robot=with_robot)
    if with_robot:
        park_robot(world)
    mujoco.mj_forward(model, data)
    return world


def park_robot(world: World) -> None:
    """Put the arm in its parked pose (joints and position targets)."""
    qadr = [world.model.joint(f"{ROBOT_PREFIX}{name}").qposadr[0] for name in _robot_joint_names()]
    for adr, q in zip(qadr, ROBOT_PARK_QPOS, strict=True):
        world.data.qpos[adr] = q
    world.data.ctrl[: len(ROBOT_PARK_QPOS)] = ROBOT_PARK_QPOS


def _robot_joint_names() -> tuple[str, ...]:
    from toolkit.sim.panda import FINGER_JOINTS, JOINT_NAMES

    return (*JOINT_NAMES, *FINGER_JOINTS)


def _set_visual(spec: mujoco.MjSpec, width: int, height: int) -> None:
    # Speed over looks (FACTS.md: shadows and multisampling dominate llvmpipe's cost).
    spec.visual.global_.offwidth = max(width, DEFAULT_WIDTH)
    spec.visual.global_.offheight = max(height, DEFAULT_HEIGHT)
    spec.visual.quality.shadowsize = 1024
    spec.visual.quality.offsamples = 0
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 50.0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]


def _add_stage(spec: mujoco.MjSpec) -> None:
    tex = spec.add_texture()
    tex.name = "wood_tex"
    tex.type = mujoco.mjtTexture.mjTEXTURE_2D
    tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
    tex.rgb1 = [0.78, 0.66, 0.5]
    tex.rgb2 = [0.7, 0.58, 0.42]
    tex.width = tex.height = 256
    mat = spec.add_material()
    mat.name = "table_mat"
    mat.textures = texture_slots("wood_tex")
    mat.texrepeat = [3, 3]
    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [3, 3, 0.1]
    floor.pos = [0, 0, -0.75]
    floor.rgba = [0.35, 0.36, 0.4, 1]
    table = spec.worldbody.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    hx, hy, hz = TABLE_HALF_EXTENTS_M
    table.size = [hx, hy, hz]
    table.pos = [TABLE_CENTER_XY_M[0], TABLE_CENTER_XY_M[1], TABLE_TOP_Z - hz]
    table.material = "table_mat"
    table.friction = [0.8, 0.01, 0.0005]
    for pos, direction in (((0.6, 0.8, 2.0), (-0.3, -0.4, -1.0)), ((-0.8, -0.6, 2.2), (0.4, 0.3, -1.0))):
        light = spec.worldbody.add_light()
        light.pos = list(pos)
        light.dir = list(direction)
        light.diffuse = [0.55, 0.55, 0.55]
        light.specular = [0.1, 0.1, 0.1]
        light.castshadow = pos[0] > 0
