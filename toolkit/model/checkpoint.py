"""Checkpoints: ``model.safetensors`` (weights) + ``config.json``; nothing is ever unpickled.

Only the parts that are not frozen-pretrained are saved: with
``freeze_backbone`` / ``freeze_text`` (the defaults) the EfficientNet-Lite0
and MiniLM weights are reloaded from their wheels when the checkpoint is
loaded, which keeps a checkpoint at a few MB. Unfrozen, they are saved too.

Layout of a checkpoint folder:
    config.json         {"format": "imdetr", "version": 1, "model": IMDETRConfig dict,
                         "train": TrainConfig dict | null, "excluded_prefixes": [...],
                         "meta": {...}}
    model.safetensors   state dict minus the excluded prefixes
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import torch

from toolkit.errors import ModelError
from toolkit.model.config import IMDETRConfig, TrainConfig
from toolkit.model.imdetr import IMDETRModel, build_model
from toolkit.model.predict import IMDETR, ProposalFn

log = logging.getLogger(__name__)

FORMAT = "imdetr"
VERSION = 1
# The checkpoint shipped with the toolkit (trained on CPU; see its MODEL_CARD.md).
DEFAULT_CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints" / "imdetr"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


def saved_state(model: IMDETRModel) -> dict[str, Any]:
    """The state dict that a checkpoint holds (frozen pretrained parts left out)."""
    excluded = model.pretrained_prefixes()
    return {k: v.detach().contiguous() for k, v in model.state_dict().items() if not k.startswith(excluded)}


def save_checkpoint(
    out_dir: Path,
    model: IMDETRModel,
    *,
    train_config: TrainConfig | None = None,
    meta: dict[str, Any] | None = None,
) -> Path:
    """Write ``out_dir/config.json`` and ``out_dir/model.safetensors``; returns ``out_dir``.

    Files are written to temporary names and renamed, so a crash mid-save
    leaves the previous checkpoint intact.
    """
    from safetensors.torch import save_file

    out_dir.mkdir(parents=True, exist_ok=True)
    config = {
        "format": FORMAT,
        "version": VERSION,
        "model": model.config.to_dict(),
        "train": None if train_config is None else train_config.to_dict(),
        "excluded_prefixes": list(model.pretrained_prefixes()),
        "meta": meta or {},
    }
    tmp_weights = out_dir / (WEIGHTS_FILE + ".tmp")
    save_file(saved_state(model), str(tmp_weights))
    tmp_weights.replace(out_dir / WEIGHTS_FILE)
    tmp_config = out_dir / (CONFIG_FILE + ".tmp")
    tmp_config.write_text(json.dumps(config, indent=2))
    tmp_config.replace(out_dir / CONFIG_FILE)
    return out_dir


def read_checkpoint_config(ckpt_dir: Path) -> dict[str, Any]:
    """The parsed ``config.json``; ModelError if missing or not an I-MDETR checkpoint."""
    path = Path(ckpt_dir) / CONFIG_FILE
    if not path.is_file():
        raise ModelError(f"not a checkpoint: {path} is missing")
    try:
        data: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ModelError(f"corrupt checkpoint config {path}: {exc}") from exc
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        raise ModelError(
            f"{path}: expected format {FORMAT!r} version {VERSION}, "
            f"got {data.get('format')!r} {data.get('version')}"
        )
    return data


def load_model(ckpt_dir: Path) -> IMDETRModel:
    """Rebuild the network from a checkpoint folder (pretrained parts from the wheels)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    ckpt_dir = Path(ckpt_dir)
    data = read_checkpoint_config(ckpt_dir)
    model = build_model(IMDETRConfig.from_dict(data["model"]))
    try:
        state = load_file(str(ckpt_dir / WEIGHTS_FILE))
    except (OSError, SafetensorError) as exc:
        raise ModelError(f"cannot read weights {ckpt_dir / WEIGHTS_FILE}: {exc}") from exc
    result = model.load_state_dict(state, strict=False)
    excluded = tuple(data["excluded_prefixes"])
    missing = [k for k in result.missing_keys if not k.startswith(excluded)]
    if missing or result.unexpected_keys:
        raise ModelError(
            f"checkpoint {ckpt_dir} does not fit the model: missing {missing[:5]}, "
            f"unexpected {result.unexpected_keys[:5]}"
        )
    return model.eval()


def load_checkpoint(
    ckpt_dir: Path = DEFAULT_CHECKPOINT_DIR, *, proposal_fn: ProposalFn | None = None, precision: str = "fp32"
) -> IMDETR:
    """Load a checkpoint folder (default: the shipped one) as a ready `IMDETR` predictor."""
    return IMDETR(load_model(Path(ckpt_dir)), proposal_fn=proposal_fn, precision=precision)


OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "train_state.json"


def save_training_state(
    out_dir: Path, optimizer: torch.optim.Optimizer, state: dict[str, Any], rng_state: torch.Tensor
) -> None:
    """Optimizer tensors + torch RNG state (safetensors) and JSON ``state`` (epoch, history...)."""
    from safetensors.torch import save_file

    opt = optimizer.state_dict()
    tensors = {"rng_state": rng_state}
    for idx, entry in opt["state"].items():
        for name, value in entry.items():
            tensors[f"state.{idx}.{name}"] = torch.as_tensor(value).contiguous()
    tmp = out_dir / (OPTIMIZER_FILE + ".tmp")
    save_file(tensors, str(tmp))
    tmp.replace(out_dir / OPTIMIZER_FILE)
    payload = {"state": state, "param_groups": opt["param_groups"]}
    tmp_state = out_dir / (STATE_FILE + ".tmp")
    tmp_state.write_text(json.dumps(payload, indent=2))
    tmp_state.replace(out_dir / STATE_FILE)


def load_training_state(
    ckpt_dir: Path, optimizer: torch.optim.Optimizer
) -> tuple[dict[str, Any], torch.Tensor]:
    """Restore optimizer tensors; returns the JSON ``state`` and the torch RNG state."""
    from safetensors.torch import load_file

    try:
        payload = json.loads((ckpt_dir / STATE_FILE).read_text())
        tensors = load_file(str(ckpt_dir / OPTIMIZER_FILE))
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"cannot resume from {ckpt_dir}: {exc}") from exc
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("state."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": payload["param_groups"]})
    return payload["state"], tensors["rng_state"]
