"""A context from a real sampled, rendered scene (about a second)."""

from __future__ import annotations

import numpy as np

from toolkit.language.context import context_from_view
from toolkit.language.generator import GeneratorConfig, InstructionGenerator
from toolkit.language.names import NameBank
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import SceneRenderer
from toolkit.sim.scene import rebuild, sample_scene


def test_context_from_a_rendered_view(catalog: Catalog) -> None:
    spec = sample_scene(3, catalog, n_objects=5, with_robot=False, scene_id="s3")
    world = rebuild(spec, catalog)
    with SceneRenderer(world, width=160, height=120) as renderer:
        frame = renderer.render_view("front")
    context = context_from_view(spec, frame, scene_id="s3", min_visible_fraction=0.3)
    assert [o.catalog_id for o in context.objects] == list(spec.catalog_ids)
    assert context.view == "front" and context.world_from_camera.shape == (4, 4)
    for obj, placed in zip(context.objects, spec.objects, strict=True):
        assert obj.position_m == placed.pos_m
        assert obj.visible == (obj.box_xyxy is not None and obj.visible_fraction >= 0.3)
    assert context.visible
    generator = InstructionGenerator(catalog, GeneratorConfig(), names=NameBank(0))
    visible = {o.index for o in context.visible}
    for instruction in generator.generate(context, np.random.default_rng(0), 20):
        assert instruction.scene_id == "s3"
        assert {s.object_index for s in instruction.spans} - {None} <= visible
