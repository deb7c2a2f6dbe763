"""A scene's files: the SceneSpec JSON and, per view, three PNGs and a JSON of boxes and cameras.

The view JSON holds `view`, `intrinsics` (pixels), `world_from_camera`
(4x4, OpenCV convention: x right, y down, z forward) and `boxes` (one per
object seen: instance index, catalog id, pixel `xyxy` of its visible part,
visible pixels, visible fraction).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.dataset import images
from toolkit.dataset.layout import SCENE_SPEC, view_files
from toolkit.errors import DatasetError
from toolkit.sim.cameras import Intrinsics
from toolkit.sim.render import ObjectBox, ViewFrame, make_frame
from toolkit.sim.scene import SceneSpec


def write_scene(root: Path, scene_rel: str, spec: SceneSpec, frames: Sequence[ViewFrame]) -> None:
    """Write the spec and every frame under `root / scene_rel` (overwriting what is there)."""
    folder = root / scene_rel
    folder.mkdir(parents=True, exist_ok=True)
    (folder / SCENE_SPEC).write_text(spec.to_json(), encoding="utf-8")
    for frame in frames:
        paths = view_files(scene_rel, frame.view)
        images.write_rgb(root / paths["rgb"], frame.rgb)
        images.write_depth(root / paths["depth"], frame.depth_m)
        images.write_mask(root / paths["mask"], frame.instance_mask)
        (root / paths["meta"]).write_text(json.dumps(view_meta(frame)), encoding="utf-8")


def view_meta(frame: ViewFrame) -> dict[str, Any]:
    return {
        "view": frame.view,
        "intrinsics": frame.intrinsics.to_dict(),
        "world_from_camera": np.asarray(frame.world_from_camera, dtype=np.float64).tolist(),
        "boxes": [b.to_dict() for b in frame.boxes],
    }


def read_view_meta(root: Path, scene_rel: str, view: str) -> dict[str, Any]:
    path = root / view_files(scene_rel, view)["meta"]
    try:
        return dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"cannot read view file {path}: {exc}") from exc


def boxes_from_meta(meta: dict[str, Any]) -> tuple[ObjectBox, ...]:
    out = []
    for b in meta["boxes"]:
        x0, y0, x1, y1 = (float(v) for v in b["box_xyxy"])
        out.append(
            ObjectBox(
                index=int(b["index"]),
                catalog_id=str(b["catalog_id"]),
                box_xyxy=(x0, y0, x1, y1),
                visible_px=int(b["visible_px"]),
                visible_fraction=float(b["visible_fraction"]),
            )
        )
    return tuple(out)


def intrinsics_from_meta(meta: dict[str, Any]) -> Intrinsics:
    k = meta["intrinsics"]
    return Intrinsics(
        width=int(k["width"]),
        height=int(k["height"]),
        fx=float(k["fx"]),
        fy=float(k["fy"]),
        cx=float(k["cx"]),
        cy=float(k["cy"]),
    )


def read_view(root: Path, scene_rel: str, view: str) -> ViewFrame:
    """Load one stored view as a ViewFrame (depth to within 1 mm of what was rendered)."""
    meta = read_view_meta(root, scene_rel, view)
    paths = view_files(scene_rel, view)
    return make_frame(
        view,
        images.read_rgb(root / paths["rgb"]),
        images.read_depth(root / paths["depth"]),
        intrinsics_from_meta(meta),
        np.asarray(meta["world_from_camera"], dtype=np.float64),
        images.read_mask(root / paths["mask"]),
        boxes_from_meta(meta),
    )


def read_spec(root: Path, scene_rel: str) -> SceneSpec:
    return SceneSpec.load(root / scene_rel / SCENE_SPEC)
