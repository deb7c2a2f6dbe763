"""Matcher checkpoints: `matcher.safetensors` (embedding weights) + `matcher.json` (config, metadata).

Nothing is unpickled. The JSON holds the net architecture (`net`), the
matching defaults (`match`: SVM C, the not-found threshold) and the training
metadata (seed, data size, wall times, accuracy). `SHIPPED_CHECKPOINT` is the
one that comes with the toolkit; `load_matcher()` loads it by default.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from toolkit.errors import ModelError

if TYPE_CHECKING:
    from toolkit.matcher.embedders import ArcFaceEmbedder
    from toolkit.matcher.matching import FewShotMatcher
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.matcher.network import EmbeddingNet

WEIGHTS_FILE = "matcher.safetensors"
CONFIG_FILE = "matcher.json"


def shipped_checkpoint_dir() -> Path:
    """Folder of the checkpoint shipped in `toolkit/checkpoints/matcher/`."""
    return Path(str(resources.files("toolkit").joinpath("checkpoints", "matcher")))


def save_checkpoint(out_dir: Path, net: EmbeddingNet, *, meta: dict[str, Any],
                    match: dict[str, float] | None = None) -> None:
    """Write the embedding net's weights and its JSON config into `out_dir`."""
    from safetensors.torch import save_file

    out_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().float().contiguous() for k, v in net.state_dict().items()}
    save_file(state, str(out_dir / WEIGHTS_FILE))
    config = {"format": "nametk-matcher/1", "net": net.config.to_dict(), "match": match or {}, "meta": meta}
    (out_dir / CONFIG_FILE).write_text(json.dumps(config, indent=1), encoding="utf-8")


def read_config(checkpoint_dir: Path) -> dict[str, Any]:
    path = checkpoint_dir / CONFIG_FILE
    try:
        raw: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"cannot read matcher checkpoint config {path}: {exc}") from exc
    if raw.get("format") != "nametk-matcher/1":
        raise ModelError(f"{path} is not a matcher checkpoint (format {raw.get('format')!r})")
    return raw


def write_match_defaults(checkpoint_dir: Path, match: dict[str, float]) -> None:
    """Update the matching defaults (e.g. a calibrated threshold) in a checkpoint's JSON."""
    raw = read_config(checkpoint_dir)
    raw["match"] = {**raw.get("match", {}), **match}
    (checkpoint_dir / CONFIG_FILE).write_text(json.dumps(raw, indent=1), encoding="utf-8")


def load_embedder(checkpoint_dir: Path | None = None) -> ArcFaceEmbedder:
    """The ArcFace embedder of a checkpoint folder (default: the shipped one)."""
    from safetensors.torch import load_file

    from toolkit.matcher.embedders import ArcFaceEmbedder
    from toolkit.matcher.network import EmbeddingNet, NetConfig

    folder = Path(checkpoint_dir) if checkpoint_dir is not None else shipped_checkpoint_dir()
    raw = read_config(folder)
    net = EmbeddingNet(NetConfig.from_dict(raw["net"]))
    try:
        state = load_file(str(folder / WEIGHTS_FILE))
        net.load_state_dict(state)
    except (OSError, RuntimeError) as exc:
        raise ModelError(f"cannot load matcher weights from {folder / WEIGHTS_FILE}: {exc}") from exc
    return ArcFaceEmbedder(net, model_id=_model_id(folder))


def load_matcher(
    checkpoint_dir: Path | None = None,
    *,
    memory: ObjectMemory | None = None,
    scorer: str = "cosine+colour",
) -> FewShotMatcher:
    """A FewShotMatcher on a checkpoint's embedder (default: the shipped checkpoint).

    `memory` defaults to a fresh in-memory store (nothing persists); pass an
    `ObjectMemory(path)` to keep named objects across restarts.
    """
    from toolkit.matcher.matching import FewShotMatcher, MatchConfig
    from toolkit.matcher.memory import ObjectMemory

    folder = Path(checkpoint_dir) if checkpoint_dir is not None else shipped_checkpoint_dir()
    raw = read_config(folder)
    defaults = raw.get("match", {})
    config = MatchConfig(scorer=scorer, **{k: float(v) for k, v in defaults.items()
                                           if k in ("svm_c", "threshold", "cosine_threshold")})
    return FewShotMatcher(load_embedder(folder), memory if memory is not None else ObjectMemory(":memory:"),
                          config=config)


def _model_id(folder: Path) -> str:
    import hashlib

    digest = hashlib.sha256((folder / WEIGHTS_FILE).read_bytes()).hexdigest()[:16]
    return f"arcface-{digest}"
