"""The oracle ladder: the same instructions with perception replaced stage by stage, SR per rung.

Each pick-and-place instruction of the chosen table scenes runs once per rung,
in both conditions, in its own view, each time in a world rebuilt from its
scene spec:

0. ``ground_truth``: the intended src and dst (the annotation), their true
   boxes, the skills grasping from the simulator's instance mask: the
   physical ceiling.
1. ``imdetr_phrases``: I-MDETR's class and phrases (roles by `assign_roles`,
   names by the role head), each chosen phrase given the true box of the
   annotated object its characters overlap.
2. ``imdetr_boxes``: as 1, but a typed phrase (src/dst) takes the RGB-D
   proposal I-MDETR's box came from; a name still its true box.
3. ``matcher``: the system's own plan (`System.plan`: a name is the
   matcher's most matched proposal after this scene's naming trials), the
   skills still grasping from the simulator's mask.
4. ``full``: the trial itself (`run_manipulation_trial`): the skills see
   RGB-D proposals only.

Rungs 0-3 read the simulator's truth on purpose, as oracles (the annotation,
the true boxes and the instance mask), and say so: the system under test
never does (`toolkit.trials.judge` is the only reader in a trial). A failed
grasp is retried after looking again through the same rung. Without naming
rung 3 is rung 2 (no names), so it is not run again. The naming rule (a
manipulation with names needs its names' naming trials to have succeeded)
applies where the matcher is used (rungs 3 and 4). Each rung's SR is a
Wilson-interval rate per condition.

    nice -n 10 python -m bench.bench_oracle_ladder --data out/ceiling/eval_seed301 --scenes 2
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.errors import NametkError, RobotError
from toolkit.evaluate.statistics import Rate
from toolkit.progress import progress_bar

if TYPE_CHECKING:
    from toolkit.language.records import Instruction
    from toolkit.model.records import Prediction, TypedPhrase
    from toolkit.sim.pickplace import Perceived, PickPlaceOutcome
    from toolkit.sim.render import ViewTruth
    from toolkit.trials.records import SceneTask, TrialSpec
    from toolkit.trials.system import Plan, Seen, System, Target

RUNGS = ("ground_truth", "imdetr_phrases", "imdetr_boxes", "matcher", "full")


# --- the oracle rungs (0-3): targets from the truth where the rung says so ------------------------


def annotated_object(instruction: Instruction, phrase: TypedPhrase) -> int | None:
    """Oracle: the object of the annotated phrase whose characters the predicted phrase overlaps most."""
    best, best_overlap = None, 0
    for span in instruction.spans:
        overlap = min(span.end, phrase.end) - max(span.start, phrase.start)
        if overlap > best_overlap and span.object_index is not None:
            best, best_overlap = span.object_index, overlap
    return best


def true_target(role: str, phrase: TypedPhrase | None, index: int | None, truth: ViewTruth) -> Target:
    """Oracle: the true box of object `index` in this view (None when it is not seen)."""
    from toolkit.trials.system import Target

    seen = None if index is None else truth.box_of(index)
    return Target(role, phrase, "oracle", None, None if seen is None else seen.box_xyxy)


def oracle_plan(rung: str, system: System, seen: Seen, truth: ViewTruth, instruction: Instruction) -> Plan:
    """The plan of rung 0-3 (see the module docstring); reads the truth as that rung's oracle."""
    from toolkit.trials.system import Plan, Target, assign_roles

    if rung == "matcher":
        return system.plan(seen, instruction.text)
    wanted = {"src": instruction.src_index, "dst": instruction.dst_index}
    if rung == "ground_truth":
        targets = {role: true_target(role, None, wanted[role], truth) for role in wanted}
        return Plan(_no_prediction(), targets["src"], targets["dst"], problem=_problem(targets))
    prediction = system.read(seen, instruction.text)
    if prediction.instruction_class != "pick-and-place":
        return Plan(prediction, None, None, problem=f"read as {prediction.instruction_class}")
    chosen: dict[str, Target] = {}
    for role, phrase in assign_roles(prediction.phrases).items():
        if phrase is None:
            chosen[role] = Target(role, None, "oracle", None, None)
        elif rung == "imdetr_boxes" and phrase.entity_type != "name" and phrase.proposal_index is not None:
            index = phrase.proposal_index
            chosen[role] = Target(role, phrase, "imdetr", index, seen.proposals[index].box_xyxy)
        else:
            chosen[role] = true_target(role, phrase, annotated_object(instruction, phrase), truth)
    return Plan(prediction, chosen["src"], chosen["dst"], problem=_problem(chosen))


