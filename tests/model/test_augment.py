"""Stray-word text augmentation keeps every phrase on its words and adds words outside them only."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from toolkit.model.augment import augment_batch, filler_words, insert_words, insertion_points
from toolkit.model.config import TrainConfig
from toolkit.model.records import GroundingSample, SampleLabels, TargetPhrase
from toolkit.model.train import train_imdetr

LABELS = SampleLabels(
    text="put the red cup on the plate.",
    instruction_class="pick-and-place",
    phrases=(TargetPhrase(4, 15, "src", (1.0, 2.0, 3.0, 4.0)), TargetPhrase(19, 28, "dst", None)),
    image_wh=(64, 48),
)


def _phrase_texts(labels: SampleLabels) -> list[tuple[str, str]]:
    return [(p.entity_type, labels.text[p.start : p.end]) for p in labels.phrases]


def test_insertion_points_avoid_phrases() -> None:
    points = insertion_points(LABELS.text, [(p.start, p.end) for p in LABELS.phrases])
    assert points == [0, 4, 16, 19]  # before "put", "the red cup", "on", "the plate"


def test_inserted_words_land_outside_the_phrases() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        out = insert_words(LABELS, rng, ("quickly", "also"), count=2)
        assert _phrase_texts(out) == _phrase_texts(LABELS)
        assert len(out.text.split()) == len(LABELS.text.split()) + 2
        assert out.phrases[0].box_xyxy == (1.0, 2.0, 3.0, 4.0)
        assert out.instruction_class == LABELS.instruction_class


def test_filler_words_leave_out_phrase_words() -> None:
    words = filler_words([LABELS])
    assert "red" not in words and "plate" not in words and "the" not in words
    assert len(words) > 500 and all(w.islower() and w.isalpha() for w in words)


def test_augment_batch_share_and_off_switch() -> None:
    rng = np.random.default_rng(1)
    out = augment_batch([LABELS] * 400, rng, ("also",), probability=0.3)
    share = sum(a is not None for a in out) / len(out)
    assert 0.22 < share < 0.38
    assert augment_batch([LABELS] * 5, rng, ("also",), probability=0.0) == [None] * 5


def test_training_with_augmentation_runs_and_learns(
    tmp_path, sample_factory: Callable[[int, int], list[GroundingSample]], tiny_train_config: TrainConfig
) -> None:
    samples = sample_factory(6, 3)
    config = dataclasses.replace(tiny_train_config, epochs=3, warmup_steps=0, text_augment=1.0)
    metrics = train_imdetr(samples, samples, config, tmp_path, seed=0, progress=False)
    history = metrics["history"]
    assert len(history) == 3 and history[-1]["losses"]["loss"] < history[0]["losses"]["loss"]
