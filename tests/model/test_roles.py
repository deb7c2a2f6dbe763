"""The role head: annotated roles, the phrase rule, fitting on cached features, checkpoints, decoding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from toolkit.language.records import EntitySpan, Instruction
from toolkit.model.checkpoint import load_model, save_checkpoint
from toolkit.model.config import IMDETRConfig
from toolkit.model.imdetr import build_model
from toolkit.model.predict import IMDETR
from toolkit.model.records import GroundingSample
from toolkit.model.roles import (
    annotated_roles,
    destination_first,
    fit_head,
    phrase_role,
    role_accuracy,
    with_role_head,
)
from toolkit.model.text_features import HeadFitConfig, TextSequence, load_sequences, save_sequences


@pytest.fixture
def sample(sample_factory) -> GroundingSample:  # type: ignore[no-untyped-def]
    return sample_factory(1, 3)[0]


def _two_names(text: str, first: str, second: str, *, dst_first: bool) -> Instruction:
    a, b = text.index(first), text.index(second)
    src, dst = (1, 0) if dst_first else (0, 1)
    return Instruction(
        text=text,
        instruction_class="pick-and-place",
        spans=(EntitySpan(a, a + len(first), "name", 0), EntitySpan(b, b + len(second), "name", 1)),
        src_index=src,
        dst_index=dst,
    )


def test_roles_come_from_the_objects_the_phrases_name() -> None:
    plain = _two_names("Scoop up Ian and put it on Юлий", "Ian", "Юлий", dst_first=False)
    assert [r for *_, r in annotated_roles(plain)] == ["src", "dst"] and not destination_first(plain)
    needs = _two_names("Юлий needs Ian", "Юлий", "Ian", dst_first=True)
    assert [r for *_, r in annotated_roles(needs)] == ["dst", "src"] and destination_first(needs)
    naming = Instruction(text="this is Ian", instruction_class="naming-object", spans=())
    assert annotated_roles(naming) == []


def test_a_phrase_takes_the_mean_of_its_tokens_logits() -> None:
    logits = torch.tensor([0.0, 3.0, 1.0, -4.0])
    role, score = phrase_role(logits, [1, 2])
    assert role == "dst" and score == pytest.approx(torch.sigmoid(torch.tensor(2.0)).item())
    role, score = phrase_role(logits, [3])
    assert role == "src" and score == pytest.approx(1 - torch.sigmoid(torch.tensor(-4.0)).item())
    assert phrase_role(logits, []) == (None, 0.0)


def _sequences(rng: np.random.Generator, n: int, d: int) -> list[TextSequence]:
    """Two-name instructions whose roles are written in the word after each name, not in the order:
    token 2 is the first name, token 3 says "to" (+1) when a dst follows or "needs" (-1) when the
    first name is the dst; the second name is token 4."""
    out = []
    for k in range(n):
        dst_first = k % 3 == 0
        memory = torch.from_numpy(0.1 * rng.normal(size=(6, d)).astype(np.float32))
        hidden = torch.from_numpy(0.1 * rng.normal(size=(6, 384)).astype(np.float32))
        memory[3, 0] = -3.0 if dst_first else 3.0
        first, second = (1, 0) if dst_first else (0, 1)
        phrases = (((2,), first, "name"), ((4,), second, "name"))
        bio = (-100, 0, 3, 0, 5, -100)
        out.append(TextSequence(memory, hidden, phrases, dst_first, f"s{k}", f"i{k}", 0, bio))
    return out


def test_fitting_learns_a_role_written_in_the_words_around_it(tiny_config: IMDETRConfig) -> None:
    model = with_role_head(build_model(tiny_config))
    assert model.role_head is not None
    rng = np.random.default_rng(0)
    train, held = _sequences(rng, 120, tiny_config.d_model), _sequences(rng, 60, tiny_config.d_model)
    before = role_accuracy(model.role_head, held)["names"]["rate"]
    history = fit_head(model.role_head, train, HeadFitConfig(epochs=20, batch_size=16), seed=0)
    after = role_accuracy(model.role_head, held)
    assert history[-1]["loss"] < history[0]["loss"]
    assert after["names"]["rate"] >= 0.95 and after["names_destination_first"]["n"] == 40
    assert after["names_destination_first"]["rate"] >= 0.95
    assert before < 0.9


def test_cached_sequences_round_trip(tiny_config: IMDETRConfig, tmp_path: Path) -> None:
    sequences = _sequences(np.random.default_rng(1), 4, tiny_config.d_model)
    save_sequences(tmp_path / "train.safetensors", sequences)
    back = load_sequences(tmp_path / "train.safetensors")
    assert [s.phrases for s in back] == [s.phrases for s in sequences]
    assert all(
        torch.equal(a.memory, b.memory) and a.dst_first == b.dst_first
        for a, b in zip(back, sequences, strict=True)
    )


def test_adding_the_head_changes_nothing_else(tiny_config: IMDETRConfig, tmp_path: Path) -> None:
    torch.manual_seed(0)
    base = build_model(tiny_config)
    model = with_role_head(base)
    kept = {k: v for k, v in model.state_dict().items() if not k.startswith("role_head.")}
    assert all(torch.equal(v, base.state_dict()[k]) for k, v in kept.items())
    save_checkpoint(tmp_path / "ckpt", model)
    loaded = load_model(tmp_path / "ckpt")
    assert loaded.config.role_head and loaded.role_head is not None
    assert all(torch.equal(v, loaded.state_dict()[k]) for k, v in model.state_dict().items())


def test_decoded_pick_and_place_phrases_carry_roles(
    tiny_config: IMDETRConfig, sample: GroundingSample
) -> None:
    torch.manual_seed(0)
    predictor = IMDETR(with_role_head(build_model(tiny_config)))
    prediction = predictor.predict(sample.rgb, sample.depth_m, sample.text, sample.proposals_xyxy)
    for phrase in prediction.phrases:
        if prediction.instruction_class == "pick-and-place":
            assert phrase.role in ("src", "dst") and 0.5 <= phrase.role_score <= 1.0
        else:
            assert phrase.role is None
    without = IMDETR(build_model(tiny_config)).predict(
        sample.rgb, sample.depth_m, sample.text, sample.proposals_xyxy
    )
    assert all(p.role is None and p.role_score == 0.0 for p in without.phrases)


@pytest.mark.slow
def test_train_roles_command_adds_the_head_to_the_shipped_checkpoint(tmp_path: Path) -> None:
    from safetensors.torch import load_file
    from typer.testing import CliRunner

    from toolkit.cli import app
    from toolkit.dataset.config import DatagenConfig
    from toolkit.dataset.generate import generate_dataset
    from toolkit.executor import SerialExecutor
    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, WEIGHTS_FILE, read_checkpoint_config

    config = DatagenConfig(
        scenes=3,
        per_scene=6,
        seed=4,
        views=1,
        width=160,
        height=120,
        min_objects=3,
        generator=(("name_rate", 0.8), ("naming_rate", 0.0), ("negative_rate", 0.0)),
    )
    with SerialExecutor() as executor:
        generate_dataset(config, tmp_path / "data", executor=executor, progress=False)
    out = tmp_path / "roles"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "roles",
            "--data",
            str(tmp_path / "data"),
            "--out",
            str(out),
            "--epochs",
            "3",
            "--no-progress",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "role accuracy on validation" in result.output
    saved = read_checkpoint_config(out)
    assert saved["model"]["role_head"] and saved["meta"]["role_head"]["phrases"]["train"] > 0
    shipped, trained = (
        load_file(str(DEFAULT_CHECKPOINT_DIR / WEIGHTS_FILE)),
        load_file(str(out / WEIGHTS_FILE)),
    )
    assert {k for k in trained if not k.startswith("role_head.")} == {
        k for k in shipped if not k.startswith("role_head.")
    }
    assert all(torch.equal(trained[k], shipped[k]) for k in shipped if not k.startswith("role_head."))
    assert load_model(out).role_head is not None
