"""Whether a pick-and-place succeeded, judged from physics alone.

Definition. After the gripper has released the object and retreated, and
physics has been stepped until the source object is still (or a time limit
passed), the episode succeeded iff all of these hold for the source object:

1. released: no contact with any robot geom (an object still in or on the
   hand is carried, not placed);
2. resting: its linear speed is below `SuccessConfig.max_speed_m_s` (an
   object that is rolling or falling has not been placed);
3. supported by the destination, not by the table: it touches no table or
   floor geom, and either
   a. it is in contact with a geom of the destination object ("on" a tray,
      plate or can; "in" a bowl or box touching its floor or walls), or
   b. its centre lies inside the destination's horizontal footprint (the
      xy bounding box of the destination's collision geoms) and above the
      destination's base (resting inside on something else that is inside,
      e.g. on another object already in the box).

Why: "on or in" means the destination carries the object's weight, which
contact with the destination but not the table captures; "next to the tray,
leaning on its wall" touches the table and fails. Requiring release and rest
rules out arm motion alone (holding the object above the destination) and
transient contacts during a bounce. The ground-truth ids are used here and
only here: the skills themselves see perceived boxes.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from toolkit.sim.world import ROBOT_LABEL, World, all_contacts


@dataclass(frozen=True)
class SuccessConfig:
    """Thresholds of the success check: speed counted as resting (m/s), settling time limit (s)."""

    max_speed_m_s: float = 0.02
    settle_max_s: float = 2.0


@dataclass(frozen=True)
class SuccessResult:
    """The verdict and the facts it rests on."""

    success: bool
    reason: str
    touches_robot: bool
    touches_table: bool
    touches_dst: bool
    inside_footprint: bool
    speed_m_s: float
    src_position_m: tuple[float, float, float]


def settle_object(world: World, index: int, config: SuccessConfig) -> float:
    """Step physics (the robot holding its targets) until object `index` is still; returns its speed."""
    model, data = world.model, world.data
    body = world.instances[index].body_id
    speed = object_speed(world, body)
    for step in range(round(config.settle_max_s / model.opt.timestep)):
        mujoco.mj_step(model, data)
        if step % 25 == 24:
            speed = object_speed(world, body)
            if speed < config.max_speed_m_s / 4:
                break
    return object_speed(world, body)


def object_speed(world: World, body_id: int) -> float:
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_BODY, body_id, vel, 0)
    return float(np.linalg.norm(vel[3:]))


def check_success(world: World, src_index: int, dst_index: int,
                  config: SuccessConfig | None = None) -> SuccessResult:
    """Judge the current state (call after release and settling; see the module docstring)."""
    cfg = config or SuccessConfig()
    model, data = world.model, world.data
    src = world.instances[src_index].body_id
    dst = world.instances[dst_index].body_id
    labels = world.body_label_table()
    table_geoms = {model.geom("table").id, model.geom("floor").id}
    touches_robot = touches_table = touches_dst = False
    for c in all_contacts(world):
        g1, g2 = int(c.geom1), int(c.geom2)
        b1, b2 = int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])
        if src not in (b1, b2):
            continue
        other_geom, other_body = (g2, b2) if b1 == src else (g1, b1)
        if other_body == src:
            continue
        if labels[other_body] == ROBOT_LABEL:
            touches_robot = True
        elif other_geom in table_geoms:
            touches_table = True
        elif other_body == dst:
            touches_dst = True
    pos = data.xpos[src].copy()
    inside = _inside_footprint(world, dst, pos)
    speed = object_speed(world, src)
    if touches_robot:
        ok, reason = False, "the object still touches the robot"
    elif speed >= cfg.max_speed_m_s:
        ok, reason = False, f"the object is still moving ({speed:.3f} m/s)"
    elif touches_table:
        against = " against the destination" if touches_dst else ""
        ok, reason = False, f"the object rests on the table{against}"
    elif touches_dst:
        ok, reason = True, "the object rests on or in the destination"
    elif inside:
        ok, reason = True, "the object rests inside the destination's footprint"
    else:
        ok, reason = False, "the object is neither on nor in the destination"
    return SuccessResult(success=ok, reason=reason, touches_robot=touches_robot, touches_table=touches_table,
                         touches_dst=touches_dst, inside_footprint=inside, speed_m_s=speed,
                         src_position_m=(float(pos[0]), float(pos[1]), float(pos[2])))


def _inside_footprint(world: World, body: int, point: np.ndarray) -> bool:
    """Whether `point` is within the xy bounding box of `body`'s collision geoms and above its base."""
    model, data = world.model, world.data
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_contype[g] != 0]
    if not geoms:
        return False
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in geoms:
        # aabb is (centre, half-size) in the geom's frame: bound its 8 corners in the world.
        center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        rot = data.geom_xmat[g].reshape(3, 3)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners = signs * half + center
        world_pts = corners @ rot.T + data.geom_xpos[g]
        lo, hi = np.minimum(lo, world_pts.min(axis=0)), np.maximum(hi, world_pts.max(axis=0))
    return bool(lo[0] <= point[0] <= hi[0] and lo[1] <= point[1] <= hi[1] and point[2] >= lo[2])
