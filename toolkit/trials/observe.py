"""The simulated camera rig of a trial, and the messages every trial records about what it saw.

`Cameras.look(view)` renders the trial's world and returns the observation
(depth at whole millimetres, stamped by the trial's clock) for the system and
the view's truth for the judge, as two separate values. The helpers below
turn the system's records into the JSON payloads of the recording's topics
(`toolkit.recording.schema` documents them).
"""

from __future__ import annotations

import dataclasses
from types import TracebackType
from typing import Any

from toolkit.language.records import Instruction
from toolkit.perception.observation import Observation, quantised
from toolkit.sim.render import SceneRenderer, ViewTruth
from toolkit.sim.scene import SceneSpec
from toolkit.sim.world import World
from toolkit.trials.clock import TrialClock
from toolkit.trials.recorder import TrialRecorder
from toolkit.trials.records import TrialSpec
from toolkit.trials.system import Plan, Seen, Target


class Cameras:
    """Renders views of one world at 640x480; a context manager that owns its renderer."""

    def __init__(self, world: World, clock: TrialClock) -> None:
        self.clock = clock
        self._renderer = SceneRenderer(world, amodal=False)

    def __enter__(self) -> Cameras:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._renderer.close()

    def look(self, view: str) -> tuple[Observation, ViewTruth]:
        frame = self._renderer.render_view(view)
        observation = dataclasses.replace(quantised(frame.observation), time_ns=self.clock.now())
        return observation, frame.truth


def instruction_payload(spec: TrialSpec) -> dict[str, Any]:
    """What the system is told: the text, and the trial's identity (no annotation)."""
    instruction = spec.instruction
    return {
        "trial_id": spec.trial_id,
        "instruction_id": spec.instruction_id,
        "kind": spec.kind,
        "condition": spec.condition,
        "text": instruction["text"],
        "view": instruction["view"],
    }


def truth_payload(scene: SceneSpec, instruction: Instruction, truths: list[ViewTruth]) -> dict[str, Any]:
    """The judge's facts: the annotated instruction, the scene spec and the true boxes per view."""
    return {
        "scene_id": scene.scene_id,
        "instruction": instruction.to_dict(),
        "scene": scene.to_dict(),
        "views": {t.view: [b.to_dict() for b in t.boxes] for t in truths},
    }


def prediction_payload(seen: Seen, plan_or_prediction: Any, *, attempt: int = 1) -> dict[str, Any]:
    """I-MDETR's output on one observation, with the proposals it was given."""
    prediction = plan_or_prediction.prediction if isinstance(plan_or_prediction, Plan) else plan_or_prediction
    return {
        "view": seen.observation.view,
        "attempt": attempt,
        **prediction.to_dict(),
        "proposals_xyxy": seen.boxes.tolist(),
    }


def target_payload(target: Target | None, covered: int | None) -> dict[str, Any] | None:
    """A chosen target; `covered` is the judge's reading of which object it is (recorded apart)."""
    if target is None:
        return None
    return {
        "role": target.role,
        "source": target.source,
        "phrase": target.phrase and target.phrase.text,
        "proposal_index": target.proposal_index,
        "box_xyxy": target.box_xyxy,
        "judged_object_index": covered,
    }


def match_payloads(plan: Plan, view: str, *, attempt: int = 1) -> list[dict[str, Any]]:
    """The matcher's scores per proposal for each name the plan looked up."""
    out = []
    for target in (plan.src, plan.dst):
        if target is None or target.match is None:
            continue
        m = target.match
        out.append(
            {
                "view": view,
                "role": target.role,
                "name": m.name,
                "attempt": attempt,
                "found": m.found,
                "index": None if m.index is None else target.candidates[m.index],
                "candidates": list(target.candidates),
                "score": m.score,
                "margin": _finite(m.margin),
                "similarity": _finite(m.similarity),
                "scores": list(m.scores),
            }
        )
    return out


def _finite(value: float) -> float | None:
    """JSON has no infinity: a margin with one candidate is None."""
    return value if abs(value) != float("inf") else None


def record_look(recorder: TrialRecorder, seen: Seen, plan_or_prediction: Any, *, attempt: int = 1) -> None:
    recorder.observation(seen.observation)
    recorder.json("/imdetr/prediction", prediction_payload(seen, plan_or_prediction, attempt=attempt))
    if isinstance(plan_or_prediction, Plan):
        for payload in match_payloads(plan_or_prediction, seen.observation.view, attempt=attempt):
            recorder.json("/matcher/scores", payload)
