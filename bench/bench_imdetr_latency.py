"""Batch-1 I-MDETR inference latency: fp32 vs bf16, with a per-stage breakdown.

The untrained default model (weights do not change the cost) predicts on a
640x480 RGB-D frame with 16 given proposals. Variants, timed round-robin
call by call so that load swings on the shared cores hit all alike:

    fp32_unfused  the predictor before BatchNorm folding (plain backbone, NCHW)
    fp32          the default predictor (folded, channels_last backbone)
    bf16          the default predictor with precision="bf16": the backbone under bf16
                  autocast, MiniLM and transformer in fp32 (only where the CPU has
                  AMX / AVX512-BF16)
    bf16_all      bf16 autocast around MiniLM and the transformer too (as in training)

Per variant: the median wall time of ``predict`` over ``--calls`` calls
(and its median process CPU time, which load from other jobs disturbs less
than wall time; with 2 threads it includes OpenMP spin-waiting), and the
median wall times of its stages (backbone incl. resizing, text encoder incl.
tokenizing, transformer + heads incl. collation, decode); "other" is the
rest of ``predict`` (input checks). Also how far each variant's features
and outputs are from fp32_unfused (relative L2 error), as a quality check.

    OMP_WAIT_POLICY=PASSIVE python -m bench.bench_imdetr_latency --calls 60

On the shared 2 cores, torch's default 2 OpenMP threads spin-wait for each
other; when another job holds a core that made batch-1 predict ~7x slower
(459 ms vs 63 ms median fp32 with OMP_WAIT_POLICY=PASSIVE, same load).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from bench.machine import write_result
from toolkit.model.config import IMDETRConfig
from toolkit.model.decode import decode_prediction
from toolkit.model.features import ImageFeatures, TextFeatures
from toolkit.model.imdetr import build_model
from toolkit.model.precision import autocast, cpu_has_fast_bf16
from toolkit.model.predict import IMDETR
from toolkit.model.preprocess import check_proposals

WIDTH, HEIGHT, N_PROPOSALS = 640, 480, 16
TEXT = "pick up the red mug next to the bowl and put it on the blue plate"
STAGES = ("backbone", "text_encoder", "transformer_heads", "decode")


class _AutocastEverywhere(IMDETR):
    """bf16 autocast around every stage (the alternative the predictor does not take)."""

    def text_features(self, texts: Sequence[str]) -> list[TextFeatures]:
        with autocast("bf16"):
            return super().text_features(texts)

    def forward(
        self, images: Sequence[ImageFeatures], texts: Sequence[TextFeatures], proposals: Sequence[np.ndarray]
    ) -> dict[str, torch.Tensor]:
        with autocast("bf16"):
            return super().forward(images, texts, proposals)


def make_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A table-like frame with blocks: rgb (480, 640, 3) uint8, depth (480, 640) m, (16, 4) xyxy boxes."""
    rgb = np.full((HEIGHT, WIDTH, 3), (120, 100, 80), dtype=np.uint8)
    rgb += rng.integers(0, 20, size=rgb.shape, dtype=np.uint8)
    depth = np.full((HEIGHT, WIDTH), 1.2, dtype=np.float32)
    x0 = rng.uniform(0, WIDTH - 80, N_PROPOSALS)
    y0 = rng.uniform(0, HEIGHT - 80, N_PROPOSALS)
    size = rng.uniform(30, 80, (N_PROPOSALS, 2))
    boxes = np.stack([x0, y0, x0 + size[:, 0], y0 + size[:, 1]], axis=1).astype(np.float32)
    for (a, b, c, d), colour in zip(boxes.astype(int), rng.integers(0, 255, (N_PROPOSALS, 3)), strict=True):
        rgb[b:d, a:c] = colour
        depth[b:d, a:c] = 1.1
    return rgb, depth, boxes


