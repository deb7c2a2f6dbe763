"""Training the crop embedding with ArcFace loss on rendered sim crops.

`train_matcher(config, out_dir, seed=...)` renders the crop set (cached in
`out_dir/crops.npz`, so a rerun or a resume skips it), trains EmbeddingNet
with an ArcFace head over identities = catalog objects x colour variants
(far ones and, with `near_variants`, nearby ones: `CropDataConfig`),
holds out whole scenes for a crop-level identification check, and writes
the checkpoint (`matcher.safetensors` + `matcher.json`, see checkpoint.py).
Training state is saved every `save_every` steps to `out_dir/state.safetensors`;
with `resume=True` training continues from it.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

from toolkit.errors import ConfigError
from toolkit.matcher.checkpoint import save_checkpoint
from toolkit.matcher.dataset import CropDataConfig, CropSet, decode, generate_crops
from toolkit.matcher.network import ArcFaceHead, EmbeddingNet, NetConfig
from toolkit.matcher.occlusion import occlude_crops

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MatcherTrainConfig:
    """Everything that defines a training run (saved into the checkpoint's JSON)."""

    data: CropDataConfig = field(default_factory=CropDataConfig)
    net: NetConfig = field(default_factory=NetConfig)
    steps: int = 700
    batch_size: int = 96
    lr: float = 3e-3
    weight_decay: float = 5e-4
    arc_scale: float = 16.0
    arc_margin_rad: float = 0.3
    val_fraction: float = 0.08
    precision: str = "auto"
    save_every: int = 150
    threads: int = 2
    # Share of each batch cut to a partly hidden object (toolkit/matcher/occlusion.py).
    occlude_share: float = 0.0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 2:
            raise ConfigError("steps must be >= 1 and batch_size >= 2")
        if not 0.0 <= self.occlude_share <= 1.0:
            raise ConfigError(f"occlude_share must be in [0, 1], got {self.occlude_share}")
        if not 0.0 <= self.val_fraction < 0.5:
            raise ConfigError(f"val_fraction must be in [0, 0.5), got {self.val_fraction}")
        if self.precision not in ("auto", "bf16", "fp32"):
            raise ConfigError(f"precision must be auto, bf16 or fp32, got {self.precision!r}")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["net"] = self.net.to_dict()
        return out


@dataclass(frozen=True)
class TrainResult:
    checkpoint_dir: Path
    steps: int
    resumed_from: int
    n_crops: int
    n_identities: int
    val_accuracy: float
    data_wall_s: float
    train_wall_s: float


def train_matcher(
    config: MatcherTrainConfig,
    out_dir: Path,
    *,
    seed: int,
    progress: bool = True,
    resume: bool = False,
) -> TrainResult:
    """Render crops, train the embedding, write the checkpoint into `out_dir`."""
    from toolkit.model.precision import autocast, resolve_precision

    out_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    precision = resolve_precision(config.precision)
    with _progress(progress) as bar:
        t0 = time.perf_counter()
        crops = _crop_set(config, out_dir, seed=seed, bar=bar)
        data_wall_s = time.perf_counter() - t0
        train_idx, val_idx = _split_scenes(crops, config.val_fraction, seed=seed)
        n_classes = config.data.identities_per_object * _n_catalog_objects()
        torch.manual_seed(seed)
        net = EmbeddingNet(config.net)
        head = ArcFaceHead(config.net.embed_dim, n_classes, scale=config.arc_scale,
                           margin_rad=config.arc_margin_rad)
        params = [*net.parameters(), *head.parameters()]
        opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=config.lr, total_steps=config.steps,
                                                    pct_start=0.1)
        start = _load_state(out_dir, net, head, opt, sched, total_steps=config.steps) if resume else 0
        rng = np.random.default_rng(seed + start)
        t1 = time.perf_counter()
        task = bar.add_task("training", total=config.steps, completed=start) if bar else None
        net.train()
        for step in range(start, config.steps):
            batch = rng.choice(train_idx, size=config.batch_size, replace=len(train_idx) < config.batch_size)
            x, s = _augment(crops, batch, rng, occlude_share=config.occlude_share)
            y = torch.from_numpy(crops.labels[batch])
            with autocast(precision):
                emb = net(x, s)
            loss = F.cross_entropy(head(emb, y), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            if bar is not None and task is not None:
                bar.update(task, advance=1, description=f"training (loss {loss.item():.2f})")
            if (step + 1) % config.save_every == 0 and step + 1 < config.steps:
                _save_state(out_dir, net, head, opt, sched, step=step + 1, total_steps=config.steps)
        train_wall_s = time.perf_counter() - t1
    val_accuracy = _identification_accuracy(net, head, crops, val_idx)
    meta = {
        "seed": seed,
        "train_config": config.to_dict(),
        "n_crops": len(crops),
        "n_train_crops": len(train_idx),
        "n_val_crops": len(val_idx),
        "n_identities": int(np.unique(crops.labels).size),
        "val_crop_identification_accuracy": val_accuracy,
        "data_wall_s": round(data_wall_s, 1),
        "train_wall_s": round(train_wall_s, 1),
        "resumed_from_step": start,
        "precision": precision,
    }
    save_checkpoint(out_dir, net, meta=meta)
    log.info("matcher trained: %d crops, val identification %.3f", len(crops), val_accuracy)
    return TrainResult(checkpoint_dir=out_dir, steps=config.steps, resumed_from=start, n_crops=len(crops),
                       n_identities=int(np.unique(crops.labels).size), val_accuracy=val_accuracy,
                       data_wall_s=data_wall_s, train_wall_s=train_wall_s)


def _n_catalog_objects() -> int:
    from toolkit.sim.catalog import default_catalog

    return len(default_catalog())


class _NoBar:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def _progress(enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeRemainingColumn())


def _crop_set(config: MatcherTrainConfig, out_dir: Path, *, seed: int, bar: Any) -> CropSet:
    cache = out_dir / "crops.npz"
    key = json.dumps({"data": asdict(config.data), "seed": seed}, sort_keys=True)
    if cache.exists():
        with np.load(cache, allow_pickle=False) as z:
            if str(z["key"]) == key:
                log.info("reusing cached crops %s", cache)
                return CropSet(inputs=z["inputs"], scalars=z["scalars"], labels=z["labels"],
                               scenes=z["scenes"])
    task = bar.add_task("rendering crops", total=config.data.n_scenes) if bar else None
    crops = generate_crops(config.data, seed=seed,
                           on_scene=(lambda done: bar.update(task, completed=done)) if bar else None)
    np.savez(cache, key=np.asarray(key), inputs=crops.inputs, scalars=crops.scalars, labels=crops.labels,
             scenes=crops.scenes)
    return crops


def _split_scenes(crops: CropSet, fraction: float, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    scenes = np.unique(crops.scenes)
    rng = np.random.default_rng(seed)
    val_scenes = rng.choice(scenes, size=round(len(scenes) * fraction), replace=False)
    is_val = np.isin(crops.scenes, val_scenes)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _augment(crops: CropSet, batch: np.ndarray, rng: np.random.Generator, *,
             occlude_share: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Occlusion (a share of the crops), flips, shifts up to 4 px, brightness/contrast on the object,
    size jitter."""
    x = decode(crops.inputs[batch])
    n = len(batch)
    sizes = crops.scalars[batch]
    if occlude_share > 0:
        x, sizes = occlude_crops(x, sizes, rng, share=occlude_share)
    flip = rng.random(n) < 0.5
    x[flip] = x[flip, :, :, ::-1]
    for k, (dy, dx) in enumerate(rng.integers(-4, 5, size=(n, 2))):
        x[k] = np.roll(x[k], (int(dy), int(dx)), axis=(1, 2))
    on = x[:, 4:5] > 0.5
    gain = rng.uniform(0.8, 1.2, size=(n, 1, 1, 1)).astype(np.float32)
    bias = rng.uniform(-0.08, 0.08, size=(n, 1, 1, 1)).astype(np.float32)
    x[:, :3] = np.where(on, np.clip((x[:, :3] + 0.5) * gain + bias, 0, 1) - 0.5, 0.0)
    s = sizes + rng.normal(0, 0.05, size=(n, 2)).astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(x)), torch.from_numpy(s.astype(np.float32))


@torch.no_grad()
def _identification_accuracy(net: EmbeddingNet, head: ArcFaceHead, crops: CropSet, idx: np.ndarray) -> float:
    """Share of held-out crops whose nearest identity vector is their own."""
    if len(idx) == 0:
        return float("nan")
    net.eval()
    hits = 0
    for start in range(0, len(idx), 256):
        part = idx[start : start + 256]
        emb = net(torch.from_numpy(decode(crops.inputs[part])), torch.from_numpy(crops.scalars[part]))
        hits += int((head.logits(emb).argmax(1).numpy() == crops.labels[part]).sum())
    return round(hits / len(idx), 4)


def _save_state(out_dir: Path, net: EmbeddingNet, head: ArcFaceHead, opt: torch.optim.Optimizer,
                sched: Any, *, step: int, total_steps: int) -> None:
    tensors = {f"net.{k}": v for k, v in net.state_dict().items()}
    tensors |= {f"head.{k}": v for k, v in head.state_dict().items()}
    for i, state in opt.state_dict()["state"].items():
        for name, value in state.items():
            tensors[f"opt.{i}.{name}"] = torch.as_tensor(value).clone()
    tensors["step"] = torch.tensor(step)
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(out_dir / "state.safetensors"))
    (out_dir / "state.json").write_text(json.dumps({"step": step, "total_steps": total_steps,
                                                    "scheduler": sched.state_dict()}))


def _load_state(out_dir: Path, net: EmbeddingNet, head: ArcFaceHead, opt: torch.optim.Optimizer,
                sched: Any, *, total_steps: int) -> int:
    path = out_dir / "state.safetensors"
    if not path.exists():
        log.info("no training state in %s: starting from step 0", out_dir)
        return 0
    tensors = load_file(str(path))
    net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
    head.load_state_dict({k[5:]: v for k, v in tensors.items() if k.startswith("head.")})
    opt_state = opt.state_dict()
    for key, value in tensors.items():
        if key.startswith("opt."):
            _, i, name = key.split(".", 2)
            opt_state["state"].setdefault(int(i), {})[name] = value
    opt.load_state_dict(opt_state)
    saved = json.loads((out_dir / "state.json").read_text())
    if saved.get("total_steps") != total_steps:
        raise ConfigError(f"{out_dir} was trained towards {saved.get('total_steps')} steps; resume it with "
                          f"the same step count, not {total_steps}")
    sched.load_state_dict(saved["scheduler"])
    return int(tensors["step"])
