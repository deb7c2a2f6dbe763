"""Replaying recorded trials through I-MDETR and the matcher: a model scored on the trials as recorded.

The recordings, not the simulator, are the input: each trial's observation
(RGB-D at whole millimetres, its calibration and exact pose) goes through
the same system code a live trial runs (`toolkit.trials.system`), under
the checkpoints being scored. With naming, a table scene's naming trials are
replayed first and fill a fresh memory; its manipulation trials then use it.
The trials of a task share the work done on each distinct observation
(`toolkit.evaluate.reuse`: proposals, image features, candidate embeddings),
which changes no output.

SR of a replayed manipulation:
- the system does not act (another class, a role without a phrase, a name it
  cannot find): known, as in a live trial;
- it acts on the same proposals the recorded robot acted on: the recorded
  physical outcome stands (the proposals of an observation are deterministic);
- it acts on other proposals: unknown, reported as such and never guessed,
  unless `resim` re-executes the trial in MuJoCo from its recorded scene spec
  (the one place the evaluator uses the simulator).

A trial without `/ground_truth` (imported from a real robot's ROS 2 bag) is
scored from a person's annotation of it (`toolkit.evaluate.imported`); without
one it is not scorable: its row has every metric and SR unknown (None),
`gt_source` "none". The judge's truth comes from the trial's `/ground_truth` topic (the
simulator's boxes; `gt_source = "sim"` per trial), so boxes, not masks,
decide which object a new target covers (the paper's IoU > 0.5 against the
object's visible box).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.boxes import iou_xyxy
from toolkit.errors import NametkError
from toolkit.evaluate.grounding import IOU_THRESHOLD
from toolkit.sim.render import ObjectBox, ViewTruth

if TYPE_CHECKING:
    from toolkit.annotate.labels import TrialAnnotation
    from toolkit.evaluate.imported import EpisodeNaming
    from toolkit.evaluate.reuse import SharedLooks
    from toolkit.matcher.embedders import Embedder
    from toolkit.model.predict import IMDETR
    from toolkit.model.records import Prediction
    from toolkit.perception.observation import Observation
    from toolkit.recording.reader import TrialLog
    from toolkit.trials.records import TrialOutcome, TrialSpec
    from toolkit.trials.system import Seen, System, Target

log = logging.getLogger(__name__)

GT_SOURCE = "sim"


@dataclass(frozen=True)
class ReplayConfig:
    """What is scored: checkpoint folders, views memorised per name (None: every recorded view),
    the matcher's rule and scorer, the phrase grammar, the spatial-relation step
    (`toolkit.model.relations`), and whether unknown outcomes are re-simulated."""

    imdetr_dir: str
    matcher_dir: str
    views: int | None = None
    match_rule: str = "most_matched"
    match_scorer: str = "svm"
    phrase_grammar: bool = True
    spatial_relations: bool = True
    resim: bool = False
    # A review folder of `nametk annotate pull` ("": none): its labels judge the trials it covers.
    annotations_dir: str = ""

    def models(self) -> tuple[IMDETR, Embedder]:
        """The predictor and the matcher's embedder this config scores with, loaded once per process
        (`toolkit.trials.run._models`, keyed by every setting that changes the predictor)."""
        from toolkit.trials.run import _models

        return _models(self.imdetr_dir, self.matcher_dir, self.phrase_grammar, self.spatial_relations)


@dataclass(frozen=True)
class ReplayTask:
    """One table scene under one condition: its recordings in run order (naming first)."""

    run_dir: str
    table_scene_id: str
    condition: str
    files: tuple[tuple[str, str, str], ...]  # (trial_id, kind, file relative to run_dir)
    config: ReplayConfig

    @property
    def name(self) -> str:
        return f"replay of scene {self.table_scene_id} ({self.condition}, {len(self.files)} trials)"


def replay_task(task: ReplayTask) -> list[dict[str, Any]]:
    """Replay a scene's trials in order (worker side): one row per trial, errors per file."""
    from toolkit.annotate.labels import load_annotations
    from toolkit.evaluate.imported import EpisodeNaming
    from toolkit.evaluate.reuse import SharedEmbeddings, SharedLooks
    from toolkit.matcher.matching import FewShotMatcher, MatchConfig
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.trials.system import System

    imdetr, embedder = task.config.models()
    folder = task.config.annotations_dir
    annotations = load_annotations(Path(task.run_dir), Path(folder)) if folder else {}
    with ObjectMemory(":memory:") as memory:
        shared = SharedEmbeddings(embedder)  # a view's candidate crops embedded once (reuse.py)
        scoring = MatchConfig(scorer=task.config.match_scorer)
        matcher = FewShotMatcher(shared, memory, config=scoring) if task.condition == "with_naming" else None
        system = System(imdetr, matcher, match_rule=task.config.match_rule)
        named: dict[int, bool] = {}
        looks = SharedLooks()  # each distinct observation perceived and encoded once (reuse.py)
        episode = EpisodeNaming()  # what imported pick-and-place trials need of the naming trials
        rows = []
        for trial_id, kind, file in task.files:
            try:
                with looks.trial(imdetr):
                    row = _replay_file(
                        Path(task.run_dir) / file,
                        kind,
                        system,
                        named,
                        task.config,
                        annotations.get(trial_id),
                        episode=episode,
                        looks=looks,
                    )
            except NametkError as exc:
                row = {
                    "trial_id": trial_id,
                    "kind": kind,
                    "condition": task.condition,
                    "status": "error",
                    "error": f"{file}: {exc}",
                }
            row.setdefault("table_scene_id", task.table_scene_id)
            rows.append(row)
        log.debug(
            "%s: %d observations perceived, %d reused; image features %d computed, %d reused; "
            "candidate crops embedded %d times, reused %d",
            task.name, looks.perceived, looks.reused, looks.image_misses, looks.image_hits,
            shared.computed, shared.reused,
        )
        return rows


