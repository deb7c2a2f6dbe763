"""The system never sees the simulator's truth: garbage masks and boxes change none of a trial's decisions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.trials import scenes
from tests.trials.conftest import outcome_of, scene_task
from toolkit.language.records import EntitySpan, Instruction
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import ObjectBox, SceneRenderer
from toolkit.trials.pipeline import Pipeline
from toolkit.trials.records import TrialSpec
from toolkit.trials.run import run_scene_task

TEXT = "put the banana on the wooden tray"


def _spec(root: Path, catalog: Catalog) -> TrialSpec:
    table = scenes.table_scene(catalog)
    banana, tray = scenes.index_of(table, "banana"), scenes.index_of(table, "wooden_tray")
    spans = (EntitySpan(4, 14, "src", banana), EntitySpan(18, len(TEXT), "dst", tray))
    instruction = Instruction(
        TEXT, "pick-and-place", spans, src_index=banana, dst_index=tray, scene_id=table.scene_id, view="front"
    )
    return TrialSpec(
        trial_id="t0-p00",
        kind="manipulation",
        condition="without_naming",
        instruction_id="t0-p00",
        scene_id=table.scene_id,
        scene_dir=scenes.write_scene(root, table),
        instruction=instruction.to_dict(),
    )


def _decisions(run_dir: Path) -> dict[str, Any]:
    """What the system decided and what physics made of it (not the judge's reading)."""
    from toolkit.recording.reader import open_trial

    log = open_trial(run_dir / "trials" / "t0-p00.mcap")
    outcome = outcome_of(run_dir, "t0-p00")
    targets = {
        role: {k: t[k] for k in ("source", "phrase", "proposal_index", "box_xyxy")}
        for role, t in outcome["details"]["targets"].items()
    }  # type: ignore[index]
    episode = {
        k: v
        for k, v in outcome["details"]["episode"].items()  # type: ignore[index]
        if k not in ("wall_s", "cpu_s")
    }
    return {
        "predictions": log.json_messages("/imdetr/prediction"),
        "targets": targets,
        "episode": episode,
        "executed": outcome["executed"],
        "physical": outcome["physical_success"],
    }


def test_garbage_masks_and_boxes_change_no_decision(
    tmp_path: Path, pipeline: Pipeline, catalog: Catalog, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = _spec(tmp_path / "scenes", catalog)
    run_scene_task(scene_task(tmp_path / "honest", pipeline, [spec], condition="without_naming"))

    rng = np.random.default_rng(0)

    def garbage_mask(self: SceneRenderer, renderer: object, view: str) -> np.ndarray:
        return rng.integers(0, 256, size=(self.height, self.width), dtype=np.uint8)

    def garbage_boxes(self: SceneRenderer, mask: np.ndarray, view: str) -> tuple[ObjectBox, ...]:
        return tuple(ObjectBox(i, "unicorn", (0.0, 0.0, 5.0, 5.0), 1, 0.01) for i in range(3))

    monkeypatch.setattr(SceneRenderer, "_segment", garbage_mask)
    monkeypatch.setattr(SceneRenderer, "_boxes", garbage_boxes)
    run_scene_task(scene_task(tmp_path / "garbage", pipeline, [spec], condition="without_naming"))

    honest, garbage = _decisions(tmp_path / "honest"), _decisions(tmp_path / "garbage")
    assert honest["executed"] and honest["physical"] is True  # a real pick-and-place took place
    assert garbage == honest
    # Only the judge's reading of the truth changed.
    assert (
        outcome_of(tmp_path / "garbage", "t0-p00")["details"]
        != outcome_of(tmp_path / "honest", "t0-p00")["details"]
    )