def _problem(targets: dict[str, Target]) -> str:
    return "; ".join(f"no {role} box" for role, t in targets.items() if t.box_xyxy is None)


def _no_prediction() -> Prediction:
    import numpy as np

    from toolkit.model.records import Prediction

    return Prediction(
        "pick-and-place", {"pick-and-place": 1.0}, (), np.zeros((0, 4), np.float32), np.zeros(0)
    )


def _judged_index(
    target: Target | None, seen: Seen, truth: ViewTruth, instruction: Instruction
) -> int | None:
    """Which object a target is: the oracle's own object, or the one a chosen proposal covers."""
    from toolkit.trials.judge import covered_object

    if target is None:
        return None
    if target.source == "oracle":
        if target.phrase is None:
            return instruction.src_index if target.role == "src" else instruction.dst_index
        return annotated_object(instruction, target.phrase)
    if target.proposal_index is None:
        return None
    return covered_object(truth, seen.proposals[target.proposal_index].mask)


def run_oracle_rung(
    rung: str, spec: TrialSpec, scene: Any, catalog: Any, system: System, naming_ok: bool | None
) -> dict[str, Any]:
    """One instruction at rung 0-3: plan, act with the simulator's mask as the label image, judge."""
    from toolkit.sim.pickplace import EpisodeConfig, Perceived, run_pick_place
    from toolkit.sim.scene import rebuild
    from toolkit.trials.clock import TrialClock
    from toolkit.trials.manipulation import acts
    from toolkit.trials.observe import Cameras
    from toolkit.trials.system import perceive

    instruction = spec.parsed
    world = rebuild(scene, catalog)
    with Cameras(world, TrialClock()) as cameras:

        def look() -> tuple[Seen, ViewTruth, Plan]:
            observation, truth = cameras.look(instruction.view)
            seen = perceive(observation)
            return seen, truth, oracle_plan(rung, system, seen, truth, instruction)

        def perceived(seen: Seen, truth: ViewTruth, plan: Plan) -> Perceived:
            assert plan.src is not None and plan.dst is not None
            assert plan.src.box_xyxy is not None and plan.dst.box_xyxy is not None
            # The oracle segmentation: the skills grasp the simulator's instance under the box.
            return Perceived(seen.observation, truth.instance_mask, plan.src.box_xyxy, plan.dst.box_xyxy)

        seen, truth, plan = look()
        judged = {
            r: _judged_index(t, seen, truth, instruction) for r, t in (("src", plan.src), ("dst", plan.dst))
        }
        episode = None
        if acts(plan, instruction):

            def look_again() -> Perceived:
                again, again_truth, replan = look()
                if replan.problem:
                    raise RobotError(f"looking again: {replan.problem}")
                return perceived(again, again_truth, replan)

            assert instruction.src_index is not None and instruction.dst_index is not None
            episode = run_pick_place(
                world,
                perceived(seen, truth, plan),
                src_index=instruction.src_index,
                dst_index=instruction.dst_index,
                config=EpisodeConfig(),
                reperceive=look_again,
            )
    return _verdict(rung, plan, judged, instruction, episode, naming_ok)


