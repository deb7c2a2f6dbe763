"""Writing one scene to a directory, and a contact sheet to look at it.

The files are those of a dataset scene (toolkit.dataset.scene_files): per
view `<view>.rgb.png`, `<view>.depth.png` (uint16 millimetres, 0 = no
reading), `<view>.mask.png` (uint8 labels: object k is k + 1, robot 255),
`<view>.json` (boxes, intrinsics, world_from_camera), plus `scene.json` (the
SceneSpec). Added here: `<view>.depth.npy` (float32 metres, exact) and
`contact_sheet.png`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from toolkit.errors import SceneError
from toolkit.sim.render import ViewFrame
from toolkit.sim.scene import SceneSpec


def write_scene(out_dir: Path, spec: SceneSpec, frames: Sequence[ViewFrame]) -> list[Path]:
    """Write a scene spec, its views and a contact sheet; returns the files written."""
    import cv2

    from toolkit.dataset import scene_files

    out_dir.mkdir(parents=True, exist_ok=True)
    scene_files.write_scene(out_dir.parent, out_dir.name, spec, frames)
    for frame in frames:
        np.save(out_dir / f"{frame.view}.depth.npy", frame.depth_m.astype(np.float32))
    cv2.imwrite(str(out_dir / "contact_sheet.png"), contact_sheet(frames)[:, :, ::-1])
    return sorted(out_dir.iterdir())


def draw_boxes(frame: ViewFrame) -> np.ndarray:
    """RGB with each object's visible box and `index:catalog_id` drawn on it."""
    import cv2

    img = np.ascontiguousarray(frame.rgb.copy())
    for box in frame.boxes:
        x0, y0, x1, y1 = (round(v) for v in box.box_xyxy)
        color = _label_color(box.index)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), color, 1)
        cv2.putText(
            img,
            f"{box.index}:{box.catalog_id}",
            (x0, max(10, y0 - 3)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.33,
            color,
            1,
            cv2.LINE_AA,
        )
    cv2.putText(img, frame.view, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return img


def contact_sheet(frames: Sequence[ViewFrame]) -> np.ndarray:
    """Annotated views in a grid of two columns (RGB uint8)."""
    if not frames:
        raise SceneError("a contact sheet needs at least one view")
    tiles = [draw_boxes(f) for f in frames]
    h, w = tiles[0].shape[:2]
    while len(tiles) % 2:
        tiles.append(np.zeros((h, w, 3), dtype=np.uint8))
    rows = [np.concatenate(tiles[i : i + 2], axis=1) for i in range(0, len(tiles), 2)]
    return np.concatenate(rows, axis=0)


def _label_color(index: int) -> tuple[int, int, int]:
    hue = (index * 0.61803) % 1.0
    r, g, b = (int(255 * (0.5 + 0.5 * np.cos(2 * np.pi * (hue + s)))) for s in (0.0, 1 / 3, 2 / 3))
    return (r, g, b)
