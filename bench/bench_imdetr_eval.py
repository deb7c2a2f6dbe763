"""I-MDETR on held-out evaluation sets: ICR, PR, BR per set and pooled, a phrasing stress set beside.

An eval set (`nametk data eval-set`) has the paper's protocol: 20 scenes of
6-8 objects, 15 instructions each, ~17% ambiguous, phrased with templates
held out of training. Several `--data` sets (fresh seeds) are scored one by
one and pooled (k and n add up). A `--data` may also be a committed
instruction set (a folder with set.json, toolkit/dataset/instruction_sets.py),
rendered on demand. `--stress` sets (hand-written phrasings, e.g.
tests/data/stress_set) are scored by the same function and reported apart:
by phrasing family, by class, by condition, every instruction's outcome,
and the generated set's own figures on the same scenes when that eval set
is among the `--data`.

Proposals come from RGB-D (toolkit.perception.proposals), as in every
evaluation. Definitions: toolkit/evaluate/grounding.py (BR is plain IoU >
0.5 in pixels, top-1 phrase box per target role); scoring and pooling:
toolkit/evaluate/grounding_sets.py. Phrases are decoded under the
instruction class's grammar (toolkit/model/phrase_decoding.py); PR without
it, from the same network, is reported beside.

    python -m bench.bench_imdetr_eval --data data/eval
    python -m bench.bench_imdetr_eval --data data/eval1 --data data/eval2 --data data/eval3 \\
        --stress tests/data/stress_set
"""

from __future__ import annotations

import os

from toolkit.thread_pools import thread_pool_env

# As the CLI does, before numpy and torch load (toolkit/thread_pools.py).
os.environ.update(thread_pool_env())

import argparse
import re
import statistics
import tempfile
from pathlib import Path
from typing import Any

from bench.machine import write_result
from toolkit.dataset.instruction_sets import is_instruction_set, materialize, read_instruction_set
from toolkit.dataset.reader import Dataset, open_dataset
from toolkit.evaluate.grounding_sets import (
    METRICS,
    ScoredInstruction,
    rate_table,
    rates_by,
    score_dataset,
    table_to_dict,
)
from toolkit.evaluate.statistics import Rate
from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, load_checkpoint
from toolkit.model.predict import IMDETR
from toolkit.progress import progress_bar
from toolkit.trials.run import portable_path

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
# On eval sets the model was not tuned on (pooled over fresh seeds), and the stress set's
# BR (unambiguous) at most this many points under the generated sets'.
TARGETS = {
    "ICR_all": 0.98,
    "PR_all": 0.95,
    "BR_unambiguous": 0.88,
    "stress_BR_gap_points": 5.0,
    "latency_ms": 50.0,
}


def open_any(path: Path, cache_dir: Path) -> tuple[str, Dataset]:
    """(set name, dataset) for an eval-set folder or a committed instruction set (rendered into the cache)."""
    if is_instruction_set(path):
        name = read_instruction_set(path).name
        with progress_bar() as bar:
            task = bar.add_task(f"rendering {name}", total=None)
            folder = materialize(path, cache_dir, on_scene=lambda _: bar.advance(task))
        return name, open_dataset(folder)
    dataset = open_dataset(path)
    manifest = dataset.manifest
    name = f"seed {manifest.seed}" if manifest.kind == "eval" else path.name
    return name, dataset


def score(
    model: IMDETR, free: IMDETR, name: str, dataset: Dataset, condition: str | None
) -> list[ScoredInstruction]:
    total = (
        len(dataset)
        if condition is None
        else sum(1 for _ in dataset.iter_rows() if _["condition"] == condition)
    )
    with progress_bar() as bar:
        task = bar.add_task(f"scoring {name}", total=total)
        return score_dataset(
            model,
            dataset,
            set_name=name,
            condition=condition,
            free=free,
            on_instruction=lambda: bar.advance(task),
        )


def set_summary(records: list[ScoredInstruction]) -> dict[str, Any]:
    free = [r.phrases_ok_free for r in records if r.phrases_ok_free is not None]
    return {
        "n_instructions": len(records),
        "metrics": table_to_dict(rate_table(records)),
        "PR_all_without_phrase_grammar": Rate.of(free).to_dict(),
    }


