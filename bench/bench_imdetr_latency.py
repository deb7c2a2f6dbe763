"""Batch-1 I-MDETR inference latency: fp32 vs bf16, with a per-stage breakdown.

The untrained default model (weights do not change the cost) predicts on a
640x480 RGB-D frame with 16 given proposals. Variants take turns a block of
5 back-to-back calls at a time (as one predictor is used), the order
rotating, so that load swings on the shared cores hit all alike:

    fp32_unfused  the predictor before BatchNorm folding (plain backbone, NCHW),
                  stages one after the other on torch's threads
    fp32_serial   folded, channels_last backbone; stages one after the other on
                  torch's threads (``stage_threads=None``, the default until now)
    fp32_eager    as fp32_serial, but one intra-op thread per stage, MiniLM on a
                  worker thread beside the backbone
    fp32          the default predictor: as fp32_eager, with the backbone a frozen
                  TorchScript graph (`RGBBackbone.traced_for_inference`)
    bf16          the default predictor with precision="bf16": the backbone under bf16
                  autocast, MiniLM and transformer in fp32 (only where the CPU has
                  AMX / AVX512-BF16)
    bf16_all      bf16 autocast around MiniLM and the transformer too (as in training)

Per variant: the median wall time of ``predict`` over ``--calls`` calls
(and its median process CPU time, which load from other jobs disturbs less
than wall time; with 2 threads it includes OpenMP spin-waiting), its median
minor page faults per call, and the median wall times of its stages
(backbone incl. resizing, text encoder incl. tokenizing, transformer +
heads incl. collation, decode), timed one after the other with the
variant's thread count; "other" is the rest of
``predict`` (input checks), or 0 where the side-by-side stages make the
call shorter than their sum. Also how far each variant's features
and outputs are from fp32_unfused (relative L2 error), as a quality check.

Then two settings that a process reads once, each side in a child process
of its own, the children taking turns a block of calls at a time:
the heap setting of `toolkit.model.runtime.keep_freed_memory` (glibc's own
heap settings, ``keep_heap=False``, vs the predictor's), and OpenBLAS's
thread count (numpy's default vs ``OPENBLAS_NUM_THREADS=1``, see
`toolkit.thread_pools`) with the RGB-D proposals (numpy) computed before
every call, as a pipeline does.

    python -m bench.bench_imdetr_latency --calls 60

It sets the thread pools as the CLI does (`toolkit.thread_pools`), among
them OMP_WAIT_POLICY=PASSIVE: on the shared 2 cores, torch's default 2
OpenMP threads spin-wait for each other; when another job holds a core that
made batch-1 predict ~7x slower (459 ms vs 63 ms median fp32 with PASSIVE,
same load). With PASSIVE, two threads per stage are slower than one (see
the stage times of fp32_serial and fp32): hence the default of one thread
per stage, with the two encoders side by side.
"""

from __future__ import annotations

import os

from toolkit.thread_pools import thread_pool_env

# As the CLI does, before numpy and torch load (see above and toolkit/thread_pools.py).
os.environ.update(thread_pool_env())

import argparse
import multiprocessing
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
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
from toolkit.model.records import TypedPhrase
from toolkit.model.relations import parse_relation
from toolkit.model.runtime import torch_threads
from toolkit.perception.proposals import propose_boxes
from toolkit.sim.cameras import Intrinsics

WIDTH, HEIGHT, N_PROPOSALS = 640, 480, 16
TEXT = "pick up the red mug next to the bowl and put it on the blue plate"
RELATIONAL_PHRASE = "the red mug next to the bowl"
STAGES = ("backbone", "text_encoder", "transformer_heads", "decode")
BLOCK_CALLS = 5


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


def _minor_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


@dataclass(frozen=True)
class ProcessSide:
    """One side of a comparison that needs a process of its own (settings read at start-up)."""

    env: dict[str, str | None]  # variables to set (None: unset) before the child starts
    keep_heap: bool = True
    proposals_between_calls: bool = False  # RGB-D proposals (numpy) before each call, as a pipeline


def _propose(rgb: np.ndarray, depth: np.ndarray) -> None:
    """The RGB-D proposals on the frame (table-plane RANSAC, numpy BLAS), as a pipeline runs them."""
    propose_boxes(rgb, depth, Intrinsics.from_fovy(WIDTH, HEIGHT, 45.0))


