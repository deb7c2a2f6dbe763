"""Fitting the text heads on cached features: what they learn, what stays, the cache, the command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from toolkit.errors import ModelError
from toolkit.model.config import IMDETRConfig
from toolkit.model.imdetr import build_model
from toolkit.model.text_features import HeadFitConfig, TextSequence, load_sequences, save_sequences
from toolkit.model.text_heads import fit_text_heads, text_heads_accuracy

# Tag of a token that starts a src phrase, and one that continues it (BIO_TAGS: O, then B/I per type).
B_SRC, I_SRC = 5, 6


def _sequences(rng: np.random.Generator, n: int, d: int) -> list[TextSequence]:
    """Instructions whose class is written in [CLS] (dimension k of token 0 for class k) and whose
    tags are written in their tokens (dimension 3 of a src token, dimension 4 of its first)."""
    out = []
    for k in range(n):
        memory = torch.from_numpy(0.1 * rng.normal(size=(7, d)).astype(np.float32))
        hidden = torch.from_numpy(0.1 * rng.normal(size=(7, 384)).astype(np.float32))
        label = k % 3
        memory[0, label] = 3.0
        bio = [-100, 0, 0, 0, 0, 0, -100]
        start = 1 + k % 3
        for i in range(start, start + 2):
            memory[i, 3] = 3.0
            bio[i] = I_SRC
        memory[start, 4] = 3.0
        bio[start] = B_SRC
        out.append(TextSequence(memory, hidden, (), False, f"s{k}", f"i{k}", label, tuple(bio)))
    return out


def test_fitting_learns_class_and_tags_and_moves_nothing_else(tiny_config: IMDETRConfig) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config).eval()
    rng = np.random.default_rng(0)
    train, held = _sequences(rng, 150, tiny_config.d_model), _sequences(rng, 60, tiny_config.d_model)
    others = {k: v.clone() for k, v in model.state_dict().items() if not k.startswith("text_heads.")}
    before = text_heads_accuracy(model, held)
    history = fit_text_heads(model, train, HeadFitConfig(epochs=30, lr=3e-3, batch_size=16), seed=0)
    after = text_heads_accuracy(model, held)
    assert history[-1]["loss"] < history[0]["loss"]
    assert after["class_all"]["n"] == 60 and after["class_all"]["rate"] >= 0.95
    assert after["tags_all"]["rate"] >= 0.9
    assert before["class_all"]["rate"] < 0.7 and before["tags_all"]["rate"] < 0.5
    assert after["class_pick-and-place"]["n"] == 20
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in others.items())
    assert not any(p.requires_grad for p in model.parameters())  # left frozen, in eval mode
    assert not model.training


def test_a_cache_without_class_or_tags_is_refused(tiny_config: IMDETRConfig, tmp_path: Path) -> None:
    model = build_model(tiny_config)
    sequences = _sequences(np.random.default_rng(1), 4, tiny_config.d_model)
    save_sequences(tmp_path / "train.safetensors", sequences)
    back = load_sequences(tmp_path / "train.safetensors")
    assert [(s.class_idx, s.bio) for s in back] == [(s.class_idx, s.bio) for s in sequences]
    # A role-head cache written before the text heads were fitted: no labels in its index.
    index = Path(f"{tmp_path / 'train.safetensors'}.json")
    index.write_text(index.read_text().replace('"class_idx"', '"old_class"').replace('"bio"', '"old_bio"'))
    old = load_sequences(tmp_path / "train.safetensors")
    assert all(s.class_idx == -1 and s.bio == () for s in old)
    with pytest.raises(ModelError, match="4 cached instructions carry no class or tags"):
        fit_text_heads(model, old, HeadFitConfig(epochs=1), seed=0)


@pytest.mark.slow
def test_train_text_heads_command_changes_only_the_text_heads_of_the_shipped_checkpoint(
    tmp_path: Path,
) -> None:
    from safetensors.torch import load_file
    from typer.testing import CliRunner

    from toolkit.cli import app
    from toolkit.dataset.config import DatagenConfig
    from toolkit.dataset.generate import generate_dataset
    from toolkit.executor import SerialExecutor
    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, WEIGHTS_FILE, read_checkpoint_config

    extra = Path(__file__).resolve().parents[2] / "pipelines" / "text_heads_templates.toml"
    config = DatagenConfig(
        scenes=3, per_scene=6, seed=4, views=1, width=160, height=120, min_objects=3,
        generator=(("extra_templates", str(extra)),),
    )
    with SerialExecutor() as executor:
        generate_dataset(config, tmp_path / "data", executor=executor, progress=False)
    out, cache = tmp_path / "heads", tmp_path / "cache"
    args = ["train", "text-heads", "--data", str(tmp_path / "data"), "--out", str(out), "--epochs", "2",
            "--features-cache", str(cache), "--no-progress"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "validation" in result.output and "class" in result.output
    record = read_checkpoint_config(out)["meta"]["text_heads"]
    assert record["instructions"]["train"] > 0 and (cache / "train.safetensors").exists()
    shipped = load_file(str(DEFAULT_CHECKPOINT_DIR / WEIGHTS_FILE))
    fitted = load_file(str(out / WEIGHTS_FILE))
    assert fitted.keys() == shipped.keys()
    changed = {k for k in shipped if not torch.equal(fitted[k], shipped[k])}
    assert changed and all(k.startswith("text_heads.") for k in changed)
    # Again from the cache: the same fit, without the network's pass.
    again = CliRunner().invoke(app, [*args[:5], str(tmp_path / "again"), *args[6:]])
    assert again.exit_code == 0, again.output
    refit = load_file(str(tmp_path / "again" / WEIGHTS_FILE))
    assert all(torch.equal(refit[k], fitted[k]) for k in fitted)