def _verdict(
    rung: str,
    plan: Plan,
    judged: dict[str, int | None],
    instruction: Instruction,
    episode: PickPlaceOutcome | None,
    naming_ok: bool | None,
) -> dict[str, Any]:
    """Success (physics, and the naming rule where it applies) and the first failure in pipeline order."""
    from toolkit.trials.judge import first_failure

    physical = None if episode is None else episode.success
    wanted = {"src": instruction.src_index, "dst": instruction.dst_index}
    targets = {"src": plan.src, "dst": plan.dst}
    chose_right = {r: judged[r] == wanted[r] for r in wanted}
    by = {r: "" if t is None else t.source for r, t in targets.items()}
    reason = first_failure(
        [
            ("wrong class", plan.prediction.instruction_class == "pick-and-place"),
            (
                "wrong phrases",
                all(
                    t is not None and (t.phrase is not None or rung == "ground_truth")
                    for t in targets.values()
                ),
            ),
            ("wrong box", all(chose_right[r] for r in wanted if by[r] != "matcher")),
            ("naming failed earlier", naming_ok),
            ("wrong match", all(chose_right[r] for r in wanted if by[r] == "matcher")),
            ("grasp failed", None if episode is None else episode.stage != "pick" or episode.success),
            ("place failed", physical),
        ]
    )
    success = bool(physical) and naming_ok is not False
    return {
        "success": success,
        "reason": "" if success else reason or plan.problem or "did not act",
        "physical_success": physical,
    }


# --- one table scene: naming trials first (with naming), then every rung of every instruction ------


def run_ladder_scene(task: SceneTask) -> list[dict[str, Any]]:
    """All rungs of a scene's manipulation trials under the task's condition (worker side)."""
    from toolkit.dataset.layout import SCENE_SPEC
    from toolkit.matcher.checkpoint import load_embedder
    from toolkit.matcher.matching import FewShotMatcher
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.model.checkpoint import load_checkpoint
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.pickplace import EpisodeConfig
    from toolkit.sim.scene import SceneSpec
    from toolkit.trials.clock import TrialClock
    from toolkit.trials.manipulation import naming_dependency, run_manipulation_trial
    from toolkit.trials.naming import run_naming_trial
    from toolkit.trials.pipeline import Recording
    from toolkit.trials.recorder import TrialRecorder
    from toolkit.trials.system import System

    catalog = default_catalog()
    imdetr = load_checkpoint()
    rows: list[dict[str, Any]] = []
    named: dict[int, bool] = {}

    def recorder() -> TrialRecorder:
        return TrialRecorder(
            None, metadata={}, attachments=[], settings=Recording(enabled=False), clock=TrialClock()
        )

    with tempfile.TemporaryDirectory() as tmp, ObjectMemory(Path(tmp) / "memory.sqlite") as memory:
        with_naming = task.condition == "with_naming"
        system = System(imdetr, FewShotMatcher(load_embedder(), memory) if with_naming else None)
        for spec in task.trials:
            scene = SceneSpec.load(Path(spec.scene_dir) / SCENE_SPEC)
            if spec.kind == "naming":
                with recorder() as rec:
                    outcome = run_naming_trial(
                        spec, scene, catalog, system, rec, views=task.pipeline.naming.views
                    )
                named[int(spec.shows_index or 0)] = outcome.success
                continue
            if spec.parsed.instruction_class != "pick-and-place":
                continue
            naming_ok = naming_dependency(spec, named)
            for rung in RUNGS:
                if rung == "matcher" and not with_naming:
                    continue  # no names: the same as imdetr_boxes
                t0 = time.perf_counter()
                try:
                    if rung == "full":
                        with recorder() as rec:
                            trial = run_manipulation_trial(
                                spec,
                                scene,
                                catalog,
                                system,
                                rec,
                                naming_ok=naming_ok,
                                episode=EpisodeConfig(),
                            )
                        verdict = {
                            "success": trial.success,
                            "reason": trial.reason,
                            "physical_success": trial.physical_success,
                        }
                    else:
                        uses_matcher = rung == "matcher"
                        verdict = run_oracle_rung(
                            rung, spec, scene, catalog, system, naming_ok if uses_matcher else None
                        )
                except NametkError as exc:
                    verdict = {
                        "success": False,
                        "reason": "error",
                        "physical_success": None,
                        "error": str(exc),
                    }
                rows.append(
                    {
                        "rung": rung,
                        "condition": task.condition,
                        "trial_id": spec.trial_id,
                        "pair_id": spec.pair_id,
                        "scene_id": spec.scene_id,
                        "text": spec.instruction["text"],
                        "ambiguity": spec.ambiguity,
                        "placement": spec.placement,
                        "wall_s": round(time.perf_counter() - t0, 2),
                        **verdict,
                    }
                )
    return rows


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """SR per condition and rung (rung 3 without naming is rung 2), overall and on ambiguous ones."""
    out: dict[str, Any] = {}
    for condition in ("without_naming", "with_naming"):
        mine = [r for r in rows if r["condition"] == condition]
        per_rung: dict[str, Any] = {}
        for rung in RUNGS:
            source = "imdetr_boxes" if rung == "matcher" and condition == "without_naming" else rung
            these = [r for r in mine if r["rung"] == source]
            per_rung[rung] = {
                "all": Rate.of(r["success"] for r in these).to_dict(),
                "ambiguous": Rate.of(
                    r["success"] for r in these if r["ambiguity"] != "unambiguous"
                ).to_dict(),
                "fitting_destinations": Rate.of(
                    r["success"] for r in these if r["placement"] != "awkward"
                ).to_dict(),
                "failures": _counts(r["reason"] for r in these if not r["success"]),
            }
        out[condition] = per_rung
    return out


