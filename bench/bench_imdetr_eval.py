"""I-MDETR on the held-out evaluation set: ICR, PR, BR and latency, beside the paper's numbers.

The eval set (`nametk data eval-set`) has the paper's protocol: 20 scenes of
6-8 objects, 15 instructions each, ~17% ambiguous, phrased with templates
held out of training. Proposals come from RGB-D (toolkit.perception.proposals),
as in every evaluation. Definitions: toolkit/evaluate/grounding.py (BR is
plain IoU > 0.5 in pixels, top-1 phrase box per target role). Phrases are
decoded under the instruction class's grammar (toolkit/model/phrase_decoding.py);
PR without it, from the same network, is reported beside.

    python -m bench.bench_imdetr_eval --data data/eval
"""

from __future__ import annotations

import os

from toolkit.thread_pools import thread_pool_env

# As the CLI does, before numpy and torch load (toolkit/thread_pools.py).
os.environ.update(thread_pool_env())

import argparse
import statistics
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bench.machine import write_result
from toolkit.dataset.reader import Dataset, open_dataset
from toolkit.evaluate.grounding import GroundingScore, score_prediction
from toolkit.evaluate.statistics import Rate
from toolkit.language.records import Instruction
from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, load_checkpoint
from toolkit.model.predict import IMDETR
from toolkit.perception.proposals import propose_boxes
from toolkit.sim.render import ViewFrame

# Table I of the paper, manipulation process (percent).
PAPER_TABLE1 = {
    "without_naming": {
        "all": {"ICR": 95.3, "PR": 72.0, "BR": 57.0},
        "unambiguous": {"ICR": 95.2, "PR": 71.5, "BR": 63.0},
        "ambiguous": {"ICR": 96.1, "PR": 74.5, "BR": 27.5},
    },
    "with_naming": {
        "all": {"ICR": 94.0, "PR": 83.7, "BR": 69.3},
        "unambiguous": {"ICR": 94.4, "PR": 85.5, "BR": 70.1},
        "ambiguous": {"ICR": 92.2, "PR": 74.5, "BR": 62.7},
    },
}
# With naming, the system finds a named object with the few-shot matcher, not with
# I-MDETR's box; BR here is I-MDETR's own box and says nothing about the system.
WITH_NAMING_NOTE = "BR uses I-MDETR's own box for name phrases; the paper's BR w/ naming uses the matcher"
TARGETS = {"ICR_all": 0.97, "PR_all": 0.90, "BR_unambiguous": 0.85, "latency_ms": 50.0}


def _views(dataset: Dataset, condition: str) -> Iterator[tuple[Instruction, ViewFrame]]:
    """Each instruction with the view it is about."""
    for instruction in dataset.iter_instructions(condition=condition):
        yield instruction, dataset.view_frame(instruction.scene_id, instruction.view)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/eval"))
    parser.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT_DIR)
    parser.add_argument("--condition", default="without_naming")
    parser.add_argument("--precision", default="fp32", help="fp32 or bf16 (backbone under autocast)")
    args = parser.parse_args()
    dataset = open_dataset(args.data)
    model = load_checkpoint(args.checkpoint, precision=args.precision)
    # The ablation: the same network, phrases decoded without the class grammar.
    free = IMDETR(model.model, phrase_grammar=False, precision=args.precision)
    groups: dict[str, list[GroundingScore]] = defaultdict(list)
    latencies_ms = []
    proposals_of: list[np.ndarray] = []
    for instruction, frame in _views(dataset, args.condition):
        proposals = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics)
        proposals_of.append(proposals)
        start = time.perf_counter()
        prediction = model.predict(frame.rgb, frame.depth_m, instruction.text, proposals)
        latencies_ms.append(1000 * (time.perf_counter() - start))
        score = score_prediction(prediction, instruction, frame)
        groups["all"].append(score)
        groups[instruction.ambiguity].append(score)
        if instruction.ambiguity != "unambiguous":
            groups["ambiguous"].append(score)
    # A pass of its own, so that the latency above is that of one predictor called in turn.
    free_phrases_ok = [
        score_prediction(free.predict(frame.rgb, frame.depth_m, ins.text, props), ins, frame).phrases_ok
        for (ins, frame), props in zip(_views(dataset, args.condition), proposals_of, strict=True)
    ]
    table = {
        name: {
            "ICR": Rate.of(s.class_ok for s in scores).to_dict(),
            "PR": Rate.of(s.phrases_ok for s in scores).to_dict(),
            "BR": Rate.of(s.boxes_ok for s in scores if s.boxes_ok is not None).to_dict(),
        }
        for name, scores in groups.items()
    }
    latency = statistics.median(latencies_ms)
    result = {
        "data": str(args.data),
        "checkpoint": str(args.checkpoint),
        "condition": args.condition,
        "precision": model.precision,
        "metrics": table,
        "PR_all_without_phrase_grammar": Rate.of(free_phrases_ok).to_dict(),
        "median_latency_ms_batch1": latency,
        "latency_note": "predict() only, proposals computed before the clock starts, one predictor "
        "called back to back (bench_imdetr_latency.py is the latency benchmark)",
        "paper_table1_percent": PAPER_TABLE1.get(args.condition, {}),
        "note": WITH_NAMING_NOTE if args.condition == "with_naming" else "",
        "targets": TARGETS,
    }
    suffix = "" if args.precision == "fp32" else f"_{args.precision}"
    path = write_result(f"imdetr_eval_{args.condition}{suffix}", result)
    print(f"{'group':<22}{'ICR':>34}{'PR':>34}{'BR':>34}   paper ICR/PR/BR")
    for name, scores in groups.items():
        rates = [Rate.of(s.class_ok for s in scores), Rate.of(s.phrases_ok for s in scores),
                 Rate.of(s.boxes_ok for s in scores if s.boxes_ok is not None)]
        paper = PAPER_TABLE1.get(args.condition, {}).get(name)
        beside = "/".join(f"{paper[m]:.1f}" for m in ("ICR", "PR", "BR")) if paper else "-"
        print(f"{name:<22}" + "".join(f"{r!s:>34}" for r in rates) + f"   {beside}")
    print(f"PR (all) without the phrase grammar (same network): {Rate.of(free_phrases_ok)}")
    if args.condition == "with_naming":
        print(f"note: {WITH_NAMING_NOTE}")
    print(f"median batch-1 latency: {latency:.1f} ms -> {path}")


if __name__ == "__main__":
    main()
