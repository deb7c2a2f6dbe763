"""Box statistics from RGB-D, and a network whose queries read them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from toolkit.model.config import IMDETRConfig
from toolkit.model.imdetr import build_model
from toolkit.model.predict import IMDETR
from toolkit.model.query_stats import STATS_DIM, query_stats
from toolkit.model.records import GroundingSample


def _image() -> tuple[torch.Tensor, torch.Tensor]:
    """A red block at 1.0 m in front of a grey table at 1.5 m, 80 x 60 px (half size)."""
    rgb = torch.full((1, 3, 60, 80), 128.0)
    depth = torch.full((1, 1, 60, 80), 1.5)
    rgb[0, :, 20:40, 30:50] = torch.tensor([220.0, 30.0, 30.0])[:, None, None]
    depth[0, 0, 20:40, 30:50] = 1.0
    return rgb, depth


def test_box_statistics_read_the_objects_colour_depth_and_size() -> None:
    rgb, depth = _image()
    # The block's own box, and a box twice as wide that takes in the table on both sides.
    boxes = torch.tensor([[[40 / 80, 30 / 60, 20 / 80, 20 / 60], [40 / 80, 30 / 60, 40 / 80, 20 / 60]]])
    stats = query_stats(rgb, depth, boxes)
    assert stats.shape == (1, 2, STATS_DIM)
    for q in range(2):
        # Only the block's samples count: the table behind is 0.5 m further off.
        assert stats[0, q, :3].tolist() == pytest.approx([220 / 255, 30 / 255, 30 / 255], abs=1e-3)
        assert stats[0, q, 7] == pytest.approx(1.0 / 3.0)
    assert stats[0, 0, 6] == pytest.approx(1.0) and stats[0, 1, 6] == pytest.approx(0.5)
    assert stats[0, 1, 8] == pytest.approx(2 * stats[0, 0, 8])  # width x depth


def test_a_box_without_depth_gives_finite_statistics() -> None:
    rgb, depth = _image()
    stats = query_stats(rgb, torch.zeros_like(depth), torch.tensor([[[0.5, 0.5, 0.2, 0.2]]]))
    assert torch.isfinite(stats).all() and stats[0, 0, 6] == 0.0


def test_a_network_with_query_statistics_reads_the_rgb_input(
    tiny_config: IMDETRConfig, sample_factory
) -> None:  # type: ignore[no-untyped-def]
    from toolkit.errors import ModelError
    from toolkit.model.features import collate

    torch.manual_seed(0)
    model = build_model(dataclasses.replace(tiny_config, query_stats=True))
    predictor = IMDETR(model)
    s: GroundingSample = sample_factory(1, 7)[0]
    prediction = predictor.predict(s.rgb, s.depth_m, s.text, s.proposals_xyxy)
    assert prediction.phrases and all(p.box_xyxy is not None for p in prediction.phrases)
    images, texts = predictor.encode([s.rgb], [s.depth_m], [s.text])
    assert images[0].rgb_half is not None
    boxes = np.array([[0.5, 0.5, 0.2, 0.2]], np.float32)
    inputs = collate(images, texts, [boxes], tiny_config.num_queries)
    with pytest.raises(ModelError, match="half-size RGB"):
        model(dataclasses.replace(inputs, rgb_half=None))


def test_training_with_query_statistics_runs_and_learns(
    tmp_path: Path, tiny_train_config, sample_factory
) -> None:  # type: ignore[no-untyped-def]
    from toolkit.model.checkpoint import load_model
    from toolkit.model.train import train_imdetr

    samples = sample_factory(6, 3)
    model = dataclasses.replace(tiny_train_config.model, query_stats=True)
    config = dataclasses.replace(tiny_train_config, model=model, epochs=6, warmup_steps=0)
    metrics = train_imdetr(samples, samples, config, tmp_path / "run", seed=0, progress=False)
    losses = [e["losses"]["loss"] for e in metrics["history"]]
    assert losses[-1] < losses[0]
    assert load_model(tmp_path / "run" / "best").stats_embed is not None