def _replay_file(
    path: Path,
    kind: str,
    system: System,
    named: dict[int, bool],
    config: ReplayConfig,
    annotation: TrialAnnotation | None = None,
    *,
    episode: EpisodeNaming | None = None,
    looks: SharedLooks | None = None,
) -> dict[str, Any]:
    from toolkit.recording.reader import open_trial

    trial = open_trial(path)
    if "/ground_truth" not in trial.topic_counts():
        # A trial that says it has no simulator truth (imported: `gt_source` in its metadata) is
        # judged by a person's label or not at all; a simulated trial without its truth is damaged.
        if "gt_source" in trial.metadata:
            from toolkit.evaluate.imported import EpisodeNaming, replay_imported

            held = EpisodeNaming() if episode is None else episode
            return replay_imported(trial, kind, path, system, config, annotation, held)
        raise _missing(path, "/ground_truth")
    spec = _spec_of(trial, path)
    truths = _truths(trial)
    if annotation is not None:  # a person's label judges the trial (toolkit/annotate/labels.py)
        from toolkit.annotate.labels import annotated

        spec, truths = annotated(spec, truths, annotation)
    if kind == "naming":
        outcome, boxes = _replay_naming(trial, spec, system, truths, config, looks=looks)
        shows = trial.metadata.get("shows_index") or spec.instruction.get("meta", {}).get("shows_index")
        if shows not in (None, ""):
            named[int(shows)] = outcome.success
        sr: bool | None = outcome.success
    else:
        outcome, sr = _replay_manipulation(trial, spec, system, truths, named, config, looks=looks)
        targets = (outcome.details or {}).get("targets") or {}
        boxes = {role: t["box_xyxy"] for role, t in targets.items() if t is not None}
    recorded = _recorded_outcome(trial)
    return trial_row(
        spec,
        outcome,
        sr,
        boxes,
        truths,
        recorded_success=bool(recorded["success"]),
        recorded_reason=recorded["reason"],
        gt_source=GT_SOURCE if annotation is None else annotation.gt_source,
        path=path,
    )


def trial_row(
    spec: TrialSpec,
    outcome: TrialOutcome,
    sr: bool | None,
    boxes: dict[str, Any],
    truths: dict[str, ViewTruth],
    *,
    recorded_success: bool | None,
    recorded_reason: str,
    gt_source: str,
    path: Path,
) -> dict[str, Any]:
    """The evaluation table's row of a replayed trial (`sr` None: its outcome is unknown)."""
    return {
        "trial_id": spec.trial_id,
        "kind": spec.kind,
        "condition": spec.condition,
        "instruction_id": spec.instruction_id,
        "pair_id": spec.pair_id,
        "scene_id": spec.scene_id,
        "table_scene_id": spec.table_scene_id,
        "view": spec.instruction["view"],
        "text": spec.instruction["text"],
        "instruction_class": spec.instruction["instruction_class"],
        "predicted_class": outcome.predicted_class,
        "ambiguity": spec.ambiguity,
        "class_ok": outcome.class_ok,
        "phrases_ok": outcome.phrases_ok,
        "boxes_ok": outcome.boxes_ok,
        "success": sr,
        "reason": outcome.reason if sr is not None else "unknown",
        "naming_ok": outcome.naming_ok,
        "recorded_success": recorded_success,
        "recorded_reason": recorded_reason,
        "boxes": json.dumps(boxes),
        "gt_boxes": json.dumps(_true_boxes(spec, truths)),
        "gt_source": gt_source,
        "status": "evaluated",
        "error": "",
        "file": str(path),
    }


