"""Writing rendered views to disk, and a contact sheet to look at them.

Per view `<view>_rgb.png`, `<view>_depth_mm.png` (uint16 millimetres, 0 = no
reading), `<view>_depth.npy` (float32 metres), `<view>_seg.png` (uint8
labels: object k is k + 1, robot 255), `<view>_boxes.json` (boxes,
intrinsics, world_from_camera); plus `scene.json` (the SceneSpec) and
`contact_sheet.png`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from toolkit.errors import SceneError
from toolkit.sim.render import ViewFrame
from toolkit.sim.scene import SceneSpec

MAX_DEPTH_MM = np.iinfo(np.uint16).max


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metric depth to uint16 millimetres (rounded; 0 stays 0 = no reading)."""
    return np.clip(np.rint(depth_m * 1000.0), 0, MAX_DEPTH_MM).astype(np.uint16)


def depth_from_mm(depth_mm: np.ndarray) -> np.ndarray:
    return depth_mm.astype(np.float32) / 1000.0


def view_metadata(frame: ViewFrame) -> dict[str, object]:
    """The JSON-able part of a view: boxes, intrinsics, extrinsics."""
    return {
        "view": frame.view,
        "intrinsics": frame.intrinsics.to_dict(),
        "world_from_camera": frame.world_from_camera.tolist(),
        "boxes": [b.to_dict() for b in frame.boxes],
    }


def write_view(out_dir: Path, frame: ViewFrame, *, with_npy: bool = True) -> None:
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = out_dir / frame.view
    fast_png = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok = cv2.imwrite(f"{stem}_rgb.png", frame.rgb[:, :, ::-1], fast_png)
    ok &= cv2.imwrite(f"{stem}_depth_mm.png", depth_to_mm(frame.depth_m), fast_png)
    ok &= cv2.imwrite(f"{stem}_seg.png", frame.instance_mask, fast_png)
    if not ok:
        raise SceneError(f"could not write images under {out_dir}")
    if with_npy:
        np.save(f"{stem}_depth.npy", frame.depth_m.astype(np.float32))
    Path(f"{stem}_boxes.json").write_text(json.dumps(view_metadata(frame), indent=1), encoding="utf-8")


def write_scene(out_dir: Path, spec: SceneSpec, frames: Sequence[ViewFrame]) -> list[Path]:
    """Write a scene spec, its views and a contact sheet; returns the files written."""
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scene.json").write_text(spec.to_json(), encoding="utf-8")
    for frame in frames:
        write_view(out_dir, frame)
    sheet = contact_sheet(frames)
    cv2.imwrite(str(out_dir / "contact_sheet.png"), sheet[:, :, ::-1])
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