def stress_summary(
    records: list[ScoredInstruction],
    condition: str,
    *,
    path: Path,
    dataset: Dataset,
    generated: list[ScoredInstruction] | None,
) -> dict[str, Any]:
    """The stress set at the bench's condition (headline), by family, class and condition, and each row."""
    headline = [r for r in records if r.condition == condition]
    out: dict[str, Any] = {
        "path": str(path),
        **set_summary(headline),
        "condition": condition,
        "by_family": table_to_dict(rates_by(headline, lambda r: r.families)),
        "by_class": table_to_dict(rates_by(headline, lambda r: (r.instruction_class,))),
        "by_condition": {
            c: table_to_dict(rate_table([r for r in records if r.condition == c]))
            for c in sorted({r.condition for r in records})
        },
        "failures": failures(records, dataset),
        "with_naming_by_family": table_to_dict(
            rates_by([r for r in records if r.condition == "with_naming"], lambda r: r.families)
        ),
        "records": [r.to_dict() for r in records],
    }
    if generated is not None:
        out["generated_on_the_same_scenes"] = table_to_dict(rate_table(generated))
    return out


def failure_kind(record: ScoredInstruction, dataset: Dataset) -> str | None:
    """What went wrong first (class, phrases, box) in one stress row; None when nothing did.

    A wrong box is named by the object it went to (the judge reads the view's truth here):
    the phrase's anchor (a relational phrase), the other role's object (swapped), another
    object of the target's category, or another object; a name's box is I-MDETR's own guess
    (the system finds named objects with the matcher).
    """
    score, prediction = record.score, record.prediction
    if not score.class_ok:
        return f"class: {record.instruction_class} read as {prediction.instruction_class}"
    if not score.phrases_ok:
        return f"phrases: {_phrase_fault(record)}"
    if score.boxes_ok is False:
        return f"box: {_box_fault(record, dataset)}"
    return None


def _phrase_fault(record: ScoredInstruction) -> str:
    got = {(p.start, p.end): p.entity_type for p in record.prediction.phrases}
    want = {(s, e): t for s, e, t, _ in record.wanted}
    if set(got) == set(want):
        return "roles swapped" if sorted(got.values()) == sorted(want.values()) else "wrong role"
    if any(t == "name" for t in got.values()) and "name" not in want.values():
        return "a reference read as a name"
    if len(got) < len(want):
        return "a phrase missing"
    if len(got) > len(want):
        return "an extra phrase"
    return "boundary"


def _box_fault(record: ScoredInstruction, dataset: Dataset) -> str:
    from toolkit.boxes import iou_xyxy
    from toolkit.sim.catalog import default_catalog

    catalog = default_catalog()
    frame = dataset.view_frame(record.scene_id, record.view)
    targets = {role: i for role, i in record.targets.items() if i is not None}
    anchors = {role: int(i) for role, i in record.meta.get("anchor_index", {}).items()}
    phrases = {p.entity_type: p for p in record.prediction.phrases}
    faults = []
    for role, index in targets.items():
        phrase = phrases.get(role) or phrases.get("name")
        truth = frame.box_of(index)
        if phrase is None or phrase.box_xyxy is None or truth is None:
            faults.append(f"{role} no box")
            continue
        if iou_xyxy(phrase.box_xyxy, truth.box_xyxy) > 0.5:
            continue
        if phrase.entity_type == "name":
            faults.append(f"{role} is a name (I-MDETR's own box)")
            continue
        hit = max(frame.boxes, key=lambda b: iou_xyxy(phrase.box_xyxy, b.box_xyxy))  # type: ignore[arg-type]
        if anchors.get(role) == hit.index:
            faults.append(f"{role} to its anchor")
        elif hit.index in targets.values():
            faults.append(f"{role} to the other role's object")
        elif catalog[hit.catalog_id].category == catalog[truth.catalog_id].category:
            faults.append(f"{role} to another {catalog[truth.catalog_id].category}")
        else:
            faults.append(f"{role} to another object")
    return ", ".join(faults) or "unknown"


def failures(records: list[ScoredInstruction], dataset: Dataset) -> dict[str, Any]:
    """Failure kinds with counts and examples; a phrase of the target's category counts as one kind."""
    out: dict[str, Any] = {}
    for record in records:
        kind = failure_kind(record, dataset)
        if kind is None:
            continue
        kind = re.sub(r"to another (?!object)[\w ]+", "to another object of the target's category", kind)
        cell = out.setdefault(kind, {"n": 0, "families": {}, "examples": []})
        cell["n"] += 1
        for family in record.families:
            cell["families"][family] = cell["families"].get(family, 0) + 1
        if len(cell["examples"]) < 3:
            cell["examples"].append(f"{record.instruction_id}: {record.text}")
    return dict(sorted(out.items(), key=lambda item: -int(item[1]["n"])))


