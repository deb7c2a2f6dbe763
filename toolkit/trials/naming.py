"""The naming trial (paper, Sec. III-B and IV-A).

A naming instruction and the naming scene (the object alone on the table,
as the user shows one object to the robot) -> I-MDETR on each of the views ->
when the class is `naming-object`, the `name` phrase of the instruction's own
view and each view's `object_to_be_named` proposal -> the memory stores the
name with those views (the paper saves 4).

What the system itself can tell is wrong stores nothing: a class other than
naming, no name phrase, or no box in the instruction's view. A name read
wrongly is stored under that wrong name (the system cannot know), so the
manipulation that uses the right name fails honestly. The judge then rules:
success = class right, the name phrase exactly the annotated name, and every
stored view's box with IoU > 0.5 against the object's visible box.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolkit.errors import MatcherError, PerceptionError, TrialError
from toolkit.evaluate.grounding import score_prediction
from toolkit.language.records import Instruction
from toolkit.sim.cameras import VIEW_NAMES
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import ViewTruth
from toolkit.sim.scene import SceneSpec, rebuild
from toolkit.trials.judge import first_failure, shows_object
from toolkit.trials.observe import Cameras, instruction_payload, record_look, truth_payload
from toolkit.trials.recorder import TrialRecorder
from toolkit.trials.records import TrialOutcome, TrialSpec
from toolkit.trials.system import Seen, System, perceive

if TYPE_CHECKING:
    from toolkit.matcher.matching import FewShotMatcher
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.model.records import Prediction, TypedPhrase

# The naming scene holds one object: index 0.
NAMED = 0


def naming_views(instruction_view: str, count: int) -> list[str]:
    """The instruction's own view first, then the others in camera order, `count` in all."""
    return [instruction_view, *(v for v in VIEW_NAMES if v != instruction_view)][:count]


def run_naming_trial(
    spec: TrialSpec,
    scene: SceneSpec,
    catalog: Catalog,
    system: System,
    recorder: TrialRecorder,
    *,
    views: int,
) -> TrialOutcome:
    """Run one naming trial in a world rebuilt from `scene` (its naming scene)."""
    instruction = spec.parsed
    matcher = system.matcher
    if matcher is None:
        raise TrialError(f"naming trial {spec.trial_id} needs a matcher with a memory")
    recorder.json("/trial/instruction", instruction_payload(spec))
    looked: list[tuple[Seen, ViewTruth, Prediction]] = []
    with Cameras(rebuild(scene, catalog), recorder.clock) as cameras:
        for view in naming_views(instruction.view, views):
            observation, truth = cameras.look(view)
            seen = perceive(observation)
            prediction = system.read(seen, instruction.text)
            record_look(recorder, seen, prediction)
            looked.append((seen, truth, prediction))
    recorder.json("/ground_truth", truth_payload(scene, instruction, [t for _, t, _ in looked]))
    return name_and_judge(spec, system, recorder, looked)


def name_and_judge(
    spec: TrialSpec, system: System, recorder: TrialRecorder, looked: list[tuple[Seen, ViewTruth, Prediction]]
) -> TrialOutcome:
    """The naming decision on views already read (the instruction's own view first), the memory's
    update, and the judge's verdict; a live trial and a replay of its recording both end here."""
    instruction = spec.parsed
    matcher = system.matcher
    if matcher is None:
        raise TrialError(f"naming trial {spec.trial_id} needs a matcher with a memory")
    primary = looked[0][2]
    name = _best(primary, "name")
    stored: list[tuple[str, bool]] = []
    if (
        primary.instruction_class == "naming-object"
        and name is not None
        and _box_proposal(primary) is not None
    ):
        _forget_earlier_attempt(matcher.memory, name.text, spec.trial_id)
        for seen, truth, prediction in looked:
            stored_ok = _memorise(matcher, recorder, spec, seen, prediction, name.text, truth)
            if stored_ok is not None:
                stored.append((seen.observation.view, stored_ok))
    return _verdict(instruction, primary, name, stored, looked[0][1])


def _best(prediction: Prediction, entity_type: str) -> TypedPhrase | None:
    return max(
        (p for p in prediction.phrases if p.entity_type == entity_type), key=lambda p: p.score, default=None
    )


def _box_proposal(prediction: Prediction) -> int | None:
    phrase = _best(prediction, "object_to_be_named")
    return None if phrase is None else phrase.proposal_index


def _memorise(
    matcher: FewShotMatcher,
    recorder: TrialRecorder,
    spec: TrialSpec,
    seen: Seen,
    prediction: Prediction,
    name: str,
    truth: ViewTruth,
) -> bool | None:
    """Store this view's object_to_be_named proposal under `name`; the judge's verdict on it, or
    None when the view gave no box (nothing stored)."""
    view = seen.observation.view
    index = _box_proposal(prediction)
    if index is None:
        recorder.json(
            "/memory/events",
            {"event": "skip", "name": name, "view": view, "why": "no object_to_be_named box in this view"},
        )
        return None
    proposal = seen.proposals[index]
    obs = seen.observation
    try:
        stored = matcher.memorise(
            name,
            obs.rgb,
            obs.depth_m,
            proposal.box_xyxy,
            intrinsics=obs.intrinsics,
            mask=proposal.mask,
            captured_ns=obs.time_ns,
            metadata={"trial_id": spec.trial_id, "view": view},
        )
    except MatcherError:
        raise  # the memory itself failed: not this view's fault
    except PerceptionError as exc:  # a crop with no depth: this view cannot be stored
        recorder.json("/memory/events", {"event": "skip", "name": name, "view": view, "why": str(exc)})
        return None
    recorder.json(
        "/memory/events",
        {
            "event": "memorise",
            "name": name,
            "view": view,
            "view_id": stored.view_id,
            "proposal_index": index,
            "box_xyxy": list(proposal.box_xyxy),
        },
    )
    return shows_object(truth, proposal.box_xyxy, NAMED)


def _forget_earlier_attempt(memory: ObjectMemory, name: str, trial_id: str) -> None:
    """A trial interrupted while memorising left some views: drop them before running it again."""
    if name not in memory:
        return
    owners = {view.metadata.get("trial_id") for view in memory.views(name)}
    if owners == {trial_id}:
        memory.forget(name)


def _verdict(
    instruction: Instruction,
    primary: Prediction,
    name: TypedPhrase | None,
    stored: list[tuple[str, bool]],
    primary_truth: ViewTruth,
) -> TrialOutcome:
    grounding = score_prediction(primary, instruction, primary_truth)
    class_ok = primary.instruction_class == instruction.instruction_class
    name_ok = name is not None and name.text == instruction.name
    boxes_ok = bool(stored) and all(ok for _, ok in stored)
    reason = first_failure(
        [
            ("wrong class", class_ok),
            ("no name", name is not None),
            ("wrong name", name_ok),
            ("no box", bool(stored)),
            ("wrong object", boxes_ok),
        ]
    )
    details = {
        "name": None if name is None else name.text,
        "annotated_name": instruction.name,
        "stored_views": [{"view": v, "shows_object": ok} for v, ok in stored],
    }
    return TrialOutcome(
        success=reason == "",
        reason=reason,
        predicted_class=primary.instruction_class,
        class_ok=class_ok,
        phrases_ok=grounding.phrases_ok,
        boxes_ok=boxes_ok,
        details=details,
    )
