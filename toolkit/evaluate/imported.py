"""Replaying an imported trial (a real robot's, from a ROS 2 bag): judged by a person's label, no simulator.

An imported trial has observations and no truth (`toolkit.ros2`). Without an annotation it is not
scorable (every metric and SR unknown). With one (`nametk annotate pull`), its spec is the trial's
metadata plus the label (`toolkit.annotate.labels.annotated` without simulator boxes: each drawn
target box is an object of its own), and it is replayed through the models being scored, as a
simulated trial is:

- ICR, PR and BR come from the label: its class, its phrases, its target boxes.
- A naming trial is judged by the label alone (no physics is involved). With naming, its success
  is remembered under the annotated name: the pick-and-place trials of its episode that use the
  name need it (the paper's rule). Real scenes have no object index linking the naming scene to
  the table, so the name is the link. A naming trial nobody annotated still fills the memory
  before an annotated pick-and-place of its episode is replayed (the system's part needs no
  truth), but the success of a name it may have given is unknown, and so is the success of a
  trial that needs it (a failure stays known: naming only adds one).
- A pick-and-place whose replay does not act (another class, a role without a phrase, a name it
  cannot find) is judged as a live trial would be: no physics is needed.
- One that acts has SR from the annotated outcome where the replayed choice of objects did not
  change, else unknown; there is no re-simulation. An imported trial records no choice of the
  system's, so "unchanged" is read from the label: the outcomes "success", "grasp failed" and
  "place failed" say that the robot acted on the intended objects, which the annotated target
  boxes mark, and the replayed choice is unchanged when each role's chosen proposal has IoU > 0.5
  with that role's annotated box (the best it overlaps). The other outcomes (the robot did not
  act, or acted on objects the label does not mark), no outcome, or a choice elsewhere: unknown.

The annotated outcome is also the row's recorded verdict (`recorded_success`, `recorded_reason`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.annotate.schema import SUCCESS, ReviewLabel
from toolkit.errors import AnnotationError

if TYPE_CHECKING:
    from toolkit.annotate.labels import TrialAnnotation
    from toolkit.evaluate.replay import ReplayConfig
    from toolkit.recording.reader import TrialLog
    from toolkit.sim.render import ViewTruth
    from toolkit.trials.records import TrialOutcome, TrialSpec
    from toolkit.trials.system import System

# The outcomes after which the robot had acted on the intended objects (pipeline order: the choices
# were right, the physics was not).
ACTED_ON_TARGETS = (SUCCESS, "grasp failed", "place failed")


@dataclass
class EpisodeNaming:
    """The naming trials of one episode replayed so far, for its pick-and-place trials (one per
    replay task): successes by annotated name, and the naming trials nobody annotated."""

    verdicts: dict[str, bool] = field(default_factory=dict)
    unjudged: int = 0
    pending: list[Path] = field(default_factory=list)  # unjudged, their system part not replayed yet


def replay_imported(
    trial: TrialLog,
    kind: str,
    path: Path,
    system: System,
    config: ReplayConfig,
    annotation: TrialAnnotation | None,
    episode: EpisodeNaming,
) -> dict[str, Any]:
    """The evaluation row of an imported trial (see the module docstring)."""
    from toolkit.evaluate.replay import _replay_naming, _unscorable_row, trial_row

    if annotation is None:
        if kind == "naming":
            episode.unjudged += 1
            episode.pending.append(path)  # its models run only if a later judged trial needs the memory
        return _unscorable_row(trial, kind, path)
    spec, truths = imported_spec(trial, annotation)
    _fill_memory(episode, system, config)  # in run order: the naming trials before this one
    if kind == "naming":
        outcome, boxes = _replay_naming(trial, spec, system, truths, config)
        if spec.parsed.name:
            episode.verdicts[spec.parsed.name] = outcome.success
        sr: bool | None = outcome.success
    else:
        outcome, sr = _replay_manipulation(trial, spec, system, truths, episode, annotation.label.outcome)
        targets = (outcome.details or {}).get("targets") or {}
        boxes = {role: t["box_xyxy"] for role, t in targets.items() if t is not None}
    marked = annotation.label.outcome
    row = trial_row(
        spec,
        outcome,
        sr,
        boxes,
        truths,
        recorded_success=None if marked is None else marked == SUCCESS,
        recorded_reason="not judged" if marked is None else ("" if marked == SUCCESS else marked),
        gt_source=annotation.gt_source,
        path=path,
    )
    # An imported trial's episode and pairing are its metadata's (its scene is the trial itself).
    return {**row, **{k: trial.metadata.get(k, "") for k in ("pair_id", "table_scene_id")}}


def imported_spec(trial: TrialLog, annotation: TrialAnnotation) -> tuple[TrialSpec, dict[str, ViewTruth]]:
    """The spec and the judge's boxes of an imported trial: its metadata, and the label for the rest."""
    from toolkit.annotate.labels import annotated
    from toolkit.trials.records import TrialSpec

    meta = trial.metadata
    label = annotation.label
    if label.instruction_class is None:
        raise AnnotationError(
            f"the annotation of {meta['trial_id']} by {annotation.annotator} marks no instruction class, "
            "and an imported trial has no other: mark it in Label Studio and pull again"
        )
    if meta["kind"] == "naming":
        label = _named_first(label)
    base = TrialSpec(
        trial_id=meta["trial_id"],
        kind=meta["kind"],
        condition=meta["condition"],
        instruction_id=meta["instruction_id"],
        scene_id=meta.get("scene_id", ""),
        scene_dir="",
        instruction={
            "text": meta["text"],
            "view": meta["view"],
            "scene_id": meta.get("scene_id", ""),
            "instruction_class": label.instruction_class,
            "ambiguity": "",  # not marked: the trial is in no ambiguity subset
            "spans": [],
        },
    )
    return annotated(base, {}, dataclasses.replace(annotation, label=label))


