"""A tiny I-MDETR overfits a handful of synthetic samples; resume continues a run."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.model.boxes import iou_xyxy_np
from toolkit.model.checkpoint import load_checkpoint
from toolkit.model.config import TrainConfig
from toolkit.model.records import GroundingSample
from toolkit.model.train import train_imdetr

Run = tuple[Path, dict[str, Any], list[GroundingSample]]


def test_loss_falls_and_validation_is_perfect(trained_run: Run) -> None:
    out, metrics, _ = trained_run
    history = metrics["history"]
    assert history[-1]["losses"]["loss"] < history[0]["losses"]["loss"] / 4
    for term in ("loss_bio", "loss_class", "loss_align", "loss_ce"):
        assert history[-1]["losses"][term] < history[0]["losses"][term]
    assert metrics["val"]["ICR"] == 1.0
    assert metrics["val"]["PR"] == 1.0
    assert metrics["val"]["BR"] == 1.0
    assert metrics["val"]["n_boxed"] == 8
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["epochs_run"] == 40
    assert (out / "checkpoint" / "model.safetensors").is_file()
    assert (out / "best" / "config.json").is_file()


def test_predictions_right_after_training(trained_run: Run) -> None:
    out, _, samples = trained_run
    predictor = load_checkpoint(out / "checkpoint")
    for s in samples:
        pred = predictor.predict(s.rgb, s.depth_m, s.text, s.proposals_xyxy)
        assert pred.instruction_class == s.instruction_class
        got = {(p.start, p.end, p.entity_type) for p in pred.phrases}
        assert got == {(p.start, p.end, p.entity_type) for p in s.phrases}
        by_span = {(p.start, p.end): p for p in pred.phrases}
        for target in s.phrases:
            if target.box_xyxy is None:
                continue
            phrase = by_span[(target.start, target.end)]
            assert phrase.text == s.text[target.start : target.end]
            assert phrase.box_xyxy is not None
            assert iou_xyxy_np(np.array([phrase.box_xyxy]), np.array([target.box_xyxy]))[0, 0] > 0.5


def test_resume_continues_from_checkpoint(
    tmp_path: Path,
    sample_factory: Callable[[int, int], list[GroundingSample]],
    tiny_train_config: TrainConfig,
) -> None:
    samples = sample_factory(6, 1)
    first = train_imdetr(samples, samples[:3], tiny_train_config, tmp_path, seed=3, progress=False)
    assert first["epochs_run"] == 1
    longer = dataclasses.replace(tiny_train_config, epochs=2)
    second = train_imdetr(samples, samples[:3], longer, tmp_path, seed=3, progress=False, resume=True)
    assert second["epochs_run"] == 2
    assert second["history"][0] == first["history"][0]
    state = json.loads((tmp_path / "checkpoint" / "train_state.json").read_text())
    assert state["state"]["epoch"] == 2


def test_stop_after_ends_early_on_the_full_schedule_and_resumes(
    tmp_path: Path,
    sample_factory: Callable[[int, int], list[GroundingSample]],
    tiny_train_config: TrainConfig,
) -> None:
    samples = sample_factory(6, 1)
    config = dataclasses.replace(tiny_train_config, epochs=3)
    first = train_imdetr(samples, samples[:3], config, tmp_path, seed=3, progress=False, stop_after_epochs=1)
    assert first["epochs_run"] == 1
    resumed = train_imdetr(samples, samples[:3], config, tmp_path, seed=3, progress=False, resume=True)
    assert resumed["epochs_run"] == 3
    assert resumed["history"][0] == first["history"][0]
