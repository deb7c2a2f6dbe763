"""Look-alikes a home has: catalog variants, occluders from scene sampling, unmemorised views, other lamps."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import CatalogError, SceneError
from toolkit.sim.appearance import OTHER_LIGHTINGS, AppearanceEditor, sample_other_lighting
from toolkit.sim.cameras import VIEW_NAMES, default_camera_poses, novel_camera_poses
from toolkit.sim.catalog import default_catalog
from toolkit.sim.objects import footprint
from toolkit.sim.render import SceneRenderer
from toolkit.sim.scene import rebuild, sample_scene, with_occluder
from toolkit.sim.variants import (
    COLOURWAY_MIN_DISTANCE,
    SAME_SHAPE_DISTANCE,
    make_variant,
    shape_colours,
    with_variants,
)


def _distance(a: str, b: str) -> float:
    catalog = default_catalog()
    return float(np.linalg.norm(np.subtract(catalog.rgb(a), catalog.rgb(b))))


@pytest.mark.parametrize("object_id", ["blue_mug", "soy_sauce_bottle", "puzzle_cube", "white_plate"])
def test_a_colourway_changes_every_colour_far_and_a_same_shape_twin_only_the_body_near(
    object_id: str,
) -> None:
    catalog = default_catalog()
    base = catalog[object_id]
    way, twin = (make_variant(base, catalog, kind, 3) for kind in ("colourway", "same_shape"))
    assert (way.id, twin.id) == (f"{object_id}@colourway-3", f"{object_id}@same_shape-3")
    for variant in (way, twin):
        assert variant.shape["template"] == base.shape["template"] and variant.category == base.category
        assert {k: v for k, v in variant.shape.items() if not isinstance(v, str)} == {
            k: v for k, v in base.shape.items() if not isinstance(v, str)
        }
    for old, new in zip(shape_colours(base, catalog), shape_colours(way, catalog), strict=True):
        assert _distance(old, new) >= COLOURWAY_MIN_DISTANCE
    body, new_body = base.shape["body"], twin.shape["body"]
    assert SAME_SHAPE_DISTANCE[0] <= _distance(body, new_body) <= SAME_SHAPE_DISTANCE[1]
    assert {k: v for k, v in twin.shape.items() if k != "body"} == {
        k: v for k, v in base.shape.items() if k != "body"
    }
    assert make_variant(base, catalog, "colourway", 3) == way  # deterministic
    assert all(e.text for e in way.expressions) and way.main_color != base.main_color


def test_variants_join_a_new_catalog_and_the_default_one_is_untouched() -> None:
    catalog = default_catalog()
    twin = make_variant(catalog["white_mug"], catalog, "same_shape", 0)
    extended = with_variants(catalog, [twin])
    assert extended[twin.id] == twin and len(extended) == len(catalog) + 1
    assert twin.id not in catalog.ids
    with pytest.raises(CatalogError, match="already in the catalog"):
        with_variants(extended, [twin])
    with pytest.raises(CatalogError, match="unknown variant kind"):
        make_variant(catalog["white_mug"], catalog, "paint", 0)


@pytest.fixture(scope="module")
def twin_scene():  # type: ignore[no-untyped-def]
    catalog = default_catalog()
    twin = make_variant(catalog["blue_mug"], catalog, "same_shape", 0)
    extended = with_variants(catalog, [twin])
    return extended, sample_scene(123, extended, object_range=(6, 8), include=["blue_mug", twin.id])


def test_a_twin_is_built_rendered_and_seen_from_views_that_were_not_memorised(twin_scene) -> None:  # type: ignore[no-untyped-def]
    catalog, spec = twin_scene
    assert spec.catalog_ids[:2] == ("blue_mug", "blue_mug@same_shape-0")
    novel = novel_camera_poses()
    assert not {c.name for c in novel} & set(VIEW_NAMES)
    with SceneRenderer(rebuild(spec, catalog, cameras=novel)) as renderer:
        frames = renderer.render_views([c.name for c in novel])
    for frame in frames:
        assert {b.catalog_id for b in frame.boxes} >= {"blue_mug", "blue_mug@same_shape-0"}
    front = next(f for f in frames if f.view == novel[0].name)
    assert (
        front.rgb[front.instance_mask == 1].mean(axis=0)[2]
        > front.rgb[front.instance_mask == 2].mean(axis=0)[2]
    )


def test_an_occluder_stands_between_the_target_and_the_camera(twin_scene) -> None:  # type: ignore[no-untyped-def]
    catalog, spec = twin_scene
    camera = default_camera_poses()[0]
    placed = None
    for lateral in (0.0, 0.03, -0.03):
        try:
            placed = with_occluder(
                spec,
                catalog,
                target=0,
                occluder_id="cracker_box",
                toward_xy_m=camera.pos_m[:2],
                lateral_m=lateral,
                keep=(1,),
            )
            break
        except SceneError:
            continue
    assert placed is not None
    assert placed.catalog_ids[:2] == spec.catalog_ids[:2] and placed.catalog_ids[-1] == "cracker_box"
    target, occluder = placed.objects[0].pos_m, placed.objects[-1].pos_m
    to_camera = np.subtract(camera.pos_m[:2], target[:2])
    assert float(np.dot(np.subtract(occluder[:2], target[:2]), to_camera)) > 0  # on the camera's side
    with SceneRenderer(rebuild(placed, catalog)) as renderer:
        before = next(b for b in renderer.render_view("front").boxes if b.index == 0)
    assert before.visible_fraction < 0.9
    # Aimed at a kept neighbour, from exactly its distance: the occluder would stand on it.
    target_xy = np.asarray(spec.objects[0].pos_m[:2])
    k, neighbour = min(
        ((k, o) for k, o in enumerate(spec.objects) if k),
        key=lambda item: float(np.linalg.norm(np.subtract(item[1].pos_m[:2], target_xy))),
    )
    reach = float(np.linalg.norm(np.subtract(neighbour.pos_m[:2], target_xy)))
    radii = sum(footprint(catalog[i], catalog).radius_m for i in ("blue_mug", "cracker_box"))
    with pytest.raises(SceneError, match="kept object"):
        with_occluder(
            spec,
            catalog,
            target=0,
            occluder_id="cracker_box",
            toward_xy_m=(neighbour.pos_m[0], neighbour.pos_m[1]),
            gap_m=reach - radii,
            keep=(k,),
        )


def test_other_lamps_tint_and_dim_the_render_and_reset_restores_it(twin_scene) -> None:  # type: ignore[no-untyped-def]
    catalog, spec = twin_scene
    world = rebuild(spec, catalog)
    editor = AppearanceEditor(world)
    with SceneRenderer(world) as renderer:
        plain = renderer.render_view("front").rgb.astype(float)
        means = {}
        for kind in OTHER_LIGHTINGS:
            editor.light(sample_other_lighting(np.random.default_rng(0), kind)[1])
            means[kind] = renderer.render_view("front").rgb.astype(float).mean(axis=(0, 1))
            editor.reset()
        again = renderer.render_view("front").rgb.astype(float)
    assert np.array_equal(plain, again)
    warm, cool = means["warm_bulb"], means["cool_daylight"]
    assert warm[0] / warm[2] > cool[0] / cool[2]
    assert means["dim_evening"].sum() < plain.mean(axis=(0, 1)).sum()
