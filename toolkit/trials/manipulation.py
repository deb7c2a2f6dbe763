"""The manipulation trial (paper, Sec. III-C).

A pick-and-place instruction and the RGB-D of its scene, in the view it was
written for -> I-MDETR -> the src and dst targets (`System.plan`: a name goes
to the few-shot matcher) -> `run_pick_place` grasping the chosen proposals'
masks; a failed grasp is retried after looking again through the same
perception (a new observation, proposals, I-MDETR and the matcher), never
the simulator's boxes -> success by physics.

An instruction read as anything but pick-and-place moves nothing; for a
not-supported instruction that is the success. With naming, the verdict also
needs the naming trials of the instruction's names to have succeeded (the
paper's rule); the robot still acts, since it cannot know, and the physics
is recorded apart (`physical_success`).

The reason of a failure is the first in pipeline order: wrong class, wrong
phrases (a role without a phrase), wrong box (I-MDETR's target is another
object, or has no box), naming failed earlier, wrong match (the matcher's
target is another object, or it found none), grasp failed, place failed. A
failed naming comes before the match it spoils: a name that was never
stored, or stored with the wrong object, cannot be matched right.
"""

from __future__ import annotations

from typing import Any

from toolkit.errors import RobotError
from toolkit.evaluate.grounding import score_prediction
from toolkit.language.records import Instruction
from toolkit.sim.catalog import Catalog
from toolkit.sim.pickplace import EpisodeConfig, Perceived, PickPlaceOutcome, run_pick_place
from toolkit.sim.render import ViewTruth
from toolkit.sim.scene import SceneSpec, rebuild
from toolkit.trials.judge import covered_object, first_failure, shows_object
from toolkit.trials.observe import Cameras, instruction_payload, record_look, target_payload, truth_payload
from toolkit.trials.recorder import TrialRecorder
from toolkit.trials.records import TrialOutcome, TrialSpec
from toolkit.trials.system import Plan, Seen, System, Target, perceive


def run_manipulation_trial(
    spec: TrialSpec,
    scene: SceneSpec,
    catalog: Catalog,
    system: System,
    recorder: TrialRecorder,
    *,
    naming_ok: bool | None,
    episode: EpisodeConfig,
) -> TrialOutcome:
    """Run one manipulation trial in a world rebuilt from `scene`; `naming_ok`: the naming trials of the
    instruction's names all succeeded (None without naming)."""
    instruction = spec.parsed
    world = rebuild(scene, catalog)
    recorder.json("/trial/instruction", instruction_payload(spec))
    truths: list[ViewTruth] = []
    attempts = [0]
    with Cameras(world, recorder.clock) as cameras:

        def look() -> tuple[Seen, Plan]:
            observation, truth = cameras.look(instruction.view)
            truths.append(truth)
            seen = perceive(observation)
            plan = system.plan(seen, instruction.text)
            attempts[0] += 1
            record_look(recorder, seen, plan, attempt=attempts[0])
            return seen, plan

        seen, plan = look()
        judged = {
            role: _judged(target, seen, truths[0]) for role, target in (("src", plan.src), ("dst", plan.dst))
        }
        episode_outcome = None
        if acts(plan, instruction):

            def look_again() -> Perceived:
                again, replan = look()
                if replan.problem:
                    raise RobotError(f"looking again: {replan.problem}")
                return _perceived(again, replan)

            hook, film = recorder.execution_hook(world, instruction.view)
            try:
                episode_outcome = run_pick_place(
                    world,
                    _perceived(seen, plan),
                    src_index=_index(instruction.src_index),
                    dst_index=_index(instruction.dst_index),
                    config=episode,
                    hook=hook,
                    reperceive=look_again,
                )
            finally:
                if film is not None:
                    film.close()
    recorder.json("/ground_truth", truth_payload(scene, instruction, truths))
    return judge_manipulation(instruction, plan, judged, truths[0], episode_outcome, naming_ok)


def naming_dependency(spec: TrialSpec, named: dict[int, bool]) -> bool | None:
    """With naming, whether the naming trials of every object the instruction names succeeded (the
    paper's rule; a name whose naming never ran counts as failed); None without naming."""
    if spec.condition != "with_naming":
        return None
    names = {s.object_index for s in spec.parsed.spans if s.entity_type == "name"}
    return all(named.get(i, False) for i in names if i is not None)


def acts(plan: Plan, instruction: Instruction) -> bool:
    """The robot moves: the plan is a complete pick-and-place (and the judge knows the pair to check)."""
    return (
        plan.prediction.instruction_class == "pick-and-place"
        and not plan.problem
        and instruction.src_index is not None
        and instruction.dst_index is not None
    )


