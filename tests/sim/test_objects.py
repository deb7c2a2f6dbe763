"""Every catalog object builds, settles on the table and is seen from >= 2 of the 4 cameras."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from toolkit.errors import CatalogError
from toolkit.sim.catalog import default_catalog
from toolkit.sim.objects import add_object
from toolkit.sim.scene import settle
from toolkit.sim.world import TABLE_TOP_Z, PlacedObject, build_world

MIN_PIXELS = 30  # at 160x120


def _views_seeing(world) -> int:  # type: ignore[no-untyped-def]
    renderer = mujoco.Renderer(world.model, 120, 160)
    try:
        renderer.enable_segmentation_rendering()
        seen = 0
        body_of_geom = world.model.geom_bodyid
        target = world.instances[0].body_id
        for cam in world.cameras:
            renderer.update_scene(world.data, camera=cam.name)
            ids = renderer.render()[..., 0]
            valid = ids >= 0
            seen += int(np.count_nonzero(body_of_geom[ids[valid]] == target) >= MIN_PIXELS)
        return seen
    finally:
        renderer.close()


@pytest.mark.parametrize("object_id", default_catalog().ids)
def test_object_builds_settles_and_is_visible(object_id: str) -> None:
    world = build_world([PlacedObject(object_id, (0.0, 0.0, 0.002))], default_catalog(), with_robot=False)
    assert settle(world), f"{object_id} never came to rest"
    pos, _ = world.object_pose(0)
    assert TABLE_TOP_Z - 0.005 < pos[2] < TABLE_TOP_Z + 0.05, f"{object_id} ended at z={pos[2]:.3f}"
    assert np.hypot(pos[0], pos[1]) < 0.05, f"{object_id} rolled away to {pos[:2]}"
    assert _views_seeing(world) >= 2


def test_unknown_template_is_a_catalog_error() -> None:
    catalog = default_catalog()
    broken = catalog["apple"].__class__(**{**catalog["apple"].__dict__, "shape": {"template": "blob"}})
    with pytest.raises(CatalogError, match="unknown shape template 'blob'"):
        add_object(mujoco.MjSpec(), broken, catalog, body_name="b", pos=(0, 0, 0))


def _rim_height(catalog_id: str) -> float:
    shape = default_catalog()[catalog_id].shape
    return float(shape["size"][2]) if "size" in shape else float(shape["height"])


@pytest.mark.parametrize("container", ["black_box", "cardboard_box", "basket", "white_bowl", "blue_bowl"])
@pytest.mark.parametrize("toy", ["cat_figure", "pig_toy", "rabbit_toy"])
def test_a_toy_dropped_from_the_rim_rests_on_the_containers_floor(container: str, toy: str) -> None:
    # What the place skill does when it sees no floor inside: it lets go just above the rim. With
    # MuJoCo's default contact stiffness the toy's thin base sank through a 5-6 mm floor to the table.
    from toolkit.sim.success import check_success

    drop_z = TABLE_TOP_Z + _rim_height(container) + 0.02
    placed = [PlacedObject(container, (0.0, 0.0, TABLE_TOP_Z)), PlacedObject(toy, (0.0, 0.0, drop_z))]
    world = build_world(placed, default_catalog(), with_robot=False)
    for _ in range(round(1.5 / world.model.opt.timestep)):
        mujoco.mj_step(world.model, world.data)
    verdict = check_success(world, 1, 0)
    assert verdict.success, verdict.reason