def _side_worker(conn: Connection, side: ProcessSide) -> None:
    """A child process with its own default predictor: times blocks of calls on request."""
    torch.manual_seed(0)
    pred = IMDETR(build_model(IMDETRConfig()).eval(), keep_heap=side.keep_heap, spatial_relations=False)
    rgb, depth, boxes = make_frame(np.random.default_rng(0))
    for _ in range(5):
        pred.predict(rgb, depth, TEXT, boxes)
    conn.send("ready")
    while (calls := conn.recv()) > 0:
        block = []
        for _ in range(calls):
            if side.proposals_between_calls:
                _propose(rgb, depth)
            faults_before = _minor_faults()
            (wall, cpu), _ = _timed(lambda: pred.predict(rgb, depth, TEXT, boxes))
            block.append((wall, cpu, _minor_faults() - faults_before))
        conn.send(block)


def _set_env(values: dict[str, str | None]) -> dict[str, str | None]:
    """Set (None: unset) environment variables; returns the values they had."""
    before = {key: os.environ.get(key) for key in values}
    for key, value in values.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    return before


def _start(ctx: Any, side: ProcessSide) -> tuple[Connection, Any]:
    """A child for ``side``, started with its environment (a spawned child copies the parent's)."""
    parent, child = ctx.Pipe()
    before = _set_env(side.env)
    try:
        proc = ctx.Process(target=_side_worker, args=(child, side), daemon=True)
        proc.start()
    finally:
        _set_env(before)
    return parent, proc


def compare_processes(sides: dict[str, ProcessSide], blocks: int) -> dict[str, Any]:
    """Median wall / CPU ms and minor page faults per call, each side in a child process.

    The children take turns, a block of calls at a time, so load swings hit
    both alike. The ratio is the first side's median over the second's.
    """
    ctx = multiprocessing.get_context("spawn")
    children = {name: _start(ctx, side) for name, side in sides.items()}
    for pipe, _ in children.values():
        pipe.recv()
    calls: dict[str, list[tuple[float, float, int]]] = {name: [] for name in sides}
    for block in range(len(sides) * blocks):
        name = list(sides)[block % len(sides)]
        pipe, _ = children[name]
        pipe.send(BLOCK_CALLS)
        calls[name] += pipe.recv()
    for pipe, proc in children.values():
        pipe.send(0)
        proc.join()
    out: dict[str, Any] = {
        name: {
            "median_ms": round(statistics.median(c[0] for c in v) * 1e3, 2),
            "median_cpu_ms": round(statistics.median(c[1] for c in v) * 1e3, 2),
            "median_minor_faults": statistics.median(c[2] for c in v),
            "calls": len(v),
        }
        for name, v in calls.items()
    }
    first, second = list(sides)
    out[f"speedup_{second}_vs_{first}"] = round(out[first]["median_ms"] / out[second]["median_ms"], 3)
    return out


@torch.inference_mode()
def stage_times(
    pred: IMDETR, rgb: np.ndarray, depth: np.ndarray, props: np.ndarray
) -> dict[str, tuple[float, float]]:
    """(wall s, CPU s) per stage of one `predict` call, run one after the other with its thread count."""
    with torch_threads(pred.stage_threads or 0):
        return _stage_times(pred, rgb, depth, props)


def _stage_times(
    pred: IMDETR, rgb: np.ndarray, depth: np.ndarray, props: np.ndarray
) -> dict[str, tuple[float, float]]:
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