def same_scenes(
    stress_path: Path, sets: dict[str, tuple[Dataset, list[ScoredInstruction]]]
) -> list[ScoredInstruction] | None:
    """The generated eval set's records on the scenes a stress set was written for, if that set was
    scored and holds those very scenes (the same specs: an eval set of the same seed made by another
    version of the generator may hold other scenes under the same ids)."""
    from toolkit.errors import DatasetError
    from toolkit.sim.scene import SceneSpec

    stress = read_instruction_set(stress_path)
    seed, scenes = stress.source.get("eval_seed"), dict(stress.source.get("scenes", {}))
    for dataset, records in sets.values():
        if dataset.manifest.kind != "eval" or dataset.manifest.seed != seed or not scenes:
            continue
        try:
            same = all(
                dataset.scene(original).objects == SceneSpec.load(stress.scene_files[ours]).objects
                for ours, original in scenes.items()
            )
        except DatasetError:
            same = False
        if same:
            wanted = set(scenes.values())
            return [r for r in records if r.scene_id in wanted]
    return None


def target_check(pooled: list[ScoredInstruction], stress: dict[str, Any]) -> dict[str, Any]:
    table = rate_table(pooled)
    values = {
        "ICR_all": table["all"]["ICR"],
        "PR_all": table["all"]["PR"],
        "BR_unambiguous": table["unambiguous"]["BR"],
    }
    out: dict[str, Any] = {
        key: {
            "value": rate.value,
            "wilson95": list(rate.wilson95()),
            "target": TARGETS[key],
            "met": rate.value >= TARGETS[key],
        }
        for key, rate in values.items()
    }
    for name, summary in stress.items():
        stress_br = summary["metrics"].get("unambiguous", {}).get("BR", {}).get("rate", float("nan"))
        gap = 100 * (values["BR_unambiguous"].value - stress_br)
        out[f"stress_BR_gap_points[{name}]"] = {
            "value": gap,
            "target": TARGETS["stress_BR_gap_points"],
            "met": gap <= TARGETS["stress_BR_gap_points"],
        }
    return out