def _counts(reasons: Any) -> dict[str, int]:
    table: dict[str, int] = {}
    for reason in reasons:
        table[reason] = table.get(reason, 0) + 1
    return dict(sorted(table.items(), key=lambda kv: -kv[1]))


def plan(data: Path, scenes: int, per_scene: int) -> list[SceneTask]:
    """The scene tasks `nametk run` would plan for the first `scenes` table scenes, both conditions."""
    from toolkit.dataset.reader import open_dataset
    from toolkit.trials.pipeline import parse_pipeline
    from toolkit.trials.run import checkpoint_dirs, plan_tasks, provenance

    text = (
        f'[eval_set]\npath = "{data}"\nscene_limit = {scenes}\nper_scene_limit = {per_scene}\n'
        "[recording]\nenabled = false\n"
    )
    pipeline = parse_pipeline(text, source="oracle ladder")
    prov = provenance(pipeline, checkpoint_dirs(pipeline))
    return plan_tasks(open_dataset(data), pipeline, Path(tempfile.gettempdir()), "oracle-ladder", prov)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="an eval set (nametk data eval-set)")
    parser.add_argument("--scenes", type=int, default=2, help="first N table scenes")
    parser.add_argument("--per-scene", type=int, default=0, help="first N instructions per scene (0: all)")
    parser.add_argument("--workers", type=int, default=2, help="scene tasks in parallel")
    parser.add_argument("--name", default="oracle_ladder", help="result file name under bench/results/")
    args = parser.parse_args()
    from toolkit.executor import make_executor

    tasks = plan(args.data, args.scenes, args.per_scene)
    rows: list[dict[str, Any]] = []
    wall0 = time.perf_counter()
    with progress_bar() as bar, make_executor(args.workers) as executor:
        task = bar.add_task("ladder scene tasks", total=len(tasks))
        for found in executor.map_unordered(run_ladder_scene, tasks):
            rows.extend(found)
            bar.advance(task)
    rows.sort(key=lambda r: (r["condition"], r["trial_id"], RUNGS.index(r["rung"])))
    result = {
        "data": str(args.data),
        "scenes": args.scenes,
        "per_scene": args.per_scene,
        "rungs": list(RUNGS),
        "wall_s": time.perf_counter() - wall0,
        "oracles": "rungs 0-3 read the simulator's truth on purpose (annotation, true boxes, instance mask)",
        "sr": summarise(rows),
        "trials": rows,
    }
    path = write_result(args.name, result, "gymnasium-robotics")
    for condition, per_rung in result["sr"].items():
        print(condition)
        for rung, rates in per_rung.items():
            all_rate = Rate.from_dict(rates["all"])
            print(f"  {RUNGS.index(rung)} {rung:16} {all_rate}  failures {rates['failures']}")
    print(f"-> {path}")



if __name__ == "__main__":
    main()