def relation_times(pred: IMDETR, rgb: np.ndarray, depth: np.ndarray, props: np.ndarray, calls: int) -> float:
    """Median wall seconds of the spatial-relation step's re-read of TEXT's binary relation (the
    decoder run again for its two readings; `IMDETR.relation_coverage`), after the first pass."""
    start = TEXT.index(RELATIONAL_PHRASE)
    phrase = TypedPhrase(RELATIONAL_PHRASE, start, start + len(RELATIONAL_PHRASE), "src", 1.0, None, 0.0)
    parse = parse_relation(RELATIONAL_PHRASE)
    assert parse is not None and parse.landmark is not None
    with torch_threads(pred.stage_threads or 0), torch.inference_mode():
        (image,), (text,) = pred.image_features([rgb], [depth]), pred.text_features([TEXT])
        _, reading = pred.encoded_forward([image], [text], [props])
        times = [_timed(lambda: pred.relation_coverage(reading, text.char_spans, phrase, parse))[0][0]
                 for _ in range(calls)]
    return statistics.median(times)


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
    # An untrained network decodes phrases at random, so whether the spatial-relation step runs
    # would be chance: the variants leave it off and it is timed on its own (`relation_times`).
    plain = {"spatial_relations": False}
    unfused = IMDETR(model, precision="fp32", stage_threads=None, trace_backbone=False, **plain)
    unfused.backbone = model.backbone
    variants = {
        "fp32_unfused": unfused,
        "fp32_serial": IMDETR(model, precision="fp32", stage_threads=None, trace_backbone=False, **plain),
        "fp32_eager": IMDETR(model, precision="fp32", trace_backbone=False, **plain),
        "fp32": IMDETR(model, precision="fp32", **plain),
    }
    if cpu_has_fast_bf16():
        variants["bf16"] = IMDETR(model, precision="bf16", **plain)
        variants["bf16_all"] = _AutocastEverywhere(model, precision="bf16", **plain)
    rgb, depth, boxes = make_frame(np.random.default_rng(0))
    props = check_proposals(boxes, WIDTH, HEIGHT, config.num_queries)
    for pred in variants.values():
        for _ in range(5):  # oneDNN builds its kernels on the first calls
            pred.predict(rgb, depth, TEXT, boxes)
            stage_times(pred, rgb, depth, props)
    totals: dict[str, list[float]] = {name: [] for name in variants}
    cpu_totals: dict[str, list[float]] = {name: [] for name in variants}
    faults: dict[str, list[int]] = {name: [] for name in variants}
    stages: dict[str, dict[str, list[float]]] = {name: {s: [] for s in STAGES} for name in variants}
    cpu_stages: dict[str, dict[str, list[float]]] = {name: {s: [] for s in STAGES} for name in variants}
    names = list(variants)
    for block in range(max(1, args.calls // BLOCK_CALLS)):
        shift = block % len(names)
        for name in names[shift:] + names[:shift]:
            pred = variants[name]
            for _ in range(BLOCK_CALLS):
                faults_before = _minor_faults()
                (wall, cpu), _ = _timed(lambda p=pred: p.predict(rgb, depth, TEXT, boxes))  # type: ignore[misc]
                faults[name].append(_minor_faults() - faults_before)
                totals[name].append(wall)
                cpu_totals[name].append(cpu)
            for _ in range(BLOCK_CALLS):
                for stage, (wall, cpu) in stage_times(pred, rgb, depth, props).items():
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
        "median_minor_faults_per_call": {},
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
        result["median_minor_faults_per_call"][name] = statistics.median(faults[name])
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
    reread = relation_times(variants["fp32"], rgb, depth, props, args.calls)
    result["relation_reread_median_ms"] = round(reread * 1e3, 2)
    # What an instruction with a binary relation costs: the predict call and the step's re-read.
    result["relational_instruction_ms"] = round(result["median_ms"]["fp32"] + reread * 1e3, 2)
    blocks = max(5, args.calls // 10)
    result["heap"] = compare_processes(
        {"glibc_default": ProcessSide({}, keep_heap=False), "kept": ProcessSide({})}, blocks
    )
    result["openblas_after_numpy_work"] = compare_processes(
        {
            # OpenBLAS's own default is one thread per core; set it, or the child's
            # toolkit.thread_pools import would put 1 back.
            "openblas_per_core": ProcessSide({"OPENBLAS_NUM_THREADS": str(os.cpu_count())}, True, True),
            "openblas_one_thread": ProcessSide({"OPENBLAS_NUM_THREADS": "1"}, True, True),
        },
        blocks,
    )
    path = write_result("imdetr_latency", result, "transformers")
    print(f"wrote {path}")
    for name in names:
        print(
            f"{name:13s} {result['median_ms'][name]:7.1f} ms wall, "
            f"{result['median_cpu_ms'][name]:7.1f} ms cpu, "
            f"{result['median_minor_faults_per_call'][name]:6.0f} page faults  "
            f"stages wall {result['stage_median_ms'][name]}, cpu {result['stage_median_cpu_ms'][name]}"
        )
    print(f"spatial-relation re-read (fp32, two readings): {result['relation_reread_median_ms']} ms; "
          f"an instruction with a binary relation: {result['relational_instruction_ms']} ms")
    print(f"heap (fp32): {result['heap']}")
    print(f"OpenBLAS threads, numpy work between calls (fp32): {result['openblas_after_numpy_work']}")


if __name__ == "__main__":
    main()
