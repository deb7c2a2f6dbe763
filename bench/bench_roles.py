"""The role of a name: I-MDETR's role head vs the text-order rule, on the with-naming eval set.

Every with-naming pick-and-place instruction of an eval set is read by the
system as a trial reads it (its own view, depth in millimetres, RGB-D
proposals, `System.read`), and its roles chosen by `assign_roles`. Two
figures per group:

- name role accuracy: the share of annotated names whose decoded phrase (the
  same characters) gets the annotated role from the role head; beside it the
  same over the names whose phrase was decoded exactly (the head's own
  accuracy: a broken phrase is a phrase error, counted in PR);
- instruction roles right: the system's src phrase is the annotated src
  phrase and its dst phrase the annotated dst phrase (what the robot acts
  on); beside it the same predictions with the roles dropped, i.e. the
  text-order rule that a checkpoint without the head falls back to.

Groups: all; two names; destination first. Destination-first word orders
are rare in the eval set, so each instruction is also rewritten (same
scene, view, objects and names, both phrases named) with the
destination-first templates: the held-out one ("{dst} needs {src}") and,
apart, those of the training split. Target: >= 99% on the with-naming eval set.

    python -m bench.bench_roles --data out/ceiling/eval_seed301
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.errors import LanguageError
from toolkit.evaluate.statistics import Rate
from toolkit.language.records import Instruction
from toolkit.model.roles import annotated_roles, destination_first
from toolkit.progress import progress_bar
from toolkit.trials.run import portable_path

HELD_OUT_DST_FIRST = "eval"
TRAINING_DST_FIRST = "train"


def _dst_first_templates(split: str) -> Any:
    from toolkit.language.templates import TemplateSet, default_templates

    chosen = tuple(
        t
        for t in default_templates().select("pick-and-place", split)
        if t.text.index("{dst}") < t.text.index("{src}")
    )
    return TemplateSet(chosen)


def rewritten(
    dataset: Any, instruction: Instruction, generators: dict[str, Any], seed: int
) -> dict[str, Instruction]:
    """The instruction rewritten with destination-first templates (per split), both phrases named."""
    from toolkit.dataset.language_step import view_contexts
    from toolkit.language.rename import rename

    names = {int(k): v for k, v in instruction.meta.get("names", {}).items()}
    src, dst = instruction.src_index, instruction.dst_index
    if src is None or dst is None or src not in names or dst not in names:
        return {}
    frame = dataset.view_frame(instruction.scene_id, instruction.view)
    context = view_contexts(
        dataset.scene(instruction.scene_id), [frame], scene_id=instruction.scene_id, min_visible_fraction=0.0
    )[instruction.view]
    out = {}
    for split, generator in generators.items():
        try:
            made = generator.pick_and_place(
                context, np.random.default_rng(seed), src=src, dst=dst, ambiguity="unambiguous"
            )
        except LanguageError:
            continue
        renamed = rename(made, {src: names[src], dst: names[dst]})
        out[split] = dataclasses.replace(renamed, scene_id=instruction.scene_id, view=instruction.view)
    return out


def score(prediction: Any, instruction: Instruction) -> dict[str, Any]:
    """Per annotated name: the head's role right; per instruction: the system's roles right, with the
    head and with the text-order rule (roles dropped)."""
    from toolkit.trials.system import assign_roles

    gold = annotated_roles(instruction)
    by_span = {(p.start, p.end): p for p in prediction.phrases}
    names = [
        {
            "name": instruction.text[s:e],
            "role": role,
            "predicted": by_span[(s, e)].role if (s, e) in by_span else None,
        }
        for s, e, kind, role in gold
        if kind == "name"
    ]
    spans = {role: (s, e) for s, e, _, role in gold}

    def right(phrases: Sequence[Any]) -> bool:
        roles = assign_roles(phrases)
        chosen = {r: roles[r] for r in ("src", "dst")}
        return all(p is not None and (p.start, p.end) == spans.get(r) for r, p in chosen.items())

    plain = [dataclasses.replace(p, role=None, role_score=0.0) for p in prediction.phrases]
    return {
        "class": prediction.instruction_class,
        "names": names,
        "roles_right": prediction.instruction_class == "pick-and-place" and right(prediction.phrases),
        "text_order_right": prediction.instruction_class == "pick-and-place" and right(plain),
    }


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    names = [n for r in rows for n in r["names"]]
    return {
        "instructions": len(rows),
        "name_role_accuracy": Rate.of(n["predicted"] == n["role"] for n in names).to_dict(),
        # The role head's own accuracy: over names whose phrase was decoded exactly (else a PR error).
        "name_role_accuracy_given_phrase": Rate.of(
            n["predicted"] == n["role"] for n in names if n["predicted"] is not None
        ).to_dict(),
        "roles_right": Rate.of(r["roles_right"] for r in rows).to_dict(),
        "roles_right_text_order": Rate.of(r["text_order_right"] for r in rows).to_dict(),
        "class_right": Rate.of(r["class"] == "pick-and-place" for r in rows).to_dict(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="an eval set (nametk data eval-set)")
    parser.add_argument("--imdetr", type=Path, default=None, help="checkpoint (default: the shipped one)")
    parser.add_argument("--limit", type=int, default=None, help="first N instructions (development)")
    args = parser.parse_args()
    from toolkit.dataset.language_step import build_generator
    from toolkit.dataset.reader import open_dataset
    from toolkit.language.generator import InstructionGenerator
    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, load_checkpoint
    from toolkit.perception.observation import quantised
    from toolkit.sim.catalog import default_catalog
    from toolkit.trials.system import System, perceive

    ckpt = args.imdetr or DEFAULT_CHECKPOINT_DIR
    system = System(load_checkpoint(ckpt))
    dataset = open_dataset(args.data)
    catalog = default_catalog()
    base = build_generator(catalog, (("split", "all"), ("stress_share", 0.0)))
    generators = {
        split: InstructionGenerator(
            catalog, base.config, names=base.names, templates=_dst_first_templates(split)
        )
        for split in (HELD_OUT_DST_FIRST, TRAINING_DST_FIRST)
    }
    chosen = [
        i
        for i in dataset.iter_instructions(condition="with_naming", instruction_class="pick-and-place")
        if any(kind == "name" for *_, kind, _ in annotated_roles(i))
    ]
    chosen = chosen[: args.limit] if args.limit else chosen
    rows: dict[str, list[dict[str, Any]]] = {"eval_set": [], HELD_OUT_DST_FIRST: [], TRAINING_DST_FIRST: []}
    seen_cache: dict[tuple[str, str], Any] = {}
    wall0, cpu0 = time.perf_counter(), time.process_time()
    with progress_bar() as bar:
        task = bar.add_task("with-naming instructions", total=len(chosen))
        for k, instruction in enumerate(chosen):
            key = (instruction.scene_id, instruction.view)
            if key not in seen_cache:
                seen_cache.clear()
                frame = dataset.view_frame(*key)
                seen_cache[key] = perceive(quantised(frame.observation))
            seen = seen_cache[key]
            variants = {"eval_set": instruction, **rewritten(dataset, instruction, generators, seed=k)}
            for group, variant in variants.items():
                row = score(system.read(seen, variant.text), variant)
                row.update(
                    instruction_id=instruction.meta.get("instruction_id"),
                    text=variant.text,
                    two_names=sum(n == "name" for *_, n, _ in annotated_roles(variant)) == 2,
                    destination_first=destination_first(variant),
                )
                rows[group].append(row)
            bar.advance(task)
    evals = rows["eval_set"]
    result: dict[str, Any] = {
        "data": str(args.data),
        "checkpoint": portable_path(ckpt),
        "target": ">= 0.99 name role accuracy and roles right on the with-naming eval set",
        "eval_set": summarise(evals),
        "eval_set_two_names": summarise([r for r in evals if r["two_names"]]),
        "eval_set_destination_first": summarise([r for r in evals if r["destination_first"]]),
        "rewritten_destination_first_held_out": summarise(rows[HELD_OUT_DST_FIRST]),
        "rewritten_destination_first_training_templates": summarise(rows[TRAINING_DST_FIRST]),
        "wall_s": time.perf_counter() - wall0,
        "cpu_s": time.process_time() - cpu0,
        "failures": [
            r
            for group in rows.values()
            for r in group
            if not r["roles_right"] or any(n["predicted"] != n["role"] for n in r["names"])
        ],
    }
    path = write_result("roles", result)
    for group in (
        "eval_set",
        "eval_set_two_names",
        "eval_set_destination_first",
        "rewritten_destination_first_held_out",
        "rewritten_destination_first_training_templates",
    ):
        g = result[group]
        print(f"{group:48} names {Rate.from_dict(g['name_role_accuracy'])}; "
              f"phrase right {Rate.from_dict(g['name_role_accuracy_given_phrase'])}")
        print(
            f"{'':48} roles {Rate.from_dict(g['roles_right'])}; "
            f"text order {Rate.from_dict(g['roles_right_text_order'])}"
        )
    print(f"-> {path}")



if __name__ == "__main__":
    main()
