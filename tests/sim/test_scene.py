"""Scenes: seeded sampling, exact rebuild, rendering that agrees with physics."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from toolkit.errors import SceneError, UnknownObjectError
from toolkit.sim.catalog import default_catalog
from toolkit.sim.render import SceneRenderer, boxes_from_mask
from toolkit.sim.scene import EVAL_OBJECT_RANGE, SceneSpec, rebuild, sample_scene
from toolkit.sim.world import WORKSPACE_XY_M


@pytest.fixture(scope="module")
def spec() -> SceneSpec:
    return sample_scene(11, default_catalog(), object_range=EVAL_OBJECT_RANGE)


@pytest.fixture(scope="module")
def frames(spec: SceneSpec):  # type: ignore[no-untyped-def]
    with SceneRenderer(rebuild(spec, default_catalog())) as renderer:
        return renderer.render_views()


def test_sampled_scene_respects_counts_and_workspace(spec: SceneSpec) -> None:
    assert EVAL_OBJECT_RANGE[0] <= len(spec.objects) <= EVAL_OBJECT_RANGE[1]
    assert len(set(spec.catalog_ids)) == len(spec.objects)
    (x0, x1), (y0, y1) = WORKSPACE_XY_M
    for obj in spec.objects:
        assert x0 - 0.05 <= obj.pos_m[0] <= x1 + 0.05 and y0 - 0.05 <= obj.pos_m[1] <= y1 + 0.05


def test_same_seed_same_scene_and_images(spec: SceneSpec, frames) -> None:  # type: ignore[no-untyped-def]
    again = sample_scene(11, default_catalog(), object_range=EVAL_OBJECT_RANGE)
    assert again == spec
    with SceneRenderer(rebuild(again, default_catalog())) as renderer:
        front = renderer.render_view("front")
    assert np.array_equal(front.rgb, frames[0].rgb)
    assert np.array_equal(front.depth_m, frames[0].depth_m)
    assert np.array_equal(front.instance_mask, frames[0].instance_mask)


def test_different_seeds_differ() -> None:
    a = sample_scene(1, default_catalog(), n_objects=4)
    b = sample_scene(2, default_catalog(), n_objects=4)
    assert a.catalog_ids != b.catalog_ids or a.state != b.state


def test_spec_json_round_trip_rebuilds_the_exact_state(spec: SceneSpec) -> None:
    restored = SceneSpec.from_dict(json.loads(spec.to_json()))
    assert restored == spec
    world_a, world_b = rebuild(spec, default_catalog()), rebuild(restored, default_catalog())
    for _ in range(200):  # and the physics goes on identically
        mujoco.mj_step(world_a.model, world_a.data)
        mujoco.mj_step(world_b.model, world_b.data)
    assert np.array_equal(world_a.data.qpos, world_b.data.qpos)


def test_depth_agrees_with_ray_casts(spec: SceneSpec, frames) -> None:  # type: ignore[no-untyped-def]
    world = rebuild(spec, default_catalog())
    rng = np.random.default_rng(0)
    geom = np.zeros(1, dtype=np.int32)
    for frame in frames[:2]:
        rot, origin, k = frame.world_from_camera[:3, :3], frame.world_from_camera[:3, 3], frame.intrinsics
        errors = []
        for _ in range(400):
            u, v = int(rng.integers(0, k.width)), int(rng.integers(0, k.height))
            ray = rot @ np.array([(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, 1.0])
            hit = mujoco.mj_ray(world.model, world.data, origin, ray, None, 1, -1, geom)
            if hit > 0 and frame.depth_m[v, u] > 0:
                errors.append(abs(hit - frame.depth_m[v, u]))
        assert len(errors) > 300
        assert np.percentile(errors, 95) < 1e-3, "depth is metres along the optical axis"
        assert max(errors) < 0.02  # edge pixels may straddle two surfaces


def test_boxes_agree_with_masks(frames) -> None:  # type: ignore[no-untyped-def]
    for frame in frames:
        assert frame.boxes, f"no object visible in {frame.view}"
        from_mask = boxes_from_mask(frame.instance_mask, [b.index + 1 for b in frame.boxes])
        for box in frame.boxes:
            (x0, y0, x1, y1), px = from_mask[box.index + 1]
            assert box.box_xyxy == (x0, y0, x1, y1) and box.visible_px == px
            inside = frame.instance_mask[int(y0) : int(y1), int(x0) : int(x1)] == box.index + 1
            assert inside.sum() == px, "every pixel of the object lies inside its box"
            assert 0.0 < box.visible_fraction <= 1.0


def test_intrinsics_match_mujoco_fovy(frames) -> None:  # type: ignore[no-untyped-def]
    k = frames[0].intrinsics
    assert k.width == 640 and k.height == 480 and k.fx == pytest.approx(k.fy)
    assert k.fy == pytest.approx(240 / np.tan(np.radians(45) / 2))


def test_bad_scene_requests_are_clear_errors() -> None:
    catalog = default_catalog()
    with pytest.raises(SceneError, match="at least 1 object"):
        sample_scene(0, catalog, n_objects=-3)
    with pytest.raises(UnknownObjectError, match="'teapot'"):
        sample_scene(0, catalog, n_objects=3, include=["teapot"])
    with pytest.raises(SceneError, match="cannot place"):
        sample_scene(0, catalog, n_objects=40, max_attempts=2)
    with pytest.raises(SceneError, match="malformed scene spec"):
        SceneSpec.from_dict({"version": 1, "objects": [{"catalog_id": "apple"}]})


def test_visible_fraction_is_one_alone_and_lower_when_hidden() -> None:
    from toolkit.sim.world import PlacedObject, build_world

    catalog = default_catalog()
    alone = build_world([PlacedObject("soup_can", (0.1, 0.0, 0.0))], catalog, with_robot=False)
    # A tall box right in front of the can, as seen from the front camera (+x).
    hidden = build_world(
        [PlacedObject("soup_can", (0.1, 0.0, 0.0)), PlacedObject("cracker_box", (0.2, 0.0, 0.0))],
        catalog,
        with_robot=False,
    )
    with SceneRenderer(alone) as renderer:
        assert renderer.render_view("front").boxes[0].visible_fraction > 0.9
    with SceneRenderer(hidden) as renderer:
        can = renderer.render_view("front").box_of(0)
    assert can is None or can.visible_fraction < 0.5