def _unscorable_row(trial: TrialLog, kind: str, path: Path) -> dict[str, Any]:
    """A trial without ground truth (imported from a real robot's bag, not annotated): nothing to score
    it against, so every metric and SR are unknown (None), never guessed. The models are not run."""
    meta = trial.metadata
    recorded = trial.json_messages("/trial/outcome")
    outcome = recorded[0] if recorded else {}
    return {
        **{k: meta.get(k, "") for k in ("trial_id", "condition", "instruction_id", "pair_id", "scene_id")},
        **{k: meta.get(k, "") for k in ("table_scene_id", "view", "text")},
        "kind": kind,
        "instruction_class": "",
        "predicted_class": "",
        "ambiguity": "",
        **dict.fromkeys(("class_ok", "phrases_ok", "boxes_ok", "success", "naming_ok")),
        "reason": "no ground truth",
        "recorded_success": outcome.get("success"),
        "recorded_reason": outcome.get("reason", ""),
        "boxes": "{}",
        "gt_boxes": "{}",
        "gt_source": meta.get("gt_source", "none"),
        "status": "evaluated",
        "error": "",
        "file": str(path),
    }


def _true_boxes(spec: TrialSpec, truths: dict[str, ViewTruth]) -> dict[str, list[float] | None]:
    """The judge's box of each target role in the instruction's view (None: not seen there)."""
    from toolkit.evaluate.grounding import target_roles

    truth = truths.get(spec.instruction["view"])
    out: dict[str, list[float] | None] = {}
    for role, index in target_roles(spec.parsed).items():
        seen = None if truth is None or index is None else truth.box_of(index)
        out[role] = None if seen is None else [float(v) for v in seen.box_xyxy]
    return out


def _spec_of(trial: TrialLog, path: Path) -> TrialSpec:
    from toolkit.trials.records import TrialSpec

    meta = trial.metadata
    truth = trial.json_messages("/ground_truth")
    if not truth:
        raise _missing(path, "/ground_truth")
    shows = meta.get("shows_index", "")
    return TrialSpec(
        trial_id=meta["trial_id"],
        kind=meta["kind"],
        condition=meta["condition"],
        instruction_id=meta["instruction_id"],
        scene_id=meta.get("scene_id", ""),
        scene_dir="",
        instruction=truth[0]["instruction"],
        shows_index=int(shows) if shows else None,
    )


def _recorded_outcome(trial: TrialLog) -> dict[str, Any]:
    found = trial.json_messages("/trial/outcome")
    if not found:
        raise _missing(trial.path, "/trial/outcome")
    return found[0]


def _missing(path: Path, topic: str) -> NametkError:
    from toolkit.errors import RecordingError

    return RecordingError(f"{path}: the recording has no {topic} message")


def _truths(trial: TrialLog) -> dict[str, ViewTruth]:
    """The recorded true boxes per view (no masks: the recording keeps boxes for the judge)."""
    payload = trial.json_messages("/ground_truth")[0]
    out = {}
    for view, boxes in payload["views"].items():
        parsed = tuple(
            ObjectBox(
                index=int(b["index"]),
                catalog_id=str(b["catalog_id"]),
                box_xyxy=tuple(b["box_xyxy"]),
                visible_px=int(b["visible_px"]),  # type: ignore[arg-type]
                visible_fraction=float(b["visible_fraction"]),
            )
            for b in boxes
        )
        out[view] = ViewTruth(view, np.zeros((0, 0), np.uint8), parsed)
    return out


def _null_recorder() -> Any:
    from toolkit.trials.clock import TrialClock
    from toolkit.trials.pipeline import Recording
    from toolkit.trials.recorder import TrialRecorder

    return TrialRecorder(
        None, metadata={}, attachments=[], settings=Recording(enabled=False), clock=TrialClock()
    )


def _replay_naming(
    trial: TrialLog,
    spec: TrialSpec,
    system: System,
    truths: dict[str, ViewTruth],
    config: ReplayConfig,
    *,
    looks: SharedLooks | None = None,
) -> tuple[TrialOutcome, dict[str, Any]]:
    """The naming verdict, and the box the model chose in the instruction's own view."""
    from toolkit.trials.naming import name_and_judge, naming_views

    observations = trial.observations()
    views = [v for v in naming_views(spec.instruction["view"], 4) if v in observations]
    if config.views is not None:
        views = views[: config.views]
    looked = []
    for view in views:
        seen = _perceived(observations[view], looks)
        looked.append((seen, truths[view], system.read(seen, spec.instruction["text"])))
    outcome = name_and_judge(spec, system, _null_recorder(), looked)
    if not looked:
        return outcome, {}
    seen, _, prediction = looked[0]
    return outcome, _named_box(seen, prediction)


