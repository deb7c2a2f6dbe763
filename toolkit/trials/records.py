"""The records a run passes around: trial specs, scene tasks, trial results.

All are frozen and picklable: a `SceneTask` is the unit of parallel work
(one table scene under one condition, with its naming trials first), so
that the memory a manipulation trial needs is built in the same process,
just before it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from toolkit.language.records import Instruction
from toolkit.trials.pipeline import Pipeline

KINDS = ("naming", "manipulation")
STATUSES = ("finished", "interrupted")


@dataclass(frozen=True)
class TrialSpec:
    """One trial: an instruction of the eval set about one scene.

    scene_dir: the scene's folder in the eval set (its `scene.json` is rebuilt
    in MuJoCo); instruction: `Instruction.to_dict()` (its `view` is the camera
    the instruction was written for); for a naming trial, `shows_index` is the
    table scene's object that the naming scene shows.
    """

    trial_id: str
    kind: str
    condition: str
    instruction_id: str
    scene_id: str
    scene_dir: str
    instruction: dict[str, Any]
    shows_index: int | None = None

    @property
    def parsed(self) -> Instruction:
        return Instruction.from_dict(self.instruction)

    @property
    def pair_id(self) -> str:
        """`e0003-p07` and `e0003-w07` (the same instruction without and with names) -> `e0003-07`."""
        if self.kind != "manipulation":
            return ""
        scene, _, slot = self.instruction_id.rpartition("-")
        return f"{scene}-{slot[1:]}"

    @property
    def ambiguity(self) -> str:
        return str(
            self.instruction.get("meta", {}).get("ambiguity_without_naming") or self.instruction["ambiguity"]
        )

    @property
    def placement(self) -> str:
        """How the source would rest on the destination (`Instruction.placement`): "in", "on",
        "top", "awkward" (the stress share, reported apart), or "" (naming trials, older eval sets)."""
        return str(self.instruction.get("placement") or "")

    @property
    def table_scene_id(self) -> str:
        return str(self.instruction.get("meta", {}).get("shows_scene_id") or self.scene_id)


@dataclass(frozen=True)
class SceneTask:
    """One table scene under one condition: its naming trials (with naming), then its manipulation trials."""

    run_dir: str
    run_id: str
    table_scene_id: str
    condition: str
    trials: tuple[TrialSpec, ...]
    pipeline: Pipeline
    provenance: tuple[tuple[str, str], ...]

    @property
    def name(self) -> str:
        return f"scene {self.table_scene_id} ({self.condition}, {len(self.trials)} trials)"


@dataclass(frozen=True)
class TrialResult:
    """One row of `trials.parquet`.

    success: the trial's verdict (for a manipulation with naming, the naming
    trials of its names must have succeeded too, as in the paper); reason:
    why it failed, in pipeline order ("" on success); executed: the robot
    moved; physical_success: the physics check alone (None if not executed);
    naming_ok: the naming trials it depends on succeeded (None without naming);
    pair_id: the same instruction in the other condition has the same pair_id
    ("" for naming trials); ambiguity: the label of the instruction as written
    without names (so both conditions are split the same way). success,
    class_ok and phrases_ok are None for a trial nobody has judged (one
    imported from a real robot's ROS 2 bag, `toolkit.ros2`). placement:
    `TrialSpec.placement` ("awkward" marks the stress share of destinations
    the source does not fit; "" where not known, as in rows written before
    the field existed).
    """

    trial_id: str
    run_id: str
    kind: str
    condition: str
    instruction_id: str
    pair_id: str
    scene_id: str
    table_scene_id: str
    view: str
    text: str
    instruction_class: str
    predicted_class: str
    ambiguity: str
    success: bool | None
    reason: str
    executed: bool
    physical_success: bool | None
    naming_ok: bool | None
    class_ok: bool | None
    phrases_ok: bool | None
    boxes_ok: bool | None
    file: str
    bytes: int
    status: str
    wall_s: float
    placement: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> TrialResult:
        return cls(**raw)


@dataclass(frozen=True)
class TrialOutcome:
    """A trial's verdict and the facts behind it (the `/trial/outcome` message; see `TrialResult`)."""

    success: bool
    reason: str
    predicted_class: str
    executed: bool = False
    physical_success: bool | None = None
    naming_ok: bool | None = None
    class_ok: bool = False
    phrases_ok: bool = False
    boxes_ok: bool | None = None
    details: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