def _named_first(label: ReviewLabel) -> ReviewLabel:
    """The label with its object_to_be_named box first, so that it becomes object 0: the naming
    judge's object, as in a simulated naming scene (`toolkit.trials.naming.NAMED`)."""
    order = sorted(range(len(label.boxes)), key=lambda k: label.boxes[k].label != "object_to_be_named")
    moved = {old: new for new, old in enumerate(order)}
    spans = tuple(
        dataclasses.replace(s, box=None if s.box is None else moved[s.box]) for s in label.spans
    )
    return dataclasses.replace(label, boxes=tuple(label.boxes[k] for k in order), spans=spans)


def _fill_memory(episode: EpisodeNaming, system: System, config: ReplayConfig) -> None:
    """The system's part of the episode's naming trials nobody annotated: it reads each instruction
    and memorises what it read, as it did live. With no truth to judge by, the verdict is dropped."""
    from toolkit.evaluate.replay import _replay_naming
    from toolkit.recording.reader import open_trial
    from toolkit.sim.render import ViewTruth
    from toolkit.trials.records import TrialSpec

    if system.matcher is None:
        episode.pending.clear()
        return
    while episode.pending:
        trial = open_trial(episode.pending.pop(0))
        meta = trial.metadata
        instruction = {"text": meta["text"], "view": meta["view"], "instruction_class": "", "spans": []}
        ids = (meta["trial_id"], "naming", meta["condition"], meta["instruction_id"])
        spec = TrialSpec(*ids, scene_id="", scene_dir="", instruction=instruction)
        nothing = {v: ViewTruth(v, np.zeros((0, 0), np.uint8), ()) for v in trial.observations()}
        _replay_naming(trial, spec, system, nothing, config)


def _naming(spec: TrialSpec, episode: EpisodeNaming) -> tuple[bool | None, bool]:
    """What the judge takes as naming_ok (None without naming), and whether it is known."""
    if spec.condition != "with_naming":
        return None, True
    instruction = spec.parsed
    names = [s.text_in(instruction.text) for s in instruction.spans if s.entity_type == "name"]
    found = [episode.verdicts.get(name) for name in names]
    if all(f is True for f in found):
        return True, True
    if any(f is False for f in found) or not episode.unjudged:
        return False, True  # a name whose naming failed, or never ran
    return True, False  # a name that only a naming trial nobody annotated may have given


def _replay_manipulation(
    trial: TrialLog,
    spec: TrialSpec,
    system: System,
    truths: dict[str, ViewTruth],
    episode: EpisodeNaming,
    marked: str | None,
) -> tuple[TrialOutcome, bool | None]:
    from toolkit.evaluate.replay import _covered_by_box
    from toolkit.trials.manipulation import acts, judge_manipulation
    from toolkit.trials.observe import target_payload
    from toolkit.trials.system import perceive

    instruction = spec.parsed
    naming_ok, naming_known = _naming(spec, episode)
    truth = truths[instruction.view]
    seen = perceive(trial.observations()[instruction.view])
    plan = system.plan(seen, instruction.text)
    targets = {"src": plan.src, "dst": plan.dst}
    covered = {role: _covered_by_box(t, seen, truth) for role, t in targets.items()}
    judged = {role: target_payload(t, covered[role]) for role, t in targets.items()}
    outcome = judge_manipulation(instruction, plan, judged, truth, None, naming_ok)
    sr: bool | None = outcome.success
    if acts(plan, instruction):
        wanted = {"src": instruction.src_index, "dst": instruction.dst_index}
        if marked in ACTED_ON_TARGETS and covered == wanted:
            outcome = _with_marked_outcome(outcome, marked)
            sr = outcome.success
        else:
            sr = None
    if not naming_known:
        # Naming can only turn a success into a failure: a failure stays known, a success does not.
        outcome = dataclasses.replace(outcome, naming_ok=None)
        sr = None if sr else sr
    return outcome, sr


def _with_marked_outcome(judged: TrialOutcome, marked: str) -> TrialOutcome:
    """The verdict of an unchanged choice: the judge's checks before the robot moved (by the label),
    then what the person saw the robot do, in the same pipeline order."""
    reason = judged.reason or ("" if marked == SUCCESS else marked)
    return dataclasses.replace(
        judged,
        success=reason == "",
        reason=reason,
        executed=True,
        physical_success=marked == SUCCESS,
        details={**(judged.details or {}), "annotated_outcome": marked},
    )
