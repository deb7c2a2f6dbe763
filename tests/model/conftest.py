"""Synthetic grounding samples: coloured blocks on a table with depth bumps."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from toolkit.model.config import IMDETRConfig, LossWeights, TrainConfig
from toolkit.model.predict import IMDETR
from toolkit.model.records import GroundingSample, TargetPhrase

COLOURS = {
    "red": (220, 30, 30),
    "blue": (30, 60, 220),
    "green": (30, 180, 40),
    "yellow": (230, 210, 30),
}
NAMES = ("Maru chan", "Zoë", "太郎", "Rex")

Box = tuple[float, float, float, float]


def _scene(
    rng: np.random.Generator, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, dict[str, Box]]:
    rgb = np.full((height, width, 3), (120, 100, 80), dtype=np.uint8)
    rgb += rng.integers(0, 12, size=rgb.shape, dtype=np.uint8)
    depth = np.full((height, width), 1.2, dtype=np.float32)
    boxes: dict[str, Box] = {}
    slots = rng.permutation(4)
    for colour, slot in zip(COLOURS, slots, strict=True):
        cw, ch = int(width * rng.uniform(0.12, 0.18)), int(height * rng.uniform(0.15, 0.22))
        x0 = int((slot % 2) * width / 2 + rng.uniform(0.05, 0.25) * width)
        y0 = int((slot // 2) * height / 2 + rng.uniform(0.05, 0.2) * height)
        rgb[y0 : y0 + ch, x0 : x0 + cw] = COLOURS[colour]
        depth[y0 : y0 + ch, x0 : x0 + cw] = 1.1
        boxes[colour] = (float(x0), float(y0), float(x0 + cw), float(y0 + ch))
    return rgb, depth, boxes


def _span(text: str, part: str, start: int = 0) -> tuple[int, int]:
    i = text.index(part, start)
    return i, i + len(part)


def make_sample(
    rng: np.random.Generator, kind: int, *, width: int = 160, height: int = 120
) -> GroundingSample:
    """kind 0: pick-and-place, 1: naming, 2: not supported."""
    rgb, depth, boxes = _scene(rng, width, height)
    a, b = rng.choice(list(COLOURS), size=2, replace=False)
    phrases: tuple[TargetPhrase, ...]
    if kind == 0:
        text = f"pick up the {a} block and put it on the {b} block"
        s0 = _span(text, f"the {a} block")
        s1 = _span(text, f"the {b} block")
        phrases = (TargetPhrase(*s0, "src", boxes[a]), TargetPhrase(*s1, "dst", boxes[b]))
        cls = "pick-and-place"
    elif kind == 1:
        name = NAMES[int(rng.integers(len(NAMES)))]
        text = f"the {a} block is called {name}"
        s0 = _span(text, f"the {a} block")
        s1 = _span(text, name)
        phrases = (TargetPhrase(*s0, "object_to_be_named", boxes[a]), TargetPhrase(*s1, "name", None))
        cls = "naming-object"
    else:
        text = "what is the weather like today"
        phrases = ()
        cls = "instruction-not-supported"
    proposals = np.array([boxes[c] for c in COLOURS], dtype=np.float32)
    jitter = rng.uniform(-3, 3, size=proposals.shape).astype(np.float32)
    return GroundingSample(rgb, depth, text, cls, phrases, proposals + jitter)


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Tiny tensors: one intra-op thread (two threads on shared, busy cores are many times slower)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def sample_factory() -> Callable[[int, int], list[GroundingSample]]:
    def build(n: int, seed: int) -> list[GroundingSample]:
        rng = np.random.default_rng(seed)
        return [make_sample(rng, i % 3) for i in range(n)]

    return build


@pytest.fixture(scope="session")
def tiny_config() -> IMDETRConfig:
    return IMDETRConfig(
        input_hw=(96, 128),
        d_model=64,
        n_heads=4,
        enc_layers=1,
        dec_layers=1,
        ffn_dim=128,
        dropout=0.0,
        num_queries=8,
        max_text_tokens=64,
        losses=LossWeights(),
    )


@pytest.fixture(scope="session")
def tiny_train_config(tiny_config: IMDETRConfig) -> TrainConfig:
    return TrainConfig(model=tiny_config, epochs=1, batch_size=6, lr=1e-3, precision="fp32", num_threads=1)


@pytest.fixture(scope="session")
def trained_run(
    tmp_path_factory: pytest.TempPathFactory,
    sample_factory: Callable[[int, int], list[GroundingSample]],
    tiny_train_config: TrainConfig,
) -> tuple[Path, dict[str, Any], list[GroundingSample]]:
    """A tiny I-MDETR overfit on 12 synthetic samples (about 10 s on 2 cores)."""
    from toolkit.model.train import train_imdetr

    samples = sample_factory(12, 0)
    out = tmp_path_factory.mktemp("imdetr_run")
    config = dataclasses.replace(tiny_train_config, epochs=40, warmup_steps=0)
    metrics = train_imdetr(samples, samples, config, out, seed=0, progress=False)
    return out, metrics, samples


@pytest.fixture(scope="session")
def untrained_predictor(tiny_config: IMDETRConfig) -> IMDETR:
    from toolkit.model.imdetr import build_model

    torch.manual_seed(0)
    return IMDETR(build_model(tiny_config))
