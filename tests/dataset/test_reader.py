"""Reading back: frames equal to a fresh render (depth within 1 mm), instructions, grounding samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.dataset.conftest import TINY
from toolkit.dataset.images import depth_from_mm, depth_to_mm
from toolkit.dataset.reader import open_dataset
from toolkit.errors import DatasetError
from toolkit.language.records import INSTRUCTION_CLASSES
from toolkit.sim.catalog import default_catalog
from toolkit.sim.render import SceneRenderer
from toolkit.sim.scene import rebuild


def test_a_stored_view_matches_a_fresh_render_of_its_spec(reference_dataset: Path) -> None:
    dataset = open_dataset(reference_dataset)
    spec = dataset.scene("s000001")
    stored = dataset.view_frame("s000001", "back")
    with SceneRenderer(rebuild(spec, default_catalog()), width=TINY.width, height=TINY.height) as renderer:
        fresh = renderer.render_view("back")
    np.testing.assert_array_equal(stored.rgb, fresh.rgb)
    np.testing.assert_array_equal(stored.instance_mask, fresh.instance_mask)
    assert np.abs(stored.depth_m - fresh.depth_m).max() <= 0.0005 + 1e-6
    assert np.array_equal(stored.depth_m == 0, fresh.depth_m == 0)
    assert stored.boxes == fresh.boxes and stored.boxes
    assert stored.intrinsics == fresh.intrinsics
    np.testing.assert_allclose(stored.world_from_camera, fresh.world_from_camera, atol=1e-12)


def test_depth_png_keeps_millimetres() -> None:
    depth = np.array([[0.0, 0.0004, 0.0006, 1.2344, 70.0]], dtype=np.float32)
    back = depth_from_mm(depth_to_mm(depth))
    np.testing.assert_allclose(back, [[0.0, 0.0, 0.001, 1.234, 65.535]], atol=1e-6)


def test_instructions_are_paired_with_views_where_their_targets_show(reference_dataset: Path) -> None:
    dataset = open_dataset(reference_dataset)
    instructions = list(dataset.iter_instructions())
    assert len(instructions) == len(dataset) == 16
    assert {i.instruction_class for i in instructions} <= set(INSTRUCTION_CLASSES)
    for ins in instructions:
        frame = dataset.view_frame(ins.scene_id, ins.view)
        for span in ins.spans:
            assert 0 <= span.start < span.end <= len(ins.text)
            if span.object_index is not None and span.entity_type != "name":
                box = frame.box_of(span.object_index)
                assert box is not None and box.visible_fraction >= TINY.min_visible_fraction
        assert ins.meta["instruction_id"].startswith(ins.scene_id)


def test_grounding_samples_carry_the_paired_views_boxes(reference_dataset: Path) -> None:
    dataset = open_dataset(reference_dataset)
    samples = list(dataset.to_grounding_samples(seed=1))
    assert len(samples) == 16
    for sample, ins in zip(samples, dataset.iter_instructions(), strict=True):
        frame = dataset.view_frame(ins.scene_id, ins.view)
        assert sample.text == ins.text and sample.rgb.shape == (TINY.height, TINY.width, 3)
        assert sample.depth_m.dtype == np.float32
        gt = sorted(b.box_xyxy for b in frame.boxes)
        assert sorted(map(tuple, sample.proposals_xyxy.tolist())) == gt
        for phrase, span in zip(sample.phrases, ins.spans, strict=True):
            if span.entity_type in ("src", "dst", "object_to_be_named") and span.object_index is not None:
                box = frame.box_of(span.object_index)
                assert box is not None and phrase.box_xyxy == box.box_xyxy
            else:  # a name, or a phrase about an object that is not there (a negative)
                assert phrase.box_xyxy is None


def test_a_proposal_function_replaces_the_oracle(reference_dataset: Path) -> None:
    dataset = open_dataset(reference_dataset)
    calls = []

    def propose(rgb: np.ndarray, depth_m: np.ndarray, intrinsics: object) -> np.ndarray:
        calls.append(rgb.shape)
        return np.array([[0, 0, 10, 10]], dtype=np.float64)

    sample = next(dataset.to_grounding_samples(propose=propose))
    assert calls == [(TINY.height, TINY.width, 3)]
    assert sample.proposals_xyxy.dtype == np.float32 and sample.proposals_xyxy.shape == (1, 4)
    with pytest.raises(DatasetError, match=r"\(N, 4\)"):
        next(dataset.to_grounding_samples(propose=lambda *a: np.zeros(4)))


def test_missing_things_are_named(reference_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        open_dataset(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match=r"no manifest\.json"):
        open_dataset(tmp_path)
    dataset = open_dataset(reference_dataset)
    with pytest.raises(DatasetError, match="no scene 's999999'"):
        dataset.scene("s999999")
    with pytest.raises(DatasetError, match="no view 'left'"):
        dataset.view_frame("s000000", "left")