def _named_box(seen: Seen, prediction: Prediction) -> dict[str, Any]:
    phrases = [p for p in prediction.phrases if p.entity_type == "object_to_be_named"]
    best = max(phrases, key=lambda p: p.score, default=None)
    if best is None:
        return {}
    if best.proposal_index is not None:
        return {"object_to_be_named": list(seen.proposals[best.proposal_index].box_xyxy)}
    return {"object_to_be_named": None if best.box_xyxy is None else list(best.box_xyxy)}


def _replay_manipulation(
    trial: TrialLog,
    spec: TrialSpec,
    system: System,
    truths: dict[str, ViewTruth],
    named: dict[int, bool],
    config: ReplayConfig,
    *,
    looks: SharedLooks | None = None,
) -> tuple[TrialOutcome, bool | None]:
    from toolkit.sim.pickplace import PickPlaceOutcome
    from toolkit.trials.manipulation import acts, judge_manipulation, naming_dependency
    from toolkit.trials.observe import target_payload

    instruction = spec.parsed
    naming_ok = naming_dependency(spec, named)
    view = instruction.view
    truth = truths[view]
    seen = _perceived(trial.observations()[view], looks)
    plan = system.plan(seen, instruction.text)
    targets = {"src": plan.src, "dst": plan.dst}
    recorded = _recorded_outcome(trial)
    rec_targets = (recorded.get("details") or {}).get("targets") or {}
    if not acts(plan, instruction):  # the robot does not move: the verdict is known, as in a live trial
        judged = {r: target_payload(t, _covered_by_box(t, seen, truth)) for r, t in targets.items()}
        outcome = judge_manipulation(instruction, plan, judged, truth, None, naming_ok)
        return outcome, outcome.success
    # The recorded physics judged the pair it was given; an annotation may name another pair.
    episode = (recorded.get("details") or {}).get("episode") or {}
    pair = (instruction.src_index, instruction.dst_index)
    same_pair = (episode.get("src_index"), episode.get("dst_index")) == pair
    same = bool(recorded.get("executed")) and same_pair and all(
        rec_targets.get(r) and rec_targets[r]["proposal_index"] == t.proposal_index  # type: ignore[union-attr]
        for r, t in targets.items()
    )
    if same:
        judged = {r: target_payload(t, rec_targets[r]["judged_object_index"]) for r, t in targets.items()}
        episode = PickPlaceOutcome(**recorded["details"]["episode"])
        outcome = judge_manipulation(instruction, plan, judged, truth, episode, naming_ok)
        return outcome, outcome.success
    if config.resim:
        outcome = _resimulate(trial, spec, system, naming_ok)
        return outcome, outcome.success
    judged = {r: target_payload(t, _covered_by_box(t, seen, truth)) for r, t in targets.items()}
    return judge_manipulation(instruction, plan, judged, truth, None, naming_ok), None


def _perceived(observation: Observation, looks: SharedLooks | None) -> Seen:
    """The observation's proposals: the task's shared ones where the replay has them."""
    from toolkit.trials.system import perceive

    return perceive(observation) if looks is None else looks.seen(observation)


def _covered_by_box(target: Target | None, seen: Seen, truth: ViewTruth) -> int | None:
    """The object whose visible box a chosen proposal's box overlaps with IoU > 0.5 (the best), if any."""
    if target is None or target.proposal_index is None:
        return None
    box = seen.proposals[target.proposal_index].box_xyxy
    scored = [(iou_xyxy(box, b.box_xyxy), b.index) for b in truth.boxes]
    best = max(scored, default=(0.0, None))
    return best[1] if best[0] > IOU_THRESHOLD else None


def _resimulate(trial: TrialLog, spec: TrialSpec, system: System, naming_ok: bool | None) -> TrialOutcome:
    """Run the trial again in MuJoCo from its recorded scene spec, under the models being scored."""
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.pickplace import EpisodeConfig
    from toolkit.sim.scene import SceneSpec
    from toolkit.trials.manipulation import run_manipulation_trial

    scene = SceneSpec.from_dict(json.loads(trial.metadata["scene_spec"]))
    return run_manipulation_trial(
        spec, scene, default_catalog(), system, _null_recorder(), naming_ok=naming_ok, episode=EpisodeConfig()
    )