def print_table(title: str, table: dict[str, dict[str, Rate]], paper: dict[str, dict[str, float]]) -> None:
    print(f"\n{title}")
    print(f"  {'group':<22}" + "".join(f"{m:>34}" for m in METRICS) + "   paper ICR/PR/BR")
    for group, row in table.items():
        beside = "/".join(f"{paper[group][m]:.1f}" for m in METRICS) if group in paper else "-"
        print(f"  {group:<22}" + "".join(f"{row[m]!s:>34}" for m in METRICS) + f"   {beside}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data",
        type=Path,
        action="append",
        help="an eval set or a committed instruction set; repeat to pool (default data/eval)",
    )
    parser.add_argument(
        "--stress",
        type=Path,
        action="append",
        default=[],
        help="a committed phrasing stress set, scored apart (repeatable)",
    )
    parser.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT_DIR)
    parser.add_argument("--name", default=None, help="result file name under bench/results/ "
                        "(default: from the condition and the kind of run)")
    parser.add_argument("--condition", default="without_naming")
    parser.add_argument("--precision", default="fp32", help="fp32 or bf16 (backbone under autocast)")
    parser.add_argument("--no-relations", action="store_true",
                        help="keep the network's box for relational phrases (toolkit.model.relations off)")
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=Path(tempfile.gettempdir()) / "nametk-instruction-sets",
        help="where committed instruction sets are rendered (reused while unchanged)",
    )
    args = parser.parse_args()
    paths = args.data or [Path("data/eval")]
    model = load_checkpoint(args.checkpoint, precision=args.precision)
    # The ablation: the same network, phrases decoded without the class grammar.
    model.spatial_relations = not args.no_relations
    free = IMDETR(
        model.model, phrase_grammar=False, precision=args.precision, spatial_relations=not args.no_relations
    )
    sets: dict[str, tuple[Dataset, list[ScoredInstruction]]] = {}
    for path in paths:
        name, dataset = open_any(path, args.cache_dir)
        sets[name] = (dataset, score(model, free, name, dataset, args.condition))
    pooled = [r for _, records in sets.values() for r in records]
    stress: dict[str, Any] = {}
    for path in args.stress:
        name, dataset = open_any(path, args.cache_dir)
        records = score(model, free, name, dataset, None)
        stress[name] = stress_summary(
            records, args.condition, path=path, dataset=dataset, generated=same_scenes(path, sets)
        )
    latency = statistics.median(r.latency_ms for r in pooled)
    relational = [r.latency_ms for r in pooled if any(p.relation for p in r.prediction.phrases)]
    paper = PAPER_TABLE1.get(args.condition, {})
    result = {
        "data": [str(p) for p in paths],
        "checkpoint": portable_path(args.checkpoint),
        "condition": args.condition,
        "precision": model.precision,
        "spatial_relations": model.spatial_relations,
        "sets": {
            name: {"path": str(p), **set_summary(records)}
            for (name, (_, records)), p in zip(sets.items(), paths, strict=True)
        },
        # Pooled over every --data set (the single set's figures when there is one).
        "metrics": table_to_dict(rate_table(pooled)),
        "PR_all_without_phrase_grammar": set_summary(pooled)["PR_all_without_phrase_grammar"],
        "stress": stress,
        "median_latency_ms_batch1": latency,
        # Instructions whose box the spatial-relation step chose: they pay its re-read.
        "median_latency_ms_batch1_relational": statistics.median(relational) if relational else None,
        "relational_instructions": len(relational),
        "latency_note": "predict() only, proposals computed before the clock starts, one predictor "
        "called back to back (bench_imdetr_latency.py is the latency benchmark)",
        "paper_table1_percent": paper,
        "note": WITH_NAMING_NOTE if args.condition == "with_naming" else "",
        "targets": TARGETS,
        "target_check": target_check(pooled, stress),
        "command": "python -m bench.bench_imdetr_eval "
        + " ".join(
            [
                *(f"--data {p}" for p in paths),
                *(f"--stress {p}" for p in args.stress),
                *([f"--condition {args.condition}"] if args.condition != "without_naming" else []),
                *([f"--precision {args.precision}"] if args.precision != "fp32" else []),
                *(["--no-relations"] if args.no_relations else []),
                *([f"--checkpoint {portable_path(args.checkpoint)}"]
                  if args.checkpoint != DEFAULT_CHECKPOINT_DIR else []),
                *([f"--name {args.name}"] if args.name else []),
            ]
        ),
    }
    # One file per kind of run: a single eval set keeps the plain name, a committed set its own.
    single = next(iter(sets)) if len(paths) == 1 and is_instruction_set(paths[0]) else ""
    suffix = (
        ("" if args.precision == "fp32" else f"_{args.precision}")
        + ("_pooled" if len(paths) > 1 else f"_{single}" if single else "")
        + ("_stress" if args.stress else "")
    )
    path = write_result(args.name or f"imdetr_eval_{args.condition}{suffix}", result)
    for name, (_, records) in sets.items():
        print_table(f"{name} ({len(records)} instructions)", rate_table(records), paper)
    if len(sets) > 1:
        print_table(f"pooled over {len(sets)} sets ({len(pooled)} instructions)", rate_table(pooled), paper)
    for name, summary in stress.items():
        print(f"\nstress set {name} ({summary['n_instructions']} instructions at {args.condition})")
        for group, row in summary["metrics"].items():
            print(f"  {group:<22}" + "".join(f"{_fmt(row[m]):>34}" for m in METRICS))
        print("  by family:")
        for family, row in summary["by_family"].items():
            print(f"    {family:<20}" + "".join(f"{_fmt(row[m]):>34}" for m in METRICS))
        print("  failures (all conditions), by kind:")
        for kind, cell in summary["failures"].items():
            print(f"    {cell['n']:3d}  {kind}  {cell['families']}  e.g. {cell['examples'][0]}")
    print(
        f"\nPR (all) without the phrase grammar (same network): "
        f"{Rate.of(r.phrases_ok_free for r in pooled if r.phrases_ok_free is not None)}"
    )
    for key, check in result["target_check"].items():
        print(
            f"target {key}: {check['value'] if 'gap' in key else 100 * check['value']:.1f}"
            f" vs {check['target'] if 'gap' in key else 100 * check['target']:.1f}"
            f" -> {'met' if check['met'] else 'MISSED'}"
        )
    if args.condition == "with_naming":
        print(f"note: {WITH_NAMING_NOTE}")
    if relational:
        print(f"median batch-1 latency where the spatial-relation step chose a box ({len(relational)}): "
              f"{statistics.median(relational):.1f} ms")
    print(f"median batch-1 latency: {latency:.1f} ms -> {path}")


def _fmt(rate: dict[str, Any]) -> str:
    return str(Rate(k=int(rate["k"]), n=int(rate["n"])))


if __name__ == "__main__":
    main()
