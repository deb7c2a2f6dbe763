"""The inference copy of the backbone computes the same features; the uint8 resize stays close."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from toolkit.model.backbone import RGBBackbone
from toolkit.model.predict import IMDETR
from toolkit.model.preprocess import image_tensor


def test_fused_backbone_matches_the_original(untrained_predictor: IMDETR) -> None:
    original = untrained_predictor.model.backbone
    fused = original.fused_for_inference()
    assert isinstance(fused, RGBBackbone) and fused is not original
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    assert not any(p.requires_grad for p in fused.parameters())
    images = torch.from_numpy(np.random.default_rng(0).uniform(0, 255, (2, 3, 96, 128)).astype(np.float32))
    with torch.inference_mode():
        want = original(images)
        got = fused(images)
    for a, b in zip(got, want, strict=True):
        assert a.shape == b.shape
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)
    # The original is untouched: still BatchNorm, still NCHW weights.
    assert any(isinstance(m, nn.BatchNorm2d) for m in original.modules())
    stem = original.conv_stem
    assert isinstance(stem, nn.Conv2d) and stem.weight.is_contiguous()


def test_traced_backbone_gives_the_fused_outputs_at_any_batch_size(untrained_predictor: IMDETR) -> None:
    hw = untrained_predictor.config.input_hw
    fused = untrained_predictor.model.backbone.fused_for_inference()
    traced = fused.traced_for_inference(hw)
    assert isinstance(traced, torch.jit.ScriptModule)
    rng = np.random.default_rng(2)
    for batch in (1, 3):
        images = torch.from_numpy(rng.uniform(0, 255, (batch, 3, *hw)).astype(np.float32))
        with torch.inference_mode():
            for a, b in zip(traced(images), fused(images), strict=True):
                torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    # The predictor runs the traced graph in fp32 only: autocast does not reach into it.
    assert isinstance(untrained_predictor.backbone, torch.jit.ScriptModule)
    model = untrained_predictor.model
    assert isinstance(IMDETR(model, trace_backbone=False).backbone, RGBBackbone)
    assert isinstance(IMDETR(model, precision="bf16").backbone, RGBBackbone)


def test_uint8_resize_is_about_one_grey_level_from_the_float_resize() -> None:
    rgb = np.random.default_rng(1).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    got = image_tensor(rgb, (96, 128))
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float()
    want = F.interpolate(x, size=(96, 128), mode="bilinear", antialias=True, align_corners=False)[0]
    assert got.dtype == torch.float32 and got.shape == (3, 96, 128)
    diff = (got - want).abs()
    # Integer rounding plus the uint8 kernel's fixed-point weights.
    assert float(diff.max()) <= 1.01 and float(diff.mean()) < 0.3
    assert torch.equal(image_tensor(rgb, (120, 160)), x[0])