def _index(value: int | None) -> int:
    assert value is not None  # `acts` checked it
    return value


def _perceived(seen: Seen, plan: Plan) -> Perceived:
    assert plan.src is not None and plan.dst is not None
    assert plan.src.box_xyxy is not None and plan.dst.box_xyxy is not None
    return Perceived(seen.observation, seen.labels(), plan.src.box_xyxy, plan.dst.box_xyxy)


def _judged(target: Target | None, seen: Seen, truth: ViewTruth) -> dict[str, Any] | None:
    covered = None
    if target is not None and target.proposal_index is not None:
        covered = covered_object(truth, seen.proposals[target.proposal_index].mask)
    return target_payload(target, covered)


def judge_manipulation(
    instruction: Instruction,
    plan: Plan,
    judged: dict[str, dict[str, Any] | None],
    truth: ViewTruth,
    episode: PickPlaceOutcome | None,
    naming_ok: bool | None,
) -> TrialOutcome:
    """The verdict of a manipulation: `judged` holds each role's target with the object the judge
    found under it (`judged_object_index`), `episode` what physics made of it (None: the robot did
    not move)."""
    predicted = plan.prediction.instruction_class
    grounding = score_prediction(plan.prediction, instruction, truth)
    class_ok = predicted == instruction.instruction_class
    details: dict[str, Any] = {
        "plan_problem": plan.problem,
        "targets": judged,
        "episode": None if episode is None else episode.to_dict(),
        # I-MDETR's own BR (its box even for a name), as the model benchmarks count it.
        "imdetr_boxes_ok": grounding.boxes_ok,
    }
    common: dict[str, Any] = {
        "predicted_class": predicted,
        "class_ok": class_ok,
        "phrases_ok": grounding.phrases_ok,
        "boxes_ok": _system_boxes_ok(instruction, plan, truth),
        "details": details,
    }
    if instruction.instruction_class != "pick-and-place":
        return TrialOutcome(success=class_ok, reason="" if class_ok else "wrong class", **common)
    wanted = {"src": instruction.src_index, "dst": instruction.dst_index}
    target_ok = {
        role: None if t is None else t["judged_object_index"] == wanted[role] for role, t in judged.items()
    }
    from_matcher = {role: t is not None and t["source"] == "matcher" for role, t in judged.items()}
    phrases_found = all(t is not None and t["phrase"] is not None for t in judged.values())
    box_ok = all(ok is not False for role, ok in target_ok.items() if not from_matcher[role])
    match_ok = all(ok is not False for role, ok in target_ok.items() if from_matcher[role])
    physical = None if episode is None else episode.success
    # Physics judges the pair itself; the checks below only say where a failure came from.
    reason = (
        ""
        if physical and naming_ok is not False
        else first_failure(
            [
                ("wrong class", class_ok),
                ("wrong phrases", phrases_found),
                ("wrong box", box_ok and _chosen(plan, from_matcher, matcher=False)),
                ("naming failed earlier", naming_ok),
                ("wrong match", match_ok and _chosen(plan, from_matcher, matcher=True)),
                ("grasp failed", None if episode is None else episode.stage != "pick" or episode.success),
                ("place failed", physical),
            ]
        )
    )
    return TrialOutcome(
        success=reason == "",
        reason=reason,
        executed=episode is not None,
        physical_success=physical,
        naming_ok=naming_ok,
        **common,
    )


def _system_boxes_ok(instruction: Instruction, plan: Plan, truth: ViewTruth) -> bool | None:
    """BR of the system, as the paper counts it: each role's box, I-MDETR's own for a typed phrase
    and the matcher's proposal for a name, has IoU > 0.5 with the intended object's visible box (None
    for an instruction without targets)."""
    if instruction.instruction_class != "pick-and-place":
        return None
    wanted = {"src": instruction.src_index, "dst": instruction.dst_index}
    for role, target in (("src", plan.src), ("dst", plan.dst)):
        index = wanted[role]
        if target is None or index is None:
            return False
        box = target.box_xyxy if target.source == "matcher" else (target.phrase and target.phrase.box_xyxy)
        if not box or not shows_object(truth, box, index):
            return False
    return True


def _chosen(plan: Plan, from_matcher: dict[str, bool], *, matcher: bool) -> bool:
    """Every target of that source has a proposal (a phrase without a box or a name not found fails)."""
    targets = [
        t
        for role, t in (("src", plan.src), ("dst", plan.dst))
        if t is not None and from_matcher[role] == matcher
    ]
    return all(t.proposal_index is not None for t in targets)