def _timed(fn: Callable[[], Any]) -> tuple[tuple[float, float], Any]:
    """((wall s, process CPU s), result) of ``fn()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return (time.perf_counter() - wall, time.process_time() - cpu), out


@torch.inference_mode()
def stage_times(
    pred: IMDETR, rgb: np.ndarray, depth: np.ndarray, props: np.ndarray
) -> dict[str, tuple[float, float]]:
    """(wall s, CPU s) per stage of one `predict` call, run stage by stage as `predict_batch` does."""
    t_img, images = _timed(lambda: pred.image_features([rgb], [depth]))
    t_txt, texts = _timed(lambda: pred.text_features([TEXT]))
    t_fwd, outputs = _timed(lambda: pred.forward(images, texts, [props]))
    t_dec, _ = _timed(
        lambda: decode_prediction(
            outputs,
            0,
            text=TEXT,
            char_spans=texts[0].char_spans,
            image_wh=(WIDTH, HEIGHT),
            temperature=pred.config.temperature,
            truncated=False,
        )
    )
    return dict(zip(STAGES, (t_img, t_txt, t_fwd, t_dec), strict=True))


def _rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.float() - b.float()).norm() / b.float().norm().clamp(min=1e-12))


@torch.inference_mode()
def quality(
    pred: IMDETR, ref: IMDETR, rgb: np.ndarray, depth: np.ndarray, props: np.ndarray
) -> dict[str, float]:
    """Relative L2 errors of ``pred`` against ``ref``: backbone features and the model's outputs."""
    a_img, b_img = pred.image_features([rgb], [depth]), ref.image_features([rgb], [depth])
    a_txt, b_txt = pred.text_features([TEXT]), ref.text_features([TEXT])
    a_out = pred.forward(a_img, a_txt, [props])
    b_out = ref.forward(b_img, b_txt, [props])
    out = {
        "rgb_s16": _rel_err(a_img[0].rgb_s16, b_img[0].rgb_s16),
        "rgb_s32": _rel_err(a_img[0].rgb_s32, b_img[0].rgb_s32),
        "text_hidden": _rel_err(a_txt[0].hidden, b_txt[0].hidden),
    }
    for key in ("pred_logits", "bio_logits", "class_logits", "pred_boxes"):
        out[key] = _rel_err(a_out[key], b_out[key])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=60, help="timed predict calls per variant (>= 50)")
    parser.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0 = default)")
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    torch.manual_seed(0)
    config = IMDETRConfig()
    model = build_model(config).eval()
    unfused = IMDETR(model, precision="fp32")
    unfused.backbone = model.backbone
    variants = {"fp32_unfused": unfused, "fp32": IMDETR(model, precision="fp32")}
    if cpu_has_fast_bf16():
        variants["bf16"] = IMDETR(model, precision="bf16")
        variants["bf16_all"] = _AutocastEverywhere(model, precision="bf16")
    rgb, depth, boxes = make_frame(np.random.default_rng(0))
    props = check_proposals(boxes, WIDTH, HEIGHT, config.num_queries)
    for pred in variants.values():
        for _ in range(5):  # oneDNN builds its kernels on the first calls
            pred.predict(rgb, depth, TEXT, boxes)
            stage_times(pred, rgb, depth, props)
    totals: dict[str, list[float]] = {name: [] for name in variants}
    cpu_totals: dict[str, list[float]] = {name: [] for name in variants}
    stages: dict[str, dict[str, list[float]]] = {name: {s: [] for s in STAGES} for name in variants}
    cpu_stages: dict[str, dict[str, list[float]]] = {name: {s: [] for s in STAGES} for name in variants}
    names = list(variants)
    for call in range(args.calls):
        for name in names[call % len(names) :] + names[: call % len(names)]:
            (wall, cpu), _ = _timed(lambda p=variants[name]: p.predict(rgb, depth, TEXT, boxes))  # type: ignore[misc]
            totals[name].append(wall)
            cpu_totals[name].append(cpu)
            for stage, (wall, cpu) in stage_times(variants[name], rgb, depth, props).items():
                stages[name][stage].append(wall)
                cpu_stages[name][stage].append(cpu)
    result: dict[str, Any] = {
        "config": {
            "input": [WIDTH, HEIGHT],
            "model_input_hw": list(config.input_hw),
            "proposals": N_PROPOSALS,
            "text": TEXT,
            "calls": args.calls,
            "torch_threads": torch.get_num_threads(),
            # Spinning OpenMP workers stall when other jobs hold the cores: PASSIVE avoids that.
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
            "cpu_fast_bf16": cpu_has_fast_bf16(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "load_avg_before_after": [load_before[0], os.getloadavg()[0]],
        },
        "median_ms": {},
        "median_cpu_ms": {},
        "stage_median_ms": {},
        "stage_median_cpu_ms": {},
        "quality_vs_fp32_unfused": {},
    }
    for name in names:
        total = statistics.median(totals[name]) * 1e3
        per_stage = {s: statistics.median(v) * 1e3 for s, v in stages[name].items()}
        per_stage["other"] = max(0.0, total - sum(per_stage.values()))
        result["median_ms"][name] = round(total, 2)
        result["median_cpu_ms"][name] = round(statistics.median(cpu_totals[name]) * 1e3, 2)
        result["stage_median_ms"][name] = {k: round(v, 2) for k, v in per_stage.items()}
        result["stage_median_cpu_ms"][name] = {
            s: round(statistics.median(v) * 1e3, 2) for s, v in cpu_stages[name].items()
        }
        if name != "fp32_unfused":
            result["quality_vs_fp32_unfused"][name] = quality(variants[name], unfused, rgb, depth, props)
    base = result["median_ms"]["fp32_unfused"]
    result["speedup_vs_fp32_unfused"] = {n: round(base / v, 3) for n, v in result["median_ms"].items()}
    cpu_base = result["median_cpu_ms"]["fp32_unfused"]
    result["cpu_speedup_vs_fp32_unfused"] = {
        n: round(cpu_base / v, 3) for n, v in result["median_cpu_ms"].items()
    }
    path = write_result("imdetr_latency", result, "transformers")
    print(f"wrote {path}")
    for name in names:
        print(
            f"{name:13s} {result['median_ms'][name]:7.1f} ms wall, "
            f"{result['median_cpu_ms'][name]:7.1f} ms cpu  "
            f"stages wall {result['stage_median_ms'][name]}, cpu {result['stage_median_cpu_ms'][name]}"
        )


if __name__ == "__main__":
    main()
