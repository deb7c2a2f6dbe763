"""Scenes: seeded sampling, physics settling, and a JSON spec that rebuilds the exact state.

A `SceneSpec` records the objects with their settled poses plus MuJoCo's
full integration state (`mj_getState` with `mjSTATE_INTEGRATION`: time,
qpos, qvel, act, ctrl, warm-start accelerations...; floats survive JSON
exactly), so
`rebuild(spec)` gives a world whose physics and images are bit-identical to
the one that was sampled.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from toolkit.errors import SceneError
from toolkit.sim.cameras import CameraPose
from toolkit.sim.catalog import Catalog
from toolkit.sim.objects import footprint
from toolkit.sim.world import TABLE_TOP_Z, WORKSPACE_XY_M, PlacedObject, World, build_world

SPEC_VERSION = 1
TRAIN_OBJECT_RANGE = (1, 10)
EVAL_OBJECT_RANGE = (6, 8)
# Clearance between footprints: keeps neighbours out of the gripper's way.
PLACEMENT_MARGIN_M = 0.03
SETTLE_MAX_S = 1.5
SETTLE_SPEED_M_S = 0.01
# Receptacles (trays, boxes, bowls) are large: at most this many in one scene.
MAX_RECEPTACLES = 2
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class SceneSpec:
    """Everything needed to rebuild a scene exactly."""

    seed: int
    objects: tuple[PlacedObject, ...]
    state: tuple[float, ...]
    with_robot: bool = True
    version: int = SPEC_VERSION
    scene_id: str = field(default="")

    @property
    def catalog_ids(self) -> tuple[str, ...]:
        return tuple(o.catalog_id for o in self.objects)

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "scene_id": self.scene_id,
            "seed": self.seed,
            "with_robot": self.with_robot,
            "objects": [
                {"index": k, "catalog_id": o.catalog_id, "pos_m": list(o.pos_m), "quat_wxyz": list(o.quat)}
                for k, o in enumerate(self.objects)
            ],
            "state": list(self.state),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> SceneSpec:
        try:
            if raw["version"] != SPEC_VERSION:
                raise SceneError(
                    f"scene spec version {raw['version']} is not supported (want {SPEC_VERSION})"
                )
            objects = tuple(
                PlacedObject(o["catalog_id"], _triple(o["pos_m"]), _quad(o["quat_wxyz"]))
                for o in raw["objects"]
            )
            return cls(
                seed=int(raw["seed"]),
                objects=objects,
                state=tuple(float(v) for v in raw["state"]),
                with_robot=bool(raw["with_robot"]),
                scene_id=str(raw.get("scene_id", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise SceneError(f"malformed scene spec: {exc!r}") from exc

    @classmethod
    def load(cls, path: Path) -> SceneSpec:
        try:
            return cls.from_dict(json.loads(Path(path).read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as exc:
            raise SceneError(f"cannot read scene spec {path}: {exc}") from exc


def _triple(v: Sequence[float]) -> tuple[float, float, float]:
    x, y, z = (float(a) for a in v)
    return (x, y, z)


def _quad(v: Sequence[float]) -> tuple[float, float, float, float]:
    w, x, y, z = (float(a) for a in v)
    return (w, x, y, z)


def rebuild(spec: SceneSpec, catalog: Catalog, *, cameras: Sequence[CameraPose] | None = None) -> World:
    """The world of a spec, in exactly its recorded state; `cameras` replace the four default views
    (e.g. `toolkit.sim.cameras.novel_camera_poses()`: the same state seen from elsewhere)."""
    world = build_world(spec.objects, catalog, with_robot=spec.with_robot, cameras=cameras)
    size = mujoco.mj_stateSize(world.model, _STATE)
    if len(spec.state) != size:
        raise SceneError(f"scene spec state has {len(spec.state)} values, the rebuilt model needs {size}")
    mujoco.mj_setState(world.model, world.data, np.asarray(spec.state, dtype=np.float64), _STATE)
    mujoco.mj_forward(world.model, world.data)
    return world


def sample_scene(
    seed: int,
    catalog: Catalog,
    *,
    n_objects: int | None = None,
    object_range: tuple[int, int] = TRAIN_OBJECT_RANGE,
    include: Sequence[str] = (),
    with_robot: bool = True,
    max_attempts: int = 20,
    scene_id: str = "",
) -> SceneSpec:
    """Sample a seeded scene of catalog objects, placed collision-free and settled by physics.

    `n_objects` fixes the count (else uniform in `object_range`); `include`
    forces those catalog ids into the scene. Raises SceneError when the
    objects cannot be placed on the table.
    """
    low, high = object_range
    if n_objects is not None and n_objects < 1:
        raise SceneError(f"a scene needs at least 1 object, got {n_objects}")
    if low < 1 or high < low:
        raise SceneError(f"invalid object range {object_range}")
    for object_id in include:
        catalog[object_id]  # raises UnknownObjectError
    rng = np.random.default_rng(seed)
    for _ in range(max_attempts):
        count = n_objects if n_objects is not None else int(rng.integers(low, high + 1))
        if count < len(include):
            raise SceneError(f"{len(include)} objects must be included but the scene has {count}")
        ids = _choose_ids(rng, catalog, count, include)
        placed = _place(rng, catalog, ids)
        if placed is None:
            continue
        world = build_world(placed, catalog, with_robot=with_robot)
        if settle(world) and _all_on_table(world):
            return _spec_of(world, seed, with_robot, scene_id)
    raise SceneError(
        f"cannot place {n_objects if n_objects is not None else object_range} objects on the table "
        f"(seed {seed}, {max_attempts} attempts): the objects do not fit in the workspace"
    )


def with_occluder(
    spec: SceneSpec,
    catalog: Catalog,
    *,
    target: int,
    occluder_id: str,
    toward_xy_m: tuple[float, float],
    lateral_m: float = 0.0,
    gap_m: float = 0.01,
    keep: Sequence[int] = (),
) -> SceneSpec:
    """`spec` with `occluder_id` standing between object `target` and the table point `toward_xy_m`
    (a camera's foot), `lateral_m` to the side of that line, all settled again.

    The occluder stands `gap_m` from the target's footprint and is the last object of the new
    spec. Objects in its way are taken off the table, except the target and `keep` (their
    indices do not change when they come before every removed one: keep them first). SceneError
    when a kept object is in the way, or the scene leaves the table or does not settle.
    """
    placed = list(spec.objects)
    tx, ty, _ = placed[target].pos_m
    direction = np.subtract(toward_xy_m, (tx, ty))
    direction /= max(float(np.linalg.norm(direction)), 1e-9)
    side = np.array([-direction[1], direction[0]])
    radius = footprint(catalog[occluder_id], catalog).radius_m
    reach = footprint(catalog[placed[target].catalog_id], catalog).radius_m + radius + gap_m
    x, y = np.array([tx, ty]) + reach * direction + lateral_m * side
    kept = []
    for k, other in enumerate(placed):
        clearance = footprint(catalog[other.catalog_id], catalog).radius_m + radius + PLACEMENT_MARGIN_M / 3
        in_way = k != target and math.hypot(x - other.pos_m[0], y - other.pos_m[1]) < clearance
        if in_way and k in keep:
            raise SceneError(f"occluder {occluder_id!r} would overlap kept object {k} ({other.catalog_id})")
        if not in_way:
            kept.append(other)
    yaw = float(np.arctan2(direction[1], direction[0]))
    kept.append(PlacedObject(occluder_id, (float(x), float(y), TABLE_TOP_Z + 0.002),
                             (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))))
    world = build_world(kept, catalog, with_robot=spec.with_robot)
    if not (settle(world) and _all_on_table(world)):
        raise SceneError(f"the scene with occluder {occluder_id!r} does not settle on the table")
    return _spec_of(world, spec.seed, spec.with_robot, spec.scene_id)


def _choose_ids(rng: np.random.Generator, catalog: Catalog, count: int, include: Sequence[str]) -> list[str]:
    pool = [i for i in catalog.ids if i not in include]
    order = rng.permutation(len(pool))
    chosen = list(include)
    receptacles = sum(1 for i in include if not catalog[i].graspable)
    for k in order:
        if len(chosen) == count:
            break
        obj = catalog[pool[int(k)]]
        if not obj.graspable:
            if receptacles >= MAX_RECEPTACLES:
                continue
            receptacles += 1
        chosen.append(obj.id)
    if len(chosen) < count:
        raise SceneError(f"the catalog cannot supply {count} objects under the scene's constraints")
    return chosen


def _place(rng: np.random.Generator, catalog: Catalog, ids: Sequence[str]) -> list[PlacedObject] | None:
    """Rejection-sample xy positions and yaws; None if some object finds no room."""
    (x0, x1), (y0, y1) = WORKSPACE_XY_M
    radii = [footprint(catalog[i], catalog).radius_m for i in ids]
    # Largest first: they are hardest to fit.
    order = sorted(range(len(ids)), key=lambda k: -radii[k])
    centers: dict[int, tuple[float, float]] = {}
    for k in order:
        r = radii[k]
        for _ in range(200):
            x, y = rng.uniform(x0 + r * 0.5, x1 - r * 0.5), rng.uniform(y0 + r * 0.5, y1 - r * 0.5)
            if all(
                math.hypot(x - cx, y - cy) > r + radii[j] + PLACEMENT_MARGIN_M
                for j, (cx, cy) in centers.items()
            ):
                centers[k] = (x, y)
                break
        else:
            return None
    placed = []
    for k, object_id in enumerate(ids):
        yaw = rng.uniform(-math.pi, math.pi)
        x, y = centers[k]
        placed.append(
            PlacedObject(
                object_id, (x, y, TABLE_TOP_Z + 0.002), (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            )
        )
    return placed


def settle(world: World, *, max_s: float = SETTLE_MAX_S) -> bool:
    """Step physics until every object is still (speed < SETTLE_SPEED_M_S); False if it never is."""
    model, data = world.model, world.data
    steps = int(max_s / model.opt.timestep)
    bodies = [i.body_id for i in world.instances]
    for step in range(steps):
        mujoco.mj_step(model, data)
        if (
            step % 25 == 24
            and _max_speed(world, bodies) < SETTLE_SPEED_M_S
            and step * model.opt.timestep > 0.2
        ):
            return True
    return _max_speed(world, bodies) < SETTLE_SPEED_M_S


def _max_speed(world: World, bodies: Sequence[int]) -> float:
    vel = np.zeros(6)
    speeds = []
    for b in bodies:
        mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        speeds.append(float(np.linalg.norm(vel[3:])))
    return max(speeds, default=0.0)


def _all_on_table(world: World) -> bool:
    (x0, x1), (y0, y1) = WORKSPACE_XY_M
    for inst in world.instances:
        x, y, z = world.data.xpos[inst.body_id]
        if z < TABLE_TOP_Z - 0.01 or not (x0 - 0.05 <= x <= x1 + 0.05 and y0 - 0.05 <= y <= y1 + 0.05):
            return False
    return True


def _spec_of(world: World, seed: int, with_robot: bool, scene_id: str) -> SceneSpec:
    state = np.zeros(mujoco.mj_stateSize(world.model, _STATE))
    mujoco.mj_getState(world.model, world.data, state, _STATE)
    objects = []
    for inst in world.instances:
        pos, quat = world.object_pose(inst.index)
        objects.append(PlacedObject(inst.catalog_id, _triple(pos.tolist()), _quad(quat.tolist())))
    return SceneSpec(
        seed=seed,
        objects=tuple(objects),
        state=tuple(state.tolist()),
        with_robot=with_robot,
        scene_id=scene_id,
    )
