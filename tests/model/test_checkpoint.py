"""Checkpoint round trip: identical outputs; only non-pretrained weights are saved."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from safetensors.torch import load_file

from toolkit.errors import ModelError
from toolkit.model.checkpoint import load_checkpoint, save_checkpoint
from toolkit.model.records import GroundingSample

Run = tuple[Path, dict[str, Any], list[GroundingSample]]


def test_round_trip_gives_identical_outputs(trained_run: Run, tmp_path: Path) -> None:
    out, _, samples = trained_run
    first = load_checkpoint(out / "checkpoint")
    save_checkpoint(tmp_path / "copy", first.model)
    second = load_checkpoint(tmp_path / "copy")
    for s in samples[:4]:
        a = first.predict(s.rgb, s.depth_m, s.text, s.proposals_xyxy)
        b = second.predict(s.rgb, s.depth_m, s.text, s.proposals_xyxy)
        assert a.instruction_class == b.instruction_class
        assert a.class_probs == b.class_probs
        assert a.phrases == b.phrases
        assert np.array_equal(a.boxes_xyxy, b.boxes_xyxy)
        assert np.array_equal(a.box_scores, b.box_scores)


def test_frozen_pretrained_weights_are_not_saved(trained_run: Run) -> None:
    out, _, _ = trained_run
    keys = load_file(str(out / "checkpoint" / "model.safetensors")).keys()
    assert not any(k.startswith(("backbone.", "text_encoder.model.")) for k in keys)
    assert any(k.startswith("text_encoder.resizer.") for k in keys)
    config = json.loads((out / "checkpoint" / "config.json").read_text())
    assert config["format"] == "imdetr"
    assert config["model"]["d_model"] == 64


def test_missing_or_foreign_checkpoint_is_a_model_error(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="not a checkpoint"):
        load_checkpoint(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"format": "other", "version": 1}))
    with pytest.raises(ModelError, match="expected format"):
        load_checkpoint(tmp_path)


def test_the_shipped_checkpoint_loads_by_default_and_reads_an_instruction() -> None:
    import toolkit.sim  # noqa: F401  (GL backend before mujoco)
    from toolkit.model.checkpoint import load_checkpoint
    from toolkit.perception.proposals import propose_boxes
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild, sample_scene

    catalog = default_catalog()
    spec = sample_scene(21, catalog, n_objects=1, include=["cola_can"], with_robot=False)
    with SceneRenderer(rebuild(spec, catalog), amodal=False) as renderer:
        frame = renderer.render_view("front")
    model = load_checkpoint()
    text = "pick up the cola can and put it down on the table"
    prediction = model.predict(
        frame.rgb, frame.depth_m, text, propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics)
    )
    assert prediction.instruction_class in {"pick-and-place", "instruction-not-supported"}
    assert sum(prediction.class_probs.values()) == pytest.approx(1.0, abs=1e-4)
    proposals = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics)
    naming = model.predict(frame.rgb, frame.depth_m, "I call this can Maru chan", proposals)
    assert naming.instruction_class == "naming-object"
    assert any(p.entity_type == "name" and p.text == "Maru chan" for p in naming.phrases)
