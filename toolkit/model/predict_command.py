"""`nametk predict`: the shipped I-MDETR on one view of a scene folder, as JSON and an overlay.

The scene folder is what `nametk sim scene` writes. Proposals come from the
view's RGB-D (`toolkit.perception.proposals`), as in every evaluation: the
scene's ground-truth boxes are never read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from toolkit.errors import SceneError
from toolkit.sim.cameras import VIEW_NAMES

if TYPE_CHECKING:
    import numpy as np

    from toolkit.model.records import Prediction

# One colour per entity type (RGB), the proposals in grey.
TYPE_COLOURS = {
    "src": (230, 60, 40),
    "dst": (40, 120, 230),
    "name": (240, 190, 20),
    "object_to_be_named": (60, 190, 80),
}
PROPOSAL_COLOUR = (170, 170, 170)


def summary_lines(prediction: Prediction, proposals_xyxy: np.ndarray) -> list[str]:
    """A few lines for a person: the class, then one line per phrase with its box."""
    top = prediction.instruction_class
    others = ", ".join(f"{name} {p:.2f}" for name, p in prediction.class_probs.items() if name != top)
    lines = [f"{top} ({prediction.class_probs[top]:.2f}; {others})"]
    for p in prediction.phrases:
        box = "no box" if p.box_xyxy is None else "box (" + ", ".join(f"{v:.0f}" for v in p.box_xyxy) + ")"
        chosen = f"  (chosen by the relation {p.relation})" if p.relation else ""
        lines.append(
            f"  {p.entity_type:<18} {p.text!r} [{p.start}, {p.end})  score {p.score:.2f}  "
            f"{box}  box score {p.box_score:.2f}{chosen}"
        )
    lines.append(f"{len(proposals_xyxy)} RGB-D proposals")
    return lines


def draw_prediction(rgb: np.ndarray, prediction: Prediction, proposals_xyxy: np.ndarray) -> np.ndarray:
    """RGB with the proposals in grey and each phrase's box in its entity type's colour."""
    import cv2
    import numpy as np

    img = np.ascontiguousarray(rgb.copy())
    for x0, y0, x1, y1 in np.round(proposals_xyxy).astype(int):
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), PROPOSAL_COLOUR, 1)
    for phrase in prediction.phrases:
        if phrase.box_xyxy is None:
            continue
        x0, y0, x1, y1 = (round(v) for v in phrase.box_xyxy)
        colour = TYPE_COLOURS[phrase.entity_type]
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        label = f"{phrase.entity_type}: {phrase.text}"
        cv2.putText(img, label, (x0, max(12, y0 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    title = prediction.instruction_class
    cv2.putText(img, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return img


def predict(
    scene: Annotated[Path, typer.Option(help="scene folder written by `nametk sim scene`")],
    text: Annotated[str, typer.Option(help="the instruction")],
    view: Annotated[str, typer.Option(help=f"camera: {', '.join(VIEW_NAMES)}")] = "front",
    checkpoint: Annotated[
        Path | None, typer.Option(help="I-MDETR checkpoint folder (default: the shipped one)")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="write an overlay PNG here")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the prediction as JSON")] = False,
) -> None:
    """Ground one instruction in one view of a scene with I-MDETR: class, typed phrases, their boxes.

    Example:

        nametk predict --scene out/demo/scene --text "put the cat figure in the basket" --out pred.png
    """
    if view not in VIEW_NAMES:
        raise SceneError(f"unknown view {view!r}: choose one of {', '.join(VIEW_NAMES)}")
    if not (scene / f"{view}.json").is_file():
        raise SceneError(f"{scene} holds no {view!r} view ({view}.json): write one with `nametk sim scene`")
    from toolkit.dataset.scene_files import read_view
    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, load_checkpoint
    from toolkit.perception.proposals import propose_boxes

    frame = read_view(scene.parent, scene.name, view)
    proposals = propose_boxes(
        frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=frame.world_from_camera
    )
    model = load_checkpoint(checkpoint or DEFAULT_CHECKPOINT_DIR)
    prediction = model.predict(frame.rgb, frame.depth_m, text, proposals)
    if out is not None:
        from toolkit.dataset.images import write_rgb

        out.parent.mkdir(parents=True, exist_ok=True)
        write_rgb(out, draw_prediction(frame.rgb, prediction, proposals))
    if as_json:
        payload = {**prediction.to_dict(), "proposals_xyxy": proposals.tolist()}
        typer.echo(json.dumps(payload, ensure_ascii=False))
    else:
        typer.echo("\n".join(summary_lines(prediction, proposals)))
